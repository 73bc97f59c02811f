"""How long `fleet` takes to refuse input that is too big, and to give up on a silent server.

These are speed numbers, so they live here and not as wall-clock limits in the test
suite (a loaded machine makes such limits fail). Usage::

    python benchmarks/refusal_times.py          # prints one line per case [s]

Each case must end with exit code 2 (or the viewer's FleetError); the time is the
wall time of that refusal in this process, best of ``REPEAT``.
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIMPLE = ROOT / "demos" / "paper_simple_do.toml"
REPEAT = 3


def big_fleet(directory: Path, n: int) -> Path:
    """The paper scenario with ``n`` point-mass agents on a grid 20 apart."""
    head = SIMPLE.read_text().split("[[agents]]")[0]
    agents = "".join(
        f'[[agents]]\nname = "a{i}"\nrobot = "planar_point_mass"\nq0 = [{20.0 * (i % 300)}, {20.0 * (i // 300)}]\n'
        for i in range(n)
    )
    p = directory / f"fleet_{n}.toml"
    p.write_text(head + agents)
    return p


def refusal_time(argv: list[str]) -> float:
    from fleet.cli.main import main

    best = float("inf")
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        with contextlib.redirect_stderr(io.StringIO()):
            code = main(argv)
        best = min(best, time.perf_counter() - t0)
        if code != 2:
            raise SystemExit(f"{argv}: expected exit 2, got {code}")
    return best


def silent_server_time(timeout: float = 0.3) -> float:
    from fleet.errors import FleetError
    from fleet.viewer.server import connect

    t0 = time.perf_counter()
    try:
        connect("tcp://127.0.0.1:9", timeout=timeout)  # nothing listens on the discard port
    except FleetError:
        return time.perf_counter() - t0
    raise SystemExit("a silent server did not raise")


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        cases = {
            "check: simulation.duration=1e9": ["check", str(SIMPLE), "--set", "simulation.duration=1e9"],
            "check: 10 000 agents": ["check", str(big_fleet(d, 10_000))],
            "check: 100 000 agents": ["check", str(big_fleet(d, 100_000))],
            "sweep: --seeds 0:10000000000": ["sweep", str(SIMPLE), "--seeds", "0:10000000000", "--out", str(d / "s")],
        }
        for name, argv in cases.items():
            try:
                print(f"{name:<36} {refusal_time(argv):8.3f} s", flush=True)
            except (Exception, SystemExit) as exc:  # noqa: BLE001 - a benchmark reports, it does not stop
                print(f"{name:<36} not refused cleanly: {type(exc).__name__}: {exc}", flush=True)
    print(f"{'viewer: silent server (timeout 0.3 s)':<36} {silent_server_time():8.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

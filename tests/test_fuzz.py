"""Robustness: bad input anywhere gets exit 2 and one clear line, never a traceback;
Ctrl-C during ``fleet run`` exits 1 with the partial run saved.

The fuzz test mutates the demo scenarios (byte flips, deleted lines, duplicated
tables, values of wrong types, huge numbers, unicode) and feeds them to
``fleet check`` in-process.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fleet.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
DEMOS = sorted((ROOT / "demos").glob("*.toml"))
BASES = [p.read_bytes() for p in DEMOS]
SIMPLE = ROOT / "demos" / "paper_simple_do.toml"

WEIRD_VALUES = [
    '"x"',
    '""',
    "true",
    "[]",
    "[[1.0]]",
    "{ a = 1 }",
    "1e308",
    "-1e308",
    "1e400",
    "nan",
    "-inf",
    "0",
    "-1",
    "0.0",
    "99999999999999999999",
    "-9223372036854775808",
    '"é漢字\u202e😀"',
    "1979-05-27T07:32:00Z",
    '[1, "a"]',
    "[1e308, 1e308]",
    '"/dev/zero"',
    '"../nope.urdf"',
    "[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
    "1e-300",
    "[nan, 1.0]",
]


MUTATIONS = [
    "flip",
    "delete",
    "delete",
    "duplicate",
    "duplicate",
    "value",
    "value",
    "value",
    "value",
    "insert",
]


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


@st.composite
def mutated_scenario(draw) -> bytes:
    data = bytearray(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(MUTATIONS))
        lines = _lines(bytes(data))
        if kind == "flip":
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
            continue
        if kind == "delete":
            i = draw(st.integers(0, len(lines) - 1))
            del lines[i : i + draw(st.integers(1, 4))]
        elif kind == "duplicate":  # a table header and what follows it, repeated
            heads = [i for i, ln in enumerate(lines) if ln.strip().startswith(b"[")] or [0]
            i = draw(st.sampled_from(heads))
            lines[i:i] = lines[i : i + draw(st.integers(1, 8))]
        elif kind == "value":
            keyed = [
                i for i, ln in enumerate(lines) if b"=" in ln and not ln.lstrip().startswith(b"#")
            ]
            i = draw(st.sampled_from(keyed))
            value = draw(
                st.one_of(
                    st.sampled_from(WEIRD_VALUES),
                    st.floats(allow_nan=False, allow_infinity=False).map(repr),
                    st.integers(-(2**70), 2**70).map(str),
                    st.text(max_size=20).map(json.dumps),
                )
            )
            lines[i] = lines[i].split(b"=", 1)[0] + b"= " + value.encode()
        else:
            i = draw(st.integers(0, len(lines)))
            lines.insert(i, draw(st.text(max_size=30)).encode("utf-8", "surrogatepass"))
        data = bytearray(b"\n".join(lines))
    return bytes(data)


@pytest.mark.slow
@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=mutated_scenario())
def test_fleet_check_never_crashes_on_mutated_scenarios(tmp_path, capsys, data):
    path = tmp_path / "fuzz.toml"
    path.write_bytes(data)
    capsys.readouterr()
    try:
        code = main(["check", str(path)])
    except SystemExit as exc:  # argparse --help/--version paths only
        code = exc.code
    out, err = capsys.readouterr()
    assert code in (0, 2), err
    assert "Traceback" not in err
    if code == 2:
        assert err.startswith("fleet: error: ") or err.startswith("usage:"), err
        assert len(err.strip().splitlines()) <= 2, err
    else:
        assert ": ok: " in out


OVERRIDE_KEYS = [
    "simulation.duration",
    "simulation.dt",
    "simulation.record_dt",
    "simulation.control_rate",
    "simulation.integrator",
    "formation.target",
    "formation.edges",
    "formation.graph",
    "formation.r_bar",
    "formation.avoidance_gain",
    "control.boundary_layer",
    "observer.type",
    "observer.L",
    "observer.s",
    "observer.eta",
    "observer.omega",
    "disturbance[0].period",
    "disturbance[0].low",
    "agents[0].q0",
    "agents[1].v0",
    "agents[2].offset",
    "agents[0].d_hat0",
    "agents[1].frame",
    "agents[0].points",
    "agents[0].armature",
    "agents[1].base",
    "agents[2].locked_joints",
    "agents[0].observer",
    "agents[1].disturbance",
    "agents[0].robot",
]


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    demo=st.sampled_from(DEMOS),
    key=st.sampled_from(OVERRIDE_KEYS),
    value=st.one_of(
        st.sampled_from(
            WEIRD_VALUES
            + [
                "{ position = [0.0, 0.0, 1e300], rpy = [nan, 0.0, 0.0] }",
                '[["a1", "a1"]]',
                '[["a1", "zz"]]',
                '"rk4"',
                '"scipy"',
                '[{ type = "sine", amplitude = 1e300, frequency = 1e300 }]',
                '{ type = "advanced", L = [[1.0, 2.0], [3.0, -4.0]] }',
            ]
        ),
        st.lists(st.floats(width=32), max_size=7).map(
            lambda v: json.dumps(v).replace("NaN", "nan").replace("Infinity", "inf")
        ),
    ),
)
def test_fleet_check_never_crashes_on_odd_overrides(capsys, demo, key, value):
    code = main(["check", str(demo), "--set", f"{key}={value}"])
    err = capsys.readouterr().err
    assert code in (0, 2) and "Traceback" not in err, err


# ------------------------------------------------------------------ bad input
def _big_fleet(tmp_path: Path, n: int) -> Path:
    head = SIMPLE.read_text().split("[[agents]]")[0]
    agents = "".join(
        f'[[agents]]\nname = "a{i}"\nrobot = "planar_point_mass"\n'
        f"q0 = [{20.0 * (i % 300)}, {20.0 * (i // 300)}]\n"
        for i in range(n)
    )
    p = tmp_path / "big.toml"
    p.write_text(head + agents)
    return p


def _unreadable(tmp_path: Path) -> Path:
    p = tmp_path / "secret.toml"
    p.write_bytes(SIMPLE.read_bytes())
    p.chmod(0)
    return p


# Only what tests/test_cli.py and tests/test_scenario.py do not cover already
# (empty/binary/invalid files, wrong types, NaN, R <= r, typos, shapes live there).
CASES = {
    "inf": (lambda t: SIMPLE, ["formation.sensing_radius=inf"], "formation.sensing_radius"),
    "latin-1 text": (lambda t: _write(t, 'name = "caf\xe9"'.encode("latin-1")), [], "not UTF-8"),
    "negative seed": (lambda t: SIMPLE, ["simulation.seed=-1"], "simulation.seed: "),
    "negative pulse seed": (lambda t: SIMPLE, ["disturbance[0].seed=-3"], "disturbance[0].seed: "),
    "duration 1e9": (lambda t: SIMPLE, ["simulation.duration=1e9"], "GB"),
    "duration 1e308": (lambda t: SIMPLE, ["simulation.duration=1e308"], "steps"),
    "duration and record_dt 1e308": (
        lambda t: SIMPLE,
        ["simulation.duration=1e308", "simulation.record_dt=1e308"],
        "simulation.duration: ",
    ),
    "no eta for an enormous mass": (lambda t: SIMPLE, ["agents[0].armature=1e308"], "observer.eta"),
    "100000 agents": (lambda t: _big_fleet(t, 100_000), [], "100000 agents"),
}
SLOW_CASES = {"100000 agents"}  # parsing 100 000 [[agents]] tables alone takes seconds


def _write(tmp_path: Path, data: bytes) -> Path:
    p = tmp_path / "bad.toml"
    p.write_bytes(data)
    return p


@pytest.mark.parametrize(
    "case", [pytest.param(c, marks=pytest.mark.slow) if c in SLOW_CASES else c for c in CASES]
)
def test_bad_input_exits_2_with_one_clear_line(tmp_path, capsys, case):
    # How fast a refusal comes is a benchmark's business (benchmarks/refusal_times.py),
    # not a wall-clock limit here: that fails on a loaded machine.
    make, overrides, match = CASES[case]
    path = make(tmp_path)
    code = main(["check", str(path), *sum((["--set", o] for o in overrides), [])])
    err = capsys.readouterr().err
    assert code == 2 and match in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their mode")
def test_an_unreadable_file_exits_2(tmp_path, capsys):
    assert main(["check", str(_unreadable(tmp_path))]) == 2
    assert "permission denied" in capsys.readouterr().err


# ------------------------------------------------------------ single runs
def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_ctrl_c_during_fleet_run_saves_the_partial_run(tmp_path):
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "fleet",
        "run",
        str(SIMPLE),
        "--out",
        str(out),
        "--quiet",
        "--no-plots",
        "--set",
        "simulation.duration=200",
    ]
    # a shell's background job (e.g. a test run started with `&`) ignores SIGINT, and so would the child
    def default_sigint():
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and _cpu_seconds(p.pid) < 3.0:
        time.sleep(0.1)  # imports and building take about 1.5 s of CPU; then it simulates
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 1, err
    assert "interrupted" in err and "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and 0 < summary["sim_time_s"] < 200
    with np.load(out / "trajectory.npz") as z:
        assert 1 < len(z["t"]) < 20001 and z["q"].shape[1:] == (4, 2)

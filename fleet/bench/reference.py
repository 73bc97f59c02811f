"""Stored demo trajectories that ``tests/test_fastpath.py`` compares every simulation against.

``tests/data/fastpath_reference.npz`` holds, for each case of :data:`CASES`, every
``EVERY``-th recorded sample of a 2 s run. The test requires ``simulate`` to stay
within 1e-9 (relative to each array's largest entry) of them: a regression guard
for the results. (The fast path's *correctness* is checked independently, state by
state, against the per-agent oracle ``tests/oracle.py``.)

Regenerate after an *intended* change of results, from a checkout (the demos are
read from ``--repo``), for all cases or the named ones (the others are kept)::

    python -m fleet.bench.reference --repo . [--case NAME ...]

History: the file was first written by the per-agent evaluation of the code before
the stacked evaluator; the sampled-data cases were rewritten when the controller's
observer update became the backward-Euler tick of :func:`fleet.controller.kernels.observer_prepare`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fleet.io.scenario import load_scenario
from fleet.loop.simulation import simulate

OUT = Path("tests") / "data" / "fastpath_reference.npz"  # relative to the repository
DURATION = 2.0  # [s] simulated
EVERY = 10  # keep every 10th recorded sample (record_dt = 0.01 s in the demos)
SIE = 'simulation.integrator="semi_implicit_euler"'

#: name: (scenario, overrides, end [s]). ur5_fleet with semi-implicit Euler is
#: compared until 1.5 s only: its discontinuous robust term (boundary_layer = 0)
#: chatters later and amplifies a perturbation of 1e-15 of q0 to 1e-4.
CASES = {
    "paper_simple_do": ("demos/paper_simple_do.toml", [], DURATION),
    "paper_advanced_do": ("demos/paper_advanced_do.toml", [], DURATION),
    "two_link_fleet": ("demos/two_link_fleet.toml", [], DURATION),
    "ur5_fleet": ("demos/ur5_fleet.toml", [], DURATION),
    "mixed_fleet": ("demos/mixed_fleet.toml", [], DURATION),
    "paper_simple_do_sie": ("demos/paper_simple_do.toml", [SIE], DURATION),
    "paper_advanced_do_sie": ("demos/paper_advanced_do.toml", [SIE], DURATION),
    "two_link_fleet_sie": ("demos/two_link_fleet.toml", [SIE], DURATION),
    "ur5_fleet_sie": ("demos/ur5_fleet.toml", [SIE], 1.5),
    "mixed_fleet_sie": ("demos/mixed_fleet.toml", [SIE], DURATION),
    "paper_simple_do_sampled": ("demos/paper_simple_do.toml", ["simulation.control_rate=200.0"], DURATION),
    "ur5_fleet_sampled": ("demos/ur5_fleet.toml", ["simulation.control_rate=100.0"], DURATION),
    "ur5_fleet_limits": (
        "demos/ur5_fleet.toml", ["control.torque_limits=true", "control.boundary_layer=0.05"], DURATION
    ),
    "paper_simple_do_neighbors": (
        "demos/paper_simple_do.toml", ['formation.avoid="neighbors"', 'observer.type="none"'], DURATION
    ),
    "two_link_fleet_nograv": ("demos/two_link_fleet.toml", ["control.gravity_compensation=false"], DURATION),
}

#: The stored results are those of the demos before their cell tables (issue 19: the table,
#: self-collision, joint limits); each case is loaded with these off. The demos with them are
#: checked against their own barriers' bounds in tests/test_cell_closed_loop.py.
CELL_OFF = ["obstacles=[]", "self_collision={enabled = false}", "joint_limits={enabled = false}"]

#: per-agent arrays compared, and stacked ones
AGENT_KEYS = ("q", "v", "tau", "d", "d_hat")
ARRAY_KEYS = ("t", "points", "e_norm")


def load(name: str, repo: Path | str = "."):
    """The scenario of case ``name``, its demo read from the repository ``repo``."""
    path, overrides, end = CASES[name]
    return load_scenario(Path(repo) / path, [f"simulation.duration={end!r}", *CELL_OFF, *overrides])


def record(result) -> dict[str, np.ndarray]:
    """The compared arrays of a run, every EVERY-th sample (and the last)."""
    n = len(result.t)
    keep = np.unique(np.r_[np.arange(0, n, EVERY), n - 1])
    out = {f"arrays/{k}": np.asarray(result.arrays[k])[keep] for k in ARRAY_KEYS}
    for k in AGENT_KEYS:
        for i, a in enumerate(result.agent_arrays[k]):
            out[f"agent/{k}/{i}"] = np.asarray(a)[keep]
    out["summary/min_distance"] = np.array(result.summary["min_distance"])
    out["summary/saturated"] = np.array(result.summary["saturated_evaluations"])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fleet.bench.reference", description=__doc__.split("\n")[0])
    parser.add_argument("--repo", default=".", help="repository with demos/ and tests/data/ (default: .)")
    parser.add_argument("--case", action="append", choices=list(CASES), help="only these cases (repeatable)")
    args = parser.parse_args(argv)
    out = Path(args.repo) / OUT
    data = dict(np.load(out)) if out.is_file() and args.case else {}
    for name in args.case or list(CASES):
        data = {k: v for k, v in data.items() if not k.startswith(name + "/")}
        for key, value in record(simulate(load(name, args.repo))).items():
            data[f"{name}/{key}"] = value
        print(name)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **data)
    tmp.replace(out)
    print(f"wrote {out} ({out.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

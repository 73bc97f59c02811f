"""Write tests/data/fastpath_reference.npz: demo trajectories from the per-agent evaluation.

The stored file holds the trajectories of the code before the stacked
evaluator (fleet/stacked.py). ``FleetSystem.rates_reference`` evaluates the
closed loop agent by agent as ``FleetSystem.rates`` did then, so this script
reproduces that file bit for bit, except for the sampled-data cases (within
1e-14), whose plant is now evaluated by the stacked evaluator.
tests/test_fastpath.py checks that ``simulate`` stays within 1e-12 (relative
to each array's largest entry) of these trajectories.

Run from the repository root after an *intended* change of the results:

    .venv/bin/python benchmarks/capture_reference.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fleet.scenario import load_scenario
from fleet.simulation import simulate
from fleet.system import FleetSystem

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "tests" / "data" / "fastpath_reference.npz"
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

#: per-agent arrays compared, and stacked ones
AGENT_KEYS = ("q", "v", "tau", "d", "d_hat")
ARRAY_KEYS = ("t", "points", "e_norm")


def load(name: str):
    path, overrides, end = CASES[name]
    return load_scenario(ROOT / path, [f"simulation.duration={end!r}", *overrides])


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


def main() -> None:
    fast = FleetSystem.rates
    FleetSystem.rates = FleetSystem.rates_reference
    try:
        data = {}
        for name in CASES:
            for key, value in record(simulate(load(name))).items():
                data[f"{name}/{key}"] = value
            print(name)
    finally:
        FleetSystem.rates = fast
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT, **data)
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()

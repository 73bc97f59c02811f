"""FleetController driving MuJoCo models of the same URDFs, written out as a cell's loop would be.

Needs the optional extra:  pip install -e ".[mujoco]"
Run:                       python demos/mujoco_plant.py [SCENARIO] [--rate HZ]

The same run is one line of the command line, `fleet run SCENARIO --out DIR --set
simulation.engine=mujoco` (docs/scenarios.md); this script shows the loop behind it with the
package's MuJoCo plant (fleet.plant.mujoco_plant): measure qpos/qvel, ask the controller for
torques, hold them over the control period while MuJoCo steps. It then prints the largest gap [m]
between the tracked points and fleet's own (Pinocchio) sampled run of the same scenario.

MuJoCo's warnings (an unstable step, a bad inertia) are printed on stderr and kept in the
result (``warnings``; fleet.plant.mujoco_plant.mujoco_warnings); without a handler MuJoCo would
also append them to MUJOCO_LOG.TXT in the working directory, e.g. the top of a checkout.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import fleet
from fleet.io.build import build_plant_spec
from fleet.io.scenario import load_scenario
from fleet.loop.simulation import simulate
from fleet.plant.mujoco_plant import MuJoCoPlant, mujoco_warnings

__all__ = ["mujoco_warnings", "run"]


def run(scenario_path: str, rate: float) -> dict:
    """Drive MuJoCo with FleetController; returns the tracked points of both runs, the gap [m] and
    MuJoCo's warnings."""
    with mujoco_warnings() as seen:
        out = _run(scenario_path, rate)
    return {**out, "warnings": seen}


def _run(scenario_path: str, rate: float) -> dict:
    sc = load_scenario(scenario_path, [f"simulation.control_rate={rate!r}"])
    ctrl = fleet.FleetController.from_scenario(sc)  # the controller: the FleetSpec alone
    agents = ctrl.spec.agents
    sim = sc.cfg.simulation
    plant_spec = build_plant_spec(sc, ctrl.spec)  # the plant's side of the scenario: true robots, disturbances
    plant = MuJoCoPlant(plant_spec, ctrl.spec.layout, sim.dt, sim.integrator)
    q, v = ctrl.initial_state
    plant.reset(q, v)
    ctrl.reset(q, v)
    steps, every = int(round(sim.duration / sim.dt)), max(1, int(round(1.0 / (rate * sim.dt))))
    record = max(1, int(round(sim.record_dt / sim.dt)))
    points, taus = [], None
    for n in range(steps + 1):
        t = n * sim.dt
        q, v = plant.state()
        if n % every == 0:
            taus = ctrl(t, q, v)  # the controller sees measured q, q̇ only
        if n % record == 0:
            points.append([a.robot.frame_position(qi, a.frame) for a, qi in zip(agents, q, strict=True)])
        if n < steps:
            plant.step(t, taus)
    ours = simulate(sc)
    x_mj, x_fleet = np.array(points), ours.arrays["x"]
    T = min(len(x_mj), len(x_fleet))
    gap = float(np.linalg.norm(x_mj[:T] - x_fleet[:T], axis=2).max())
    return {"mujoco": x_mj, "fleet": x_fleet, "gap": gap, "fleet_summary": ours.summary}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenario", nargs="?", default=str(Path(__file__).with_name("ur5_fleet.toml")))
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz] (default 1000)")
    args = parser.parse_args(argv)
    out = run(args.scenario, args.rate)
    print(f"largest distance between MuJoCo's and fleet's tracked points: {1e3 * out['gap']:.3f} mm")
    print(f"fleet's run: collision_free = {out['fleet_summary']['collision_free']}, "
          f"formation error at the end {out['fleet_summary']['formation_error_final']:.4g} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())

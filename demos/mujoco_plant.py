"""FleetController driving MuJoCo models of the same URDFs: the controller on a plant it did not model.

Needs the optional extra:  pip install -e ".[mujoco]"
Run:                       python demos/mujoco_plant.py [SCENARIO] [--rate HZ]

Each agent's URDF is compiled by MuJoCo (visuals and collisions stripped, no
contacts), so MuJoCo integrates its own rigid-body dynamics; the scenario's
external disturbances are applied to it as generalised forces. At every control
tick the script measures MuJoCo's qpos/qvel, asks `fleet.FleetController` for
torques (zero-order hold) and steps MuJoCo. It then compares the tracked points
with fleet's own sampled-data run of the same scenario and prints the largest
gap [m].

MuJoCo's warnings (an unstable step, a bad inertia) are printed on stderr and
kept in the result (``warnings``); without a handler MuJoCo would also append
them to MUJOCO_LOG.TXT in the working directory, e.g. the top of a checkout.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import sys
from pathlib import Path

import numpy as np

import fleet
from fleet.io.build import build_plant_spec
from fleet.io.scenario import load_scenario
from fleet.loop.simulation import simulate

COMPILER = '<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false"/></mujoco>'


def mujoco_model(urdf: Path, dt: float):
    """A MuJoCo model of a URDF (no visuals, no collisions, RK4 at dt [s])."""
    import mujoco

    text = urdf.read_text()
    text = re.sub(r"<visual.*?</visual>|<collision.*?</collision>", "", text, flags=re.S)
    text = re.sub(r"(<robot[^>]*>)", r"\1" + COMPILER, text, count=1)
    model = mujoco.MjModel.from_xml_string(text)
    model.opt.timestep = dt
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return model


@contextlib.contextmanager
def mujoco_warnings():
    """MuJoCo's warnings as a list (also printed on stderr), never written to MUJOCO_LOG.TXT."""
    import mujoco

    seen: list[str] = []

    def handler(message: str) -> None:
        seen.append(message)
        print(f"mujoco: warning: {message}", file=sys.stderr)

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(handler)
    try:
        yield seen
    finally:
        mujoco.set_mju_user_warning(previous)


def run(scenario_path: str, rate: float) -> dict:
    """Drive MuJoCo with FleetController; returns the tracked points of both runs, the gap [m] and
    MuJoCo's warnings."""
    with mujoco_warnings() as seen:
        out = _run(scenario_path, rate)
    return {**out, "warnings": seen}


def _run(scenario_path: str, rate: float) -> dict:
    import mujoco

    sc = load_scenario(scenario_path, [f"simulation.control_rate={rate!r}"])
    ctrl = fleet.FleetController.from_scenario(sc)  # the controller: the FleetSpec alone
    agents = ctrl.spec.agents
    disturbances = build_plant_spec(sc, ctrl.spec).disturbances  # the plant's side of the scenario
    if any(a.nq != a.nv for a in agents):
        raise SystemExit("this example handles robots with nq == nv only")
    dt = sc.cfg.simulation.dt
    models = [mujoco_model(a.robot.source.urdf, dt) for a in agents]
    datas = [mujoco.MjData(m) for m in models]
    for a, m, d in zip(agents, models, datas, strict=True):  # same joints, same order as Pinocchio's
        names = [m.joint(j).name for j in range(m.njnt)]
        if tuple(names) != a.robot.joint_names:
            raise SystemExit(f"joint order differs for {a.name}: {names} vs {a.robot.joint_names}")
        d.qpos[:], d.qvel[:] = a.q0, a.v0
        mujoco.mj_forward(m, d)
    ctrl.reset([d.qpos.copy() for d in datas], [d.qvel.copy() for d in datas])
    steps = int(round(sc.cfg.simulation.duration / dt))
    every = max(1, int(round(1.0 / (rate * dt))))
    record = max(1, int(round(sc.cfg.simulation.record_dt / dt)))
    points, taus = [], None
    for n in range(steps + 1):
        t = n * dt
        if n % every == 0:
            taus = ctrl(t, [d.qpos.copy() for d in datas], [d.qvel.copy() for d in datas])
        if n % record == 0:
            points.append([a.robot.frame_position(d.qpos, a.frame) for a, d in zip(agents, datas, strict=True)])
        if n == steps:
            break
        for dist, m, d, tau in zip(disturbances, models, datas, taus, strict=True):
            d.qfrc_applied[:] = tau + dist(t)
            mujoco.mj_step(m, d)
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

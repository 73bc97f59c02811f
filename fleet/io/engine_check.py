"""``simulation.engine``: what a scenario must satisfy to run on MuJoCo (:mod:`fleet.plant.mujoco_plant`)."""

from __future__ import annotations

from .scenario import Scenario


def control_rate(sim) -> float:
    """The controller's rate [Hz] of a run (0: continuous): ``simulation.control_rate``, or 1/dt on MuJoCo
    with control_rate = 0 (MuJoCo's loop ticks at every step)."""
    rate = float(sim.control_rate)
    return 1.0 / float(sim.dt) if rate == 0 and sim.engine == "mujoco" else rate


def check_engine(sc: Scenario) -> None:
    """Refuse (ScenarioError, exit 2) what ``engine = "mujoco"`` cannot run, naming the key.

    MuJoCo must be installed (``fleet[mujoco]``), the integrator fixed-step (``rk4`` or
    ``semi_implicit_euler``; MuJoCo has no adaptive scipy counterpart), every agent's model error
    expressible in MuJoCo (:func:`fleet.plant.mujoco_plant.unsupported_keys`).
    """
    sim = sc.cfg.simulation
    if sim.engine != "mujoco":
        return
    from ..errors import FleetError
    from ..plant.mujoco_plant import import_mujoco, unsupported_keys

    try:
        import_mujoco()
    except FleetError as exc:
        raise sc.error("simulation.engine", str(exc)) from None
    if sim.integrator == "scipy":
        raise sc.error("simulation.integrator", "engine = 'mujoco' integrates with MuJoCo's fixed step: use "
                                                "integrator = 'rk4' or 'semi_implicit_euler', not 'scipy'")
    for i, a in enumerate(sc.cfg.agents):
        for key, why in unsupported_keys(a.plant):
            raise sc.error(f"agents[{i}].plant.{key}", f"not available with simulation.engine = 'mujoco': {why}; "
                                                       "use engine = 'pinocchio' or drop the key")

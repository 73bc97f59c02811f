"""Turn a validated :class:`~fleet.io.scenario.Scenario` into the fleet's descriptions and closed loop.

- :func:`fleet.io.fleet_spec.build_fleet_spec` (re-exported here): the controller's
  :class:`~fleet.controller.spec.FleetSpec` (with its :class:`~fleet.controller.layout.Layout`), all a
  :class:`~fleet.controller.controller.FleetController` needs;
- :func:`build_plant_spec`: the plant's :class:`~fleet.plant.spec.PlantSpec` (true robots, disturbances, friction);
- :func:`build_system`: both, the simulation settings checked, joined in a :class:`~fleet.loop.system.FleetSystem`.

The plant and the simulation are checked here (model errors, simulation settings, the fixed
step's stiffness, the record size), each error naming its key path in the scenario file.
"""

from __future__ import annotations

import numpy as np

from ..controller.gains import ControlGains
from ..controller.spec import FleetSpec
from ..errors import RobotError
from ..loop.system import FleetSystem
from ..mathematics.observers import AdvancedObserver, SimpleObserver
from ..plant.spec import PlantSpec
from ..robot.model_error import plant_robot
from ..robot.robot import Robot
from .derived import check_derived
from .engine_check import check_engine
from .fleet_spec import (
    agent_disturbance,
    base_placement,
    build_fleet_spec,
    check_formation,
    fleet_spec_and_disturbances,
)
from .observer_filter import observer_filters
from .resources import memory_budget
from .scenario import Scenario
from .sensing_config import check_latency
from .supervisor_config import supervisor_options

__all__ = ["base_placement", "build_fleet_spec", "build_plant_spec", "build_system"]

MAX_RECORD_BYTES = 4e9  # refuse runs whose recorded arrays would exceed this
MAX_STEPS = 1e12  # refuse runs with more integration steps (years of wall time, and int overflow)


def _plant(sc: Scenario, i: int, a, nominal: Robot):
    """The plant's robot and friction of agent i (its model error, :mod:`fleet.robot.model_error`)."""
    if a.plant is None:
        return nominal, None
    key = f"agents[{i}].plant"
    try:
        return plant_robot(nominal, a.plant, a.armature)
    except RobotError as exc:
        msg = str(exc)
        sub = ("payload" if "payload" in msg or "carry" in msg else "mass_scale" if "scale" in msg
               else "friction.viscous" if "friction.viscous" in msg else "friction.coulomb" if "friction" in msg
               else "armature" if "armature" in msg else "robot")
        raise sc.error(f"{key}.{sub}", msg) from None


def build_plant_spec(sc: Scenario, spec: FleetSpec, disturbances=None) -> PlantSpec:
    """The plant of a scenario (:class:`~fleet.plant.spec.PlantSpec`): true robots, disturbances, friction.

    Args:
        disturbances: the agents' d_i(t) if already built (by :func:`build_fleet_spec`'s design of the
            observer bounds), else built here.
    """
    if disturbances is None:
        disturbances = [agent_disturbance(sc, i, a, ag.robot.nv)
                        for i, (a, ag) in enumerate(zip(sc.cfg.agents, spec.agents, strict=True))]
    robots, friction = [], []
    for i, (a, ag) in enumerate(zip(sc.cfg.agents, spec.agents, strict=True)):
        rb, f = _plant(sc, i, a, ag.robot)
        robots.append(rb)
        friction.append(f)
    return PlantSpec(tuple(robots), tuple(disturbances), tuple(friction), spec.robots)


def build_system(sc: Scenario) -> tuple[FleetSystem, dict]:
    """Build the closed-loop system of a scenario (its FleetSpec, PlantSpec and simulation settings,
    all validated); also returns per-agent observer info."""
    check_formation(sc)
    _check_simulation(sc)
    check_engine(sc)
    _check_memory_early(sc)
    spec, disturbances, info = fleet_spec_and_disturbances(sc)
    plant_spec = build_plant_spec(sc, spec, disturbances)
    for i, a in enumerate(sc.cfg.agents):
        if a.plant is not None:
            info["observers"][i]["model_error"] = True
    _check_stiffness(sc, spec.agents, spec.gains)
    observer_filters(sc)  # refused in a continuous run
    supervisor_options(sc, spec.robots)  # idem; per-joint bounds of the right length
    check_latency(sc, spec.agents, spec.gains.b)  # the guard of a sampled run ([sensing] refused in a continuous one)
    system = FleetSystem(spec, plant_spec)
    _check_memory(sc, system)
    check_derived(sc, system, info["observers"])  # V_col(0), V̄, M(q0), ... finite, or the key that overflowed
    return system, info


def _check_simulation(sc: Scenario) -> None:
    """The simulation settings against each other (dt, duration, record_dt, control_rate)."""
    sim = sc.cfg.simulation
    if sim.dt > sim.duration:
        raise sc.error("simulation.dt", f"dt = {sim.dt} is longer than the duration {sim.duration}")
    if not sim.duration / sim.dt <= MAX_STEPS:
        raise sc.error(
            "simulation.duration",
            f"{sim.duration:g} s at dt = {sim.dt:g} s is {sim.duration / sim.dt:.3g} steps "
            f"(at most {MAX_STEPS:.0e}); shorten the duration or raise dt",
        )
    if sim.record_dt < sim.dt:
        raise sc.error("simulation.record_dt", f"record_dt = {sim.record_dt} must be >= dt = {sim.dt}")
    if sim.record_dt > sim.duration:
        raise sc.error(
            "simulation.record_dt", f"record_dt = {sim.record_dt} is longer than the duration {sim.duration}"
        )
    ratio = sim.record_dt / sim.dt
    if abs(ratio - round(ratio)) > 1e-6 * ratio:
        raise sc.error(
            "simulation.record_dt",
            f"record_dt = {sim.record_dt} must be a whole multiple of dt = {sim.dt} "
            f"(e.g. {round(ratio) * sim.dt:g})",
        )
    if sim.control_rate > 0 and 1.0 / sim.control_rate < sim.dt * (1 - 1e-9):
        raise sc.error("simulation.control_rate", f"{sim.control_rate} Hz is faster than 1/dt = {1 / sim.dt:g} Hz")


#: Largest h·λ of a decaying mode -λ that each fixed-step integrator damps, with a 10 % margin: RK4's
#: real stability interval ends at 2.785, explicit Euler's (the velocity and δ of semi-implicit Euler) at 2.
STIFFNESS_LIMIT = {"rk4": 0.9 * 2.785, "semi_implicit_euler": 0.9 * 2.0}


def _lambda_min_M(robot: Robot, q0: np.ndarray, cache: dict) -> float:
    """Smallest eigenvalue of M(q) over q0 and 64 seeded random configurations (M does not depend on the base)."""
    key = (robot.name, robot.locked_joints, tuple(robot.armature))
    if key not in cache:
        rng = np.random.default_rng(0)
        qs = [q0] + [robot.random_configuration(rng) for _ in range(64)]
        cache[key] = min(float(np.linalg.eigvalsh(robot.mass_matrix(q))[0]) for q in qs)
    return cache[key]


def _check_stiffness(sc: Scenario, agents, gains: ControlGains) -> None:
    r"""Refuse continuous-time runs whose fixed step cannot damp the loop's fastest modes.

    The simple observer's error obeys ė = −s M⁻¹ e and the damped velocity q̈ = −b M⁻¹ q̇ + …;
    the advanced observer's ė = −L e + ḋ. A fixed-step integrator is stable on a mode −λ only
    while h·λ stays below its limit (:data:`STIFFNESS_LIMIT`), with λ = s/λ_min(M), b/λ_min(M)
    or the largest |eigenvalue| of L (λ_min(M) sampled as in σ̄). The message gives the fixes:
    a smaller gain or dt, or more armature.

    Sampled runs (``simulation.control_rate > 0``, or ``engine = "mujoco"``) are not checked: the observer's
    own update (:func:`fleet.controller.kernels.observer_prepare`) is stable at any rate, and whether the loop it closes
    through the held torques is has no simple bound (a three-link arm at s·h/λ_min(M) = 4.7
    diverged, two-link arms at the same ratio did not).
    """
    sim = sc.cfg.simulation
    if sim.control_rate > 0 or sim.engine == "mujoco" or sim.integrator not in STIFFNESS_LIMIT:
        return
    limit, h = STIFFNESS_LIMIT[sim.integrator], sim.dt
    cache: dict = {}
    stiff: dict[str, list] = {}  # key -> [(i, agent, what, gain, λ, λ_min(M))] of every agent too stiff on it
    for i, a in enumerate(agents):
        over = sc.cfg.agents[i].observer
        okey = f"agents[{i}].observer" if over is not None else "observer"
        lam_M = _lambda_min_M(a.robot, np.asarray(a.q0), cache)
        modes = [("control.b", "the joint damping b", gains.b, gains.b / lam_M)]
        if isinstance(a.observer, SimpleObserver):
            modes.append((f"{okey}.s", "the simple observer gain s", a.observer.s, a.observer.s / lam_M))
        elif isinstance(a.observer, AdvancedObserver):
            lam_L = float(np.max(np.abs(np.linalg.eigvals(np.asarray(a.observer.L)))))
            modes.append((f"{okey}.L", "the advanced observer gain L", lam_L, lam_L))
        for key, what, gain, lam in modes:
            if h * lam > limit:
                stiff.setdefault(key, []).append((i, a, what, gain, lam, lam_M))
    if stiff:
        key, rows = next(iter(stiff.items()))
        raise sc.error(key, _stiffness_message(key, rows, h, limit, [k for k in stiff if k != key], stiff))


def _stiffness_message(key: str, rows: list, h: float, limit: float, others: list[str], stiff: dict) -> str:
    """One line naming every agent too stiff on ``key``, with the fixes for all of them at once."""
    what, gain = rows[0][2], rows[0][3]
    who = ", ".join(f"'{a.name}' ({a.robot.name})" for _, a, *_ in rows)
    plural = "agents" if len(rows) > 1 else "agent"
    lams = ", ".join(f"{h * lam:.3g}" for *_, lam, _ in rows)
    lam_Ms = ", ".join(f"{lam_M:.3g}" for *_, lam_M in rows)
    fix = (f"use a gain <= {min(g * limit / (h * lam) for *_, g, lam, _ in rows):.3g}, "
           f"simulation.dt <= {min(limit / lam for *_, lam, _ in rows):.3g} s")
    if not key.endswith(".L"):
        need = [f"armature >= {max(g * h / limit - lam_M, 0.0) * 1.01:.3g} on agents[{i}].armature"
                for i, _, _, g, _, lam_M in rows]
        fix += ", " + (need[0] if len(need) == 1 else ", ".join(need[:-1]) + " and " + need[-1])
    also = "".join(f"; also too stiff: {k} ({', '.join(repr(r[1].name) for r in stiff[k])})" for k in others)
    return (
        f"{what} = {gain:g} is too stiff for {plural} {who} at simulation.dt = {h:g} s: "
        f"h·λ = {lams} > {limit:.3g} (the stability limit of the fixed step with a 10 % margin; "
        f"λ = {'gain' if key.endswith('.L') else 'gain / λ_min(M)'}, λ_min(M) = {lam_Ms} sampled at "
        f"65 configurations); {fix}{also}"
    )


def _check_memory(sc: Scenario, system: FleetSystem) -> None:
    _refuse_big_record(sc, system.N, system.nv_total, system.nq_total, len(system.point_owner))


def _check_memory_early(sc: Scenario) -> None:
    """The record-size check on a lower bound of the sizes, before any robot is loaded.

    Each agent counts len(q0) coordinates (1 when q0 is not given) and one
    tracked point plus its extra ``points``, so a fleet of 100 000 agents or a
    duration of 1e9 s is refused in a moment instead of after loading every robot.
    """
    agents = sc.cfg.agents
    n = sum(len(a.q0) if a.q0 else 1 for a in agents)
    points = sum(1 + len(a.points) for a in agents)
    _refuse_big_record(sc, len(agents), n, n, points)


def _refuse_big_record(sc: Scenario, N: int, nv_total: int, nq_total: int, P: int) -> None:
    sim = sc.cfg.simulation
    samples = sim.duration / sim.record_dt + 2  # a float: 1e308 / 0.01 is inf, not an error
    per_sample = 8 * (5 * nv_total + 2 * nq_total + 3 * P * 2 + 4 * N)
    need = samples * per_sample
    budget = memory_budget()
    limit, why = (MAX_RECORD_BYTES, "the limit") if MAX_RECORD_BYTES <= budget else (
        budget, "half the memory this process may still use: available memory and ulimit -v")
    if need > limit:
        raise sc.error(
            "simulation.record_dt",
            f"recording {samples:.4g} samples of {N} agents needs about {need / 1e9:.4g} GB "
            f"({why}: {limit / 1e9:.3g} GB); raise record_dt or shorten the duration",
        )

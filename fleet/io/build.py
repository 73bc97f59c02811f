"""Turn a validated :class:`~fleet.io.scenario.Scenario` into a :class:`~fleet.loop.system.FleetSystem`.

Everything that needs a robot model is checked here (shapes of q0, v0,
offsets and disturbances against nq/nv, frames, joint-space compatibility,
initial distances), each error naming its key path in the scenario file.
"""

from __future__ import annotations

import numpy as np

from ..controller.gains import ControlGains
from ..errors import FleetError, RobotError, ScenarioError
from ..loop.agents import Agent
from ..loop.system import FleetSystem, FormationSpec
from ..mathematics.graph import CommunicationGraph
from ..mathematics.observers import AdvancedObserver, NoObserver, SimpleObserver
from ..plant import disturbances as dist
from ..robot.model_error import plant_robot
from ..robot.placement import Placement
from ..robot.robot import Robot
from .fleet_size import check_robot_memory
from .observer_filter import filter_lag_bound, observer_filters
from .scenario import Scenario
from .schema import ObserverCfg
from .sensing_config import check_latency

MAX_RECORD_BYTES = 4e9  # refuse runs whose recorded arrays would exceed this
MAX_STEPS = 1e12  # refuse runs with more integration steps (years of wall time, and int overflow)


def _vec(sc: Scenario, key: str, value, n: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise sc.error(key, f"{what} must have {n} entries, got {np.asarray(value).tolist()!r}")
    return arr


def base_placement(sc: Scenario, key: str, base) -> Placement:
    if base is None:
        return Placement()
    try:
        if base.quaternion is not None:
            return Placement.from_quaternion(base.position, base.quaternion)
        if base.rotation is not None:
            return Placement(np.asarray(base.position, dtype=float), np.asarray(base.rotation, dtype=float))
        return Placement.from_rpy(base.position, base.rpy if base.rpy is not None else (0.0, 0.0, 0.0))
    except (RobotError, ValueError) as exc:
        raise sc.error(key, str(exc)) from None


def _robot(sc: Scenario, i: int, a) -> Robot:
    key = f"agents[{i}]"
    base = base_placement(sc, f"{key}.base", a.base)
    try:
        return Robot.load(a.robot, base=base, locked_joints=a.locked_joints, armature=a.armature)
    except RobotError as exc:
        text = str(exc)
        bad = "armature" if "armature" in text else "locked_joints" if "lock" in text else "robot"
        raise sc.error(f"{key}.{bad}", str(exc)) from None


def _disturbance(sc: Scenario, key: str, terms, nv: int) -> dist.Disturbance:
    parts: list[dist.Disturbance] = []
    for k, t in enumerate(terms):
        tk = f"{key}[{k}]"
        try:
            if t.type == "constant":
                parts.append(dist.Constant(_vec(sc, f"{tk}.value", t.value, nv, "value")))
            elif t.type == "pulses":
                seed = sc.cfg.simulation.seed if t.seed is None else t.seed
                parts.append(dist.Pulses(low=t.low, high=t.high, period=t.period, seed=seed, dim=nv, start=t.start))
            else:
                parts.append(
                    dist.Sine(
                        _vec(sc, f"{tk}.amplitude", t.amplitude, nv, "amplitude"),
                        _vec(sc, f"{tk}.frequency", t.frequency, nv, "frequency"),
                        _vec(sc, f"{tk}.phase", t.phase, nv, "phase"),
                    )
                )
        except ScenarioError:
            raise
        except FleetError as exc:
            raise sc.error(tk, str(exc)) from None
    if not parts:
        return dist.Zero(nv)
    return parts[0] if len(parts) == 1 else dist.Sum(tuple(parts))


SIGMA_MARGIN = 1.05  # sampled max eigenvalues underestimate sup ||M||; 5 % margin (exact M: no margin)


def _normalized(sc: Scenario, key: str, robot: Robot, q0: np.ndarray) -> np.ndarray:
    """Normalise the (cos, sin) pairs of continuous joints; refuse pairs far from unit norm."""
    import pinocchio as pin

    model = robot.model
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq == 2 and jm.nv == 1:
            n = float(np.linalg.norm(q0[jm.idx_q : jm.idx_q + 2]))
            if abs(n - 1.0) > 1e-3:
                raise sc.error(
                    key,
                    f"joint '{model.names[j]}' is continuous: q0[{jm.idx_q}:{jm.idx_q + 2}] must be "
                    f"(cos θ, sin θ) of unit norm, got norm {n:.4g}",
                )
    return np.array(pin.normalize(model, q0))


def _sigma_max(robot: Robot, q0: np.ndarray, rng: np.random.Generator) -> float:
    """σ̄ ≥ ||M(q)||: exact when M is constant (point masses), else the largest
    eigenvalue over q0 and 64 random configurations times ``SIGMA_MARGIN``."""
    qs = [q0] + [robot.random_configuration(rng) for _ in range(64)]
    eig = [float(np.linalg.eigvalsh(robot.mass_matrix(q))[-1]) for q in qs]
    return max(eig) if max(eig) - min(eig) <= 1e-12 * max(eig) else SIGMA_MARGIN * max(eig)


def _observer(sc: Scenario, i: int, agent_cfg, robot: Robot, d: dist.Disturbance, d_hat0, q0):
    base: ObserverCfg = sc.cfg.observer
    over = agent_cfg.observer
    cfg = base.model_copy(update={k: v for k, v in over.model_dump().items() if v is not None}) if over else base
    key = f"agents[{i}].observer" if over else "observer"
    nv = robot.nv
    info: dict = {"type": cfg.type}
    obs: SimpleObserver | AdvancedObserver | NoObserver
    e0 = d.sup_norm() + float(np.linalg.norm(d_hat0))
    if cfg.type == "simple":
        obs = SimpleObserver(cfg.s)
        sigma = _sigma_max(robot, q0, np.random.default_rng(0))
        try:
            jumps = (d.max_jump(), d.min_jump_interval())
            eta = obs.eta(e0, *jumps, sigma) if cfg.eta == "auto" else float(cfg.eta)
        except FleetError as exc:
            raise sc.error(f"{key}.eta", str(exc)) from None
        rho = eta if cfg.robust_gain == "auto" else float(cfg.robust_gain)
        info.update(s=cfg.s, sigma_max=sigma, eta=eta, decay_rate=cfg.s / sigma)
        bound = eta
    elif cfg.type == "advanced":
        L = np.asarray(cfg.L, dtype=float)
        if L.ndim == 0:
            L = np.eye(nv) * float(L)
        elif L.ndim == 1:
            L = np.diag(_vec(sc, f"{key}.L", L, nv, "L (diagonal)"))
        if L.shape != (nv, nv):
            raise sc.error(f"{key}.L", f"L must be a scalar, {nv} diagonal entries or a {nv}x{nv} matrix")
        if cfg.r == "identity" and robot.nq != robot.nv:
            raise sc.error(
                f"{key}.r",
                f"r = 'identity' needs nq == nv but robot '{robot.name}' has nq={robot.nq}, nv={robot.nv} "
                "(continuous joints); use r = 'zero'",
            )
        try:
            obs = AdvancedObserver(L, cfg.r)
        except FleetError as exc:
            raise sc.error(f"{key}.L", str(exc)) from None
        omega = d.sup_rate() if cfg.omega == "auto" else float(cfg.omega)
        rho = obs.c * omega if cfg.robust_gain == "auto" else float(cfg.robust_gain)
        bound = obs.c * omega
        if not d.is_continuous and cfg.omega == "auto":
            bound = None
            info["warning"] = "disturbance jumps: the advanced observer's bound c*omega does not hold"
        info.update(c=obs.c, omega=omega)
    else:
        obs = NoObserver()
        rho = 0.0 if cfg.robust_gain == "auto" else float(cfg.robust_gain)
        bound = None
    if cfg.filter_hz > 0 and cfg.type != "none":
        lag = filter_lag_bound(d, cfg.filter_hz)
        info.update(filter_hz=cfg.filter_hz, filter_lag_bound=lag)
        bound = None if bound is None or lag is None else bound + lag  # the applied d̂_f's error
        if cfg.robust_gain == "auto" and bound is not None:
            rho = bound
    info["robust_gain"] = rho
    return obs, rho, bound, info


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


def build_system(sc: Scenario) -> tuple[FleetSystem, dict]:
    """Build the closed-loop system of a scenario; also returns per-agent observer info."""
    cfg = sc.cfg
    fcfg = cfg.formation
    R, r = fcfg.sensing_radius, fcfg.avoidance_radius
    if not R > r:
        raise sc.error("formation.sensing_radius", f"R = {R} must be larger than avoidance_radius r = {r}")
    if fcfg.r_bar is not None and not (r < fcfg.r_bar < R):
        raise sc.error("formation.r_bar", f"r_bar = {fcfg.r_bar} must lie strictly between r = {r} and R = {R}")
    sim = cfg.simulation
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
    _check_memory_early(sc)
    check_robot_memory(sc)  # fleet_size: Pinocchio data of every agent, before any robot is built
    robots = [_robot(sc, i, a) for i, a in enumerate(cfg.agents)]
    joint = fcfg.space == "joint"
    if joint:
        nvs = {rb.nv for rb in robots}
        if len(nvs) > 1:
            listing = ", ".join(f"{a.name} ({rb.name}) nv={rb.nv}" for a, rb in zip(cfg.agents, robots, strict=True))
            raise sc.error(
                "formation.space", f"joint space needs every agent with the same nv, got {listing}; use space = 'task'"
            )
        for i, rb in enumerate(robots):
            if rb.nq != rb.nv:
                raise sc.error(
                    f"agents[{i}].robot",
                    f"joint space needs nq == nv, robot '{rb.name}' has nq={rb.nq}, nv={rb.nv}; use space = 'task'",
                )
    m = robots[0].nv if joint else 3
    target = _vec(sc, "formation.target", fcfg.target if fcfg.target is not None else np.zeros(m), m, "target")
    names = [a.name for a in cfg.agents]
    try:
        if fcfg.edges is not None:
            graph = CommunicationGraph.from_edges(names, [tuple(e) for e in fcfg.edges])
        else:
            graph = CommunicationGraph.from_topology(names, fcfg.graph)
        graph.check_connected()
    except FleetError as exc:
        raise sc.error("formation.edges" if fcfg.edges is not None else "formation.graph", str(exc)) from None
    agents, infos = [], []
    for i, (a, rb) in enumerate(zip(cfg.agents, robots, strict=True)):
        key = f"agents[{i}]"
        q0 = rb.neutral() if a.q0 is None else _vec(sc, f"{key}.q0", a.q0, rb.nq, "q0")
        if rb.nq != rb.nv:
            q0 = _normalized(sc, f"{key}.q0", rb, q0)
        v0 = np.zeros(rb.nv) if a.v0 is None else _vec(sc, f"{key}.v0", a.v0, rb.nv, "v0")
        offset = np.zeros(m) if a.offset is None else _vec(sc, f"{key}.offset", a.offset, m, "offset")
        d_hat0 = np.zeros(rb.nv) if a.d_hat0 is None else _vec(sc, f"{key}.d_hat0", a.d_hat0, rb.nv, "d_hat0")
        frame = a.frame or rb.default_frame
        try:
            rb.frame_id(frame)
            for f in a.points:
                rb.frame_id(f)
        except RobotError as exc:
            bad_key = f"{key}.frame" if a.frame and not rb.model.existFrame(a.frame) else f"{key}.points"
            raise sc.error(bad_key, str(exc)) from None
        if joint and a.points:
            raise sc.error(f"{key}.points", "extra avoidance points need space = 'task'")
        terms = a.disturbance if a.disturbance is not None else cfg.disturbance
        dkey = f"{key}.disturbance" if a.disturbance is not None else "disturbance"
        d = _disturbance(sc, dkey, terms, rb.nv)
        obs, rho, bound, info = _observer(sc, i, a, rb, d, d_hat0, q0)
        plant_rb, friction = _plant(sc, i, a, rb)
        if a.plant is not None:
            info["model_error"] = True
        infos.append(info)
        agents.append(Agent(a.name, rb, frame, tuple(a.points), q0, v0, offset, d, obs, rho, bound, d_hat0,
                            plant_rb if plant_rb is not rb else None, friction))
    gains = ControlGains(
        b=cfg.control.b,
        k=cfg.control.k,
        boundary_layer=cfg.control.boundary_layer,
        gravity_compensation=cfg.control.gravity_compensation,
        torque_limits=cfg.control.torque_limits,
    )
    _check_stiffness(sc, agents, gains)
    observer_filters(sc)  # refused in a continuous run
    check_latency(sc, agents, gains.b)  # the guard of a sampled run (and [sensing] refused in a continuous one)
    spec = FormationSpec(fcfg.space, target, R, r, fcfg.avoid, fcfg.avoidance_gain)
    bodies = None
    if sc.cfg.bodies is not None and sc.cfg.bodies.enabled:  # coal and the bodies: only when asked for
        from ..bodies.config import build_body_avoidance

        bodies = build_body_avoidance(sc, agents)
    system = FleetSystem(agents, graph, gains, spec, bodies=bodies)
    _check_initial_distances(sc, system)
    _check_memory(sc, system)
    return system, {"observers": infos, "bodies": bodies}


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

    Sampled runs (``simulation.control_rate > 0``) are not checked: the observer's own update
    (:func:`fleet.controller.kernels.observer_prepare`) is stable at any rate, and whether the loop it closes
    through the held torques is has no simple bound (a three-link arm at s·h/λ_min(M) = 4.7
    diverged, two-link arms at the same ratio did not).
    """
    sim = sc.cfg.simulation
    if sim.control_rate > 0 or sim.integrator not in STIFFNESS_LIMIT:
        return
    limit, h = STIFFNESS_LIMIT[sim.integrator], sim.dt
    cache: dict = {}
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
            if h * lam <= limit:
                continue
            fix = f"use a gain <= {gain * limit / (h * lam):.3g}, simulation.dt <= {limit / lam:.3g} s"
            if not key.endswith(".L"):
                fix += f", armature >= {max(gain * h / limit - lam_M, 0.0) * 1.01:.3g} on agents[{i}].armature"
            raise sc.error(
                key,
                f"{what} = {gain:g} is too stiff for agent '{a.name}' ({a.robot.name}) at simulation.dt = {h:g} s: "
                f"h·λ = {h * lam:.3g} > {limit:.3g} (the stability limit of the fixed step with a 10 % margin; "
                f"λ = {'gain' if key.endswith('.L') else 'gain / λ_min(M)'}, λ_min(M) = {lam_M:.3g} sampled at "
                f"65 configurations); {fix}",
            )


def _check_initial_distances(sc: Scenario, system: FleetSystem) -> None:
    from ..mathematics.avoidance import min_pair_distance

    qs = system.split(system.initial_state())[0]
    points, _ = system.kinematics(qs)
    if len(points) < 2:
        return
    own = system.point_owner
    dmin, p, q = min_pair_distance(points, owner=own)
    if dmin <= system.r:
        a, b = system.agents[own[p]].name, system.agents[own[q]].name
        raise sc.error(
            "agents",
            f"agents '{a}' and '{b}' start {dmin:.4g} apart, within the avoidance radius "
            f"r = {system.r:g} (formation.avoidance_radius); start them more than r apart",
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
    if need > MAX_RECORD_BYTES:
        raise sc.error(
            "simulation.record_dt",
            f"recording {samples:.4g} samples of {N} agents needs about {need / 1e9:.4g} GB "
            f"(limit {MAX_RECORD_BYTES / 1e9:.0f} GB); raise record_dt or shorten the duration",
        )

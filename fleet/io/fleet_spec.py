"""The controller's side of a scenario: a validated :class:`~fleet.controller.spec.FleetSpec`.

Everything the controller knows is built and checked here, each error naming its key
path in the scenario file: the nominal robots at their bases (frames, locked joints,
armature), shapes of q0, v0, offsets and d̂_0 against nq/nv, joint-space compatibility,
the graph, gains, formation, observers (their robust gains designed from the scenario's
declared disturbances, :mod:`fleet.plant.disturbances`, which are descriptions, not the
plant), body avoidance and the initial distances. Nothing of the plant's dynamics or of
the simulator is imported (``tests/test_layout.py``); :mod:`fleet.io.build` adds the
plant and the simulation.
"""

from __future__ import annotations

import numpy as np

from ..controller.gains import ControlGains
from ..controller.spec import AgentSpec, FleetSpec, FormationSpec
from ..errors import FleetError, RobotError, ScenarioError
from ..mathematics.graph import CommunicationGraph
from ..mathematics.observers import AdvancedObserver, NoObserver, SimpleObserver
from ..plant import disturbances as dist
from ..robot.placement import Placement
from ..robot.robot import Robot
from .derived import check_disturbance, check_gains
from .fleet_size import check_robot_memory
from .joint_limits import check_q0_limits
from .observer_filter import filter_lag_bound
from .scenario import Scenario
from .schema import ObserverCfg
from .target_path import target_path

MAX_MAGNITUDE = 1e150  # entries of a vector key: their squares (norms, energies) must stay finite


def build_fleet_spec(sc: Scenario) -> tuple[FleetSpec, dict]:
    """The fleet as the controller knows it (:class:`~fleet.controller.spec.FleetSpec`), validated;
    also returns per-agent observer info. Builds nothing of the plant (a scenario without
    disturbance and plant sections is a controller's whole description)."""
    spec, _, info = fleet_spec_and_disturbances(sc)
    return spec, info


def _vec(sc: Scenario, key: str, value, n: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise sc.error(key, f"{what} must have {n} entries, got {np.asarray(value).tolist()!r}")
    if not np.all(np.abs(arr) <= MAX_MAGNITUDE):  # (the schema has refused nan and inf)
        raise sc.error(key, f"{what} = {arr.tolist()} is out of range: every entry must be at most "
                       f"{MAX_MAGNITUDE:.0e} in magnitude (norms and energies square it)")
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
        check_disturbance(sc, tk, parts[-1])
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


def check_formation(sc: Scenario) -> None:
    fcfg = sc.cfg.formation
    R, r = fcfg.sensing_radius, fcfg.avoidance_radius
    if not R > r:
        raise sc.error("formation.sensing_radius", f"R = {R} must be larger than avoidance_radius r = {r}")
    if fcfg.r_bar is not None and not (r < fcfg.r_bar < R):
        raise sc.error("formation.r_bar", f"r_bar = {fcfg.r_bar} must lie strictly between r = {r} and R = {R}")


def agent_disturbance(sc: Scenario, i: int, a, nv: int) -> dist.Disturbance:
    terms = a.disturbance if a.disturbance is not None else sc.cfg.disturbance
    dkey = f"agents[{i}].disturbance" if a.disturbance is not None else "disturbance"
    return _disturbance(sc, dkey, terms, nv)


def fleet_spec_and_disturbances(sc: Scenario) -> tuple[FleetSpec, list[dist.Disturbance], dict]:
    """The FleetSpec, the agents' disturbances (their declared bounds design the observers) and the info."""
    cfg = sc.cfg
    fcfg = cfg.formation
    R, r = fcfg.sensing_radius, fcfg.avoidance_radius
    check_formation(sc)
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
    path = target_path(sc, m, fcfg.space)
    target = _vec(sc, "formation.target", fcfg.target if fcfg.target is not None else np.zeros(m), m, "target")
    if path is not None:
        target = path(0.0)[0]
    names = [a.name for a in cfg.agents]
    try:
        if fcfg.edges is not None:
            graph = CommunicationGraph.from_edges(names, [tuple(e) for e in fcfg.edges])
        else:
            graph = CommunicationGraph.from_topology(names, fcfg.graph)
        graph.check_connected()
    except FleetError as exc:
        raise sc.error("formation.edges" if fcfg.edges is not None else "formation.graph", str(exc)) from None
    agents, infos, disturbances = [], [], []
    for i, (a, rb) in enumerate(zip(cfg.agents, robots, strict=True)):
        key = f"agents[{i}]"
        q0 = rb.neutral() if a.q0 is None else _vec(sc, f"{key}.q0", a.q0, rb.nq, "q0")
        if rb.nq != rb.nv:
            q0 = _normalized(sc, f"{key}.q0", rb, q0)
        check_q0_limits(sc, f"{key}.q0", a.name, rb, q0, a.q0 is not None)  # fleet.io.joint_limits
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
        d = agent_disturbance(sc, i, a, rb.nv)
        obs, rho, bound, info = _observer(sc, i, a, rb, d, d_hat0, q0)
        infos.append(info)
        disturbances.append(d)
        agents.append(AgentSpec(a.name, rb, frame, tuple(a.points), q0, v0, offset, obs, rho, bound, d_hat0))
    gains = ControlGains(
        b=cfg.control.b,
        k=cfg.control.k,
        boundary_layer=cfg.control.boundary_layer,
        gravity_compensation=cfg.control.gravity_compensation,
        torque_limits=cfg.control.torque_limits,
    )
    formation = FormationSpec(fcfg.space, target, R, r, fcfg.avoid, fcfg.avoidance_gain, path=path,
                              feedforward=fcfg.path.feedforward if fcfg.path is not None else True)
    if path is not None:  # before check_gains, which would blame formation.target for the path's start
        with np.errstate(all="ignore"):
            big = float(np.max(np.abs(path.points)))
            if not (np.isfinite(gains.k * big) and np.isfinite(gains.k * len(agents) * big * big)):
                raise sc.error("formation.path.waypoints", f"k x* and the formation energy are not finite along "
                                                           f"the path (largest |x| = {big:.3g}, k = {gains.k:g}); "
                                                           "use smaller waypoints or k")
    check_gains(sc, graph, gains.k, target, agents, formation)  # the law's constants finite
    bodies = None
    if sc.cfg.bodies is not None and sc.cfg.bodies.enabled:  # coal and the bodies: only when asked for
        from ..bodies.config import build_body_avoidance

        bodies = build_body_avoidance(sc, agents)
    cell = None
    if sc.cfg.obstacles or sc.cfg.self_collision is not None or sc.cfg.joint_limits is not None:
        from ..bodies.cell_config import build_cell  # obstacles, own links, joint limits (docs/cell.md)

        cell = build_cell(sc, agents, bodies)
    spec = FleetSpec(tuple(agents), graph, gains, formation, bodies=cell if cell is not None else bodies)
    _check_initial_distances(sc, spec)
    return spec, disturbances, {"observers": infos, "bodies": bodies, "cell": cell}


def _check_initial_distances(sc: Scenario, spec: FleetSpec) -> None:
    from ..mathematics.avoidance import min_pair_distance

    if spec.joint_space:
        points = np.array([a.q0 for a in spec.agents], dtype=float)
    else:
        points = np.array([a.robot.point_jacobian(a.q0, f)[0] for a in spec.agents for f in a.frame_ids])
    if len(points) < 2:
        return
    own = spec.layout.point_owner
    dmin, p, q = min_pair_distance(points, owner=own)
    r = spec.formation.avoidance_radius
    if dmin <= r:
        a, b = spec.agents[own[p]].name, spec.agents[own[q]].name
        raise sc.error(
            "agents",
            f"agents '{a}' and '{b}' start {dmin:.4g} apart, within the avoidance radius "
            f"r = {r:g} (formation.avoidance_radius); start them more than r apart",
        )

"""The ``[bodies]`` scenario table: building a :class:`BodyAvoidance` and the checks at t = 0.

:func:`build_body_avoidance` is called by :func:`fleet.io.build.build_system` once
the agents exist; every problem becomes a :class:`~fleet.errors.ScenarioError`
naming the file and key (exit code 2):

- r_body >= R_body (globally or for a pair);
- an agent in ``bodies.agents`` or ``bodies.pairs`` that does not exist, or a body
  name an agent does not have;
- a robot with no geometry at all (no collision, no visual element, no link of
  non-zero length) whose bodies are asked to take part;
- a body pair within its r_body (or in contact) at t = 0: the agents, the bodies
  and the distance are named.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..errors import RobotError, ScenarioError
from .avoidance import BodyAvoidance
from .pairs import PairOverride
from .robot_bodies import robot_bodies


def _overrides(cfg) -> list[PairOverride]:
    return [
        PairOverride(
            tuple(p.agents), tuple(p.bodies) if p.bodies is not None else None,
            p.sensing_radius, p.avoidance_radius, p.gain, p.enabled,
        )
        for p in cfg.pairs
    ]


def _included(sc, names: Sequence[str]) -> list[bool]:
    chosen = sc.cfg.bodies.agents
    if chosen is None:
        return [True] * len(names)
    for k, n in enumerate(chosen):
        if n not in names:
            raise sc.error(f"bodies.agents[{k}]", f"unknown agent {n!r}; agents: {', '.join(names)}")
    return [n in chosen for n in names]


def build_body_avoidance(sc, agents: Sequence) -> BodyAvoidance | None:
    """The scenario's body avoidance (``None`` when ``[bodies]`` is absent or disabled).

    Args:
        sc: the :class:`~fleet.io.scenario.Scenario`.
        agents: the built :class:`~fleet.controller.spec.AgentSpec` objects (robots, names, q0).

    Raises:
        ScenarioError: see the module docstring.
    """
    cfg = sc.cfg.bodies
    if cfg is None or not cfg.enabled:
        return None
    if not cfg.sensing_radius > cfg.avoidance_radius:
        raise sc.error(
            "bodies.avoidance_radius",
            f"r_body = {cfg.avoidance_radius:g} must be smaller than sensing_radius R_body = "
            f"{cfg.sensing_radius:g} [m]",
        )
    names = [a.name for a in agents]
    include = _included(sc, names)
    for i, (a, inc) in enumerate(zip(agents, include, strict=True)):
        if inc:
            try:
                robot_bodies(a.robot, cfg.shape, cfg.link_radius)
            except RobotError as exc:
                fix = "fix or replace the mesh" if "mesh" in str(exc) else "give its URDF <collision> elements"
                hint = f"; leave agent '{a.name}' out of bodies.agents or {fix}"
                raise sc.error(f"agents[{i}].robot", f"{exc}{hint}") from None
    try:
        bodies = BodyAvoidance(
            [a.robot for a in agents], names,
            sensing_radius=cfg.sensing_radius, avoidance_radius=cfg.avoidance_radius, gain=cfg.gain,
            shape=cfg.shape, link_radius=cfg.link_radius, overrides=_overrides(cfg), include=include,
        )
    except ScenarioError as exc:
        raise ScenarioError(exc.detail, source=sc.source, key=exc.key or "bodies") from None
    check_initial_bodies(sc, bodies, [a.q0 for a in agents])
    return bodies


def check_initial_bodies(sc, bodies: BodyAvoidance, q0: Sequence) -> None:
    """Refuse a start with an enabled body pair within its r_body (contact included).

    Uses :meth:`BodyAvoidance.distances` (every pair, no broad phase).
    """
    res = bodies.distances(q0)
    if len(res.distance) == 0:
        return
    margin = res.distance - bodies.pairs.r[res.first, res.second]
    k = int(margin.argmin())
    if margin[k] > 0:
        return
    a, b = int(res.first[k]), int(res.second[k])
    d, r = float(res.distance[k]), float(bodies.pairs.r[a, b])
    state = "overlap by" if d < 0 else ("touch" if d == 0 else "start")
    amount = f"{-d:.4g} m" if d < 0 else ("" if d == 0 else f"{d:.4g} m apart")
    raise sc.error(
        "agents",
        f"{bodies.pairs.describe(a, b)} {state} {amount}".rstrip()
        + f" at t = 0, within r_body = {r:g} m (bodies.avoidance_radius); start them further apart, "
        "or disable the pair in [[bodies.pairs]]",
    )


def describe_bodies(agents: Sequence, shape: str = "capsule", link_radius: float = 0.05) -> list[str]:
    """One line per distinct robot: where its bodies come from and what stands in for them.

    A robot without any geometry gets a line saying so instead of an error.
    """
    lines: dict[str, str] = {}
    for a in agents:
        if a.robot.name in lines:
            continue
        try:
            lines[a.robot.name] = robot_bodies(a.robot, shape, link_radius).description
        except RobotError as exc:
            lines[a.robot.name] = f"{a.robot.name}: no bodies ({exc})"
    return list(lines.values())

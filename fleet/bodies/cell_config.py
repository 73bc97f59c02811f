"""The cell's scenario tables (``[[obstacles]]``, ``[self_collision]``, ``[joint_limits]``) into :class:`CellBarriers`.

:func:`build_cell` is called by :func:`fleet.io.build.build_system` after the agents
(and the ``[bodies]`` table) exist. Every problem becomes a
:class:`~fleet.errors.ScenarioError` naming the file and key (exit code 2):

- an obstacle or ``[self_collision]`` radius or gain that is neither given nor in
  ``[bodies]``, or radii not ``sensing_radius > avoidance_radius``;
- a mesh, cell URDF or SRDF that cannot be read;
- a moving body within an obstacle's ``avoidance_radius`` at t = 0 (body and obstacle named);
- a bounded joint within ``joint_limits.clearance`` of a limit at t = 0 (agent, joint, limit named).

Self-collision pairs whose stand-ins are already within ``avoidance_radius`` at t = 0
(e.g. capsules of neighbouring finger links) cannot be held apart by a barrier that starts
infinite: they are left out and ``fleet check`` lists how many, per robot.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import RobotError
from .avoidance import BodyAvoidance
from .cell import CellBarriers
from .joint_limits import JointLimitBarrier
from .obstacles import ObstacleAvoidance, make_obstacle, obstacles_from_urdf
from .point_obstacles import PointObstacleAvoidance
from .robot_bodies import robot_bodies
from .self_collision import SelfAvoidance


def _defaults(sc, key: str, cfg) -> tuple[float, float, float]:
    bodies = sc.cfg.bodies
    vals = []
    for name in ("sensing_radius", "avoidance_radius", "gain"):
        v = getattr(cfg, name)
        if v is None and bodies is not None:
            v = getattr(bodies, name)
        if v is None and name == "gain":
            v = 1.0  # as bodies.gain
        if v is None:
            raise sc.error(f"{key}.{name}", f"no {name} given and no [bodies] table to take it from; "
                                            f"set {key}.{name}")
        vals.append(float(v))
    R, r, g = vals
    if not R > r:
        raise sc.error(f"{key}.avoidance_radius", f"avoidance_radius = {r:g} must be smaller than "
                                                   f"sensing_radius = {R:g} [m]")
    return R, r, g


def _resolve(sc, path: str) -> str:
    p = Path(path)
    if not p.is_absolute() and sc.source and Path(sc.source).exists():
        p = Path(sc.source).resolve().parent / p
    return str(p)


def build_obstacles(sc) -> list:
    """The scenario's obstacles (``[[obstacles]]``), cell URDFs expanded."""
    out = []
    for k, o in enumerate(sc.cfg.obstacles):
        key = f"obstacles[{k}]"
        R, r, g = _defaults(sc, key, o)
        common = dict(sensing_radius=R, avoidance_radius=r, gain=g)
        try:
            if o.urdf is not None:
                out += obstacles_from_urdf(_resolve(sc, o.urdf), o.name, position=o.position, rpy=o.rpy, **common)
            else:
                mesh = _resolve(sc, o.mesh) if o.mesh is not None else None
                out.append(make_obstacle(o.name, o.shape, position=o.position, rpy=o.rpy, size=o.size,
                                         radius=o.radius, length=o.length, normal=o.normal, mesh=mesh, **common))
        except RobotError as exc:
            raise sc.error(f"{key}.{'urdf' if o.urdf else 'mesh'}", str(exc)) from None
    names = [o.name for o in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise sc.error("obstacles", f"obstacle names must be unique, got {', '.join(dup)} twice")
    return out


def _has_bodies(robot, shape: str, link_radius: float) -> bool:
    try:
        return len(robot_bodies(robot, shape, link_radius).bodies) > 0
    except RobotError:
        return False


def build_cell(sc, agents: Sequence, bodies: BodyAvoidance | None) -> CellBarriers | None:
    """The cell's barriers composed with the inter-robot bodies, or None without any cell table.

    Args:
        sc: the scenario; agents: the built agents; bodies: the ``[bodies]`` avoidance (or None).
    """
    cfg = sc.cfg
    sc_cfg = cfg.self_collision if cfg.self_collision is not None and cfg.self_collision.enabled else None
    jl_cfg = cfg.joint_limits if cfg.joint_limits is not None and cfg.joint_limits.enabled else None
    if not cfg.obstacles and sc_cfg is None and jl_cfg is None:
        return None
    robots, names = [a.robot for a in agents], [a.name for a in agents]
    base = bodies
    if base is None and (cfg.obstacles or sc_cfg is not None):
        shape = cfg.bodies.shape if cfg.bodies is not None else "capsule"
        link = cfg.bodies.link_radius if cfg.bodies is not None else 0.05
        base = BodyAvoidance(robots, names, sensing_radius=1.0, avoidance_radius=0.5, shape=shape, link_radius=link,
                             include=[_has_bodies(rb, shape, link) for rb in robots], inter_robot=False)
    q0 = [np.asarray(a.q0) for a in agents]
    obstacles = None
    if cfg.obstacles and base is not None:
        obs = build_obstacles(sc)
        bare = [[a.frame, *a.extra_frames] if not base.sets[i].bodies else [] for i, a in enumerate(agents)]
        points = PointObstacleAvoidance(robots, names, bare, obs) if any(bare) else None
        obstacles = ObstacleAvoidance(base, obs, points)
        _check_obstacles(sc, obstacles, q0)
    self_term = None
    if sc_cfg is not None and base is not None:
        R, r, g = _defaults(sc, "self_collision", sc_cfg)
        srdf = sc_cfg.srdf if sc_cfg.srdf in ("auto", "none") else _resolve(sc, sc_cfg.srdf)
        try:
            self_term = SelfAvoidance(base, robots, sensing_radius=R, avoidance_radius=r, gain=g, srdf=srdf)
        except RobotError as exc:
            raise sc.error("self_collision.srdf", str(exc)) from None
        _leave_out_initial_contacts(self_term, q0)
    limits = None
    if jl_cfg is not None:
        limits = JointLimitBarrier(robots, names, margin=jl_cfg.margin, clearance=jl_cfg.clearance, gain=jl_cfg.gain)
        _check_joint_limits(sc, limits, q0)
    return CellBarriers(base, obstacles=obstacles, self_collision=self_term, joint_limits=limits,
                        inter_robot=bodies is not None)


def _check_obstacles(sc, oa: ObstacleAvoidance, q0) -> None:
    D = oa.distances(q0)
    if D.size == 0:
        return
    margin = D - oa.r[None, :]
    m, o = (int(x) for x in np.unravel_index(int(np.argmin(margin)), margin.shape))
    if margin[m, o] > 0:
        return
    d = float(margin[m, o] + oa.r[o])
    raise sc.error(
        f"obstacles[{_entry(sc, oa.obstacles[o].name)}]",
        f"{oa.describe_row(m, o)} start {d:.4g} m apart at t = 0, within its avoidance_radius "
        f"{oa.r[o]:g} m; move the agent's base or q0, or the obstacle",
    )


def _entry(sc, name: str) -> int:
    for k, o in enumerate(sc.cfg.obstacles):
        if name == o.name or name.startswith(o.name + "/"):
            return k
    return 0


def _leave_out_initial_contacts(sa: SelfAvoidance, q0) -> None:
    """Drop the self pairs within r_self at t = 0 (a barrier cannot start inside r); record them."""
    d = sa.distances(q0)
    keep = d > sa.r
    sa.left_out = [sa.pair_name(a, b) for a, b in zip(sa.I[~keep], sa.J[~keep], strict=True)]
    if not keep.all():
        sa.restrict(keep)


def _check_joint_limits(sc, jl: JointLimitBarrier, q0) -> None:
    if not jl.limits:
        return
    s = jl.distances(np.concatenate(q0))
    k = int(np.argmin(s))
    if s[k] > jl.clearance:
        return
    b = jl.limits[k]
    raise sc.error(
        f"agents[{b.agent}].q0",
        f"{jl.describe(k)} starts {s[k]:.4g} from its limit, within joint_limits.clearance = {jl.clearance:g}; "
        "start it further inside its limits or lower the clearance",
    )


def describe_cell(cell: CellBarriers) -> list[str]:
    """Lines for ``fleet check``: the pairs (and limits) that take part, per class."""
    lines = []
    if cell.obstacles is not None:
        oa = cell.obstacles
        for o in oa.obstacles:
            lines.append(f"obstacle '{o.name}': {o.kind}, R = {o.sensing_radius:g} m, r = {o.avoidance_radius:g} m, "
                         f"gain {o.gain:g}")
        pts = oa.points.points if oa.points is not None else []
        for i, agent in enumerate(oa.bodies.names):
            moving = [oa.bodies.pairs.name(int(b))[1] for b in oa.moving if oa.bodies.pairs.owner[b] == i]
            frames = [f for j, f in pts if j == i]
            what = (f"{len(moving)} moving bodies ({', '.join(moving)}) x {len(oa.obstacles)} obstacles" if moving
                    else f"no bodies: its points {', '.join(frames)} x {len(oa.obstacles)} obstacles" if frames
                    else "no moving bodies (takes no part)")
            lines.append(f"obstacle pairs of '{agent}': {what}")
    if cell.self_collision is not None:
        sa = cell.self_collision
        lines += [f"self-collision: {d}" for d in sa.description]
        by_agent: dict[int, list[str]] = {}
        for a, b in zip(sa.I.tolist(), sa.J.tolist(), strict=True):
            i, na, nb = sa.pair_name(a, b)
            by_agent.setdefault(i, []).append(f"{na}-{nb}")
        for i, pairs in by_agent.items():
            lines.append(f"self-collision pairs of '{sa.bodies.names[i]}': {', '.join(pairs)}")
        if sa.left_out:
            lines.append(f"self-collision: {len(sa.left_out)} pairs within r_self = {sa.r:g} m at t = 0 left out: "
                         + ", ".join(f"{a}-{b}" for _, a, b in sa.left_out))
    if cell.joint_limits is not None:
        jl = cell.joint_limits
        per: dict[str, set[str]] = {}
        for b in jl.limits:
            per.setdefault(jl.names[b.agent], set()).add(b.joint)
        for name in jl.names:
            joints = sorted(per.get(name, ()))
            lines.append(f"joint limits of '{name}': {len(joints)} bounded joints ({', '.join(joints) or 'none'}), "
                         f"clearance {jl.clearance:g}, barrier within {jl.R:g}")
    return lines

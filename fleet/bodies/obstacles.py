r"""Static obstacles of the cell and the barrier (2) on body-to-obstacle distances.

An :class:`Obstacle` is a shape fixed in the world: a box, sphere, cylinder,
capsule, halfspace (the plane through ``position`` with outward ``normal``; the
solid side is behind it), or the convex hull of a mesh; a cell URDF contributes
one obstacle per collision geometry of its fixed links (:func:`obstacles_from_urdf`).

For a moving body b of agent i and an obstacle o at distance :math:`d(q_i)` [m]
(signed: negative inside), with :math:`R_o > r_o > 0` and gain :math:`\kappa_o`,

.. math::  V_{bo} = \Big(\min\Big\{0, \frac{d^2 - R_o^2}{d^2 - r_o^2}\Big\}\Big)^2, \qquad
           \frac{\partial V_{bo}}{\partial q_i} = c(d^2)\, d\; n^T J_{p_b}(q_i),

n the unit normal from the obstacle's witness to the body's, :math:`p_b` the
body's witness point: the body-pair formula of :mod:`fleet.bodies.avoidance` with
the second body fixed (:math:`J = 0`). Bodies no joint moves (a base standing on
the table) take no part: their distance is constant and they cannot avoid.

:meth:`ObstacleAvoidance.forces` takes the compiled path
(:mod:`fleet.bodies.obstacle_kernel`) for capsule and sphere stand-ins and
primitive obstacles, coal for meshes and convex-hull stand-ins;
:meth:`ObstacleAvoidance.forces_coal` is coal for every pair (its oracle), and
:meth:`ObstacleAvoidance.distances` the independent check over a trajectory
(Pinocchio's geometry placements, coal on every pair, no broad phase).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import coal
import numpy as np

from ..errors import RobotError
from ..mathematics.avoidance import force_distance
from .capsule_path import CapsulePath
from .checks import GeometryPlacements
from .info import JointState
from .obstacle_kernel import (
    ACTIVE,
    ARGMIN,
    BOX,
    CANDIDATES,
    CAPSULE,
    CYLINDER,
    HALFSPACE,
    MESH,
    MIN_D,
    POTENTIAL,
    SPHERE,
    obstacle_forces,
)
from .shapes import homogeneous, rotation_z_to

#: coal's GJK / EPA tolerance [m] for body-obstacle distances (its default 1e-6 shows in the potential's 7th digit).
GJK_TOLERANCE = 1e-10

KINDS = {"halfspace": HALFSPACE, "sphere": SPHERE, "capsule": CAPSULE, "box": BOX, "cylinder": CYLINDER,
         "mesh": MESH}


@dataclass(frozen=True, eq=False)
class Obstacle:
    """One static obstacle.

    Attributes:
        name: its name (``<entry>/<geometry>`` for the geometries of a cell URDF).
        kind: ``"box"``, ``"sphere"``, ``"cylinder"``, ``"capsule"``, ``"halfspace"`` or ``"mesh"``.
        H: world placement (4, 4) of its frame (cylinders and capsules along its z; a
            halfspace: origin on the plane, z the outward normal).
        dim: (3,) box half extents [m]; (radius, half-length, 0) for cylinders and
            capsules; (radius, 0, 0) for spheres; zeros for halfspaces and meshes.
        shape: the coal shape (in the frame H; a halfspace in world coordinates).
        sensing_radius, avoidance_radius, gain: R_o [m], r_o [m], κ_o.
        centre, radius: a bounding sphere (world) [m]; ``inf`` radius for a halfspace.
    """

    name: str
    kind: str
    H: np.ndarray
    dim: np.ndarray
    shape: coal.CollisionGeometry
    sensing_radius: float
    avoidance_radius: float
    gain: float
    centre: np.ndarray
    radius: float

    def spec(self) -> dict:
        """Plain numbers for the viewer and ``summary.json``: name, kind, H (4 x 4), dim, and the convex
        hull's vertices (K, 3, obstacle frame) of a mesh."""
        out = {"name": self.name, "kind": self.kind, "H": self.H.tolist(), "dim": self.dim.tolist(),
               "sensing_radius": self.sensing_radius, "avoidance_radius": self.avoidance_radius, "gain": self.gain}
        if self.kind == "mesh":
            out["vertices"] = np.asarray(self.shape.points()).tolist()
        return out

    @property
    def transform(self) -> coal.Transform3s:
        """coal placement of :attr:`shape`."""
        if self.kind == "halfspace":
            return coal.Transform3s()
        return coal.Transform3s(self.H[:3, :3], self.H[:3, 3])


def rpy_matrix(rpy) -> np.ndarray:
    """Rotation (3, 3) of roll-pitch-yaw angles [rad] (URDF convention: R = Rz(y) Ry(p) Rx(r))."""
    import pinocchio as pin

    return np.array(pin.rpy.rpyToMatrix(*[float(a) for a in rpy]))


def _hull(mesh_path: str, name: str) -> coal.ConvexBase:
    from pathlib import Path

    if not Path(mesh_path).is_file():
        raise RobotError(f"obstacle '{name}': mesh file '{mesh_path}' does not exist (paths are relative to the "
                         "scenario file)")
    try:
        mesh = coal.MeshLoader().load(str(mesh_path), np.ones(3))
    except (RuntimeError, ValueError) as exc:  # coal's multi-line loader report: keep its message line
        lines = [ln for ln in str(exc).splitlines() if ln.startswith("message:")] or str(exc).splitlines()[:1]
        raise RobotError(f"obstacle '{name}': cannot read mesh '{mesh_path}': {' '.join(lines)}") from None
    if mesh.num_vertices < 4:
        raise RobotError(f"obstacle '{name}': a mesh of {mesh.num_vertices} vertices has no convex hull")
    mesh.buildConvexHull(False, "Qt")
    return mesh.convex


def make_obstacle(name: str, kind: str, *, position, rpy=(0.0, 0.0, 0.0), size=None, radius=None, length=None,
                  normal=None, mesh=None, hull=None, sensing_radius: float, avoidance_radius: float,
                  gain: float = 1.0) -> Obstacle:
    """An :class:`Obstacle` from scenario-style parameters (sizes in metres, full lengths).

    ``hull`` (a coal convex shape) replaces reading ``mesh`` (a file) for mesh obstacles.
    """
    p = np.asarray(position, dtype=float)
    Rw = rpy_matrix(rpy)
    dim = np.zeros(3)
    if kind == "halfspace":
        n = np.asarray(normal, dtype=float)
        n = n / np.linalg.norm(n)
        H = homogeneous(rotation_z_to(n), p)
        shape: coal.CollisionGeometry = coal.Halfspace(n, float(n @ p))
        centre, rad = p.copy(), math.inf
    elif kind == "box":
        dim = 0.5 * np.asarray(size, dtype=float)
        H, shape = homogeneous(Rw, p), coal.Box(*(2 * dim))
        centre, rad = p.copy(), float(np.linalg.norm(dim))
    elif kind == "sphere":
        dim[0] = radius
        H, shape = homogeneous(Rw, p), coal.Sphere(float(radius))
        centre, rad = p.copy(), float(radius)
    elif kind in ("cylinder", "capsule"):
        dim[:2] = radius, 0.5 * length
        H = homogeneous(Rw, p)
        shape = (coal.Cylinder if kind == "cylinder" else coal.Capsule)(float(radius), float(length))
        centre = p.copy()
        rad = float(np.hypot(radius, 0.5 * length)) if kind == "cylinder" else float(radius + 0.5 * length)
    elif kind == "mesh":
        shape = hull if hull is not None else _hull(mesh, name)
        H = homogeneous(Rw, p)
        pts = np.asarray(shape.points()) @ Rw.T + p
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        rad = float(np.sqrt(((pts - centre) ** 2).sum(axis=1).max()))
    else:
        raise RobotError(f"unknown obstacle shape {kind!r}; valid: {', '.join(KINDS)}")
    for a in (H, dim, centre):
        a.setflags(write=False)
    return Obstacle(name, kind, H, dim, shape, float(sensing_radius), float(avoidance_radius), float(gain), centre,
                    rad)


def obstacles_from_urdf(path: str, name: str, *, position=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0),
                        sensing_radius: float, avoidance_radius: float, gain: float = 1.0) -> list[Obstacle]:
    """One obstacle per ``<collision>`` element of the fixed links of a cell URDF.

    Fixed links are those no joint moves (attached to the root through fixed joints);
    the URDF is placed at ``position`` / ``rpy`` in the world. Primitives stay primitives,
    meshes become their convex hulls.

    Raises:
        RobotError: the URDF cannot be read, or has no collision geometry on its fixed links.
    """
    import warnings
    from pathlib import Path

    import pinocchio as pin

    from ..robot.meshes import package_dirs

    try:
        model = pin.buildModelFromUrdf(str(path))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            geom = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.COLLISION, list(package_dirs(Path(path))))
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RobotError(f"cell URDF '{path}' could not be loaded: {first}") from None
    world = homogeneous(rpy_matrix(rpy), np.asarray(position, dtype=float))
    out = []
    for g in geom.geometryObjects:
        if g.parentJoint != 0:
            continue
        H = world @ g.placement.homogeneous
        Rg, pg = H[:3, :3], H[:3, 3]
        rpy_g = np.array(pin.rpy.matrixToRpy(Rg))
        common = dict(position=pg, rpy=rpy_g, sensing_radius=sensing_radius, avoidance_radius=avoidance_radius,
                      gain=gain)
        s, full = g.geometry, f"{name}/{g.name}"
        if isinstance(s, coal.Box):
            out.append(make_obstacle(full, "box", size=2 * np.asarray(s.halfSide), **common))
        elif isinstance(s, coal.Sphere):
            out.append(make_obstacle(full, "sphere", radius=float(s.radius), **common))
        elif isinstance(s, (coal.Cylinder, coal.Capsule)):
            kind = "cylinder" if isinstance(s, coal.Cylinder) else "capsule"
            out.append(make_obstacle(full, kind, radius=float(s.radius), length=2 * float(s.halfLength), **common))
        elif isinstance(s, coal.BVHModelBase):
            m = s.clone()
            m.buildConvexHull(False, "Qt")
            out.append(make_obstacle(full, "mesh", hull=m.convex, **common))
        elif isinstance(s, coal.ConvexBase):
            out.append(make_obstacle(full, "mesh", hull=s.clone(), **common))
        else:
            raise RobotError(f"cell URDF '{path}': geometry '{g.name}' is a {type(s).__name__}; "
                             "valid: box, sphere, cylinder, capsule, mesh")
    if not out:
        raise RobotError(f"cell URDF '{path}' has no <collision> geometry on a fixed link")
    return out


@dataclass(frozen=True)
class ObstacleInfo:
    """What one evaluation of the obstacle barrier saw (see :class:`~fleet.bodies.info.BodyInfo`).

    Attributes:
        min_distance: smallest body-obstacle distance [m] among the pairs the broad phase passed, else inf.
        potential: Σ κ_o V_bo; candidates, active: pairs passed to the narrow phase, pairs within R_o.
        pair: (body or point key, obstacle index) of the closest pair, resolved by ``namer`` into
            :attr:`closest` = (agent index, body name or ``point:<frame>``, obstacle name).
    """

    min_distance: float
    potential: float
    candidates: int
    active: int
    pair: tuple | None = None
    namer: Callable[..., tuple[int, str, str]] | None = field(default=None, repr=False, compare=False)

    @property
    def closest(self) -> tuple[int, str, str] | None:
        return None if self.pair is None or self.namer is None else self.namer(*self.pair)


class ObstacleAvoidance:
    """The barrier (2) between every moving body of a fleet and every static obstacle.

    Args:
        bodies: the fleet's bodies (:class:`~fleet.bodies.avoidance.BodyAvoidance`; its inter-robot
            pairs may be disabled): shapes, placements, the shared :meth:`~BodyAvoidance.joint_state`.
        obstacles: the obstacles (each with its own R_o > r_o > 0 and κ_o > 0).
        points: the tracked points of the agents without bodies
            (:class:`~fleet.bodies.point_obstacles.PointObstacleAvoidance`), or None; evaluated by
            :class:`~fleet.bodies.cell.CellBarriers` and reported with the bodies.
    """

    def __init__(self, bodies, obstacles, points=None):
        self.bodies = bodies
        self.obstacles = tuple(obstacles)
        self.points = points  # fleet.bodies.point_obstacles.PointObstacleAvoidance of the agents without bodies
        self.moving = bodies.moving
        n_obs = len(self.obstacles)
        self.kind = np.array([KINDS[o.kind] for o in self.obstacles], dtype=np.int64)
        self.oR = np.ascontiguousarray(np.array([o.H[:3, :3] for o in self.obstacles]).reshape(n_obs, 3, 3))
        self.op = np.ascontiguousarray(np.array([o.H[:3, 3] for o in self.obstacles]).reshape(n_obs, 3))
        self.dim = np.ascontiguousarray(np.array([o.dim for o in self.obstacles]).reshape(n_obs, 3))
        self.ocen = np.ascontiguousarray(np.array([o.centre for o in self.obstacles]).reshape(n_obs, 3))
        self.orho = np.array([o.radius for o in self.obstacles])
        self.R = np.array([o.sensing_radius for o in self.obstacles])
        self.r = np.array([o.avoidance_radius for o in self.obstacles])
        self.gain = np.array([o.gain for o in self.obstacles])
        self._mesh = np.flatnonzero(self.kind == MESH)
        self._req, self._res = coal.DistanceRequest(), coal.DistanceResult()
        self._req.enable_signed_distance = True
        self._req.gjk_tolerance = self._req.epa_tolerance = GJK_TOLERANCE
        self._geometry: list[GeometryPlacements] | None = None
        cp: CapsulePath | None = bodies.compiled
        self.compiled = cp is not None
        if cp is not None:
            M = len(self.moving)
            self._dist, self._wit, self._stats = np.empty(M * n_obs), np.empty((M * n_obs, 3, 3)), np.zeros(5)
            self._tau = np.empty(cp.nv)
            self.forces(bodies.joint_state([_neutral(k) for k in bodies.kinematics]))  # compile now

    @property
    def nv(self) -> int:
        return int(self.bodies.v_offsets[-1])

    def pair_name(self, body: int, obstacle: int) -> tuple[int, str, str]:
        """(agent index, body name, obstacle name) of a global body index and an obstacle index."""
        agent, name = self.bodies.pairs.name(int(body))
        return agent, name, self.obstacles[obstacle].name

    def describe(self, body: int, obstacle: int) -> str:
        agent, name, obs = self.pair_name(body, obstacle)
        return f"agent '{self.bodies.names[agent]}' body '{name}' and obstacle '{obs}'"

    def row_name(self, row: int, obstacle: int) -> tuple[int, str, str]:
        """(agent, body or ``point:<frame>``, obstacle) of a row of :meth:`distances`."""
        M = len(self.moving)
        if row < M:
            return self.pair_name(self.moving[row], obstacle)
        i, f = self.points.points[row - M]
        return i, f"point:{f}", self.obstacles[obstacle].name

    def describe_row(self, row: int, obstacle: int) -> str:
        agent, name, obs = self.row_name(row, obstacle)
        what = f"point '{name[6:]}'" if name.startswith("point:") else f"body '{name}'"
        return f"agent '{self.bodies.names[agent]}' {what} and obstacle '{obs}'"

    # ---------------------------------------------------------------- forces
    def forces(self, state: JointState, out: np.ndarray | None = None) -> tuple[np.ndarray, ObstacleInfo]:
        """Σ κ_o ∂V_bo/∂q (Σ nv_i,) and an :class:`ObstacleInfo`, from a shared joint state.

        With ``out`` (Σ nv_i,) the forces are added to it and it is returned (the cell's one buffer)."""
        if not self.compiled:
            tau_c, info_c = self.forces_coal(state)
            if out is None:
                return tau_c, info_c
            out += tau_c
            return out, info_c
        cp = self.bodies.compiled
        if out is None:
            out = np.zeros(cp.nv)
        tau, dist, wit, st = out, self._dist, self._wit, self._stats
        obstacle_forces(state.rotation, state.origin, cp.slot, cp.ends, cp.cen, cp.rho, cp.rad, self.moving,
                        self.kind, self.oR, self.op, self.dim, self.ocen, self.orho, self.R, self.r, self.gain,
                        state.jacobian, cp.support, cp.cols, tau, dist, wit, st)
        best, arg, pot = float(st[MIN_D]), int(st[ARGMIN]), float(st[POTENTIAL])
        cand, act = int(st[CANDIDATES]), int(st[ACTIVE])
        n_obs = len(self.obstacles)
        pair = (int(self.moving[arg // n_obs]), arg % n_obs) if arg >= 0 else None
        namer = self.pair_name
        if len(self._mesh):
            t2, info = self._coal(state, self._mesh)
            tau += t2
            if info.min_distance < best:
                best, pair = info.min_distance, info.pair
            pot, cand, act = pot + info.potential, cand + info.candidates, act + info.active
        return tau, ObstacleInfo(best, pot, cand, act, pair, namer)

    def forces_coal(self, state: JointState) -> tuple[np.ndarray, ObstacleInfo]:
        """:meth:`forces` through coal for every pair (the oracle of the compiled path)."""
        return self._coal(state, np.arange(len(self.obstacles)))

    def _candidates(self, state: JointState, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ba = self.bodies
        slot = ba._slot[self.moving]
        c = (state.rotation[slot] @ ba.centre[self.moving][:, :, None])[:, :, 0] + state.origin[slot]
        rho = ba.radii[self.moving]
        B, Ob = [], []
        for o in which.tolist():
            ob = self.obstacles[o]
            if ob.kind == "halfspace":
                gap = (c - ob.H[:3, 3]) @ ob.H[:3, 2] - rho
            elif ob.kind in ("box", "cylinder"):  # the bounding centre's distance to the solid
                x = (c - ob.H[:3, 3]) @ ob.H[:3, :3]
                if ob.kind == "box":
                    px = np.clip(x, -ob.dim, ob.dim)
                else:
                    rxy = np.hypot(x[:, 0], x[:, 1])
                    scale = np.where(rxy <= ob.dim[0], 1.0, ob.dim[0] / np.maximum(rxy, 1e-300))
                    px = np.column_stack([x[:, 0] * scale, x[:, 1] * scale, np.clip(x[:, 2], -ob.dim[1], ob.dim[1])])
                gap = np.linalg.norm(x - px, axis=1) - rho
            else:
                gap = np.linalg.norm(c - ob.centre, axis=1) - rho - ob.radius
            keep = np.flatnonzero(gap < ob.sensing_radius)
            B.append(self.moving[keep])
            Ob.append(np.full(len(keep), o))
        cat = (lambda x: np.concatenate(x).astype(np.intp)) if B else (lambda x: np.zeros(0, np.intp))
        return cat(B), cat(Ob)

    def _coal(self, state: JointState, which: np.ndarray) -> tuple[np.ndarray, ObstacleInfo]:
        A, Ob = self._candidates(state, which)
        tau = np.zeros(self.nv)
        if len(A) == 0:
            return tau, ObstacleInfo(math.inf, 0.0, 0, 0)
        H = self.bodies.world_placements(state, A)
        req, res = self._req, self._res
        d, pa, n = np.empty(len(A)), np.empty((len(A), 3)), np.empty((len(A), 3))
        for k, (a, o) in enumerate(zip(A.tolist(), Ob.tolist(), strict=True)):
            ob = self.obstacles[o]
            res.clear()
            d[k] = coal.distance(self.bodies.shapes[a], coal.Transform3s(H[k, :3, :3], H[k, :3, 3]), ob.shape,
                                 ob.transform, req, res)
            p1, p2 = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2())
            diff = p1 - p2
            norm = float(np.linalg.norm(diff))
            if ob.kind == "halfspace":
                n[k] = ob.H[:3, 2]
            elif d[k] > 0.0 and norm > 1e-12:
                n[k] = diff / norm
            else:
                n[k] = -np.array(res.normal) / max(float(np.linalg.norm(res.normal)), 1e-300)
            pa[k] = p1
        R, r, g = self.R[Ob], self.r[Ob], self.gain[Ob]
        from .avoidance import _potential_and_coefficient

        V, c = _potential_and_coefficient(d, R, r)
        act = d < R
        if act.any():
            f = (g * c * force_distance(d, r))[act, None] * n[act]
            tau = self.bodies.wrench_forces(state, A[act], pa[act], f)
        m = int(np.argmin(d))
        return tau, ObstacleInfo(float(d[m]), float((g * V).sum()), len(A), int(act.sum()), (int(A[m]), int(Ob[m])),
                                 self.pair_name)

    def potential(self, state: JointState) -> float:
        """Σ κ_o V_bo (pairs beyond R_o contribute 0)."""
        return self.forces(state)[1].potential

    # ---------------------------------------------------------------- checks
    def distances(self, qs) -> np.ndarray:
        """Distances (M + P, O) [m] of every moving body (rows: :attr:`moving`) and every point of
        :attr:`points` to every obstacle, by an independent path: Pinocchio's ``updateGeometryPlacements``
        on the robots' own models (frame positions for points) and one coal call per pair (no broad phase)."""
        ba = self.bodies
        if self._geometry is None:
            self._geometry = [GeometryPlacements(k) for k in ba.kinematics]
        H = np.concatenate([g(q) for g, q in zip(self._geometry, qs, strict=True)])[self.moving]
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        req.enable_signed_distance = True
        req.gjk_tolerance = req.epa_tolerance = GJK_TOLERANCE
        out = np.empty((len(self.moving), len(self.obstacles)))
        for m, b in enumerate(self.moving.tolist()):
            tf = coal.Transform3s(H[m, :3, :3], H[m, :3, 3])
            for o, ob in enumerate(self.obstacles):
                res.clear()
                out[m, o] = coal.distance(ba.shapes[b], tf, ob.shape, ob.transform, req, res)
        if self.points is not None and self.points.points:
            out = np.vstack([out, self.points.distances(qs)])
        return out


def _neutral(kin) -> np.ndarray:
    import pinocchio as pin

    return pin.neutral(kin.model)

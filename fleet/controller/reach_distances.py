r"""The reach certificate's own distances at a measured q: the buffers of
:func:`~fleet.controller.reach_kernels.reach_distances` built once, one compiled call per tick, and coal for
the shapes the kernel does not handle.

Nothing here reads the control law's kinematics pass or its barrier kernels' buffers: the joint table is
taken from each robot's Pinocchio model (``jointPlacements``, the joints' motion subspaces) and the bodies'
and obstacles' geometry from their specs, and the certificate runs its own forward kinematics on them.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from ..errors import FleetError
from ..mathematics.bound_call import bind, entry
from .reach_kernels import PRISMATIC, REVOLUTE, REVOLUTE_UNBOUNDED, TODO_OBSTACLES, TODO_SELF, reach_distances_bound

_POINT = coal.Sphere(0.0)


def _request() -> coal.DistanceRequest:
    """coal's signed distance with GJK/EPA to :data:`~fleet.bodies.obstacles.GJK_TOLERANCE` (its default, 1e-6,
    leaves box and cylinder pairs up to 2e-6 m off)."""
    from ..bodies.obstacles import GJK_TOLERANCE

    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    req.gjk_tolerance = req.epa_tolerance = GJK_TOLERANCE
    return req


def joint_table(robots) -> tuple[np.ndarray, ...]:
    """(parent, kind, axis, qi, R0, p0) of :func:`~fleet.controller.reach_kernels.joint_placements` for the
    robots stacked (base placements folded into the root joints), and per robot the slot of its joint j
    (``slot0[i] + j - 1``; the world is slot S) as ``slot0`` (N,)."""
    parent, kind, axis, qi, R0, p0, slot0 = [], [], [], [], [], [], []
    s0, q0 = 0, 0
    S = sum(rb.model.njoints - 1 for rb in robots)
    for rb in robots:
        model = rb.model
        base = pin.SE3(np.array(rb.base.rotation, dtype=float), np.array(rb.base.position, dtype=float))
        slot0.append(s0)
        for j in range(1, model.njoints):
            jm = model.joints[j]
            data = jm.createData()  # the motion subspace S = (linear, angular) (6, 1) in the joint frame
            jm.calc(data, pin.neutral(model)[jm.idx_q: jm.idx_q + jm.nq])
            motion = np.asarray(data.S).reshape(6, -1)
            lin, ang = motion[:3, 0], motion[3:, 0]
            if jm.nv != 1 or jm.nq > 2 or min(np.linalg.norm(lin), np.linalg.norm(ang)) > 1e-12:
                raise FleetError(f"ReachCertificate: joint {model.names[j]!r} of {model.name!r} is not a "
                                 f"one-dof revolute or prismatic joint ({jm.shortname()})")
            if np.linalg.norm(ang) > 0.5:
                kind.append(REVOLUTE if jm.nq == 1 else REVOLUTE_UNBOUNDED)
                axis.append(ang / np.linalg.norm(ang))
            else:
                kind.append(PRISMATIC)
                axis.append(lin / np.linalg.norm(lin))
            place = model.jointPlacements[j]
            par = int(model.parents[j])
            if par == 0:
                place = base * place
            parent.append(S if par == 0 else s0 + par - 1)
            qi.append(q0 + jm.idx_q)
            R0.append(np.array(place.rotation))
            p0.append(np.array(place.translation))
        s0 += model.njoints - 1
        q0 += model.nq
    c = np.ascontiguousarray
    return (c(np.array(parent, dtype=np.int64)), c(np.array(kind, dtype=np.int64)),
            c(np.array(axis, dtype=float).reshape(-1, 3)), c(np.array(qi, dtype=np.int64)),
            c(np.array(R0, dtype=float).reshape(-1, 3, 3)), c(np.array(p0, dtype=float).reshape(-1, 3)),
            np.array(slot0, dtype=np.int64))


def _frame_rows(robots, frames, slot0, S) -> tuple[np.ndarray, np.ndarray]:
    """Per (agent, frame id) its joint slot and its position in that joint's frame (world: base applied)."""
    slots, pos = [], []
    for i, f in frames:
        rb = robots[i]
        fr = rb.model.frames[f]
        j = int(fr.parentJoint)
        p = np.array(fr.placement.translation, dtype=float)
        if j == 0:  # fixed to the base: a world position
            p = np.asarray(rb.base.rotation, dtype=float) @ p + np.asarray(rb.base.position, dtype=float)
        slots.append(S if j == 0 else int(slot0[i]) + j - 1)
        pos.append(p)
    return np.array(slots, dtype=np.int64), np.ascontiguousarray(np.array(pos, dtype=float).reshape(-1, 3))


class ReachDistances:
    """Every distance of the reach certificate's classes at a measured q, in one compiled call.

    Args:
        spec: the fleet (its robots, avoidance frames, whether x_i = q_i).
        movers: the rows of the certificate's lever table (δ has one more entry: 0, a static partner).
        pi, pj: the point pairs (rows of the stacked avoidance frames, or agents in joint space) (Kp,).
        bodies: the fleet's :class:`~fleet.bodies.avoidance.BodyAvoidance` or None; body_rows: per body its
            mover row in the certificate's δ (B,).
        inter_robot: whether the bodies of different robots form a class (their enabled pairs).
        obstacles: the cell's :class:`~fleet.bodies.obstacles.ObstacleAvoidance` or None.
        self_pairs: the cell's :class:`~fleet.bodies.self_collision.SelfAvoidance` or None.

    Calling it with (q per agent, δ) returns the distances per class in the certificate's order (points,
    then those of bodies, obstacles, own links that exist), fresh arrays [m].
    """

    def __init__(self, spec, movers: int, pi, pj, bodies=None, body_rows=None, inter_robot=False, obstacles=None,
                 self_pairs=None):
        robots = [a.robot for a in spec.agents]
        self.joint_space = bool(spec.joint_space)
        self.N = spec.N
        parent, kind, axis, qi, R0, p0, slot0 = joint_table(robots)
        S = len(parent)
        Rot, Tr = np.zeros((S + 1, 3, 3)), np.zeros((S + 1, 3))
        Rot[S] = np.eye(3)
        frames = [] if self.joint_space else [(i, int(f)) for i, a in enumerate(spec.agents) for f in a.frame_ids]
        self.n_points = len(frames)
        if obstacles is not None and obstacles.points is not None:
            frames += [(i, robots[i].frame_id(f)) for i, f in obstacles.points.points]
        fslot, fpos = _frame_rows(robots, frames, slot0, S)
        X = np.zeros((len(frames), 3))
        i64, f64, c = np.int64, float, np.ascontiguousarray
        self.pi, self.pj = c(pi, dtype=i64), c(pj, dtype=i64)
        self.dpts = np.zeros(len(self.pi))
        self.bodies, self.inter_robot, self.obstacles, self.self_pairs = bodies, bool(inter_robot), obstacles, \
            self_pairs
        if bodies is not None:
            shapes = bodies.shapes
            B = len(shapes)
            owner, joint = bodies.pairs.owner, bodies.joint
            bslot = np.array([S if j == 0 else int(slot0[i]) + int(j) - 1 for i, j in zip(owner, joint, strict=True)],
                             dtype=i64)
            capsule = np.array([isinstance(s, (coal.Capsule, coal.Sphere)) for s in shapes], dtype=np.bool_)
            half = np.array([float(s.halfLength) if isinstance(s, coal.Capsule) else 0.0 for s in shapes])
            rad = np.array([float(s.radius) if k else 0.0 for s, k in zip(shapes, capsule, strict=True)])
            L = np.asarray(bodies.local, dtype=f64).reshape(B, 4, 4)
            local = c(L[:, :3, :])
            ends = c(np.stack([L[:, :3, 3] - half[:, None] * L[:, :3, 2], L[:, :3, 3] + half[:, None] * L[:, :3, 2]],
                              axis=1).reshape(B, 2, 3))
            cen, rho = c(np.asarray(bodies.centre, dtype=f64).reshape(B, 3)), c(bodies.radii, dtype=f64)
            brow = c(body_rows, dtype=i64)
            self.shapes = shapes
        else:
            B, shapes = 0, ()
            bslot, brow = np.zeros(0, dtype=i64), np.zeros(0, dtype=i64)
            capsule = np.zeros(0, dtype=np.bool_)
            rad, rho, cen = np.zeros(0), np.zeros(0), np.zeros((0, 3))
            local, ends = np.zeros((0, 3, 4)), np.zeros((0, 2, 3))
        W, H, move = np.zeros((B, 3, 3)), np.zeros((B, 3, 4)), np.zeros(B)
        empty = (np.zeros(0, dtype=i64), np.zeros(0, dtype=i64), np.zeros(0))
        if bodies is not None and inter_robot:
            p = bodies.pairs
            bI, bJ, bR = c(p.I, dtype=i64), c(p.J, dtype=i64), c(p.R[p.I, p.J], dtype=f64)
        else:
            bI, bJ, bR = empty
        if self_pairs is not None:
            sI, sJ = c(self_pairs.I, dtype=i64), c(self_pairs.J, dtype=i64)
            sR = np.full(len(sI), float(self_pairs.R))
        else:
            sI, sJ, sR = empty
        self.dbod, self.dself = np.zeros(len(bI)), np.zeros(len(sI))
        if obstacles is not None:
            oa = obstacles
            n_pts = 0 if oa.points is None else len(oa.points.points)
            orow = [(0, int(b)) for b in oa.moving] + [(1, self.n_points + k) for k in range(n_pts)]
            okind, oR, op, odim = (c(a) for a in (oa.kind, oa.oR, oa.op, oa.dim))
            self._obstacle_shapes = [(ob.shape, ob.transform) for ob in oa.obstacles]
            self._req_obs = _request()  # as ObstacleAvoidance: GJK for meshes to its tolerance
        else:
            orow, okind, oR, op, odim = [], np.zeros(0, dtype=i64), np.zeros((0, 3, 3)), np.zeros((0, 3)), \
                np.zeros((0, 3))
        orow = c(np.array(orow, dtype=i64).reshape(-1, 2))
        self.orow = orow
        self.dobs = np.zeros(len(orow) * len(okind))
        self.todo = np.zeros((len(bI) + len(sI) + len(self.dobs), 2), dtype=i64)
        self.n_todo = np.zeros(1, dtype=i64)
        self.q = np.zeros(sum(rb.model.nq for rb in robots))
        self.delta = np.zeros(int(movers) + 1)
        self.X, self.H, self.W = X, H, W  # the last call's frame positions, shape placements, axis ends
        self._req, self._res = _request(), coal.DistanceResult()
        args = (self.q, self.delta, parent, kind, axis, qi, R0, p0, Rot, Tr, fslot, fpos, X, self.pi, self.pj,
                self.dpts, bslot, local, ends, cen, rho, rad, capsule, brow, W, H, move, bI, bJ, bR, self.dbod,
                sI, sJ, sR, self.dself, orow, okind, oR, op, odim, self.dobs, self.todo, self.n_todo)
        self._bound = bind(*args)
        self._entry = entry(reach_distances_bound, self._bound)
        self([rb.neutral() for rb in robots], np.zeros(len(self.delta)))  # compile (or load) the kernel now

    def __call__(self, q, delta: np.ndarray) -> list[np.ndarray]:
        """The distances per class (class docstring) at q (per agent (nq_i,)) for the movers' reach δ (rows + 1,)."""
        self.delta[:] = delta
        self.measure(q)
        out = [self.dpts.copy()]
        if self.bodies is not None and self.inter_robot:
            out.append(self.dbod.copy())
        if self.obstacles is not None:
            out.append(self.dobs.copy())
        if self.self_pairs is not None:
            out.append(self.dself.copy())
        return out

    def measure(self, q) -> None:
        """The distances at q (per agent (nq_i,)) for the reach in :attr:`delta`, into the buffers of
        :meth:`buffers` (no copies; the stacked q stays in :attr:`q`)."""
        np.concatenate(q, out=self.q)
        self._entry(self._bound)
        if self.n_todo[0]:
            self._coal()
        if self.joint_space:  # x_i = q_i
            Q = self.q.reshape(self.N, -1)
            self.dpts[:] = np.sqrt(np.sum((Q[self.pi] - Q[self.pj]) ** 2, axis=1))

    def buffers(self) -> tuple[np.ndarray, ...]:
        """The distance buffers :meth:`measure` writes, one per class in the certificate's order."""
        out = [self.dpts]
        if self.bodies is not None and self.inter_robot:
            out.append(self.dbod)
        if self.obstacles is not None:
            out.append(self.dobs)
        if self.self_pairs is not None:
            out.append(self.dself)
        return tuple(out)

    def _transform(self, b: int) -> coal.Transform3s:
        return coal.Transform3s(self.H[b, :, :3].copy(), self.H[b, :, 3].copy())

    def _coal(self) -> None:
        """The pairs the kernel left (convex-hull bodies, mesh obstacles): coal's signed distance."""
        req, res = self._req, self._res
        for which, k in self.todo[: self.n_todo[0]].tolist():
            res.clear()
            if which == TODO_OBSTACLES:
                m, o = divmod(k, len(self._obstacle_shapes))
                point, b = self.orow[m]
                shape, place = self._obstacle_shapes[o]
                if point:
                    mine, tf = _POINT, coal.Transform3s(np.eye(3), self.X[b].copy())
                else:
                    mine, tf = self.shapes[b], self._transform(b)
                self.dobs[k] = coal.distance(mine, tf, shape, place, self._req_obs, res)
                continue
            pairs, d = (self.self_pairs, self.dself) if which == TODO_SELF else (self.bodies.pairs, self.dbod)
            a, b = int(pairs.I[k]), int(pairs.J[k])
            d[k] = coal.distance(self.shapes[a], self._transform(a), self.shapes[b], self._transform(b), req, res)

r"""The cell's compiled barriers in one call: inter-robot pairs, self pairs, obstacles, joint limits.

:func:`cell_forces` runs, on one joint state (:class:`~fleet.bodies.info.JointState`), the
kernels of the classes one after the other — :func:`fleet.bodies.capsule_kernel.capsule_forces`
on the inter-robot pairs and again on the self pairs,
:func:`fleet.bodies.obstacle_kernel.obstacle_forces` on every (moving body, obstacle),
:func:`fleet.bodies.joint_limits.limit_forces` on every finite limit — and sums their
generalised forces into ``tau``. It is the same mathematics as calling each term
(every equation stays in its kernel); one dispatch from Python instead of four is what it
saves (:class:`~fleet.bodies.cell.CellBarriers` uses it when every body is a capsule or a
sphere). Empty pair, obstacle or limit arrays switch a class off.

Numba's on-disk cache of :func:`cell_forces` is keyed on this file alone, not on the kernels it
inlines: a change to :mod:`~fleet.bodies.capsule_kernel`, :mod:`~fleet.bodies.obstacle_kernel` or
:mod:`~fleet.bodies.joint_limits` must come with a change here (or the cache cleared), or a stale
compiled copy keeps running (the obstacle broad phase of issue 21's third pass).
"""

from __future__ import annotations

import numba
import numpy as np
import pinocchio as pin

from .capsule_kernel import ACTIVE, ARGMIN, CANDIDATES, MIN_D, POTENTIAL, capsule_forces
from .info import NO_PAIR, BodyInfo
from .joint_limits import JointLimitInfo, limit_forces
from .obstacle_kernel import obstacle_forces
from .obstacles import ObstacleInfo
from .self_collision import SelfInfo

_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)


@_jit
def cell_forces(Rot, Tr, J, slot, ends, cen, rho, rad, support, cols,
                bI, bJ, bthr, bR, br, bg, btau, bdist, bwit, bstats,
                sI, sJ, sthr, sR, sr, sg, stau, sdist, swit, sstats,
                moving, kind, oR, op, dim, ocen, orho, oRs, ors, og, odist, owit, ostats,
                q_flat, q_index, v_column, limit, side, jR, jr, jk, jout, tau):  # pragma: no cover - compiled
    """Every class's forces summed into ``tau`` (zeroed here); each class's outputs as its own kernel's.

    Returns the number of limits within their barrier (``limit_forces``)."""
    capsule_forces(Rot, Tr, slot, ends, cen, rho, rad, bI, bJ, bthr, bR, br, bg, J, support, cols, btau, bdist, bwit,
                   bstats)
    capsule_forces(Rot, Tr, slot, ends, cen, rho, rad, sI, sJ, sthr, sR, sr, sg, J, support, cols, stau, sdist, swit,
                   sstats)
    for c in range(tau.shape[0]):
        tau[c] = btau[c] + stau[c]
    obstacle_forces(Rot, Tr, slot, ends, cen, rho, rad, moving, kind, oR, op, dim, ocen, orho, oRs, ors, og, J,
                    support, cols, tau, odist, owit, ostats)
    return limit_forces(q_flat, q_index, v_column, limit, side, jR, jr, jk, tau, jout)


@_jit
def cell_forces_bound(b):  # pragma: no cover - compiled
    """:func:`cell_forces` with every argument bound once (:class:`fleet.mathematics.bound_call.Bound`)."""
    return cell_forces(*b.args)


class FusedCell:
    """:meth:`CellBarriers.generalized_forces <fleet.bodies.cell.CellBarriers.generalized_forces>` through
    :func:`cell_forces`: one kinematics pass, one compiled call, then coal for mesh obstacles and the
    points of agents without bodies. Set up once from the terms' own arrays."""

    def __init__(self, cell):
        self.cell = cell
        ba = cell.bodies
        cp = ba.compiled
        self.cp, nv = cp, cp.nv
        e_i, e_f = np.zeros(0, np.int64), np.zeros(0)
        if cell.inter_robot:
            self.b = (cp.I, cp.J, cp.thr, cp.R, cp.r, cp.g)
        else:
            self.b = (e_i, e_i, e_f, e_f, e_f, e_f)
        K = len(self.b[0])
        self.b_out = (np.empty(nv), np.empty(K), np.empty((K, 3, 3)), np.zeros(5))
        sa = cell.self_collision
        if sa is not None and len(sa.I):
            self.s = (sa.I, sa.J, sa._thr, sa._R, sa._r, sa._g)
        else:
            self.s = (e_i, e_i, e_f, e_f, e_f, e_f)
        K = len(self.s[0])
        self.s_out = (np.zeros(nv), np.empty(K), np.empty((K, 3, 3)), np.zeros(5))
        oa = cell.obstacles
        if oa is not None:
            self.o = (oa.moving, oa.kind, oa.oR, oa.op, oa.dim, oa.ocen, oa.orho, oa.R, oa.r, oa.gain)
            self.o_out = (oa._dist, oa._wit, oa._stats)
        else:
            self.o = (e_i, e_i, np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), e_f, e_f,
                      e_f, e_f)
            self.o_out = (e_f, np.zeros((0, 3, 3)), np.zeros(5))
        jl = cell.joint_limits
        if jl is not None and jl.limits:
            self.j = (jl.q_index, jl.v_column, jl.limit, jl.side, jl.R, jl.r, jl.gain)
        else:
            self.j = (e_i, e_i, e_f, e_f, 1.0, 0.5, 0.0)
        self.j_out = np.zeros(3)
        self.nv = nv
        self._act, self._coal = 0, {}
        self([pin.neutral(k.model) for k in ba.kinematics])  # compile (or load from Numba's cache) now

    def __call__(self, qs, state=None):
        cell, cp = self.cell, self.cp
        st = cp.joint_state(qs) if state is None else state  # a controller's pass (slots as BodyAvoidance's)
        tau = np.empty(self.nv)
        q_flat = np.concatenate(qs) if self.j[0].shape[0] else np.zeros(0)
        self._act = cell_forces(st.rotation, st.origin, st.jacobian, cp.slot, cp.ends, cp.cen, cp.rho, cp.rad,
                                cp.support, cp.cols, *self.b, *self.b_out, *self.s, *self.s_out, *self.o, *self.o_out,
                                q_flat, *self.j, self.j_out, tau)
        total = self._potential()
        self._coal = {}
        oa = cell.obstacles
        if oa is not None and len(oa._mesh):  # meshes through coal, on the same joint state
            t2, mi = oa._coal(st, oa._mesh)
            tau += t2
            self._coal["mesh"] = mi
            total += mi.potential
        if oa is not None and oa.points is not None:  # agents without bodies: their points
            t3, pi = oa.points.forces(qs)
            tau += t3
            self._coal["obstacle_points"] = pi
            total += pi.potential
        forces = [tau[a:b] for a, b in cell._offsets]
        return forces, self._body_info(total)

    def _potential(self) -> float:
        """Σ over the compiled classes of the last call's potentials."""
        return float(self.b_out[3][POTENTIAL] + self.s_out[3][POTENTIAL] + self.o_out[2][POTENTIAL] + self.j_out[2])

    def _body_info(self, total: float) -> BodyInfo:
        """The inter-robot :class:`BodyInfo` of the last call, its potential ``total`` (every class's)."""
        info = self.cp.info(self.b_out[3], self.b[0], self.b[1]) if self.cell.inter_robot else NO_PAIR
        return BodyInfo(info.min_distance, info.closest, float(total), info.candidates, info.active)

    def binds(self) -> bool:
        """Whether :meth:`bind_pass` applies: every class is compiled (no mesh obstacle, no agent's points)."""
        oa = self.cell.obstacles
        return oa is None or (not len(oa._mesh) and oa.points is None)

    def bind_pass(self, rotations: np.ndarray, origins: np.ndarray, jacobians: np.ndarray, slots: np.ndarray,
                  q_flat: np.ndarray, tau: np.ndarray):
        """A callable ``run()`` computing what :meth:`__call__` computes, in one compiled call on a
        controller's kinematics pass, every argument bound once (only where :meth:`binds`).

        Args:
            rotations, origins, jacobians: the pass's arrays (:class:`fleet.robot.world_kinematics.FleetKinematics`),
                read at every call.
            slots: per slot of the bodies' numbering (:meth:`BodyAvoidance.joints`, then the world) its row
                in ``rotations`` / ``origins``.
            q_flat: (Σ nq,) the concatenated q of the agents, read at every call (the joint limits).
            tau: (Σ nv,) written: Σ over every class of κ ∂V/∂q.

        ``run.info()`` is the :class:`BodyInfo` the last ``run()`` would have returned.
        """
        from ..mathematics.bound_call import bind, entry

        cp = self.cp
        slot = np.ascontiguousarray(np.asarray(slots, dtype=np.int64)[cp.slot])
        q = q_flat if self.j[0].shape[0] else np.zeros(0)
        bound = bind(rotations, origins, jacobians, slot, cp.ends, cp.cen, cp.rho, cp.rad, cp.support, cp.cols,
                     *self.b, *self.b_out, *self.s, *self.s_out, *self.o, *self.o_out, q, *self.j, self.j_out, tau)
        return _BoundRun(self, entry(cell_forces_bound, bound), bound)

    def ran(self, act: int) -> None:
        """Record a bound call's result (the limits within their barrier; no coal term ran)."""
        self._act, self._coal = act, {}

    def infos(self) -> dict:
        """Each class's info of the last call, from the kernels' stats (see ``CellBarriers.last``)."""
        cell, cp = self.cell, self.cp
        last: dict = {}
        act = int(self._act)
        if cell.inter_robot:
            info = cp.info(self.b_out[3], self.b[0], self.b[1])
            last["bodies"] = info
        sa = cell.self_collision
        if sa is not None:
            s = self.s_out[3]
            m = int(s[ARGMIN]) if len(self.s[0]) else -1
            pair = (int(self.s[0][m]), int(self.s[1][m])) if m >= 0 else None
            last["self"] = SelfInfo(float(s[MIN_D]) if m >= 0 else float("inf"), float(s[POTENTIAL]),
                                    int(s[CANDIDATES]), int(s[ACTIVE]), pair, sa.pair_name)
        oa = cell.obstacles
        if oa is not None:
            o = self.o_out[2]
            arg, n_obs = int(o[ARGMIN]), len(oa.obstacles)
            pair = (int(oa.moving[arg // n_obs]), arg % n_obs) if arg >= 0 else None
            oi = ObstacleInfo(float(o[MIN_D]), float(o[POTENTIAL]), int(o[CANDIDATES]), int(o[ACTIVE]), pair,
                              oa.pair_name)
            mi = self._coal.get("mesh")
            if mi is not None:
                if mi.min_distance < oi.min_distance:
                    oi = ObstacleInfo(mi.min_distance, oi.potential + mi.potential, oi.candidates + mi.candidates,
                                      oi.active + mi.active, mi.pair, oa.pair_name)
                else:
                    oi = ObstacleInfo(oi.min_distance, oi.potential + mi.potential, oi.candidates + mi.candidates,
                                      oi.active + mi.active, oi.pair, oa.pair_name)
            last["obstacles"] = oi
            if "obstacle_points" in self._coal:
                last["obstacle_points"] = self._coal["obstacle_points"]
        jl = cell.joint_limits
        if jl is not None:
            j = self.j_out
            if jl.limits:
                b = jl.limits[int(j[1])]
                last["joint_limits"] = JointLimitInfo(float(j[0]), (b.agent, b.joint, "lower" if b.side > 0 else
                                                                    "upper"), float(j[2]), act)
            else:
                last["joint_limits"] = JointLimitInfo(float("inf"), None, 0.0, 0)
        return last


class _BoundRun:
    """:meth:`FusedCell.bind_pass`'s callable."""

    __slots__ = ("_fused", "_call", "_bound")

    def __init__(self, fused: FusedCell, call, bound):
        self._fused, self._call, self._bound = fused, call, bound

    def __call__(self) -> None:
        self._fused.ran(self._call(self._bound))

    @property
    def bound(self):
        """The bound arguments of :func:`cell_forces` (for a compiled caller that records :meth:`ran`)."""
        return self._bound

    def ran(self, act: int) -> None:
        """Record a compiled caller's result of :func:`cell_forces` (the limits within their barrier)."""
        self._fused.ran(act)

    def info(self) -> BodyInfo:
        """The last call's :class:`BodyInfo` (its potential every class's)."""
        f = self._fused
        return f._body_info(f._potential())

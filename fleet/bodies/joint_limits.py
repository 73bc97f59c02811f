r"""The barrier (2) on the distance of every bounded joint to its limits.

For a one-dof joint (revolute, prismatic; nq = nv = 1) with finite limits
:math:`\ell < u`, the distances to them are :math:`s_\ell = q - \ell` and
:math:`s_u = u - q` [rad or m]. With clearance :math:`r > 0` (the closest a joint may
come to a limit), margin :math:`m > 0` (where the barrier starts acting,
:math:`R = r + m`) and gain :math:`\kappa`, each limit contributes

.. math::  V = \Big(\min\Big\{0, \frac{s^2 - R^2}{s^2 - r^2}\Big\}\Big)^2, \qquad
           \frac{\partial V}{\partial q} = \pm\, c(s^2)\, s, \quad
           c = \frac{4 (R^2 - r^2)(s^2 - R^2)}{(s^2 - r^2)^3},

(+ for the lower limit, − for the upper), the function of (2) on the scalar distance
s, with :math:`\partial s/\partial q = \pm 1` in place of the Jacobian. The force
enters the velocity row of the joint (``idx_v``) through the law's external rows like
the body barriers; joints with nq ≠ nv (continuous, spherical, free) have no finite
limits and take no part, while the bounded joints of the same robot (e.g. the
Kinova's joints 2, 3 and 5) do. Limits closer together than 2R are still barriers
on both sides (the potential is the sum).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from ..mathematics.avoidance_kernel import coefficient, force_distance, potential
from ..robot import Robot

_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)


@_jit
def limit_forces(q_flat, q_index, v_column, limit, side, R, r, kappa, tau, out):
    """Σ κ ∂V/∂q *added* to ``tau`` for every limit; ``out`` (3,): min s, its index, Σ κ V; returns active.

    s = side (q − limit); within R: V = ((s² − R²)/(s² − r²))², ∂V/∂q = side · c(s²) · s (c of (2),
    :mod:`fleet.mathematics.avoidance_kernel`); s ≤ r gives V = inf and the clamped force back inside.
    """
    R2, r2 = R * R, r * r
    best, arg, pot, act = math.inf, -1, 0.0, 0
    for k in range(q_index.shape[0]):
        s = side[k] * (q_flat[q_index[k]] - limit[k])
        if s < best:
            best, arg = s, k
        if s >= R:
            continue
        act += 1
        s2 = s * s if s > r else 0.0  # past the limit (s < 0) is inside r as well
        pot += kappa * potential(s2, R2, r2)
        tau[v_column[k]] += kappa * coefficient(s2, R2, r2) * force_distance(s, r) * side[k]
    out[0], out[1], out[2] = best, arg, pot
    return act


@dataclass(frozen=True)
class BoundedJoint:
    """One joint limit: agent index, joint name, q index (in the agent's q), v column (in the stacked v),
    the limit value and its side (+1: lower, −1: upper)."""

    agent: int
    joint: str
    q_index: int
    v_column: int
    limit: float
    side: int


def bounded_joints(robots: Sequence[Robot]) -> list[BoundedJoint]:
    """Every finite limit of every one-dof joint of the robots (agent order, joint order, lower before upper)."""
    out, v0 = [], 0
    for i, rb in enumerate(robots):
        m = rb.model
        lo, hi = np.asarray(rb.lower_position_limit), np.asarray(rb.upper_position_limit)
        for j in range(1, m.njoints):
            jm = m.joints[j]
            if jm.nq != 1 or jm.nv != 1:
                continue
            a, b = float(lo[jm.idx_q]), float(hi[jm.idx_q])
            if not (math.isfinite(a) and math.isfinite(b) and b > a):
                continue
            out.append(BoundedJoint(i, m.names[j], jm.idx_q, v0 + jm.idx_v, a, 1))
            out.append(BoundedJoint(i, m.names[j], jm.idx_q, v0 + jm.idx_v, b, -1))
        v0 += rb.nv
    return out


@dataclass(frozen=True)
class JointLimitInfo:
    """What one evaluation saw: the smallest distance s to a limit [rad or m] (inf without limits), that
    limit as (agent index, joint name, "lower" | "upper"), Σ κ V, and the number of limits within R."""

    min_distance: float
    closest: tuple[int, str, str] | None
    potential: float
    active: int


class JointLimitBarrier:
    """Barriers (2) on the distances of every bounded joint of a fleet to its limits.

    Args:
        robots: one robot per agent.
        names: agent names.
        margin: m [rad or m], the barrier acts while s < clearance + margin.
        clearance: r [rad or m] > 0, the closest a joint may come to a limit.
        gain: κ > 0.
    """

    def __init__(self, robots: Sequence[Robot], names: Sequence[str], *, margin: float, clearance: float,
                 gain: float = 1.0):
        self.names = tuple(names)
        self.margin, self.clearance, self.gain = float(margin), float(clearance), float(gain)
        self.limits = tuple(bounded_joints(robots))
        L = self.limits
        self.nv_per_agent = tuple(int(rb.nv) for rb in robots)
        self.nv = int(sum(self.nv_per_agent))
        self._q_offsets = np.cumsum([0] + [rb.nq for rb in robots])
        self.q_index = np.array([self._q_offsets[b.agent] + b.q_index for b in L], dtype=np.intp)
        self.v_column = np.array([b.v_column for b in L], dtype=np.intp)
        self.limit = np.array([b.limit for b in L], dtype=float)
        self.side = np.array([b.side for b in L], dtype=float)
        self.R, self.r = self.clearance + self.margin, self.clearance
        self.q_index, self.v_column = self.q_index.astype(np.int64), self.v_column.astype(np.int64)
        self._out = np.zeros(3)

    def distances(self, q_flat: np.ndarray) -> np.ndarray:
        """s (L,) [rad or m] of every limit at the stacked configuration (Σ nq_i,)."""
        return self.side * (q_flat[self.q_index] - self.limit)

    def forces_flat(self, q_flat: np.ndarray, out: np.ndarray | None = None) -> tuple[np.ndarray, JointLimitInfo]:
        """κ Σ ∂V/∂q (Σ nv_i,) and a :class:`JointLimitInfo` at the stacked configuration (Σ nq_i,).

        With ``out`` (Σ nv_i,) the forces are added to it and it is returned (the cell's one buffer)."""
        tau = np.zeros(self.nv) if out is None else out
        if len(self.limits) == 0:
            return tau, JointLimitInfo(math.inf, None, 0.0, 0)
        st = self._out
        act = limit_forces(q_flat, self.q_index, self.v_column, self.limit, self.side, self.R, self.r, self.gain,
                           tau, st)
        b = self.limits[int(st[1])]
        return tau, JointLimitInfo(float(st[0]), (b.agent, b.joint, "lower" if b.side > 0 else "upper"),
                                   float(st[2]), int(act))

    def describe(self, k: int) -> str:
        b = self.limits[k]
        side = "lower" if b.side > 0 else "upper"
        return f"agent '{self.names[b.agent]}' joint '{b.joint}' ({side} limit {b.limit:.4g})"

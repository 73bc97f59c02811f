r"""Compiled body avoidance for capsule (and sphere) stand-ins: one kernel call per evaluation.

:func:`capsule_forces` does, after the robots' Pinocchio kinematics, everything of
one :meth:`BodyAvoidance.generalized_forces <fleet.bodies.avoidance.BodyAvoidance.generalized_forces>`
evaluation:

1. **placements.** Body b rides on joint slot ``slot[b]`` with world rotation
   :math:`R_k` (3, 3) and origin :math:`o_k` (3,); its capsule axis ends
   :math:`e_{b,0}, e_{b,1}` (joint frame) go to :math:`R_k e + o_k`, its bounding-sphere
   centre likewise (a sphere is a capsule of half-length 0);
2. **broad phase.** A pair (a, b) goes on only when the bounding spheres' gap
   :math:`\|c_a - c_b\| - \rho_a - \rho_b < R_{ab}` (``thr = R_ab + ρ_a + ρ_b``);
3. **narrow phase.** The closest points :math:`s_a, s_b` of the two axis segments
   (Ericson, *Real-Time Collision Detection* §5.1.9, clamped closed form),
   :math:`d = \|s_a - s_b\| - r_a - r_b`, normal :math:`n = (s_a - s_b)/\|s_a - s_b\|`
   (from b to a), witness points :math:`p_a = s_a - r_a n`, :math:`p_b = s_b + r_b n`
   on the capsules' surfaces (coal's convention);
4. **forces.** For :math:`r_{ab} < d < R_{ab}`,
   :math:`f = \kappa_{ab}\,c(d^2)\,d\,n` with
   :math:`c = 4(R^2 - r^2)(d^2 - R^2)/(d^2 - r^2)^3` and
   :math:`V = ((d^2 - R^2)/(d^2 - r^2))^2`; the world wrench about the origin
   :math:`w = (f, p_a \times f)` is applied to body a and :math:`-w` (at :math:`p_b`)
   to body b through the stacked world joint Jacobians :math:`J` (6, Σ nv):
   :math:`\tau_c \mathrel{+}= w^T J_{:,c}` for every velocity column c that moves the
   body (``support``). V and c are :mod:`fleet.mathematics.avoidance_kernel`'s: a pair at
   :math:`d \le r_{ab}` gets :math:`V = +\infty` and the clamped, finite, repulsive force.

Shapes: S joint slots (+1: the world, identity, for bodies fixed to a base), B bodies,
K enabled pairs, nv = Σ nv_i. The coal path of :class:`~fleet.bodies.avoidance.BodyAvoidance`
is the oracle this kernel is tested against (``tests/test_body_kernel.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..mathematics.avoidance_kernel import coefficient, force_distance, potential

_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)

#: ``stats`` of :func:`capsule_forces`: min distance, its pair index, Σ κV, candidates, active pairs.
MIN_D, ARGMIN, POTENTIAL, CANDIDATES, ACTIVE = 0, 1, 2, 3, 4


@_jit
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@_jit
def segment_closest(p1, q1, p2, q2, out):
    """Closest points of segments [p1, q1] and [p2, q2] (each (3,)) into ``out`` (2, 3)."""
    d1x, d1y, d1z = q1[0] - p1[0], q1[1] - p1[1], q1[2] - p1[2]
    d2x, d2y, d2z = q2[0] - p2[0], q2[1] - p2[1], q2[2] - p2[2]
    rx, ry, rz = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-300
    if a <= eps and e <= eps:
        s, t = 0.0, 0.0
    elif a <= eps:
        s, t = 0.0, _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            s, t = _clamp01(-c / a), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            den = a * e - b * b
            s = _clamp01((b * f - c * e) / den) if den > 1e-14 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, _clamp01(-c / a)
            elif t > 1.0:
                t, s = 1.0, _clamp01((b - c) / a)
    out[0, 0], out[0, 1], out[0, 2] = p1[0] + s * d1x, p1[1] + s * d1y, p1[2] + s * d1z
    out[1, 0], out[1, 1], out[1, 2] = p2[0] + t * d2x, p2[1] + t * d2y, p2[2] + t * d2z


@_jit
def _to_world(Rot, Tr, k, x, out):
    for r in range(3):
        out[r] = Rot[k, r, 0] * x[0] + Rot[k, r, 1] * x[1] + Rot[k, r, 2] * x[2] + Tr[k, r]


@_jit
def _apply(J, support, cols, body, p, fx, fy, fz, sign, tau):
    w3 = p[1] * fz - p[2] * fy
    w4 = p[2] * fx - p[0] * fz
    w5 = p[0] * fy - p[1] * fx
    for c in range(cols[body, 0], cols[body, 1]):
        if support[body, c]:
            tau[c] += sign * (fx * J[0, c] + fy * J[1, c] + fz * J[2, c] + w3 * J[3, c] + w4 * J[4, c]
                              + w5 * J[5, c])


@_jit
def capsule_forces(Rot, Tr, slot, ends, cen, rho, rad, pa, pb, thr, Rp, rp, gp, J, support, cols, tau, dist,
                   wit, stats):
    """One evaluation (see the module docstring); returns nothing, writes its outputs.

    Args:
        Rot, Tr: joint-slot world rotations (S+1, 3, 3) and origins (S+1, 3).
        slot: per body its slot (B,) int64; ends: axis ends in the joint frame (B, 2, 3);
        cen, rho: bounding-sphere centres (B, 3) in the joint frame and radii (B,); rad: capsule radii (B,).
        pa, pb: the pairs' bodies (K,) int64; thr: R_ab + ρ_a + ρ_b (K,); Rp, rp, gp: R_ab, r_ab, κ_ab (K,).
        J: stacked world joint Jacobians (6, nv) (any layout); support: (B, nv) bool;
        cols: per body the column range [lo, hi) of its agent (B, 2) int64.
        tau: output (nv,), Σ κ ∂V/∂q (zeroed here).
        dist: output (K,): d of the pairs that passed the broad phase, +inf for the others.
        wit: output (K, 3, 3): witness p_a, witness p_b, normal n (b → a) of those pairs.
        stats: output (5,), see :data:`MIN_D` ... :data:`ACTIVE`.
    """
    B = slot.shape[0]
    W = np.empty((B, 3, 3))  # per body: world axis ends 0, 1 and bounding centre
    for b in range(B):
        k = slot[b]
        _to_world(Rot, Tr, k, ends[b, 0], W[b, 0])
        _to_world(Rot, Tr, k, ends[b, 1], W[b, 1])
        _to_world(Rot, Tr, k, cen[b], W[b, 2])
    tau[:] = 0.0
    cl = np.empty((2, 3))
    best, arg, pot, cand, act = math.inf, -1, 0.0, 0, 0
    for k in range(pa.shape[0]):
        dist[k] = math.inf
        a, b = pa[k], pb[k]
        gx, gy, gz = W[a, 2, 0] - W[b, 2, 0], W[a, 2, 1] - W[b, 2, 1], W[a, 2, 2] - W[b, 2, 2]
        if gx * gx + gy * gy + gz * gz >= thr[k] * thr[k]:
            continue
        cand += 1
        segment_closest(W[a, 0], W[a, 1], W[b, 0], W[b, 1], cl)
        nx, ny, nz = cl[0, 0] - cl[1, 0], cl[0, 1] - cl[1, 1], cl[0, 2] - cl[1, 2]
        s = math.sqrt(nx * nx + ny * ny + nz * nz)
        if s > 0.0:
            nx, ny, nz = nx / s, ny / s, nz / s
        else:  # axes meet: any normal is one; take the world z (the force is NaN there anyway)
            nx, ny, nz = 0.0, 0.0, 1.0
        d = s - rad[a] - rad[b]
        dist[k] = d
        wit[k, 2, 0], wit[k, 2, 1], wit[k, 2, 2] = nx, ny, nz
        for r in range(3):
            nr = wit[k, 2, r]
            wit[k, 0, r] = cl[0, r] - rad[a] * nr
            wit[k, 1, r] = cl[1, r] + rad[b] * nr
        if d < best:
            best, arg = d, k
        R, rr, kap = Rp[k], rp[k], gp[k]
        if d >= R:
            continue
        act += 1
        d2 = d * d if d > rr else 0.0  # overlapping bodies (d < 0) are inside r as well
        R2, r2 = R * R, rr * rr
        pot += kap * potential(d2, R2, r2)
        m = kap * coefficient(d2, R2, r2) * force_distance(d, rr)  # κ dV/dd, clamped inside r: apart
        _apply(J, support, cols, a, wit[k, 0], m * nx, m * ny, m * nz, 1.0, tau)
        _apply(J, support, cols, b, wit[k, 1], m * nx, m * ny, m * nz, -1.0, tau)
    stats[MIN_D], stats[ARGMIN], stats[POTENTIAL], stats[CANDIDATES], stats[ACTIVE] = best, arg, pot, cand, act


@_jit
def capsule_forces_bound(b):  # pragma: no cover - compiled
    """:func:`capsule_forces` with every argument bound once (:class:`fleet.mathematics.bound_call.Bound`)."""
    capsule_forces(*b.args)

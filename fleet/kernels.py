r"""Compiled kernels of the closed loop: everything of one evaluation of ẏ between Pinocchio calls.

The evaluation of :class:`fleet.stacked.StackedLoop` is Pinocchio calls
(RNEA derivatives, frames, ABA; per agent, from Python) and the arithmetic
around them. That arithmetic is small (a few hundred flops per agent) but, as
numpy operations on (N, n) arrays, it costs about 1 µs of call overhead per
operation whatever N: for a few agents more than the Pinocchio calls
themselves. Here it is two Numba-compiled loops, called once per evaluation:

:func:`control` (before the plant's ABA)
    .. math::

        \hat d_i &= \delta_i + p_i(q_i, \dot q_i), \quad
        p_i = L_i M_i(q_i)\dot q_i + \iota_i q_i \ \text{(advanced)}, \
        p_i = s_i \dot q_i \ \text{(simple)}, \ 0 \ \text{(none)}, \\
        A_p &= \sum_{\text{pairs } (p, o)} \kappa\,\frac{4 (R^2 - r^2)(d^2 - R^2)}{(d^2 - r^2)^3}
               (x_p - x_o) \quad (d < R;\ d^2 \text{ clamped to } r^2 (1 + 10^{-9})
               \text{ from below}), \\
        F_i &= \sum_j (k \mathcal{L}')_{ij} X_j - C^0_i \quad (X_j \text{ the tracked points}), \\
        \tau_i &= -\Bigl(b + \frac{\rho_i}{\max(\lVert\dot q_i\rVert, \varepsilon)}\Bigr)\dot q_i
                  - \Bigl(\sum_{p \in i} J_p^\top (A_p + [p \text{ tracked}] F_i) + \hat d_i\Bigr)
                  \ (+\, g_i(q_i)),

    then saturation, τ + d (the plant's ABA input) and τ + d̂ (the simple
    observer's);
:func:`observer` (after the ABA calls)
    .. math::

        \dot\delta_i = -L_i\bigl(M_i \ddot q_i - d_i + \hat d_i + K_i \dot q_i\bigr) - \iota_i \dot q_i
        \ \text{(advanced)}, \quad \dot\delta_i = -s_i\,\mathrm{aba}_i(q_i, \dot q_i, \tau_i + \hat d_i)
        \ \text{(simple)}, \quad 0 \ \text{(none)},

    with :math:`K_i = \partial(M_i \dot q_i)/\partial q_i` and
    :math:`M_i\ddot q_i - d_i = \tau_i - (C_i\dot q_i + g_i)` (see
    :mod:`fleet.stacked`; for robots with nq ≠ nv the right-hand side is used,
    with Pinocchio's own C q̇ + g).

Shapes: N agents, n = the largest nv (rows of smaller robots are zero-padded,
so padded entries stay 0), P avoidance points of dimension m (3 in task space;
in joint space the points are q itself, P = N, m = n), K candidate pairs.
Every array is float64 and C-contiguous unless said otherwise; the kernels
allocate nothing per call but two (n,) temporaries.

Compiled on first use and cached on disk (``cache=True``: next to this file,
or in Numba's user cache directory when that is not writable); the first run
on a new machine spends a few seconds compiling.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

#: Observer kinds of :func:`control` and :func:`observer` (the ``kind`` array).
NONE, SIMPLE, ADVANCED = 0, 1, 2

#: ``flags`` of :func:`control`: robust term, add g(q) to τ, torque limits, task space, d(t) from sines.
ROBUST, GRAVITY, LIMITS, TASK, SINES = 0, 1, 2, 3, 4

#: ``par`` of :func:`control`: R², r², the clamp r²(1 + 1e-9), κ 4 (R² − r²), −b, ε.
R2, r2, R2C, C4K, NEG_B, EPS = 0, 1, 2, 3, 4, 5

_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)


@_jit
def _sqdist(pts, p, o):  # pragma: no cover - compiled
    """||pts[p] − pts[o]||²."""
    d2 = 0.0
    for c in range(pts.shape[1]):
        x = pts[p, c] - pts[o, c]
        d2 += x * x
    return d2


@_jit
def control(
    V, Q, DL, MK, MV, kind, own, coef, L, pts, pi, pj, par, flags, tracked, lk_ptr, lk_idx, lk_val, C0, owner,
    J6, G, lim, saturated, t, SN, D, out, AV, FX,
):  # pragma: no cover - compiled (covered through StackedLoop, against the per-agent evaluation)
    """d̂, τ, τ + d and τ + d̂ of every agent; returns the closest distance of a pair within R (inf if none).

    Args:
        V, Q, DL: q̇, q (nq = nv rows; zeros where r(q) = q does not exist) and δ, (N, n).
        MK: [M; ∂(M q̇)/∂q] per agent, (N, 2n, n). MV: M q̇ from Pinocchio, (N, n),
            used instead of M @ q̇ where ``own[i]``.
        kind: observer kind per agent, (N,) int64 (:data:`NONE`, :data:`SIMPLE`, :data:`ADVANCED`).
        own: (N,) int64, 1 where the advanced observer's M q̇ and C q̇ + g are Pinocchio's own.
        coef: (3, N): s_i (simple observer), ι_i (1 where r(q) = q), ρ_i (robust gain).
        L: advanced observer gains, (N, n, n).
        pts: avoidance points, (P, m). pi, pj: candidate pairs, (K,) int64.
        par: (6,) see :data:`R2` .. :data:`EPS`. flags: (4,) int64, see :data:`ROBUST` .. :data:`TASK`.
        tracked: index of each agent's tracked point, (N,) int64.
        lk_ptr, lk_idx, lk_val: k 𝓛' (the Laplacian with the master's anchor) in CSR form.
        C0: the formation's constant term, (N, m). owner: agent of each point, (P,) int64.
        J6: world-aligned point Jacobians (linear rows first), (P, 6, n) (task space only).
        G: g(q), (N, n) (added to τ with ``flags[GRAVITY]``). lim: torque limits, (N, n).
        saturated: (N,) int64, incremented for every agent whose τ was clipped.
        t: the time [s]. SN: (3, N, n) ω, φ, a of disturbances that are all sines.
        D: d(t), (N, n); written first, a sin(ω t + φ), with ``flags[SINES]``.
        out: (5, N, n) written: d̂, τ, τ + d, τ + d̂, and a work row.
        AV: (P, m) work: avoidance forces. FX: (N, m) work: formation forces.
    """
    N, n = V.shape
    P, m = pts.shape
    DH, TAU, TD, TS, FQ = out[0], out[1], out[2], out[3], out[4]
    mv = np.empty(n)
    if flags[SINES]:  # d(t) = a sin(ω t + φ), the operations of DisturbanceBank
        for i in range(N):
            for a in range(n):
                D[i, a] = math.sin(SN[0, i, a] * t + SN[1, i, a]) * SN[2, i, a]
    # --- d̂ = δ + p(q, q̇)
    for i in range(N):
        k = kind[i]
        if k == ADVANCED:
            if own[i]:
                for a in range(n):
                    mv[a] = MV[i, a]
            else:
                for a in range(n):
                    acc = 0.0
                    for b in range(n):
                        acc += MK[i, a, b] * V[i, b]
                    mv[a] = acc
            for a in range(n):
                acc = 0.0
                for b in range(n):
                    acc += L[i, a, b] * mv[b]
                DH[i, a] = acc + coef[1, i] * Q[i, a] + DL[i, a]
        elif k == SIMPLE:
            for a in range(n):
                DH[i, a] = coef[0, i] * V[i, a] + DL[i, a]
        else:
            for a in range(n):
                DH[i, a] = DL[i, a]
    # --- avoidance: the closest candidate pair, then the forces of the pairs within R
    Rsq, rsq, rsqc, c4k = par[R2], par[r2], par[R2C], par[C4K]
    d2min, nan = math.inf, False
    for k in range(pi.shape[0]):
        d2 = _sqdist(pts, pi[k], pj[k])
        if d2 < d2min:
            d2min = d2
        elif d2 != d2:
            nan = True
    for p in range(P):
        for c in range(m):
            AV[p, c] = 0.0
    dmin = math.inf
    if not nan and d2min < Rsq:
        dmin = math.sqrt(d2min)
        for k in range(pi.shape[0]):
            p, o = pi[k], pj[k]
            d2 = _sqdist(pts, p, o)
            if d2 < Rsq:
                d2c = max(d2, rsqc)  # just outside r, so that the push stays repulsive
                q3 = d2c - rsq
                w = (d2c - Rsq) * c4k / (q3 * q3 * q3)
                for c in range(m):
                    f = w * (pts[p, c] - pts[o, c])
                    AV[p, c] += f
                    AV[o, c] -= f
    # --- formation: F = k 𝓛' X − C0 on the tracked points
    for i in range(N):
        for c in range(m):
            FX[i, c] = -C0[i, c]
        for e in range(lk_ptr[i], lk_ptr[i + 1]):
            j, w = lk_idx[e], lk_val[e]
            tj = tracked[j]
            for c in range(m):
                FX[i, c] += w * pts[tj, c]
    # --- generalised forces J_iᵀ[formation gradient + avoidance gradients] + d̂
    if flags[TASK]:
        for i in range(N):
            for a in range(n):
                FQ[i, a] = 0.0
        for p in range(P):
            i = owner[p]
            is_tracked = tracked[i] == p
            for a in range(n):
                acc = 0.0
                for c in range(3):
                    f = AV[p, c] + FX[i, c] if is_tracked else AV[p, c]
                    acc += J6[p, c, a] * f
                FQ[i, a] += acc
    else:
        for i in range(N):
            for a in range(n):
                FQ[i, a] = FX[i, a] + AV[i, a]
    # --- control law (14), saturation, the plant's and the simple observer's inputs
    neg_b, eps = par[NEG_B], par[EPS]
    robust, gravity, limits = flags[ROBUST], flags[GRAVITY], flags[LIMITS]
    for i in range(N):
        gain = neg_b
        if robust:
            n2 = 0.0
            for a in range(n):
                n2 += V[i, a] * V[i, a]
            if n2 > 0.0:  # the robust term ρ q̇/max(||q̇||, ε) is 0 where q̇ = 0
                gain = neg_b - coef[2, i] / max(math.sqrt(n2), eps)
        clipped = False
        for a in range(n):
            tau = V[i, a] * gain - (FQ[i, a] + DH[i, a])
            if gravity:
                tau += G[i, a]
            if limits and abs(tau) > lim[i, a]:
                tau = min(max(tau, -lim[i, a]), lim[i, a])
                clipped = True
            TAU[i, a] = tau
            TD[i, a] = tau + D[i, a]
            TS[i, a] = tau + DH[i, a]
        if clipped:
            saturated[i] += 1
    return dmin


@_jit
def observer(V, ACC, ACC2, MK, NLE, D, DH, TAU, kind, own, coef, L, DR):  # pragma: no cover - compiled
    """δ̇ of every agent into DR (N, n), from the plant's q̈ (ACC) and the simple observer's ABA (ACC2).

    Args are those of :func:`control` (same meaning), and NLE: Pinocchio's
    C q̇ + g, (N, n), used where ``own[i]``.
    """
    N, n = V.shape
    w = np.empty(n)
    for i in range(N):
        k = kind[i]
        if k == ADVANCED:  # W = M q̈ − d (= τ − (C q̇ + g)) + d̂ + K q̇
            for a in range(n):
                if own[i]:
                    acc = TAU[i, a] - NLE[i, a]
                else:
                    acc = 0.0
                    for b in range(n):
                        acc += MK[i, a, b] * ACC[i, b]
                    acc -= D[i, a]
                kv = 0.0
                for b in range(n):
                    kv += MK[i, n + a, b] * V[i, b]
                w[a] = acc + DH[i, a] + kv
            for a in range(n):
                acc = 0.0
                for b in range(n):
                    acc += L[i, a, b] * w[b]
                DR[i, a] = -acc - coef[1, i] * V[i, a]
        elif k == SIMPLE:
            for a in range(n):
                DR[i, a] = -coef[0, i] * ACC2[i, a]
        else:
            for a in range(n):
                DR[i, a] = 0.0


@intrinsic
def _pointer(typingctx, address):  # pragma: no cover - compiled
    """The int64 ``address`` as a float64 pointer (for :func:`numba.carray`)."""
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))

    return sig, codegen


@_jit
def _view(table, v):  # pragma: no cover - compiled
    """(flat buffer, row stride, column stride) of view ``v`` of a :func:`gather` table."""
    return numba.carray(_pointer(table[v, 0]), (table[v, 5],)), table[v, 3], table[v, 4]


@_jit
def gather(table, agent_rows, point_rows, offsets, support, MK, Pb, J6):  # pragma: no cover - compiled
    r"""Copy Pinocchio's results from its Data into the stacked buffers (see :mod:`fleet.pinviews`).

    ``table`` (V, 6) int64 describes V 2-D float64 arrays in memory that
    Pinocchio owns: address, rows, columns, row and column strides (in
    elements) and extent. Per agent a of ``agent_rows`` (its row i), views
    3a, 3a + 1, 3a + 2 are ∂(M q̇)/∂q (k, k), M (k, k) and the world-frame
    joint Jacobians J (6, k); per point e of ``point_rows`` (its point index p
    and agent slot a), views 3A + 2e and 3A + 2e + 1 are the rotation R (3, 3)
    and translation t (3, 1) of its parent joint's placement. Writes
    MK[i] = [M; K] (padded), and the world position and world-aligned Jacobian
    of every point,

    .. math::  p = R o + t, \quad J_p[:, c] = \begin{bmatrix} J_{\mathrm{lin}}[:, c]
               + J_{\mathrm{ang}}[:, c] \times p \\ J_{\mathrm{ang}}[:, c] \end{bmatrix}
               \ \text{(columns c supporting the joint, 0 elsewhere)},

    with o = ``offsets[e]`` (3,) the point's offset in its joint and ``support[e]``
    (n,) int64 the column mask.
    """
    n = MK.shape[2]
    A = agent_rows.shape[0]
    for a in range(A):
        i = agent_rows[a]
        K, k0, k1 = _view(table, 3 * a)
        M, m0, m1 = _view(table, 3 * a + 1)
        k = table[3 * a, 1]
        for r in range(k):
            for c in range(k):
                MK[i, r, c] = M[r * m0 + c * m1]
                MK[i, n + r, c] = K[r * k0 + c * k1]
    for e in range(point_rows.shape[0]):
        p, a = point_rows[e, 0], point_rows[e, 1]
        Jw, j0, j1 = _view(table, 3 * a + 2)
        R, r0, r1 = _view(table, 3 * A + 2 * e)
        T, t0, _ = _view(table, 3 * A + 2 * e + 1)
        o0, o1, o2 = offsets[e, 0], offsets[e, 1], offsets[e, 2]
        for r in range(3):
            Pb[p, r] = R[r * r0] * o0 + R[r * r0 + r1] * o1 + R[r * r0 + 2 * r1] * o2 + T[r * t0]
        px, py, pz = Pb[p, 0], Pb[p, 1], Pb[p, 2]
        for c in range(table[3 * a + 2, 2]):
            if support[e, c]:
                col = c * j1
                wx, wy, wz = Jw[3 * j0 + col], Jw[4 * j0 + col], Jw[5 * j0 + col]
                J6[p, 0, c] = Jw[col] + (wy * pz - wz * py)
                J6[p, 1, c] = Jw[j0 + col] + (wz * px - wx * pz)
                J6[p, 2, c] = Jw[2 * j0 + col] + (wx * py - wy * px)
                J6[p, 3, c], J6[p, 4, c], J6[p, 5, c] = wx, wy, wz
            else:
                for r in range(6):
                    J6[p, r, c] = 0.0


# ------------------------------------------------------------- integrator updates
# The Euclidean updates of fleet.integrators (every agent with nq = nv), with the
# same floating-point operations as their numpy forms, in one call each.


@_jit
def axpy(y, k, h):  # pragma: no cover - compiled
    """``y + h k`` as a new array (FleetSystem.advance of a Euclidean state: ``k * h + y``)."""
    out = np.empty_like(y)
    for i in range(y.shape[0]):
        out[i] = k[i] * h + y[i]
    return out


@_jit
def rk4_finish(y, k1, k2, k3, k4, h):  # pragma: no cover - compiled
    """``y + h (k1 + 2 (k2 + k3) + k4) / 6`` as a new array."""
    out = np.empty_like(y)
    for i in range(y.shape[0]):
        out[i] = (((k2[i] + k3[i]) * 2.0 + k1[i]) + k4[i]) / 6.0 * h + y[i]
    return out


@_jit
def sie_update(y, k1, h, nv):  # pragma: no cover - compiled
    """Semi-implicit Euler on y = [q, q̇, δ]: ``y + h k1``, then q += h² q̈ (q moves with the new q̇)."""
    out = np.empty_like(y)
    for i in range(y.shape[0]):
        out[i] = k1[i] * h + y[i]
    hh = h * h
    for i in range(nv):
        out[i] += hh * k1[nv + i]
    return out


def warm_up_updates(y: np.ndarray, nv: int) -> None:
    """Compile (or load) :func:`axpy`, :func:`rk4_finish` and :func:`sie_update` for states like y (float64, 1-D)."""
    axpy(y, y, 0.0)
    rk4_finish(y, y, y, y, y, 0.0)
    sie_update(y, y, 0.0, nv)

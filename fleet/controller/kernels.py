r"""Compiled kernels of the controller: everything of one evaluation between Pinocchio calls.

One evaluation of the controller (:class:`fleet.controller.law.FleetLaw`) is Pinocchio
calls on its nominal model (RNEA derivatives, frames, C q̇ + g, g; per agent,
from Python) and the arithmetic around them. That arithmetic is small (a few
hundred flops per agent) but, as numpy operations on (N, n) arrays, it costs
about 1 µs of call overhead per operation whatever N: for a few agents more
than the Pinocchio calls themselves. Here it is Numba-compiled loops, called
once per evaluation. They are *the* implementation of the paper's control law
(14) and of both observers; ``tests/oracle.py`` holds the readable per-agent
version they are checked against.

:func:`control` (control law (14))
    .. math::

        \hat d_i &= \delta_i + p_i(q_i, \dot q_i), \quad
        p_i = L_i M_i(q_i)\dot q_i + \iota_i q_i \ \text{(advanced)}, \
        p_i = s_i \dot q_i \ \text{(simple)}, \ 0 \ \text{(none)}, \\
        A_p &= \sum_{\text{pairs } (p, o)} \kappa\,\frac{4 (R^2 - r^2)(d^2 - R^2)}{(d^2 - r^2)^3}
               (x_p - x_o) \quad (d < R;\ d^2 \text{ clamped to } r^2 (1 + 10^{-9})
               \text{ from below}), \\
        F_i &= \sum_j (k \mathcal{L}')_{ij} X_j - C^0_i \quad (X_j \text{ the tracked points}), \\
        \tau_i &= -\Bigl(b + \frac{\rho_i}{\max(\lVert\dot q_i\rVert, \varepsilon)}\Bigr)\dot q_i
                  - \Bigl(\sum_{p \in i} J_p^\top (A_p + [p \text{ tracked}] F_i) + E_i + \hat d_i\Bigr)
                  \ (+\, g_i(q_i)),

    then saturation (E_i: body-avoidance forces, when enabled);
:func:`observer_rate` (continuous time), :func:`observer_prepare` and :func:`observer_finish` (one control tick)
    the observers' δ̇ from the controller's nominal M, ∂(M q̇)/∂q, C q̇ + g and the
    torque it commanded — never from the plant.

Shapes: N agents, n = the largest nv (rows of smaller robots are zero-padded,
so padded entries stay 0), P avoidance points of dimension m (3 in task space;
in joint space the points are q itself, P = N, m = n), K candidate pairs.
Every array is float64 and C-contiguous unless said otherwise; the kernels
allocate nothing per call but a few (n,) and (n, n) temporaries.

Compiled on first use and cached on disk (``cache=True``: next to this file,
or in Numba's user cache directory when that is not writable); the first run
on a new machine spends a few seconds compiling.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from ..mathematics.avoidance_kernel import coefficient
from ..robot.world_kinematics import gather

#: Observer kinds of :func:`control` and :func:`observer` (the ``kind`` array).
NONE, SIMPLE, ADVANCED = 0, 1, 2



class LawParameters(NamedTuple):
    """The scalar parameters and switches of :func:`control`, in the order of its last arguments."""

    sensing_radius2: float  #: R² [m²]
    avoidance_radius2: float  #: r² [m²]
    avoidance_gain: float  #: κ
    damping: float  #: b of (14) [N m s/rad]
    boundary_layer: float  #: ε of the robust term [rad/s]
    robust: bool  #: add the robust term −ρ q̇ / max(||q̇||, ε)
    gravity: bool  #: add g(q) to τ
    torque_limits: bool  #: clip τ at the effort limits
    task_space: bool  #: the points are task-space positions (forces through Jᵀ)
    external: bool  #: add the further generalised forces EXT (body avoidance)
    rate: bool  #: compute the observers' δ̇ (:func:`observer_rate`) at the end of the same call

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
def _solve(A, b, k, x):  # pragma: no cover - compiled
    """x[:k] = A[:k, :k]⁻¹ b[:k] by Gaussian elimination with partial pivoting (A and b are overwritten)."""
    for c in range(k):
        piv, best = c, abs(A[c, c])
        for r in range(c + 1, k):
            if abs(A[r, c]) > best:
                piv, best = r, abs(A[r, c])
        if piv != c:
            for j in range(k):
                A[c, j], A[piv, j] = A[piv, j], A[c, j]
            b[c], b[piv] = b[piv], b[c]
        for r in range(c + 1, k):
            f = A[r, c] / A[c, c]
            for j in range(c, k):
                A[r, j] -= f * A[c, j]
            b[r] -= f * b[c]
    for r in range(k - 1, -1, -1):
        acc = b[r]
        for j in range(r + 1, k):
            acc -= A[r, j] * x[j]
        x[r] = acc / A[r, r]


@_jit
def observer_rate(V, MK, NLE, DH, TAU, kind, nv, coef, L, DR):  # pragma: no cover - compiled
    r"""δ̇ of every agent into DR (N, n), from the controller's nominal model and the torque it commanded.

    .. math::

        \dot\delta_i = -L_i\bigl(\hat d_i + K_i\dot q_i + \tau_i - h_i\bigr) - \iota_i\dot q_i
        \ \text{(advanced)}, \qquad
        \dot\delta_i = -s_i M_i^{-1}\bigl(\tau_i + \hat d_i - h_i\bigr) \ \text{(simple)}, \qquad 0 \ \text{(none)},

    with :math:`h_i = C_i(q_i, \dot q_i)\dot q_i + g_i(q_i)` (NLE) and
    :math:`K_i = \partial(M_i\dot q_i)/\partial q_i`: the observer laws of :mod:`fleet.mathematics.observers`
    with :math:`\hat d = \delta + p`. ``nv`` (N,) int64: each agent's real size.
    """
    N, n = V.shape
    w = np.empty(n)
    A = np.empty((n, n))
    x = np.empty(n)
    for i in range(N):
        k = kind[i]
        if k == ADVANCED:
            for a in range(n):
                kv = 0.0
                for b in range(n):
                    kv += MK[i, n + a, b] * V[i, b]
                w[a] = DH[i, a] + kv + TAU[i, a] - NLE[i, a]
            for a in range(n):
                acc = 0.0
                for b in range(n):
                    acc += L[i, a, b] * w[b]
                DR[i, a] = -acc - coef[1, i] * V[i, a]
        elif k == SIMPLE:
            ki = nv[i]
            for a in range(ki):
                w[a] = TAU[i, a] + DH[i, a] - NLE[i, a]
                for b in range(ki):
                    A[a, b] = MK[i, a, b]
            _solve(A, w, ki, x)
            for a in range(ki):
                DR[i, a] = -coef[0, i] * x[a]
            for a in range(ki, n):
                DR[i, a] = 0.0
        else:
            for a in range(n):
                DR[i, a] = 0.0


@_jit
def control(
    V, Q, DL, MK, kind, coef, L, pts, pi, pj, tracked, lk_ptr, lk_idx, lk_val, C0, owner,
    J6, G, lim, saturated, EXT, out, AV, FX, NLE, nlek, nv, DR,
    sensing_radius2, avoidance_radius2, avoidance_gain, damping, boundary_layer,
    robust, gravity, torque_limits, task_space, external, rate,
):  # pragma: no cover - compiled (covered through FleetLaw, against the per-agent oracle in tests/)
    r"""d̂ and τ of every agent (control law (14)); returns the closest distance of a pair within R (inf if none).

    Args:
        V, Q, DL: q̇, q (nq = nv rows; zeros where r(q) = q does not exist) and δ, (N, n).
        MK: [M; ∂(M q̇)/∂q] per agent from the controller's nominal model, (N, 2n, n).
        kind: observer kind per agent, (N,) int64 (:data:`NONE`, :data:`SIMPLE`, :data:`ADVANCED`).
        coef: (3, N): s_i (simple observer), ι_i (1 where r(q) = q), ρ_i (robust gain).
        L: advanced observer gains, (N, n, n).
        pts: avoidance points, (P, m). pi, pj: candidate pairs, (K,) int64.
        tracked: index of each agent's tracked point, (N,) int64.
        lk_ptr, lk_idx, lk_val: k 𝓛' (the Laplacian with the master's anchor) in CSR form.
        C0: the formation's constant term, (N, m). owner: agent of each point, (P,) int64.
        J6: world-aligned point Jacobians (linear rows first), (P, 6, n) (task space only).
        G: g(q), (N, n) (added to τ with ``gravity``). lim: torque limits, (N, n).
        saturated: (N,) int64, incremented for every agent whose τ was clipped.
        EXT: further generalised avoidance forces (N, n) added to Jᵀ(...) with ``external``
            (body avoidance).
        out: (4, N, n) written: d̂, τ, the generalised forces J^T(...) and p(q, q̇).
        AV: (P, m) work: avoidance forces. FX: (N, m) work: formation forces.
        NLE: C q̇ + g, (N, n): read, and written for the agents with ``nlek[i]`` (advanced observer),
            from the Christoffel identity :math:`C(q,\dot q)\dot q = K\dot q - \tfrac12 K^T\dot q`
            (K = ∂(M q̇)/∂q: :math:`\dot M\dot q = K\dot q` and
            :math:`\partial(\dot q^T M\dot q)/\partial q = K^T\dot q`) plus G.
        nv, DR: as :func:`observer_rate`, which runs at the end with ``rate``.
        sensing_radius2 .. rate: the fields of :class:`LawParameters`, by name (scalars: the
            dispatcher types them fast; ``control(..., *params)``).
    """
    N, n = V.shape
    P, m = pts.shape
    DH, TAU, FQ, PP = out[0], out[1], out[2], out[3]
    mv = np.empty(n)
    # --- d̂ = δ + p(q, q̇)
    for i in range(N):
        k = kind[i]
        if k == ADVANCED:
            for a in range(n):
                acc = 0.0
                for b in range(n):
                    acc += MK[i, a, b] * V[i, b]
                mv[a] = acc
            if nlek[i]:  # C q̇ = K q̇ − ½ Kᵀ q̇ (Christoffel form, K = ∂(M q̇)/∂q), then + g
                for a in range(n):
                    kv = 0.0
                    kt = 0.0
                    for b in range(n):
                        kv += MK[i, n + a, b] * V[i, b]
                        kt += MK[i, n + b, a] * V[i, b]
                    NLE[i, a] = kv - 0.5 * kt + G[i, a]
            for a in range(n):
                acc = 0.0
                for b in range(n):
                    acc += L[i, a, b] * mv[b]
                PP[i, a] = acc + coef[1, i] * Q[i, a]
        elif k == SIMPLE:
            for a in range(n):
                PP[i, a] = coef[0, i] * V[i, a]
        else:
            for a in range(n):
                PP[i, a] = 0.0
        for a in range(n):
            DH[i, a] = PP[i, a] + DL[i, a]
    # --- avoidance: the closest candidate pair, then the forces of the pairs within R
    Rsq, rsq, kappa = sensing_radius2, avoidance_radius2, avoidance_gain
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
            if d2 < Rsq:  # κ c(d²), clamped inside r (mathematics.avoidance_kernel): finite and repulsive
                w = kappa * coefficient(d2, Rsq, rsq)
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
    # --- generalised forces J_iᵀ[formation gradient + avoidance gradients] (+ body avoidance)
    if task_space:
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
    if external:
        for i in range(N):
            for a in range(n):
                FQ[i, a] += EXT[i, a]
    # --- control law (14) and saturation
    neg_b, eps = -damping, boundary_layer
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
            if torque_limits and abs(tau) > lim[i, a]:
                tau = min(max(tau, -lim[i, a]), lim[i, a])
                clipped = True
            TAU[i, a] = tau
        if clipped:
            saturated[i] += 1
    if rate:
        observer_rate(V, MK, NLE, DH, TAU, kind, nv, coef, L, DR)
    return dmin


@_jit
def control_bound(b, pi, pj, saturated, which):  # pragma: no cover - compiled
    """:func:`control` with the law's own buffers bound once (:class:`fleet.mathematics.bound_call.Bound`).

    ``b.args`` = (head, mid, tail, params): the arguments before ``pi``, between ``pj`` and ``saturated``,
    after ``saturated``, and a tuple of :class:`LawParameters` as plain tuples, of which entry ``which`` is used.
    """
    head, mid, tail, params = b.args
    return control(*head, pi, pj, *mid, saturated, *tail, *params[which])


@_jit
def measured_control(kin, b, pi, pj, saturated, which):  # pragma: no cover - compiled
    """The kinematics pass's copies (:func:`fleet.robot.world_kinematics.gather`, its arguments bound in
    ``kin``) and then :func:`control_bound`, in one call (:meth:`fleet.controller.law.FleetLaw.evaluate`)."""
    gather(*kin.args)
    return control_bound(b, pi, pj, saturated, which)


@_jit
def _p(V, Q, MK, kind, coef, L, i, out):  # pragma: no cover - compiled
    """p_i(q_i, q̇_i) into out (n,): L M q̇ + ι q (advanced), s q̇ (simple), 0 (none)."""
    n = V.shape[1]
    k = kind[i]
    if k == ADVANCED:
        for a in range(n):
            acc = 0.0
            for b in range(n):
                mv = 0.0
                for c in range(n):
                    mv += MK[i, b, c] * V[i, c]
                acc += L[i, a, b] * mv
            out[a] = acc + coef[1, i] * Q[i, a]
    elif k == SIMPLE:
        for a in range(n):
            out[a] = coef[0, i] * V[i, a]
    else:
        for a in range(n):
            out[a] = 0.0


@_jit
def observer_prepare(V, MK, NLE, DH, PP, TAU, kind, nv, coef, L, h, AM, RHS, BM, POLD):  # pragma: no cover
    r"""First half of a control tick of h [s]: the held terms of the observers' update, before the new measurement.

    Over the tick the estimate obeys :math:`\frac{d}{dt}\hat d = -A\hat d + u' + \dot p` with the
    measurement, τ and the model terms held at the tick's start (zero-order hold) except p, whose
    change Δp over the tick is measured at its end. Backward Euler:

    .. math::

        (I + hL)\,\hat d^+ = \hat d + \Delta p - h\bigl(L(K\dot q + \tau - h_{\mathrm{nle}}) + \iota\dot q\bigr)
        \ \text{(advanced)}, \qquad
        (M + hsI)\,\hat d^+ = M(\hat d + \Delta p) + hs\,(h_{\mathrm{nle}} - \tau) \ \text{(simple)},

    stable for every h and gain, first order in h; then δ⁺ = d̂⁺ − p⁺. Writes AM (N, n, n) the matrix on the
    left, RHS (N, n) the right-hand side without Δp, BM (N, n, n) the matrix multiplying Δp (I or M), and
    POLD (N, n) = p at the start (from PP).
    """
    N, n = V.shape
    w = np.empty(n)
    for i in range(N):
        k = kind[i]
        ki = nv[i]
        for a in range(n):
            POLD[i, a] = PP[i, a]
            RHS[i, a] = 0.0
            for b in range(n):
                AM[i, a, b] = 1.0 if a == b else 0.0
                BM[i, a, b] = 1.0 if a == b else 0.0
        if k == ADVANCED:
            for a in range(ki):
                kv = 0.0
                for b in range(ki):
                    kv += MK[i, n + a, b] * V[i, b]
                w[a] = kv + TAU[i, a] - NLE[i, a]  # K q̇ + τ − h
            for a in range(ki):
                acc = 0.0
                for b in range(ki):
                    acc += L[i, a, b] * w[b]
                    AM[i, a, b] += h * L[i, a, b]
                RHS[i, a] = DH[i, a] - h * (acc + coef[1, i] * V[i, a])
        elif k == SIMPLE:
            s = coef[0, i]
            for a in range(ki):
                acc = 0.0
                for b in range(ki):
                    acc += MK[i, a, b] * DH[i, b]
                    AM[i, a, b] = MK[i, a, b]
                    BM[i, a, b] = MK[i, a, b]
                AM[i, a, a] += h * s
                RHS[i, a] = acc + h * s * (NLE[i, a] - TAU[i, a])


@_jit
def observer_finish(V, Q, MK, kind, nv, coef, L, AM, RHS, BM, POLD, DL, DH, PP):  # pragma: no cover - compiled
    """Second half of a control tick: with the new measurement loaded (V, Q, and MK from it), p⁺, Δp = p⁺ − p,
    the solve of :func:`observer_prepare`'s system for d̂⁺, and δ⁺ = d̂⁺ − p⁺ into DL, d̂⁺ into DH and p⁺ into PP
    (observers of kind NONE keep δ)."""
    N, n = V.shape
    p = np.empty(n)
    w = np.empty(n)
    x = np.empty(n)
    A = np.empty((n, n))
    for i in range(N):
        if kind[i] == NONE:
            continue
        ki = nv[i]
        _p(V, Q, MK, kind, coef, L, i, p)
        for a in range(ki):
            acc = RHS[i, a]
            for b in range(ki):
                acc += BM[i, a, b] * (p[b] - POLD[i, b])
                A[a, b] = AM[i, a, b]
            w[a] = acc
        _solve(A, w, ki, x)
        for a in range(ki):
            DL[i, a] = x[a] - p[a]
            DH[i, a] = x[a]
            PP[i, a] = p[a]


@_jit
def observer_prepare_bound(b, h):  # pragma: no cover - compiled
    """:func:`observer_prepare` with the law's buffers bound once: ``b.args`` = (the arguments before h, after)."""
    head, tail = b.args
    observer_prepare(*head, h, *tail)


@_jit
def observer_finish_bound(b):  # pragma: no cover - compiled
    """:func:`observer_finish` with every argument bound once (:class:`fleet.mathematics.bound_call.Bound`)."""
    observer_finish(*b.args)


# ------------------------------------------------------------- integrator updates
# The Euclidean updates of fleet.loop.integrators (every agent with nq = nv), with the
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
def _sie_into(out, y, v, a, d, h, nv):  # pragma: no cover - compiled
    r"""Semi-implicit Euler on y = [q, q̇, δ] with ẏ = [v, a, d] (each (nv,); q Euclidean, nq = nv):
    :math:`\dot q^+ = \dot q + h a`, :math:`q^+ = q + h (v + h a)`, :math:`\delta^+ = \delta + h d`, into out.
    Written as ``(v h + q) + h² a`` (the order every caller had: results unchanged to the last bit)."""
    hh = h * h
    for i in range(nv):
        out[i] = v[i] * h + y[i] + hh * a[i]
        out[nv + i] = a[i] * h + y[nv + i]
        out[2 * nv + i] = d[i] * h + y[2 * nv + i]


@_jit
def sie_update(y, k1, h, nv):  # pragma: no cover - compiled
    """Semi-implicit Euler (:func:`_sie_into`) from ``k1 = ẏ``, as a new array."""
    out = np.empty_like(y)
    _sie_into(out, y, k1[:nv], k1[nv : 2 * nv], k1[2 * nv :], h, nv)
    return out


@_jit
def sie_next(y, a, d, h, nv):  # pragma: no cover - compiled
    """Semi-implicit Euler (:func:`_sie_into`) from the evaluation's buffers: ẏ = [y's q̇, a, d] is never
    assembled. A new array, or ``None`` if an entry of ẏ is NaN or ±inf (what :func:`all_finite` of
    ẏ says)."""
    for i in range(nv):
        if not (math.isfinite(y[nv + i]) and math.isfinite(a[i]) and math.isfinite(d[i])):
            return None
    out = np.empty_like(y)
    _sie_into(out, y, y[nv : 2 * nv], a, d, h, nv)
    return out


@_jit
def all_finite(a):  # pragma: no cover - compiled
    """True if no entry of the 1-D array ``a`` is NaN or ±inf (the simulator's divergence check of ẏ).

    Compiled on purpose: the BLAS ``k1 @ zeros`` it replaces costs 0.6 µs in a tight loop, but inside the
    simulator's loop it made a ur5_4 step 2.6 µs (semi-implicit Euler) to 7.6 µs (RK4) slower, against
    0.3 µs for this check (measured on this project's machine; docs/benchmarks.md, third pass)."""
    for i in range(a.shape[0]):
        if not math.isfinite(a[i]):
            return False
    return True


@_jit
def any_beyond(a, limit):  # pragma: no cover - compiled
    """True if some entry of the 1-D array ``a`` has ``|a_i| > limit`` (the simulator's blow-up check of y;
    ``np.max(np.abs(y)) > limit`` for a finite y, at 0.3 instead of 2.4 µs for a ur5_4 state)."""
    for i in range(a.shape[0]):
        if abs(a[i]) > limit:
            return True
    return False


def warm_up_updates(y: np.ndarray, nv: int) -> None:
    """Compile (or load) :func:`axpy`, :func:`rk4_finish`, :func:`sie_update`, :func:`sie_next`,
    :func:`all_finite` and :func:`any_beyond` for states like y (float64, 1-D)."""
    all_finite(y)
    any_beyond(y, 1.0)
    axpy(y, y, 0.0)
    rk4_finish(y, y, y, y, y, 0.0)
    sie_update(y, y, 0.0, nv)
    if y.shape[0] == 3 * nv:
        sie_next(y, y[:nv], y[:nv], 0.0, nv)

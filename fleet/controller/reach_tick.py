r"""The reach certificate's per-tick arithmetic in two compiled calls: the window's travel and reach
(:func:`window_reach`), then every class's floor, margin and first failure (:func:`class_floors`).

:class:`~fleet.controller.reach_certificate.ReachCertificate` (its docstring has the argument) calls them on
buffers it binds once (:mod:`fleet.mathematics.bound_call`):

1. per agent i, :func:`fleet.mathematics.reach_bound.travel_bound` on M(q₀), q̇₀ and the known forces
   F_j = τ_j − g(q₀) of the window's holds: B_i (nv_i,) and E_i; then δ = ℓ B for every mover (rows of the
   lever table; the last entry of δ is 0, a static partner);
2. per class c and distance p, the floor f_p = d_p − δ_a − δ_b (joint space, the points class: δ of an agent
   is ‖B_i‖₂), the margin m_p = f_p − r_p; the class keeps min_p f_p (its row of ``tick_floors``), and at the
   first index w of the smallest margin f_w and m_w (NaN counts as smallest, as ``numpy.argmin``); a class
   with m_w ≤ 0 (or NaN) is the tick's failure and the classes after it are not looked at;
3. the joint limits: s_b = side_b (q_b − limit_b) − B_b, the same minimum, failure when s_w ≤ clearance.

Running minima follow Python's ``min(old, new)`` (new only if new < old). The numpy form these replace is
``tests/oracle.py::ReachCertificateOracle``; ``tests/test_reach_tick.py`` checks both agree on every tick.
"""

from __future__ import annotations

import math

import numba

from ..mathematics.reach_bound import travel_bound

_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)


@_jit
def window_reach(nH, T, M, V, TAU, G, nvs, voff, sigma, gamma, L_g, d_sup, lever, F, B, delta, energy, trow):
    """Step 1: B (Σ nv,), δ (rows + 1,) and E (N + 1,: then max(0, max B)) written, the tick's travel row
    ``trow`` (Σ nv,) raised to B; returns the first agent with no bound (−1: none).

    nH: the window's holds; T [s]; M (N, n, n), V (N, n), G (N, n): M(q₀), q̇₀, g(q₀) per agent (padded to
    n = max nv); TAU (≥ nH, N, ≥ n) the held torques; nvs (N,), voff (N + 1,); σ, L_g, d̄ (N,), γ (N, n);
    lever (rows, Σ nv); F (≥ nH, n) scratch. δ, ``trow`` and E[N] are not written when an agent has no bound."""
    for i in range(nvs.shape[0]):
        nv, o = nvs[i], voff[i]
        for j in range(nH):
            for k in range(nv):
                F[j, k] = TAU[j, i, k] - G[i, k]
        e, _ = travel_bound(M[i, :nv, :nv], V[i, :nv], F[:nH, :nv], T, sigma[i], gamma[i, :nv], L_g[i], d_sup[i],
                            B[o: o + nv])
        energy[i] = e
        if not math.isfinite(e):
            return i
    for r in range(lever.shape[0]):
        s = 0.0
        for c in range(lever.shape[1]):
            s += lever[r, c] * B[c]
        delta[r] = s
    delta[lever.shape[0]] = 0.0
    mb = 0.0
    for k in range(B.shape[0]):
        mb = max(mb, B[k])
        trow[k] = max(trow[k], B[k])
    energy[nvs.shape[0]] = mb
    return -1


@_jit
def window_reach_bound(b, nH, T, trow):  # pragma: no cover - compiled
    """:func:`window_reach` with its buffers bound once (``trow``: this tick's travel row)."""
    return window_reach(nH, T, *b.args, trow)


@_jit
def _keep(cur, new):
    return new if new < cur else cur


@_jit
def class_floors(dists, ca, cb, cr, joint_points, voff, delta, B, q, lq, lv, lside, llim, clearance, dq,
                 row, floors, margins, fail):
    """Steps 2 and 3: ``row`` (C + 1,), ``floors``, ``margins`` (C + 1,) updated; returns the failing class (C:
    the joint limits; −1: none) with ``fail`` = (its index w, its floor f_w).

    dists: per class its distances (a tuple of (K_c,)); ca, cb, cr: per class its movers (rows of δ; the
    static partner is the last) and radii; joint_points: the points class (0) of a joint-space fleet, whose
    movers are agents (δ = ‖B_i‖₂, into dq (N,)); q (Σ nq,) the measurement; lq, lv, lside, llim: per bounded
    joint its entry of q, its column of B, its side (±1) and limit (L,)."""
    C = len(cr)
    if joint_points:
        for i in range(dq.shape[0]):
            s = 0.0
            for k in range(voff[i], voff[i + 1]):
                s += B[k] * B[k]
            dq[i] = math.sqrt(s)
    for c in range(C):
        d, a, b, r = dists[c], ca[c], cb[c], cr[c]
        if d.shape[0] == 0:
            continue
        lo, w, mw, fw = math.inf, -1, math.inf, math.inf
        for p in range(d.shape[0]):
            if joint_points and c == 0:
                f = d[p] - dq[a[p]] - dq[b[p]]
            else:
                f = d[p] - delta[a[p]] - delta[b[p]]
            m = f - r[p]
            if w < 0 or m < mw or (math.isnan(m) and not math.isnan(mw)):
                if not (w >= 0 and math.isnan(mw)):
                    w, mw, fw = p, m, f
            if math.isnan(f) or math.isnan(lo):
                lo = math.nan
            elif f < lo:
                lo = f
        row[c] = _keep(row[c], lo)
        floors[c] = _keep(floors[c], fw)
        margins[c] = _keep(margins[c], mw)
        if not mw > 0.0:
            fail[0], fail[1] = w, fw
            return c
    if lq.shape[0]:
        w, sw = -1, math.inf
        for p in range(lq.shape[0]):
            s = lside[p] * (q[lq[p]] - llim[p]) - B[lv[p]]
            if w < 0 or s < sw or (math.isnan(s) and not math.isnan(sw)):
                if not (w >= 0 and math.isnan(sw)):
                    w, sw = p, s
        row[C] = _keep(row[C], sw)
        floors[C] = _keep(floors[C], sw)
        margins[C] = _keep(margins[C], sw - clearance)
        if not sw > clearance:
            fail[0], fail[1] = w, sw
            return C
    return -1


@_jit
def class_floors_bound(b, row):  # pragma: no cover - compiled
    """:func:`class_floors` with its buffers bound once (``row``: this tick's)."""
    a = b.args
    return class_floors(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], a[12], a[13],
                        a[14], row, a[15], a[16], a[17])

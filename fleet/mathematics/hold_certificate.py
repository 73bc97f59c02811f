r"""The holds of the sampled controller, bounded from what the controller knows at its tick.

Joint space, constant M_i (point masses, prismatic chains), gravity known. The controller's latest
measurement is the exact state (x₀, ẋ₀) at t₀ = t_{k−D} (D = the measurement delay in ticks, 0 for
ideal sensing); over the *window* [t₀, t_{k+1}) of H = D + 1 holds of h [s] the torques applied are
known to it (the ones it sent, shifted by the torque delay). On hold j, M_i ẍ_i = F_{j,i} + ε_i(s),
with the *known* force F_j = τ_j − g + d̂_k and the unknown residual ε = d(t₀ + s) − d̂_k,
‖ε_i(s)‖ ≤ ε̄_i(s) = e_i + ω_i s (e_i: the observer error at the tick, the disturbance's drift over
the measurement delay and the jumps the window can meet; ω_i the smooth part's rate). With
a_j = M⁻¹F_j the known motion is u_{j+1} = u_j + h a_j, p_{j+1} = p_j + h u_j + ½h²a_j (u₀ = ẋ₀,
p₀ = 0), and ẋ(s) = u(s) + η(s), ‖η_i(s)‖ ≤ m_i(s) = (e_i s + ½ω_i s²)/σ_i. So every agent stays within

.. math:: \|x_i(t_0 + s) - x_{i,0}\| \le \rho^x_i = \max_j\big(\|p_{j,i}\| + h\|u_{j,i}\|
          + \tfrac12 h^2\|a_{j,i}\|\big) + \int_0^{Hh} m_i \qquad (0 \le s \le Hh),

and every pair's distance stays ≥ d_ij(t₀) − ρ^y_ij (the *reach floor*), ρ^y_ij the same bound for
y_ij = x_i − x_j (the differences of p, u, a, plus both η integrals). With V = ½ẋᵀMẋ + Φ (V_col of
(18)) and G_j = F_j + ∇Φ(x₀) (= −bẋ₀ − ρ∘u₀ for the unsaturated law without delay), exactly

.. math:: V(t_{k+1}) - V(t_0) = \int_0^{Hh} \dot x^T (G(s) + \varepsilon)\,ds
          + \underbrace{\Phi(x(t_{k+1})) - \Phi(x_0) - \nabla\Phi(x_0)^T\Delta x}_{\text{Bregman}},

bounded hold by hold (:func:`window_bound`): ∫ẋᵀG_j = h u_jᵀG_j + ½h²a_jᵀG_j + ∫ηᵀG_j;
∫ẋ_iᵀε_i ≤ (‖u_{j,i}‖ + h‖a_{j,i}‖)∫ε̄_i + ε̄_i(s_{j+1})∫m_i; the Bregman divergence ≤
½kλ_max(SᵀS)Σ(ρ^x_i)² + ½κΣ_pairs H_ij (ρ^y_ij)², H_ij the barrier's largest curvature at distances ≥
the pair's reach floor (:func:`pair_curvatures`: the *local* curvature, not the one at the a-priori
floor). Without delay (H = 1) the leading terms −bh‖ẋ₀‖² + hΣ‖ẋ_{i,0}‖(e_i − ρ_i) are the continuous
law's (19); the rest is O(h²). V_cert,k+1 = V_col(x₀, ẋ₀) + ΔV̄_k ≥ V_col(t_{k+1}).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .avoidance_kernel import potential


def pair_curvature(d_floor: float, R: float, r: float) -> tuple[float, float]:
    """(max |c|, max ‖∇²V_ij‖) over distances d ∈ [d_floor, R) [1/m², 1/m²] (:func:`pair_curvatures`)."""
    c, curv = pair_curvatures(np.array([float(d_floor)]), R, r)
    return float(c[0]), float(curv[0])


def pair_curvatures(d_floor: np.ndarray, R: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """(max |c|, max ‖∇²V_ij‖) over d ∈ [d_floor, R) for each floor of the array [1/m², 1/m²].

    ∇V_ij = c y, ∇²V_ij = c I + 2c'(D) y yᵀ (y = x_i − x_j, D = ‖y‖²), eigenvalues c ≤ 0 and c + 2c'D
    with c' ≥ 0, so ‖∇²V_ij‖ ≤ max(|c|, 2c'D). Both decrease in D on (r², R²): |c| visibly; with
    u = D − r², A = 3(R² − r²), c'D ∝ (A − 2u)(r² + u)/u⁴, whose derivative is u⁻⁵(4u² − 3(A − 2r²)u −
    4Ar²) ≤ u⁻⁵(−2Ar² − (5A/3)u) < 0 for u ≤ A/3. So both are largest at the floor. 0 at or beyond R;
    inf at or below r.
    """
    R2, r2 = R * R, r * r
    f = np.asarray(d_floor, dtype=float)
    inside = f <= r
    D = np.where(inside, R2, np.minimum(f * f, R2))  # placeholders where the answer is fixed
    c = 4.0 * (R2 - r2) * (R2 - D) / (D - r2) ** 3
    dc = 4.0 * (R2 - r2) * (3.0 * R2 - r2 - 2.0 * D) / (D - r2) ** 4
    curv = np.where(D < R2, np.maximum(c, 2.0 * dc * D), 0.0)
    return np.where(inside, np.inf, c), np.where(inside, np.inf, curv)


@dataclass(frozen=True)
class HoldConstants:
    """What one hold's bound needs besides the tick's state (joint space, constant M).

    Attributes:
        M_inv: M_i⁻¹, (N, n, n) (rows and columns beyond nv_i zero).
        sigma_min: λ_min(M_i), (N,) [kg].
        e_tick: e_i with ‖d_i(t₀ + s) − d̂_i,k‖ ≤ e_i + ω_i s on the window: the observer error bound at
            the tick, the drift over the measurement delay and the jumps the window can meet, (N,) [N]
            (:func:`window_bound` takes a tick's own in its ``e_tick`` argument).
        omega: ω_i ≥ ‖ḋ_i‖ of the smooth part, (N,) [N/s].
        k: formation stiffness. lam_max: λ_max(SᵀS). kappa: κ. R, r: the barrier's radii [m].
    """

    M_inv: np.ndarray
    sigma_min: np.ndarray
    e_tick: np.ndarray
    omega: np.ndarray
    k: float
    lam_max: float
    kappa: float
    R: float
    r: float


@dataclass(frozen=True)
class HoldBound:
    """A window's certificate: ``dV`` ≥ V_col(t_{k+1}) − V_col(t₀) [J], the reach ρ^x_i (N,) [m] and
    the reach floor [m] over the window (inf when no pair can come within R), its pair (i, j) (or None)."""

    dV: float
    reach: np.ndarray
    floor: float
    pair: tuple[int, int] | None
    dv_int: np.ndarray | None = None  # ∫‖ẋ_i − ẋ_i,0‖ over the window (N,) [m]
    potential: float | None = None  # Σ_{i<j} V_ij at x₀ (the allowed pairs)


_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)


@_jit
def _curvature(f: float, R: float, r: float) -> float:
    """max ‖∇²V_ij‖ over [f, R) (:func:`pair_curvatures`, scalar, for the compiled hold bound)."""
    if f <= r:
        return math.inf
    R2, r2, D = R * R, r * r, f * f
    if D >= R2:
        return 0.0
    c = 4.0 * (R2 - r2) * (R2 - D) / (D - r2) ** 3
    dc = 4.0 * (R2 - r2) * (3.0 * R2 - r2 - 2.0 * D) / (D - r2) ** 4
    return max(c, 2.0 * dc * D)


@_jit
def _window(M_inv, sigma, e, w, k_lam, kappa, R, r, h, X, V, Fs, grad, allow, reach, dvi, out):
    """The window bound of the module docstring: H = len(Fs) holds of h from (X, V); writes ρ^x into
    ``reach`` (N,), ∫‖ẋ_i − ẋ_i,0‖ over the window into ``dvi`` (N,) and (ΔV̄, floor, i, j, Σ V_ij(x₀))
    into ``out`` (5,) (floor inf, i = j = −1: no pair within R; the sum over the pairs ``allow`` marks)."""
    H = Fs.shape[0]
    N, n = X.shape
    A = np.empty((H, N, n))  # a_j = M⁻¹F_j
    U = np.empty((H + 1, N, n))  # u_j: the known velocity at the start of hold j
    P = np.empty((H + 1, N, n))  # p_j: the known displacement
    m_int = np.empty(N)  # ∫_0^{Hh} m_i
    total = 0.0
    for i in range(N):
        for a in range(n):
            U[0, i, a] = V[i, a]
            P[0, i, a] = 0.0
        for j in range(H):
            for a in range(n):
                acc = 0.0
                for b in range(n):
                    acc += M_inv[i, a, b] * Fs[j, i, b]
                A[j, i, a] = acc
                U[j + 1, i, a] = U[j, i, a] + h * acc
                P[j + 1, i, a] = P[j, i, a] + h * U[j, i, a] + 0.5 * h * h * acc
        m_int[i] = (e[i] * (H * h) ** 2 / 2.0 + w[i] * (H * h) ** 3 / 6.0) / sigma[i]
        far, dvi[i] = 0.0, m_int[i]
        for j in range(H):
            s0, s1 = j * h, (j + 1) * h
            un, an, gn, ug, ag, pn, du = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            for a in range(n):
                du += (U[j, i, a] - U[0, i, a]) ** 2
                g = Fs[j, i, a] + grad[i, a]
                un += U[j, i, a] * U[j, i, a]
                an += A[j, i, a] * A[j, i, a]
                pn += P[j, i, a] * P[j, i, a]
                gn += g * g
                ug += U[j, i, a] * g
                ag += A[j, i, a] * g
            un, an, gn, pn = math.sqrt(un), math.sqrt(an), math.sqrt(gn), math.sqrt(pn)
            far = max(far, pn + h * un + 0.5 * h * h * an)
            dvi[i] += h * math.sqrt(du) + 0.5 * h * h * an
            mj = (e[i] * (s1 * s1 - s0 * s0) / 2.0 + w[i] * (s1**3 - s0**3) / 6.0) / sigma[i]  # ∫ m_i on hold j
            total += h * ug + 0.5 * h * h * ag + gn * mj  # ∫ẋᵀG_j
            total += (un + h * an) * (e[i] * h + w[i] * (s1 * s1 - s0 * s0) / 2.0) + mj * (e[i] + w[i] * s1)  # ∫ẋᵀε
        reach[i] = far + m_int[i]
        total += 0.5 * k_lam * reach[i] * reach[i]  # the formation's Bregman divergence
    worst, wi, wj, pot = math.inf, -1, -1, 0.0
    for i in range(N):
        for k in range(i + 1, N):
            d2, far = 0.0, 0.0
            for a in range(n):
                y = X[i, a] - X[k, a]
                d2 += y * y
            if allow[i, k]:
                pot += potential(d2, R * R, r * r)
            for j in range(H):
                pn, un, an = 0.0, 0.0, 0.0
                for a in range(n):
                    y = P[j, i, a] - P[j, k, a]
                    pn += y * y
                    y = U[j, i, a] - U[j, k, a]
                    un += y * y
                    y = A[j, i, a] - A[j, k, a]
                    an += y * y
                far = max(far, math.sqrt(pn) + h * math.sqrt(un) + 0.5 * h * h * math.sqrt(an))
            rel = far + m_int[i] + m_int[k]  # ≥ ‖y_ik(t₀ + s) − y_ik(t₀)‖
            f = math.sqrt(d2) - rel
            if f < R:
                total += 0.5 * kappa * _curvature(f, R, r) * rel * rel  # the pair's Bregman divergence
                if f < worst:
                    worst, wi, wj = f, i, k
    out[0], out[1], out[2], out[3], out[4] = total, worst, wi, wj, pot


def window_bound(c: HoldConstants, h: float, X: np.ndarray, V: np.ndarray, Fs: np.ndarray, grad: np.ndarray,
                 e_tick: np.ndarray | None = None, allow: np.ndarray | None = None) -> HoldBound:
    """The bound of the module docstring for the window of ``len(Fs)`` holds of h [s] from the measured
    state; compiled (``tests/oracle.py`` keeps the readable numpy form it is checked against).

    Args:
        X, V: the measured x₀, ẋ₀, (N, n) [m, m/s].
        Fs: the known forces F_j = τ_j − g + d̂_k of the holds, (H, N, n) [N].
        grad: ∇Φ(x₀), (N, n) [N].
        e_tick: the window's e_i (N,) in place of ``c.e_tick``.
        allow: (N, N) bool, the pairs in V_col (default all) for ``potential``.
    """
    N = len(X)
    reach, dvi, out = np.empty(N), np.empty(N), np.empty(5)
    allow = np.ones((N, N), dtype=np.bool_) if allow is None else np.asarray(allow, dtype=np.bool_)
    f8 = np.float64
    e = c.e_tick if e_tick is None else np.array(e_tick, dtype=f8)
    # fresh, writable, C-ordered copies: one compiled signature whatever the caller holds (a read-only view
    # of ∇Φ would otherwise compile another one at the first tick of a run)
    _window(c.M_inv, c.sigma_min, e, c.omega, c.k * c.lam_max, c.kappa, c.R, c.r, float(h),
            np.array(X, dtype=f8, order="C"), np.array(V, dtype=f8, order="C"),
            np.array(Fs, dtype=f8, order="C").reshape(-1, *np.shape(X)), np.array(grad, dtype=f8, order="C"),
            allow, reach, dvi, out)
    pair = None if out[2] < 0 else (int(out[2]), int(out[3]))
    return HoldBound(float(out[0]), reach, float(out[1]), pair, dvi, float(out[4]))


def warm_up(c: HoldConstants, h: float) -> None:
    """Compile (or load from Numba's cache) the kernel of :func:`window_bound` for these constants, so that a
    run's first tick does not (N agents 10 R apart, at rest; the result is not used)."""
    N, n = c.M_inv.shape[:2]
    far = np.zeros((N, n))
    far[:, 0] = 10.0 * c.R * np.arange(N)
    window_bound(c, h, far, np.zeros((N, n)), np.zeros((1, N, n)), np.zeros((N, n)))


def hold_bound(c: HoldConstants, h: float, X: np.ndarray, V: np.ndarray, F: np.ndarray, grad: np.ndarray) -> HoldBound:
    """One hold (no delay): :func:`window_bound` with the single known force F (N, n) [N]."""
    return window_bound(c, h, X, V, np.asarray(F, dtype=float)[None], grad)


@dataclass(frozen=True)
class DiscreteObserverBound:
    r"""The controller's discrete observer error at the ticks, bounded without assuming it (ideal sensing,
    nominal plant, constant M): e_{k+1} = A e_k + inputs, per agent

    - advanced (:func:`fleet.controller.kernels.observer_prepare`, backward Euler, p = LMq̇ + ιq):
      (I + hL)e_{k+1} = e_k + (d_{k+1} − d_k) + L∫(d_{k+1} − d) − ι∫(q̇ − q̇_k), so with L symmetric
      q = 1/(1 + hλ_min(L)), smooth input (ωh + ‖L‖ωh²/2 + ι∫‖q̇ − q̇_k‖)/(1 + hλ_min), jump gain
      (1 + h‖L‖)/(1 + hλ_min);
    - simple ((M + hsI)d̂⁺ = M(d̂ + Δp) + hs(g − τ), p = sq̇): (M + hsI)e_{k+1} = Me_k + M(d_{k+1} − d_k)
      + s∫(d_{k+1} − d), so q = σ_max/(σ_max + hs), smooth input (σ_max ωh + sωh²/2)/(σ_min + hs), jump
      gain (σ_max + hs)/(σ_min + hs).

    By linearity ‖e_k‖ ≤ S_k + J̄, S_{k+1} = qS_k + (smooth input), S_0 = ‖e(0)‖, and J̄ = gain · J'/(1 − qⁿ)
    for jumps of J_i at least T_i apart (n = max(1, ⌊T/h⌋) holds; J' = J(1 + ⌊h/T⌋) when T < h): the
    latest jump decays by q per tick, the ones before by qⁿ more each.

    Attributes (per agent, (N,)): q, smooth (the input per tick without the ι term), iota (ι/(1 + hλ_min),
    0 for simple), jump_part J̄, e0 = ‖e(0)‖.
    """

    q: np.ndarray
    smooth: np.ndarray
    iota: np.ndarray
    jump_part: np.ndarray
    e0: np.ndarray

    def step(self, S: np.ndarray, dv_int: np.ndarray) -> np.ndarray:
        """S_{k+1} from S_k (N,) and the hold's ∫‖q̇_i − q̇_i,k‖ bounds (N,) [m or rad]."""
        return self.q * S + self.smooth + self.iota * dv_int


def discrete_observer_bound(kinds, gains, sigma_min, sigma_max, omega, jump, jump_interval, e0, h: float,
                            iota) -> DiscreteObserverBound:
    """:class:`DiscreteObserverBound` for agents of observer ``kinds`` ("advanced": gains[i] the symmetric L_i
    (n, n); "simple": gains[i] = s_i) at period h [s]; ``iota`` the ι_i of p (1 for r(q) = q)."""
    N = len(kinds)
    q, smooth, io, jp = (np.zeros(N) for _ in range(4))
    for i, (kind, g) in enumerate(zip(kinds, gains, strict=True)):
        w, J, T = float(omega[i]), float(jump[i]), float(jump_interval[i])
        if kind == "advanced":
            L = np.asarray(g, dtype=float)
            lam, nrm = float(np.linalg.eigvalsh(L)[0]), float(np.linalg.norm(L, 2))
            den = 1.0 + h * lam
            q[i], smooth[i], io[i], gain = 1.0 / den, (w * h + nrm * w * h * h / 2) / den, float(iota[i]) / den, \
                (1.0 + h * nrm) / den
        else:
            s, smax, smin = float(g), float(sigma_max[i]), float(sigma_min[i])
            q[i], smooth[i], gain = smax / (smax + h * s), (smax * w * h + s * w * h * h / 2) / (smin + h * s), \
                (smax + h * s) / (smin + h * s)
        if J > 0:
            n = max(1, math.floor(T / h)) if math.isfinite(T) else math.inf
            per_hold = J * (1 + math.floor(h / T)) if T < h else J
            jp[i] = gain * per_hold / (1.0 - q[i] ** n) if math.isfinite(n) else gain * per_hold
    return DiscreteObserverBound(q, smooth, io, jp, np.asarray(e0, dtype=float).copy())

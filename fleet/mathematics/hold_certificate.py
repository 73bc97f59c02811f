r"""One hold of the sampled controller, bounded from what the controller knows at its tick.

Joint space, constant M_i (point masses, prismatic chains), gravity known. On [t_k, t_k + h) the
torque τ_k is held and M_i ẍ_i = F_i + ε_i(s), with the *known* force F = τ_k − g + d̂_k and the
unknown residual ε = d(t_k + s) − d̂_k, ‖ε_i(s)‖ ≤ ε̄_i(s) = e_i + ω_i s (e_i bounds the observer
error at the tick plus the largest jump the hold can meet, ω_i the smooth part's rate). With
a = M⁻¹F, ẋ(s) = ẋ_k + s a + η(s), ‖η_i(s)‖ ≤ (e_i s + ½ω_i s²)/σ_i, so every agent stays within

.. math:: \|x_i(t_k + s) - x_{i,k}\| \le \rho^x_i = h\|\dot x_{i,k}\| + \tfrac12 h^2\|a_i\|
          + (e_i h^2/2 + \omega_i h^3/6)/\sigma_i \qquad (0 \le s \le h),

and every pair's distance stays ≥ d_ij(t_k) − ρ^y_ij (the *reach floor*), ρ^y_ij = h‖ẋ_{i,k} − ẋ_{j,k}‖ +
½h²‖a_i − a_j‖ + (the η terms of i and j) ≥ ‖y_ij(t_k + s) − y_ij(t_k)‖, y_ij = x_i − x_j. With
V = ½ẋᵀMẋ + Φ (V_col of (18)) and G = F + ∇Φ(x_k) (= −bẋ_k − ρ∘u_k for the unsaturated law),
exactly

.. math:: V_{k+1} - V_k = \int_0^h \dot x^T (G + \varepsilon)\,ds
          + \underbrace{\Phi(x_{k+1}) - \Phi(x_k) - \nabla\Phi(x_k)^T\Delta x}_{\text{Bregman}},

bounded term by term (:func:`hold_bound`): ∫ẋᵀG = hẋ_kᵀG + ½h²aᵀG + ∫ηᵀG; ∫ẋ_iᵀε_i ≤
‖ẋ_{i,k}‖(e_i h + ½ω_i h²) + (e_i + ω_i h)∫‖ẋ_i − ẋ_{i,k}‖; the Bregman divergence ≤
½kλ_max(SᵀS)Σ(ρ^x_i)² + ½κΣ_pairs H_ij (ρ^y_ij)², H_ij the barrier's largest curvature at
distances ≥ the pair's reach floor (:func:`pair_curvature`: the *local* curvature, not the one at
the a-priori floor). The leading terms −bh‖ẋ_k‖² + hΣ‖ẋ_{i,k}‖(e_i − ρ_i) are the continuous
law's (19); the rest is O(h²). Summed along a run, V_cert,k+1 = V_cert,k + ΔV̄_k ≥ V_col(t_{k+1}).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np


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
        e_tick: e_i ≥ ‖d_i(t) − d̂_i,k‖ at s = 0⁺: the observer error bound at the tick plus the largest
            jump of d_i one hold can meet, (N,) [N].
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
    """One hold's certificate: ``dV`` ≥ V_col(t_k + h) − V_col(t_k) [J], the reach ρ^x_i (N,) [m] and
    the reach floor [m] (inf when no pair can come within R), its pair (i, j) (or None)."""

    dV: float
    reach: np.ndarray
    floor: float
    pair: tuple[int, int] | None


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
def _hold(M_inv, sigma, e, w, k_lam, kappa, R, r, h, X, V, F, G, reach, out):
    """The hold bound of the module docstring; writes ρ^x into ``reach`` (N,) and (ΔV̄, floor, i, j)
    into ``out`` (4,) (floor inf and i = j = −1 when no pair can come within R)."""
    N, n = X.shape
    A = np.empty((N, n))  # a = M⁻¹F
    eta = np.empty(N)
    total = 0.0
    for i in range(N):
        vn, an, gn, ag, vg = 0.0, 0.0, 0.0, 0.0, 0.0
        for a in range(n):
            acc = 0.0
            for b in range(n):
                acc += M_inv[i, a, b] * F[i, b]
            A[i, a] = acc
            an += acc * acc
            ag += acc * G[i, a]
            vn += V[i, a] * V[i, a]
            gn += G[i, a] * G[i, a]
            vg += V[i, a] * G[i, a]
        vn, an, gn = math.sqrt(vn), math.sqrt(an), math.sqrt(gn)
        eta[i] = (e[i] * h * h / 2.0 + w[i] * h * h * h / 6.0) / sigma[i]  # ∫‖η_i‖ ≥ ‖∫_0^s η_i‖ (s ≤ h)
        reach[i] = h * vn + 0.5 * h * h * an + eta[i]
        dv = 0.5 * h * h * an + eta[i]  # ∫‖ẋ_i − ẋ_i,k‖
        total += h * vg + 0.5 * h * h * ag + gn * eta[i]  # ∫ẋᵀG
        total += vn * (e[i] * h + 0.5 * w[i] * h * h) + dv * (e[i] + w[i] * h)  # ∫ẋᵀε
        total += 0.5 * k_lam * reach[i] * reach[i]  # the formation's Bregman divergence
    worst, wi, wj = math.inf, -1, -1
    for i in range(N):
        for j in range(i + 1, N):
            d2, dv2, da2 = 0.0, 0.0, 0.0
            for a in range(n):
                y = X[i, a] - X[j, a]
                d2 += y * y
                y = V[i, a] - V[j, a]
                dv2 += y * y
                y = A[i, a] - A[j, a]
                da2 += y * y
            rel = h * math.sqrt(dv2) + 0.5 * h * h * math.sqrt(da2) + eta[i] + eta[j]  # ‖y(s) − y_k‖
            f = math.sqrt(d2) - rel
            if f < R:
                total += 0.5 * kappa * _curvature(f, R, r) * rel * rel  # the pair's Bregman divergence
                if f < worst:
                    worst, wi, wj = f, i, j
    out[0], out[1], out[2], out[3] = total, worst, wi, wj


def hold_bound(c: HoldConstants, h: float, X: np.ndarray, V: np.ndarray, F: np.ndarray, G: np.ndarray) -> HoldBound:
    """The bound of the module docstring for the hold [t_k, t_k + h) (h [s]); compiled
    (``tests/oracle.py`` keeps the readable numpy form it is checked against).

    Args:
        X, V: the tick's positions x_k and velocities ẋ_k, (N, n) [m, m/s].
        F: the held known force τ_k − g + d̂_k, (N, n) [N].
        G: F + ∇Φ(x_k), (N, n) [N].
    """
    reach, out = np.empty(len(X)), np.empty(4)
    _hold(c.M_inv, c.sigma_min, c.e_tick, c.omega, c.k * c.lam_max, c.kappa, c.R, c.r, float(h),
          np.ascontiguousarray(X, dtype=float), np.ascontiguousarray(V, dtype=float),
          np.ascontiguousarray(F, dtype=float), np.ascontiguousarray(G, dtype=float), reach, out)
    pair = None if out[2] < 0 else (int(out[2]), int(out[3]))
    return HoldBound(float(out[0]), reach, float(out[1]), pair)

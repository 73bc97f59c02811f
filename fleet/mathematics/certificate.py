r"""The ultimate certificate with the avoidance inside the potential (joint space): closed forms.

Φ(X) = ½k‖SZ‖² + κ Σ_{pairs} V_ij is the potential the law (14) descends; V_col = ½ẊᵀMẊ + Φ,
and V̇_col ≤ −b‖Ẋ‖² while ‖e_i‖ ≤ ρ_i (no g, no r̄). Hence (docs/guarantees.md, "The
certificate"):

1. Ẋ → 0 (∫‖Ẋ‖² ≤ V̄/b, Ẍ bounded on {V_col ≤ V̄}: Barbalat), and for every window τ,
   τ∇_iΦ(X(t)) − ∫_t^{t+τ}(e_i − ρ_i u_i) → 0 (integrate d(Mq̇)/dt = Cᵀq̇ − bq̇ − ∇Φ + e − ρu,
   ‖u_i‖ ≤ 1). So X(t) ends in 𝒜 = {‖∇_iΦ‖ ≤ B_i, Φ ≤ V̄}, B_i = ρ_i + ē_i with ē_i the
   *window average* of the bound on ‖e_i‖ (:func:`averaged_error_bound`).
2. Σ_i ∇_iΦ = k(x_1 − x*) exactly (edge and pair terms cancel), so on 𝒜
   ‖x_1 − x*‖ ≤ μ = Σ_i B_i / k (:func:`master_bound`).
3. Every pair on 𝒜 has κ|c(d)|d ≤ T(F) = Σ B + kμ + k√|E| F whenever ‖SZ‖ ≤ F on 𝒜
   (sum ∇Φ over the agents on one side of the pair's bisecting plane: internal terms
   cancel, every crossing pair pushes outward; :func:`pair_floor`).
4. With equal offsets, Zᵀ∇Φ = k‖SZ‖² − κΣ|c(d)|d² (virial), so
   k‖SZ‖² ≤ ‖B‖‖SZ‖/√λ_min + n_pairs max_{d ≥ d_A} κ|c(d)|d² (:func:`formation_closed_form`,
   iterated with 3 from F = √(2V̄/k): each step is sound, so is the limit).

c(d²) = 4(R² − r²)(d² − R²)/(d² − r²)³ is the pair gradient coefficient of (2); |c(d)|d
decreases on (r, R). The verified tightening of sup ‖SZ‖ is :mod:`fleet.mathematics.limit_set`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq


def averaged_error_bound(jump: float, jump_interval: float, s: float, sigma_max: float) -> float:
    r"""ē: limsup of the window average of the simple observer's ‖e‖ for pulses [N or N m].

    Between jumps ‖e‖ decays at least as e^{−λt}, λ = s/σ̄; after the initial error has
    decayed each jump starts at most at E = J/(1 − e^{−λT}) (T the shortest time between
    jumps). A window of length τ meets at most τ/T + 2 inter-jump pieces of integral ≤ E/λ:

    .. math:: \frac1\tau\int_t^{t+\tau}\|e\| \le \Big(\frac1T + \frac2\tau\Big)\frac{E}{\lambda}
              \xrightarrow{\tau\to\infty} \frac{J}{\lambda T (1 - e^{-\lambda T})}.

    Without jumps (J = 0 or T = ∞) the error decays to 0, so ē = 0.
    """
    if jump <= 0 or not math.isfinite(jump_interval):
        return 0.0
    lam = s / sigma_max
    return float(jump / (lam * jump_interval * -math.expm1(-lam * jump_interval)))


def master_bound(B: np.ndarray, k: float) -> float:
    """μ = Σ_i B_i / k ≥ limsup ‖x_1 − x*‖ [m] (item 2 of the module docstring)."""
    return float(np.sum(B)) / k


def _c_abs(d: float, R: float, r: float) -> float:
    D = d * d
    return 4.0 * (R * R - r * r) * (R * R - D) / (D - r * r) ** 3 if D < R * R else 0.0


def pair_floor(T: float, R: float, r: float, kappa: float) -> float:
    """d_A: the distance below which one pair's push κ|c(d)|d exceeds T (rounded down) [m].

    κ|c(d)|d decreases from +∞ at r to 0 at R, so d_A is its unique crossing (R if none).
    """
    f = lambda d: kappa * _c_abs(d, R, r) * d - T  # noqa: E731
    hi = R * (1.0 - 1e-12)
    if f(hi) >= 0.0:
        return hi
    root = brentq(f, r * (1.0 + 1e-12), hi, xtol=1e-13, rtol=1e-14)
    return float(root * (1.0 - 1e-9))


def virial_bound(d_floor: float, R: float, r: float, kappa: float, n_pairs: int) -> float:
    r"""P ≥ κ Σ_pairs |c(d)|d² for distances ≥ d_A: n_pairs κ 4(R² − r²) max(R² − D)D / (D_A − r²)³,
    the numerator maximised over D ∈ [D_A, R²] (at max(D_A, R²/2)), the denominator at D_A."""
    if d_floor >= R:
        return 0.0
    R2, r2, DA = R * R, r * r, d_floor * d_floor
    D = max(DA, 0.5 * R2)
    return n_pairs * kappa * 4.0 * (R2 - r2) * (R2 - D) * D / (DA - r2) ** 3 * (1.0 + 1e-12)


def formation_closed_form(v_bar: float, k: float, kappa: float, R: float, r: float, B: np.ndarray,
                          lam_min: float, n_edges: int, n_pairs: int, equal_offsets: bool,
                          iterations: int = 200) -> tuple[float, float]:
    r"""(F, d_A): sound bounds on 𝒜 of ‖SZ‖ ≤ F and of every avoidance distance ≥ d_A.

    Starts from F = √(2V̄/k) (½k‖SZ‖² ≤ Φ ≤ V̄) and alternates items 3 and 4 of the module
    docstring, keeping the smaller F (item 4 needs equal offsets; without, F stays √(2V̄/k)):

    .. math:: F \leftarrow \min\Big(F,\ \frac{\beta + \sqrt{\beta^2 + 4kP(d_A(F))}}{2k}\Big),
              \quad \beta = \frac{\|B\|}{\sqrt{\lambda_{min}}}.
    """
    B = np.asarray(B, float)
    mu = master_bound(B, k)
    F = math.sqrt(2.0 * v_bar / k)
    beta = float(np.linalg.norm(B)) / math.sqrt(lam_min)
    d_a = pair_floor(float(B.sum()) + k * mu + k * math.sqrt(n_edges) * F, R, r, kappa)
    for _ in range(iterations if equal_offsets else 0):
        P = virial_bound(d_a, R, r, kappa, n_pairs)
        F_new = min(F, (beta + math.sqrt(beta * beta + 4.0 * k * P)) / (2.0 * k) * (1.0 + 1e-12))
        d_a = pair_floor(float(B.sum()) + k * mu + k * math.sqrt(n_edges) * F_new, R, r, kappa)
        if F_new >= F * (1.0 - 1e-12):
            break
        F = F_new
    return F, d_a


def hop_counts(N: int, edges) -> np.ndarray:
    """Graph distance of every agent from the master (agent 0), shape (N,)."""
    hops = np.full(N, -1)
    hops[0] = 0
    frontier = [0]
    while frontier:
        nxt = []
        for a in frontier:
            for i, j in edges:
                b = j if i == a else i if j == a else None
                if b is not None and hops[b] < 0:
                    hops[b] = hops[a] + 1
                    nxt.append(b)
        frontier = nxt
    return hops

r"""A finite-horizon avoidance guarantee for the sampled (zero-order-hold) controller, joint space.

With τ held at τ_k = τ(t_k) on [t_k, t_k + h), V̇_col = q̇ᵀ(τ_k + d + ∇Φ(X)) (gravity compensated,
no saturation) instead of ≤ −b‖q̇‖². On the level set {V_col ≤ V₁} (V₁ = 2V̄ here) the excess
is bounded term by term; every bound below holds while V_col ≤ V₁:

- potential (formation and avoidance): over one period ∫q̇ᵀ(∇Φ(X) − ∇Φ(X_k)) is the Bregman
  divergence Φ(X_{k+1}) − Φ(X_k) − ∇Φ(X_k)ᵀΔX ≤ ½H‖ΔX‖² ≤ ½H h² v², H ≥ ‖∇²Φ‖ on distances
  ≥ d_V(V₁) (formation kλ_max plus 2(N − 1) times the largest pair curvature above the floor),
  v = √(2V₁/σ_min): power ½H h v²;
- damping: b q̇ᵀ(q̇ − q̇_k) ≤ b v · h a, a ≥ ‖q̈‖ on the level set: power b v a h;
- observer and robust term: q̇ᵀ(d − d̂_k − ρ u_k) ≤ ‖q̇_i‖(ē_i + ρ_i + ω_i h) per agent, if the
  controller's estimate at the ticks keeps the continuous-time bound ‖e_i(t_k)‖ ≤ ē_i (an
  assumption: the discrete observer update is not analysed), ω_i ≥ sup‖ḋ_i‖ (pulses: J/T per
  unit time); the held unit vector gives −ρ_i q̇ᵀu_k ≤ ρ_i‖q̇_i‖ whatever its direction. With
  −b‖q̇_i‖², at most (ē_i + ρ_i + ω_i h)²/(4b).

So V_col(t) ≤ V̄ + t P(h) with P(h) the sum of the powers, and avoidance (every distance ≥
d_V(V₁) > r) is guaranteed on [0, T] when V̄ + T P(h) ≤ V₁. :func:`max_period` is the largest
such h (bisection on the increasing P). The guarantee is for the run's duration T only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .theory import distance_floor


@dataclass(frozen=True)
class SampledData:
    """Fleet constants for the sampled bound (joint space)."""

    v_bar: float
    duration: float  # T [s]
    N: int
    b: float
    k: float
    kappa: float
    R: float
    r: float
    lam_max: float
    sigma_min: float
    k_C: float
    e_bar: np.ndarray  # ē_i, shape (N,)
    rho: np.ndarray  # ρ_i
    omega: np.ndarray  # ω_i [N/s]: rate of d (pulses: J/T)
    d_sup: np.ndarray  # sup‖d_i‖
    z_max: float  # ‖Z‖ ≤ √(2V₁/(kλ_min)) on the level set V₁ = 2V̄


def _pair_curvature(d_floor: float, R: float, r: float) -> tuple[float, float]:
    """(max |c|, max ‖∇²V_ij‖) for d ∈ [d_floor, R): |c| + 2c'D, |c| and c' decrease in D = d²."""
    R2, r2, D = R * R, r * r, d_floor * d_floor
    if D >= R2:
        return 0.0, 0.0
    c = 4.0 * (R2 - r2) * (R2 - D) / (D - r2) ** 3
    dc = 4.0 * (R2 - r2) * (3.0 * R2 - r2 - 2.0 * D) / (D - r2) ** 4
    return c, c + 2.0 * dc * R2


def power(s: SampledData, h: float, level: float) -> float:
    """P(h): bound on the power a hold of period h can inject while V_col ≤ ``level`` [W]."""
    floor = distance_floor(level, s.R, s.r, s.kappa)
    c_max, curv = _pair_curvature(floor, s.R, s.r)
    H = s.k * s.lam_max + 2.0 * (s.N - 1) * s.kappa * curv
    v = math.sqrt(2.0 * level / s.sigma_min)
    grad = s.k * s.lam_max * s.z_max + math.sqrt(s.N) * (s.N - 1) * s.kappa * c_max * s.R
    tau = grad + s.b * v + float(np.linalg.norm(s.d_sup + s.e_bar)) + float(np.linalg.norm(s.rho))
    a = (tau + float(np.linalg.norm(s.d_sup)) + s.k_C * v * v) / s.sigma_min
    obs = float(np.sum((s.e_bar + s.rho + s.omega * h) ** 2)) / (4.0 * s.b)
    return 0.5 * H * h * v * v + s.b * v * a * h + obs


@dataclass(frozen=True)
class SampledGuarantee:
    max_period_s: float | None
    level: float
    floor: float
    power_at_zero: float
    reason: str


def max_period(s: SampledData) -> SampledGuarantee:
    """Largest h with V̄ + T P(h) ≤ V₁ = 2V̄ (None when even h → 0 fails: the robust term alone)."""
    level = 2.0 * s.v_bar
    budget = (level - s.v_bar) / s.duration
    floor = distance_floor(level, s.R, s.r, s.kappa)
    p0 = power(s, 0.0, level)
    if p0 >= budget:
        return SampledGuarantee(None, level, floor, p0, f"the held robust term alone injects {p0:.4g} W "
                                f"> (V1 - V_bar)/T = {budget:.4g} W")
    lo, hi = 0.0, 1.0
    while power(s, hi, level) <= budget and hi < 1e6:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if power(s, mid, level) <= budget else (lo, mid)
    return SampledGuarantee(lo, level, floor, p0, f"V_col <= V_bar + T P(h) <= 2 V_bar on [0, {s.duration:g}] s, "
                            f"so every distance >= d_V(2 V_bar) = {floor:.6g}")

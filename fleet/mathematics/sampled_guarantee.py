r"""A finite-horizon avoidance guarantee for the sampled (zero-order-hold) controller:
joint space, constant M (point masses, prismatic chains), gravity compensated, no saturation.

On [t_k, t_k + h) the law is held: M ẍ = τ_k + d(t), τ_k = −∇Φ_k − bẋ_k − d̂_k − ρ∘u_k. With
V = ½ẋᵀMẋ + Φ, w = Δx/h the mean velocity of the step and δ = w − ẋ_k (‖δ_i‖ ≤ δ̄_i = h a_i/2,
a_i ≥ ‖ẍ_i‖ on the level set):

.. math::
    V_{k+1} - V_k = \underbrace{\Phi_{k+1} - \Phi_k - \nabla\Phi_k^T\Delta x}_{\le \frac12 H h^2\|w\|^2}
      \underbrace{- b\dot x_k^T\Delta x}_{= -bh\|w\|^2 + bh\,\delta^T w}
      + \int \dot x^T(d - \hat d_k) - \sum_i \rho_i u_{k,i}^T\Delta x_i,

and u_{k,i}ᵀw_i ≥ ‖w_i‖ − 2‖δ_i‖, ‖d(t) − d̂_k‖ ≤ ‖e(t_k)‖ + ω(t − t_k) with ‖e_i(t_k)‖ ≤ ρ_i
(an assumption about the controller's discrete observer update, not proved), so

.. math:: V_{k+1} - V_k \le -h(b - \tfrac12 Hh)\|w\|^2 + h\|w\|\beta + h\gamma
          \le h\Big(\frac{\beta^2}{4(b - \frac12 Hh)} + \gamma\Big) = h\,P(h),

β = b‖δ̄‖ + (h/2)‖ω‖, γ = Σ_i δ̄_i(2ρ_i + (3h/2)ω_i), H ≥ ‖∇²Φ‖ on distances ≥ d_V(V₁)
(formation kλ_max plus 2(N − 1) times the largest pair curvature above that floor). The dissipation
absorbs the curvature term while h < 2b/H; what is left is O(h). Every bound holds on the level
set {V ≤ V₁}, V₁ = 2V̄, so V(t) ≤ V̄ + tP(h) ≤ V₁ on [0, T] when T P(h) ≤ V̄, and then every
distance stays ≥ d_V(2V̄) > r. :func:`max_period` is the largest such h (bisection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .hold_certificate import pair_curvature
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
    rho: np.ndarray  # ρ_i
    omega: np.ndarray  # ω_i [N/s]: rate of d (pulses: J/T)
    d_sup: np.ndarray  # sup‖d_i‖ (d̂_k ≤ d_sup + ρ)
    z_max: float  # ‖Z‖ ≤ √(2V₁/(kλ_min)) on the level set V₁ = 2V̄


def step_terms(s: SampledData, h: float, level: float) -> tuple[float, float, float, float]:
    """(H, β, γ, v): the constants of one step's bound on {V ≤ ``level``} (module docstring)."""
    floor = distance_floor(level, s.R, s.r, s.kappa)
    c_max, curv = pair_curvature(floor, s.R, s.r)
    H = s.k * s.lam_max + 2.0 * (s.N - 1) * s.kappa * curv
    v = math.sqrt(2.0 * level / s.sigma_min)  # ‖ẋ‖ on the level set
    grad = s.k * s.lam_max * s.z_max + math.sqrt(s.N) * (s.N - 1) * s.kappa * c_max * s.R  # ‖∇Φ‖ (fleet)
    tau = grad + s.b * v + float(np.linalg.norm(s.d_sup + s.rho)) + float(np.linalg.norm(s.rho))
    a = (tau + float(np.linalg.norm(s.d_sup))) / s.sigma_min  # ‖ẍ‖ (fleet), bounds every agent's too
    dbar = 0.5 * h * a
    beta = s.b * dbar + 0.5 * h * float(np.linalg.norm(s.omega))
    gamma = dbar * float(np.sum(2.0 * s.rho + 1.5 * h * s.omega))
    return H, beta, gamma, v


def step_bound(s: SampledData, h: float, level: float, w: float) -> float:
    """V_{k+1} − V_k ≤ −h(b − ½Hh)w² + hwβ + hγ for a step of mean speed w = ‖Δx‖/h [J]."""
    H, beta, gamma, _ = step_terms(s, h, level)
    return -h * (s.b - 0.5 * H * h) * w * w + h * w * beta + h * gamma


def power(s: SampledData, h: float, level: float) -> float:
    """P(h) = max_w step_bound / h on {V ≤ ``level``} [W]; inf when h ≥ 2b/H."""
    H, beta, gamma, _ = step_terms(s, h, level)
    if not h < 2.0 * s.b / H:
        return math.inf
    return beta * beta / (4.0 * (s.b - 0.5 * H * h)) + gamma


@dataclass(frozen=True)
class SampledGuarantee:
    max_period_s: float | None
    level: float
    floor: float
    reason: str


def max_period(s: SampledData) -> SampledGuarantee:
    """Largest h with V̄ + T P(h) ≤ V₁ = 2V̄ (P(0) = 0: some h > 0 always works)."""
    level = 2.0 * s.v_bar
    budget = (level - s.v_bar) / s.duration
    floor = distance_floor(level, s.R, s.r, s.kappa)
    p0 = power(s, 0.0, level)
    if p0 >= budget:  # not reached with P(0) = 0; kept for a budget of 0 (V_bar = 0)
        return SampledGuarantee(None, level, floor, f"no energy budget: (V1 - V_bar)/T = {budget:.4g} W")
    lo, hi = 0.0, 1.0
    while power(s, hi, level) <= budget and hi < 1e6:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if power(s, mid, level) <= budget else (lo, mid)
    return SampledGuarantee(lo, level, floor, f"V_col <= V_bar + T P(h) <= 2 V_bar on [0, {s.duration:g}] s, "
                            f"so every distance >= d_V(2 V_bar) = {floor:.6g}")

r"""The a-priori bounds of the paper, corrected (SPEC section 2): pure functions of numbers.

Notation (joint space, x_i = q_i; N agents, X = [x_1; ...; x_N]):

- Z = X − X_goal with z_i = x_i − x* − (c_i − c_1): the formation energy of the
  control law is ½ k ‖S Z‖², so the paper's X (x* = 0, c = 0) is Z here, and
  ξ = [Z; Ẋ] is the state the ultimate bound is about.
- λ_min, λ_max: extreme eigenvalues of SᵀS (S of the paper's Section II-E).
- σ_min, σ_max, k_C: bounds on M(q) (P1: σ_min I ⪯ M ⪯ σ_max I) and on C
  (P2: ‖C(q, q̇)‖ ≤ k_C ‖q̇‖) over the configurations the run can reach.
- V_col of (18) and V_st of (24), with φ(Z) = Z/(1 + ‖Z‖).

Chain of the argument, one function each:

1. :func:`transient_energy` — energy the advanced observer's transient can add
   to V_col; V̄ = V_col(0) + W bounds V_col(t) for all t ((19) with ‖e‖ ≤ ρ).
2. :func:`distance_floor` — d_V: no pair can come closer than d_V while V_col ≤ V̄;
   the default r̄.
3. :func:`gradient_bound_at` — g of (22) at r̄, and (21) ‖L(X)‖ ≤ N^{3/2} g.
4. :func:`c3_choice`, :func:`nu_paper` — c₃ and ν of (30), with λ_min(SᵀS) in place
   of the paper's ‖S‖².
5. :func:`lyapunov_constants`, :func:`decrease_radius`, :func:`ultimate_bound` — ε, c₁,
   c₂ of (25), the radius beyond which V̇_st < 0 is proved, and √(c₂/c₁)·radius.

Why a separate decrease radius: (27) gives V̇_st ≤ −wᵀ A w + wᵀ B f with
w = [‖Ẋ‖, ‖Z‖] and B = diag(1, β), β = ε/(1 + ‖Z‖). With A ⪰ c₃ B and Young's
inequality,

.. math:: \dot V_{st} \le -\tfrac{c_3}{2}(\|\dot X\|^2 + \beta\|Z\|^2) + \frac{f_1^2 + \varepsilon f_2^2}{2 c_3},

and β ≥ β_min = ε/(1 + Z_max) only on the bounded set ‖Z‖ ≤ Z_max that V_col allows.
(30) as the paper states it (‖ξ‖ ≥ ν ⇒ V̇_st < 0) drops the weight β, which is
small: it does not follow from (27). So ν of (30) is reported for comparison and
the ultimate bound uses :func:`decrease_radius`. See docs/guarantees.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from ..errors import FleetError
from .avoidance import gradient_bound


def gram_spectrum(StS: np.ndarray) -> tuple[float, float]:
    """``(λ_min, λ_max)`` of the Gram matrix SᵀS of the connection matrix S (shape (N, N) for m = 1;
    the spectrum for m > 1 is the same, SᵀS ⊗ I_m).

    λ_min > 0 exactly when S has full column rank (a connected graph with the
    master term); λ_max = ‖S‖², the paper's constant.
    """
    eig = np.linalg.eigvalsh(StS)
    return float(eig[0]), float(eig[-1])


def transient_energy(e0: np.ndarray, rho: np.ndarray, lam_L: np.ndarray, b: float) -> float:
    r"""W: the energy an advanced observer's initial transient can inject into V_col [J].

    With ė = −L e + ḋ, L symmetric positive definite, ‖ḋ‖ ≤ ω and ρ ≥ ω/λ_min(L):
    ‖e(t)‖ − ρ ≤ e^{−λ t}(‖e(0)‖ − ρ). (19) becomes V̇_col ≤ Σ_i [−b‖q̇_i‖² +
    ‖q̇_i‖(‖e_i‖ − ρ_i)] ≤ Σ_i ((‖e_i‖ − ρ_i)⁺)²/(4b), whose integral is

    .. math:: W = \sum_i \frac{((\|e_i(0)\| - \rho_i)^+)^2}{8 b \lambda_{min}(L_i)}
              \le \sum_i \frac{\|e_i(0)\|^2}{8 b \lambda_{min}(L_i)} \quad\text{(SPEC section 2)}.

    Args:
        e0: ‖e_i(0)‖ per agent, shape (N,) (agents without a transient contribute 0).
        rho: robust gains ρ_i, shape (N,).
        lam_L: λ_min(L_i), shape (N,) (any positive value where e0 ≤ ρ).
        b: damping gain, > 0.
    """
    excess = np.maximum(np.asarray(e0, float) - np.asarray(rho, float), 0.0)
    return float(np.sum(excess**2 / (8.0 * b * np.asarray(lam_L, float))))


def distance_floor(v_bound: float, R: float, r: float, kappa: float = 1.0) -> float:
    r"""d_V: the distance below which one pair's κ V_ij alone would exceed V̄.

    Every term of V_col (18) is ≥ 0, so V_col ≤ V̄ gives κ V_ij(d) ≤ V̄ for every pair.
    With u = √(V̄/κ), κ V_ij(d) = V̄ at (R² − d²)/(d² − r²) = u, i.e.

    .. math:: d_V = \sqrt{\frac{R^2 + u r^2}{1 + u}} \in (r, R].

    Returns d_V [m] (R when V̄ = 0: no pair can even enter the sensing ring).
    """
    if not (v_bound >= 0 and math.isfinite(v_bound)):
        raise FleetError(f"the bound on V_col must be a finite number >= 0, got {v_bound!r}")
    u = math.sqrt(v_bound / kappa)
    return math.sqrt((R * R + u * r * r) / (1.0 + u))


def gradient_bound_at(R: float, r: float, r_bar: float, kappa: float = 1.0) -> float:
    """κ g: bound (22) on ‖κ ∂V_ij/∂x_i‖ for distances ≥ r̄ [1/m]; 0 when r̄ ≥ R."""
    if r_bar >= R:
        return 0.0
    return kappa * gradient_bound(R, r, r_bar)


def c3_choice(b: float, k: float, lam_min: float) -> float:
    r"""c₃ = ½ min(b, k λ_min(SᵀS)).

    (27) needs b > c₃ (damping) and kλ_min > c₃ (the formation term −εk ZᵀSᵀSZ/(1+‖Z‖),
    bounded from below with λ_min(SᵀS), not the paper's ‖S‖²); the paper's min(b, k)λ_min
    is not needed. The factor ½ makes both strict.
    """
    return 0.5 * min(b, k * lam_min)


def nu_paper(N: int, g: float, eta: float, c3: float) -> float:
    r"""ν of (30) (η → ρ ω_d for the advanced observer, (37)):

    .. math:: \nu = \frac{2\sqrt N}{c_3}\sqrt{(N g)^2 + (2\eta + N g)^2}
    """
    return 2.0 * math.sqrt(N) / c3 * math.sqrt((N * g) ** 2 + (2.0 * eta + N * g) ** 2)


def forcing(N: int, g: float, rho: float, e_bound: float) -> tuple[float, float]:
    r"""(f₁, f₂) of (29): f₁ = N^{3/2} g ≥ ‖L(X)‖, f₂ = N^{3/2} g + √N(ρ + ē) ≥ ‖L‖ + ‖P‖ + ‖E_D‖.

    ρ = max_i ρ_i (‖p_i‖ = ρ_i) and ē = max_i of the bound on ‖e_i‖; the paper's
    2√N η is the case ρ = ē = η.
    """
    f1 = N**1.5 * g
    return f1, f1 + math.sqrt(N) * (rho + e_bound)


@dataclass(frozen=True)
class MassBounds:
    """Bounds on the inertia and Coriolis matrices over the reachable configurations.

    Attributes:
        sigma_min: σ_min > 0 with M(q) ⪰ σ_min I [kg, kg m²].
        sigma_max: σ_max with M(q) ⪯ σ_max I.
        k_C: k_C ≥ 0 with ‖C(q, q̇)‖ ≤ k_C ‖q̇‖.
        exact: True when the bounds are exact (M constant), False when sampled.
        source: one line saying how they were obtained.
        certified: True when all three hold for every configuration (proved, not sampled).
    """

    sigma_min: float
    sigma_max: float
    k_C: float
    exact: bool
    source: str
    certified: bool = False

    def __post_init__(self) -> None:
        if not (0 < self.sigma_min <= self.sigma_max < math.inf and 0 <= self.k_C < math.inf):
            raise FleetError(
                f"mass bounds need 0 < sigma_min <= sigma_max < inf and k_C >= 0, got "
                f"{self.sigma_min!r}, {self.sigma_max!r}, {self.k_C!r}"
            )


def _eps_max(b: float, k: float, lam_min: float, mb: MassBounds, c3: float) -> float:
    r"""Largest ε for which A ⪰ c₃B of (27) and c₁ > 0 hold (any ‖Z‖).

    A = [[b − ε a, −εb/(2(1+z))], [−εb/(2(1+z)), εkλ/(1+z)]], a = σ_max + 3k_C
    (from εφ̇ᵀMẊ ≤ εσ_max‖Ẋ‖², εφᵀṀẊ ≤ 2εk_C‖Ẋ‖², −εφᵀCẊ ≤ εk_C‖Ẋ‖²).
    A − c₃B ⪰ 0 ⇐ b − εa − c₃ ≥ 0 and (b − εa − c₃)(kλ − c₃) ≥ εb²/4.
    """
    a = mb.sigma_max + 3.0 * mb.k_C
    kl = k * lam_min
    cands = [
        (b - c3) * (kl - c3) / (a * (kl - c3) + 0.25 * b * b),
        mb.sigma_min / mb.sigma_max,
        kl / mb.sigma_max,
    ]
    return min(cands)


def lyapunov_constants(eps: float, k: float, lam_min: float, lam_max: float, mb: MassBounds) -> tuple[float, float]:
    r"""(c₁, c₂) of (25) for V_st = ½ẊᵀMẊ + ½k ZᵀSᵀSZ + ε φᵀMẊ.

    |εφᵀMẊ| ≤ εσ_max‖Z‖‖Ẋ‖ ≤ ½εσ_max(‖Z‖² + ‖Ẋ‖²) (‖φ‖ ≤ ‖Z‖), so

    .. math:: c_1 = \tfrac12\min(\sigma_{min} - \varepsilon\sigma_{max},\ k\lambda_{min} - \varepsilon\sigma_{max}),
              \quad c_2 = \tfrac12\max(\sigma_{max}(1 + \varepsilon),\ k\lambda_{max} + \varepsilon\sigma_{max}).
    """
    c1 = 0.5 * min(mb.sigma_min - eps * mb.sigma_max, k * lam_min - eps * mb.sigma_max)
    c2 = 0.5 * max(mb.sigma_max * (1.0 + eps), k * lam_max + eps * mb.sigma_max)
    return c1, c2


def decrease_radius(eps: float, c3: float, f1: float, f2: float, z_max: float) -> float:
    r"""Radius ν_ε beyond which V̇_st < 0 is proved, on ‖Z‖ ≤ Z_max:

    .. math:: \nu_\varepsilon = \frac{\sqrt{f_1^2 + \varepsilon f_2^2}}{c_3\sqrt{\beta_{min}}},
              \quad \beta_{min} = \frac{\varepsilon}{1 + Z_{max}}

    (see the module docstring; ε < 1 here, so β ≤ 1).
    """
    beta = eps / (1.0 + z_max)
    return math.sqrt(f1 * f1 + eps * f2 * f2) / (c3 * math.sqrt(beta))


@dataclass(frozen=True)
class UltimateBound:
    """Result of :func:`ultimate_bound`: ‖ξ(t)‖ ≤ ``bound`` for all t ≥ some finite T."""

    bound: float
    eps: float
    c1: float
    c2: float
    radius: float  # ν_ε of decrease_radius


def ultimate_bound(
    b: float, k: float, lam_min: float, lam_max: float, mb: MassBounds, c3: float, f1: float, f2: float, z_max: float
) -> UltimateBound:
    r"""√(c₂/c₁)·ν_ε (Khalil, Theorem 4.18), minimised over the admissible ε ∈ (0, ε_max).

    Every admissible ε gives a valid bound, so minimising over ε keeps it valid.
    """
    top = _eps_max(b, k, lam_min, mb, c3)

    def value(log_eps: float) -> float:
        eps = math.exp(log_eps)
        c1, c2 = lyapunov_constants(eps, k, lam_min, lam_max, mb)
        return math.sqrt(c2 / c1) * decrease_radius(eps, c3, f1, f2, z_max)

    hi = math.log(0.999 * top)
    res = minimize_scalar(value, bounds=(hi - 30.0, hi), method="bounded", options={"xatol": 1e-6})
    eps = math.exp(float(res.x))
    c1, c2 = lyapunov_constants(eps, k, lam_min, lam_max, mb)
    radius = decrease_radius(eps, c3, f1, f2, z_max)
    return UltimateBound(math.sqrt(c2 / c1) * radius, eps, c1, c2, radius)


def formation_radius(v_bound: float, k: float, lam_min: float) -> float:
    """Z_max = √(2V̄/(kλ_min)): ½kλ_min‖Z‖² ≤ ½k‖SZ‖² ≤ V_col ≤ V̄ for all t."""
    return math.sqrt(2.0 * v_bound / (k * lam_min))


def state_bound(v_bound: float, k: float, lam_min: float, sigma_min: float) -> float:
    r"""‖ξ(t)‖ ≤ √(2V̄ / min(σ_min, kλ_min)) for ALL t, from the single inequality

    .. math:: \tfrac12\min(\sigma_{min}, k\lambda_{min})\|\xi\|^2 \le
              \tfrac12\sigma_{min}\|\dot X\|^2 + \tfrac12 k\lambda_{min}\|Z\|^2 \le V_{col} \le \bar V.
    """
    return math.sqrt(2.0 * v_bound / min(sigma_min, k * lam_min))


def state_norm(x: np.ndarray, v: list[np.ndarray], target: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    r"""‖ξ(t)‖ = √(‖Z‖² + ‖Ẋ‖²) per sample, shape (T,), in joint space.

    Args:
        x: tracked points x_i = q_i, shape (T, N, m).
        v: per-agent joint velocities, N arrays of shape (T, m).
        target: x*, shape (m,), or x*(t) per sample, shape (T, m).
        offsets: c_i, shape (N, m); z_i = x_i − x* − (c_i − c_1).
    """
    x = np.asarray(x, float)
    off = np.asarray(offsets, float)
    tgt = np.asarray(target, float)
    goal = (tgt[:, None, :] if tgt.ndim == 2 else tgt[None, None, :]) + (off - off[0])[None]
    z2 = np.sum((x - goal) ** 2, axis=(1, 2))
    v2 = sum(np.sum(np.asarray(vi, float) ** 2, axis=1) for vi in v)
    return np.sqrt(z2 + v2)

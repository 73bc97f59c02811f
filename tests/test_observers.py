"""Disturbance observers: decay integral c, the bound η of the simple observer, formulas."""

from __future__ import annotations

import math

import numpy as np
import oracle
import pytest
import scipy.integrate
import scipy.linalg
from helpers import random_spd

from fleet.errors import FleetError
from fleet.mathematics.observers import AdvancedObserver, NoObserver, SimpleObserver, decay_integral


def _norm_integral(L: np.ndarray, horizon: float, n: int = 20001) -> float:
    """∫_0^horizon ||exp(-L t)||_2 dt by Simpson's rule on a fine grid (independent oracle)."""
    t = np.linspace(0.0, horizon, n)
    step = scipy.linalg.expm(-L * (t[1] - t[0]))
    mats = np.empty((n, *L.shape))
    mats[0] = np.eye(len(L))
    for k in range(1, n):  # exp(-L t_k) = exp(-L h)^k
        mats[k] = mats[k - 1] @ step
    vals = np.linalg.norm(mats, 2, axis=(1, 2))
    return float(scipy.integrate.simpson(vals, x=t))


# ------------------------------------------------------------- decay integral
@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_decay_integral_of_spd_matrix_is_inverse_smallest_eigenvalue(rng, n):
    L = random_spd(rng, n)
    assert decay_integral(L) == pytest.approx(1.0 / np.linalg.eigvalsh(L)[0], rel=1e-12)


def test_decay_integral_of_paper_gain():
    assert decay_integral(np.diag([7.0, 7.0])) == pytest.approx(1.0 / 7.0, rel=1e-14)


@pytest.mark.parametrize(("a", "w"), [(2.0, 5.0), (0.5, 1.0)])
def test_decay_integral_of_normal_nonsymmetric_matrix(a, w):
    # L = aI + w J (J a rotation generator) is normal: ||exp(-Lt)|| = exp(-a t), so c = 1/a.
    L = np.array([[a, -w], [w, a]])
    assert decay_integral(L) == pytest.approx(1.0 / a, rel=1e-6)


@pytest.mark.parametrize(
    "L",
    [
        np.array([[2.0, 3.0], [0.0, 1.0]]),  # non-normal, real eigenvalues
        np.array([[1.0, 4.0], [0.0, 1.0]]),  # Jordan-like, strongly non-normal
        np.array([[1.0, 2.0, 0.0], [-1.0, 1.5, 1.0], [0.0, 0.0, 3.0]]),  # complex pair
    ],
)
def test_decay_integral_of_nonsymmetric_matrix_matches_quadrature(L):
    slow = float(np.min(np.linalg.eigvals(L).real))
    c = decay_integral(L)
    assert c == pytest.approx(_norm_integral(L, 40.0 / slow), rel=1e-5)
    # ||exp(-Lt)|| >= spectral radius exp(-λ t), so c >= 1/min Re λ, strictly for non-normal L
    assert c > 1.0 / slow


@pytest.mark.parametrize(
    "L", [np.diag([1.0, 0.0]), np.diag([1.0, -2.0]), np.array([[0.0, 1.0], [-1.0, 0.0]])]
)
def test_decay_integral_rejects_eigenvalues_without_positive_real_part(L):
    with pytest.raises(FleetError, match="positive real part"):
        decay_integral(L)


def test_advanced_observer_ultimate_bound_holds_for_worst_rates(rng):
    """(11)-(12): e(t) = e^{-Lt} e(0) + ∫ e^{-L(t-s)} ḋ(s) ds.

    So with e(0) = 0 and ||ḋ|| <= ω, ||e(t)|| <= c ω for all t.
    """
    L = np.array([[2.0, 3.0], [0.0, 1.0]])
    obs = AdvancedObserver(L)
    omega, h = 1.5, 0.01
    Phi = scipy.linalg.expm(-L * h)
    G = np.linalg.solve(L, np.eye(2) - Phi)  # ∫_0^h e^{-Ls} ds
    # ḋ piecewise constant of norm ω: random directions, and the direction that
    # maximises the growth of ||e|| (ḋ along e^{-L h}-adjusted e), which nearly attains c ω.
    worst = 0.0
    for mode in ("random", "greedy"):
        e = np.zeros(2)
        for _ in range(4000):
            if mode == "random" or not np.any(e):
                u = rng.normal(size=2)
            else:
                u = G.T @ (Phi @ e)
            ddot = omega * u / np.linalg.norm(u)
            e = Phi @ e + G @ ddot
            worst = max(worst, float(np.linalg.norm(e)))
    assert worst <= obs.ultimate_bound(omega) * (1 + 1e-9)
    assert obs.ultimate_bound(omega) == pytest.approx(obs.c * omega)


# ---------------------------------------------------------- simple observer η
def _worst_error_sequence(E0, J, T, rate, jumps, aligned=True, rng=None):
    """||e|| just after each jump: decay by exp(-rate T) between jumps, then a jump of size <= J."""
    rho = math.exp(-rate * T)
    e = np.array([E0, 0.0])
    peak = E0
    for _ in range(jumps):
        e = rho * e
        if aligned:  # the jump adds J along e: the worst case
            d = e / np.linalg.norm(e) if np.any(e) else np.array([1.0, 0.0])
            e = e + J * d
        else:
            u = rng.normal(size=2)
            e = e + J * rng.random() * u / np.linalg.norm(u)
        peak = max(peak, float(np.linalg.norm(e)))
    return peak


@pytest.mark.parametrize(("E0", "J"), [(11.3, 8.5), (1.0, 6.0), (0.0, 2.0), (5.0, 0.1)])
@pytest.mark.parametrize("T", [0.05, 0.2, 1.0])
def test_simple_observer_eta_bounds_the_error_for_all_time(rng, E0, J, T):
    obs = SimpleObserver(20.0)
    sigma = 1.7
    eta = obs.eta(E0, J, T, sigma)
    rate = obs.error_rate_scale(sigma)
    assert rate == pytest.approx(20.0 / 1.7)
    worst = _worst_error_sequence(E0, J, T, rate, 500)
    assert worst <= eta * (1 + 1e-12)
    assert _worst_error_sequence(E0, J, T, rate, 500, aligned=False, rng=rng) <= eta
    # tight when jumps dominate: the aligned sequence tends to J / (1 - ρ)
    rho = math.exp(-rate * T)
    if J >= E0:
        assert worst == pytest.approx(J / (1 - rho), rel=1e-6)
        assert eta == pytest.approx(J / (1 - rho))


def test_simple_observer_eta_without_jumps_is_the_initial_bound():
    obs = SimpleObserver(5.0)
    assert obs.eta(3.0, 0.0, 1.0, 1.0) == 3.0
    assert obs.eta(3.0, 2.0, math.inf, 1.0) == 3.0


def test_simple_observer_eta_refuses_arbitrarily_close_jumps():
    # Two pulse trains with different periods: no positive time between jumps, no finite η.
    with pytest.raises(FleetError, match="eta"):
        SimpleObserver(5.0).eta(3.0, 2.0, 0.0, 1.0)


# ------------------------------------------------------------------- formulas
@pytest.mark.parametrize("s", [0.0, -1.0, math.nan, math.inf])
def test_simple_observer_rejects_bad_gain(s):
    with pytest.raises(FleetError, match="positive"):
        SimpleObserver(s)


def test_simple_observer_p_is_gain_times_velocity(rng):
    v = rng.normal(size=3)
    np.testing.assert_array_equal(oracle.observer_p(SimpleObserver(4.0), rng.normal(size=3), v), 4.0 * v)
    np.testing.assert_array_equal(oracle.observer_p(NoObserver(), None, v, None), np.zeros(3))


def test_advanced_observer_validates_and_freezes_L():
    with pytest.raises(FleetError, match="square"):
        AdvancedObserver(np.ones((2, 3)))
    with pytest.raises(FleetError, match="square"):
        AdvancedObserver(np.array([[1.0, np.nan], [0.0, 1.0]]))
    with pytest.raises(FleetError, match="identity"):
        AdvancedObserver(np.eye(2), r_design="q")
    with pytest.raises(FleetError, match="positive real part"):
        AdvancedObserver(-np.eye(2))
    obs = AdvancedObserver(np.diag([7.0, 3.0]))
    assert obs.c == pytest.approx(1.0 / 3.0)
    with pytest.raises(ValueError):
        obs.L[0, 0] = 1.0


@pytest.mark.parametrize("r_design", ["identity", "zero"])
def test_advanced_observer_formulas(rng, r_design):
    """p = L M q̇ + r(q) (9) and δ̇ of (10) with gravity:

    δ̇ = −Lδ − (L ∂(Mq̇)/∂q + ∂r/∂q) q̇ + L(Cq̇ + g − p − τ).
    """
    n = 3
    L = random_spd(rng, n) + rng.normal(size=(n, n)) * 0.1
    obs = AdvancedObserver(L, r_design)
    q, v, delta, tau, nle = (rng.normal(size=n) for _ in range(5))
    M = random_spd(rng, n)
    K = rng.normal(size=(n, n))
    Mv = M @ v
    r_q, dr = (q, np.eye(n)) if r_design == "identity" else (np.zeros(n), np.zeros((n, n)))
    p = L @ Mv + r_q
    np.testing.assert_allclose(oracle.observer_p(obs, q, v, Mv), p, rtol=1e-13, atol=1e-13)
    expected = -L @ delta - (L @ K + dr) @ v + L @ (nle - p - tau)
    np.testing.assert_allclose(
        oracle.advanced_delta_rate(obs, q, v, delta, tau, nle, Mv, K), expected, rtol=1e-12, atol=1e-12
    )

"""The control law's pieces: formation energy and gradient, robust term (the oracle's), gains."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import random_connected_edges
from oracle import formation_gradient, robust_term

from fleet.controller.gains import ControlGains
from fleet.errors import FleetError
from fleet.mathematics.formation import formation_energy, formation_error
from fleet.mathematics.graph import CommunicationGraph


def _fleet(rng, n, m):
    names = [f"a{i}" for i in range(n)]
    graph = CommunicationGraph(tuple(names), tuple(random_connected_edges(rng, n)))
    X = rng.normal(scale=3.0, size=(n, m))
    target = rng.normal(size=m)
    offsets = rng.normal(size=(n, m))
    return graph, X, target, offsets


@pytest.mark.parametrize(("n", "m"), [(1, 2), (2, 2), (4, 2), (5, 3), (7, 3)])
def test_formation_gradient_is_gradient_of_formation_energy(rng, n, m):
    graph, X, target, offsets = _fleet(rng, n, m)
    k = 3.7
    G = formation_gradient(X, target, offsets, graph.laplacian(), k)
    assert G.shape == (n, m)
    h = 1e-5
    fd = np.zeros_like(X)
    for i in range(n):
        for c in range(m):
            Xp, Xm = X.copy(), X.copy()
            Xp[i, c] += h
            Xm[i, c] -= h
            fd[i, c] = (
                formation_energy(Xp, target, offsets, graph.edges, k)
                - formation_energy(Xm, target, offsets, graph.edges, k)
            ) / (2 * h)
    np.testing.assert_allclose(G, fd, rtol=1e-7, atol=1e-7)


@pytest.mark.parametrize(("n", "m"), [(3, 2), (6, 3)])
def test_formation_terms_match_connection_matrix(rng, n, m):
    """Without offsets: energy ½k||SX − E*||², gradient k Sᵀ(SX − E*) (the paper's kSᵀSX, (15))."""
    graph, X, target, _ = _fleet(rng, n, m)
    zero = np.zeros((n, m))
    S = graph.connection_matrix(m)
    goal = np.zeros(S.shape[0])
    goal[:m] = target
    res = S @ X.ravel() - goal
    k = 2.5
    assert formation_energy(X, target, zero, graph.edges, k) == pytest.approx(
        0.5 * k * res @ res, rel=1e-12
    )
    np.testing.assert_allclose(
        formation_gradient(X, target, zero, graph.laplacian(), k).ravel(),
        k * S.T @ res,
        rtol=1e-12,
        atol=1e-12,
    )
    assert formation_error(X, target, zero, graph.edges) == pytest.approx(
        np.linalg.norm(res), rel=1e-12
    )


def test_formation_gradient_sums_to_master_term(rng):
    """Σ_i of the formation forces is k(x_1 − x*): neighbour terms cancel pairwise."""
    graph, X, target, offsets = _fleet(rng, 6, 2)
    G = formation_gradient(X, target, offsets, graph.laplacian(), 4.0)
    np.testing.assert_allclose(G.sum(axis=0), 4.0 * (X[0] - target), rtol=1e-12, atol=1e-12)


def test_formation_at_goal_has_zero_energy_and_gradient(rng):
    graph, _, target, offsets = _fleet(rng, 5, 3)
    X = offsets - offsets[0] + target  # master at x*, every edge keeps its offset difference
    assert formation_energy(X, target, offsets, graph.edges, 5.0) == pytest.approx(0.0, abs=1e-20)
    np.testing.assert_allclose(
        formation_gradient(X, target, offsets, graph.laplacian(), 5.0), 0.0, atol=1e-12
    )
    assert formation_error(X, target, offsets, graph.edges) == pytest.approx(0.0, abs=1e-10)


# --------------------------------------------------------------- robust term
@pytest.mark.parametrize("eps", [0.0, 1e-3, 0.5])
def test_robust_term_is_zero_at_rest(eps):
    np.testing.assert_array_equal(robust_term(np.zeros(3), 2.0, eps), np.zeros(3))


@pytest.mark.parametrize("eps", [0.0, 0.1])
def test_robust_term_has_norm_rho_outside_boundary_layer(rng, eps):
    rho = 2.5
    for _ in range(50):
        v = rng.normal(size=4) * rng.choice([1e-6, 1e-2, 1.0, 100.0])
        if np.linalg.norm(v) < eps:
            continue
        out = robust_term(v, rho, eps)
        assert np.linalg.norm(out) == pytest.approx(rho, rel=1e-12)
        # along q̇: q̇ᵀ p = ρ||q̇||, the term that cancels ||q̇|| ||e|| in (19)
        assert out @ v == pytest.approx(rho * np.linalg.norm(v), rel=1e-12)


def test_robust_term_inside_boundary_layer_is_linear_and_continuous(rng):
    rho, eps = 3.0, 0.2
    u = rng.normal(size=2)
    u /= np.linalg.norm(u)
    for s in (1e-9, 0.05, 0.1999):
        np.testing.assert_allclose(robust_term(s * u, rho, eps), rho * s * u / eps, rtol=1e-12)
    inside, outside = (
        robust_term((eps - 1e-9) * u, rho, eps),
        robust_term((eps + 1e-9) * u, rho, eps),
    )
    np.testing.assert_allclose(inside, outside, atol=1e-7)
    assert np.linalg.norm(robust_term(0.5 * eps * u, rho, eps)) < rho


def test_robust_term_with_zero_gain_is_zero(rng):
    np.testing.assert_array_equal(robust_term(rng.normal(size=3), 0.0, 0.0), np.zeros(3))


# --------------------------------------------------------------------- gains
@pytest.mark.parametrize(
    "kwargs",
    [
        {"b": 0.0, "k": 1.0},
        {"b": -1.0, "k": 1.0},
        {"b": 1.0, "k": 0.0},
        {"b": 1.0, "k": math.nan},
        {"b": math.inf, "k": 1.0},
        {"b": 1.0, "k": 1.0, "boundary_layer": -0.1},
        {"b": 1.0, "k": 1.0, "boundary_layer": math.nan},
    ],
)
def test_control_gains_reject_bad_values(kwargs):
    with pytest.raises(FleetError):
        ControlGains(**kwargs)


def test_control_gains_accept_positive_values():
    g = ControlGains(b=10, k=2.5, boundary_layer=0.01)
    assert (g.b, g.k, g.boundary_layer, g.gravity_compensation, g.torque_limits) == (
        10,
        2.5,
        0.01,
        True,
        False,
    )

"""Avoidance functions (2): values, gradients, bound (22), pair search and forces."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.errors import FleetError
from fleet.mathematics import avoidance as av

RADII = [(15.0, 10.0), (1.0, 0.2), (0.3, 0.25), (2.0, 1.9)]


def value_at(xi: np.ndarray, xj: np.ndarray, R: float, r: float) -> float:
    d = xi - xj
    return float(av.pair_value(d @ d, R, r))


def points_in_ring(rng, R, r, m):
    """A pair (xi, xj) at a random distance in (r, R) and random direction."""
    u = rng.standard_normal(m)
    d = rng.uniform(r + 0.05 * (R - r), R - 0.05 * (R - r))
    xj = rng.standard_normal(m)
    return xj + d * u / np.linalg.norm(u), xj


@pytest.mark.parametrize(("R", "r"), RADII)
@pytest.mark.parametrize("m", [2, 3])
def test_gradient_matches_central_differences(rng, R, r, m):
    for _ in range(10):
        xi, xj = points_in_ring(rng, R, r, m)
        diff = xi - xj
        grad = av.pair_gradient_coefficient(diff @ diff, R, r) * diff
        h = 1e-6 * (R - r)
        fd = np.array(
            [
                (value_at(xi + h * e, xj, R, r) - value_at(xi - h * e, xj, R, r)) / (2 * h)
                for e in np.eye(m)
            ]
        )
        np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-9 * np.abs(fd).max())
        assert grad @ diff < 0  # -dV/dx_i pushes i away from j


@pytest.mark.parametrize(("R", "r"), RADII)
def test_value_blows_up_at_r_and_vanishes_beyond_R(R, r):
    d = r + np.geomspace(1e-9, 1.0, 400) * (R - r)  # from just above r up to R
    v = av.pair_value(d**2, R, r)
    assert np.all(np.diff(v) < 0)  # strictly decreasing in d on (r, R)
    assert v[0] > 1e12 and v[-1] == 0.0
    beyond = np.array([R, 1.0001 * R, 2 * R, 1e6 * R]) ** 2
    np.testing.assert_array_equal(av.pair_value(beyond, R, r), 0.0)
    np.testing.assert_array_equal(av.pair_gradient_coefficient(beyond, R, r), 0.0)
    inside = np.array([0.0, 0.5 * r, r]) ** 2
    assert np.all(np.isinf(av.pair_value(inside, R, r)))
    c_inside = av.pair_gradient_coefficient(inside, R, r)  # clamped at d² = r²(1 + 1e-9): finite, repulsive
    c_clamp = 4.0 * (R * R - r * r) * (r * r * (1 + 1e-9) - R * R) / (r * r * 1e-9) ** 3
    assert np.all(np.isfinite(c_inside)) and np.all(c_inside < 0)
    np.testing.assert_allclose(c_inside, c_clamp, rtol=1e-6)  # the clamp's q = r²·1e-9 is rounded


@pytest.mark.parametrize(("R", "r"), RADII)
@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.8])
def test_gradient_bound_holds_and_is_nearly_attained(R, r, fraction):
    r_bar = r + fraction * (R - r)
    g = av.gradient_bound(R, r, r_bar)
    d = np.linspace(r_bar, R, 20001)
    norm = np.abs(av.pair_gradient_coefficient(d**2, R, r)) * d
    assert norm.max() <= g
    # the maximum sits at d = r_bar and is g r_bar / R: the bound is tight up to R / r_bar
    np.testing.assert_allclose(norm.max(), g * r_bar / R, rtol=1e-12)
    assert norm.max() >= g * r / R


def test_gradient_bound_rejects_r_bar_outside_the_ring():
    for r_bar in (10.0, 15.0, 20.0, float("nan")):
        with pytest.raises(FleetError, match="r_bar must lie strictly between"):
            av.gradient_bound(15.0, 10.0, r_bar)
    for R, r in ((10.0, 10.0), (5.0, 10.0), (15.0, 0.0), (float("inf"), 1.0)):
        with pytest.raises(FleetError, match="R > r > 0"):
            av.pair_value(1.0, R, r)


def naive_pairs(points, R, owner, allowed):
    out = set()
    for p in range(len(points)):
        for q in range(p + 1, len(points)):
            if owner[p] == owner[q] or not allowed[owner[p], owner[q]]:
                continue
            if np.linalg.norm(points[p] - points[q]) < R:
                out.add((p, q))
    return out


def random_cloud(rng, n_agents, per_agent, m, R):
    owner = np.repeat(np.arange(n_agents), per_agent)
    side = len(owner) ** (1.0 / m) * R  # a few neighbours within R each
    points = rng.uniform(0.0, side, (len(owner), m))
    allowed = rng.random((n_agents, n_agents)) < 0.6
    allowed = allowed | allowed.T
    return points, owner, allowed


@pytest.mark.parametrize("m", [2, 3])
def test_brute_and_kdtree_find_the_same_pairs(rng, m):
    for n_agents, per_agent in ((5, 1), (20, 2), (90, 3)):
        pts, owner, allowed = random_cloud(rng, n_agents, per_agent, m, R=1.0)
        expected = naive_pairs(pts, 1.0, owner, allowed)
        assert expected  # the clouds are dense enough to have pairs
        for method in ("brute", "kdtree", "auto"):
            i, j = av.close_pairs(pts, 1.0, owner=owner, allowed=allowed, method=method)
            assert np.all(i < j)
            assert set(zip(i.tolist(), j.tolist(), strict=True)) == expected
            assert len(i) == len(expected)
        i, j = av.close_pairs(pts, 1.0, method="kdtree")
        bi, bj = av.close_pairs(pts, 1.0, method="brute")
        assert set(zip(i.tolist(), j.tolist(), strict=True)) == set(
            zip(bi.tolist(), bj.tolist(), strict=True)
        )


def test_pairs_without_owner_use_point_indices_for_allowed():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    allowed = np.ones((3, 3), bool)
    allowed[0, 1] = allowed[1, 0] = False
    i, j = av.close_pairs(pts, 1.5, allowed=allowed)
    assert list(zip(i.tolist(), j.tolist(), strict=True)) == [(1, 2)]
    i, j = av.close_pairs(pts, 1.5, owner=np.array([0, 0, 1]))
    assert list(zip(i.tolist(), j.tolist(), strict=True)) == [(1, 2)]


@pytest.mark.parametrize("n_agents", [4, 40])
def test_forces_are_sums_of_pair_gradients_and_obey_newton(rng, n_agents):
    R, r = 1.0, 0.4
    pts, owner, allowed = random_cloud(rng, n_agents, 2, 2, R)
    pts = spread_out(rng, pts, owner, r)
    naive = np.zeros_like(pts)
    for p, q in naive_pairs(pts, R, owner, allowed):
        diff = pts[p] - pts[q]
        grad = 4 * (R**2 - r**2) * (diff @ diff - R**2) / (diff @ diff - r**2) ** 3 * diff
        naive[p] += grad
        naive[q] -= grad
    forces = av.avoidance_forces(pts, R, r, owner=owner, allowed=allowed)
    np.testing.assert_allclose(forces, naive, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(forces.sum(axis=0), 0.0, atol=1e-9 * np.abs(forces).max())
    pairs = av.close_pairs(pts, R, owner=owner, allowed=allowed)
    np.testing.assert_allclose(av.avoidance_forces(pts, R, r, pairs=pairs), forces)


def spread_out(rng, pts, owner, r):
    """Resample points until no two points of different owners are within r."""
    pts = pts.copy()
    while True:
        d, p, q = av.min_pair_distance(pts, owner=owner)
        if d > r * 1.01:
            return pts
        pts[q] = rng.uniform(pts.min(), pts.max(), pts.shape[1])


def test_pair_forces_are_opposite_and_repulsive():
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 12.0, 5.0]])  # 13 apart, R = 15, r = 10
    f = av.avoidance_forces(pts, 15.0, 10.0)
    np.testing.assert_allclose(f[0], -f[1])
    assert f[0] @ (pts[0] - pts[1]) < 0  # gradient points towards j, -gradient away
    np.testing.assert_array_equal(av.avoidance_forces(pts, 12.0, 10.0), 0.0)  # beyond R


def test_forces_within_r_are_finite_and_push_apart():
    """d <= r: the clamped coefficient (one decision, mathematics.avoidance_kernel): −∂V/∂x points apart."""
    pts = np.array([[0.0, 0.0], [5.0, 0.0], [100.0, 0.0]])
    f = av.avoidance_forces(pts, 15.0, 10.0)
    assert np.all(np.isfinite(f)) and np.all(f[2] == 0.0)
    assert -f[0] @ (pts[0] - pts[1]) > 0 and -f[1] @ (pts[1] - pts[0]) > 0


def test_potential_is_the_sum_of_pair_values(rng):
    R, r = 1.0, 0.3
    pts, owner, allowed = random_cloud(rng, 30, 1, 2, R)
    pts = spread_out(rng, pts, owner, r)
    expected = 0.0
    for p in range(len(pts)):
        for q in range(p + 1, len(pts)):
            diff = pts[p] - pts[q]
            expected += float(av.pair_value(diff @ diff, R, r))
    assert expected > 0.0
    assert av.avoidance_potential(pts, R, r) == pytest.approx(expected, rel=1e-12)
    collided = np.vstack([pts, pts[:1] + 0.1 * r])
    assert av.avoidance_potential(collided, R, r) == np.inf


@pytest.mark.parametrize("per_agent", [1, 3])
def test_min_pair_distance_matches_naive(rng, per_agent):
    for n_agents in (3, 12, 60):  # brute and k-d tree paths
        pts, owner, _ = random_cloud(rng, n_agents, per_agent, 3, 1.0)
        best = (np.inf, -1, -1)
        for p in range(len(pts)):
            for q in range(p + 1, len(pts)):
                if owner[p] != owner[q]:
                    best = min(best, (float(np.linalg.norm(pts[p] - pts[q])), p, q))
        d, p, q = av.min_pair_distance(pts, owner=owner)
        assert d == pytest.approx(best[0], rel=1e-12) and (p, q) == best[1:]
    assert av.min_pair_distance(np.zeros((3, 2)), owner=np.zeros(3, int)) == (np.inf, -1, -1)
    assert av.min_pair_distance(np.zeros((1, 2))) == (np.inf, -1, -1)


def test_bad_inputs_name_the_problem():
    pts = np.zeros((4, 2))
    with pytest.raises(FleetError, match="unknown pair search method 'octree'"):
        av.close_pairs(pts, 1.0, method="octree")
    with pytest.raises(FleetError, match="owner must be 4 non-negative integer"):
        av.close_pairs(pts, 1.0, owner=np.zeros(3, int))
    with pytest.raises(FleetError, match="allowed must be a square boolean mask"):
        av.close_pairs(pts, 1.0, owner=np.arange(4), allowed=np.ones((2, 2), bool))
    with pytest.raises(FleetError, match=r"shape \(P, m\)"):
        av.avoidance_forces(np.zeros(4), 15.0, 10.0)


def _distances(R: float, r: float) -> np.ndarray:
    """d < r (and overlap 0), d = r, r < d < R (near r, middle, near R), d = R, d > R [m]."""
    return np.array([0.0, 0.5 * r, r, r * (1 + 1e-12), r * (1 + 1e-6), 0.5 * (r + R), 0.999 * R, R, 1.5 * R])


@pytest.mark.parametrize(("R", "r"), [(15.0, 10.0), (0.3, 0.1)])
def test_every_caller_of_the_avoidance_coefficient_agrees(R, r):
    """One implementation of (2)'s coefficient and one decision for d <= r: the compiled scalar
    (called from Python), the array function, the forces, the controller's point kernel (through a
    FleetLaw) and the body paths give the same numbers at d < r, d = r, r < d < R and d >= R."""
    from helpers import point_mass_fleet, scenario

    from fleet.bodies.avoidance import _potential_and_coefficient
    from fleet.controller.law import FleetLaw
    from fleet.io.fleet_spec import build_fleet_spec
    from fleet.mathematics import avoidance_kernel as ak

    d = _distances(R, r)
    R2, r2 = R * R, r * r
    scalar = np.array([ak.coefficient(x * x, R2, r2) for x in d])
    assert np.all(np.isfinite(scalar)) and np.all(scalar[d < R] < 0) and np.all(scalar[d >= R] == 0)
    assert scalar[0] == scalar[1] == scalar[2] == ak.coefficient(r2 * (1 + ak.CLAMP), R2, r2)  # the clamp
    np.testing.assert_array_equal(av.pair_gradient_coefficient(d**2, R, r), scalar)
    V = np.array([ak.potential(x * x, R2, r2) for x in d])
    assert np.all(np.isinf(V[d <= r])) and np.all(np.isfinite(V[d > r])) and np.all(V[d >= R] == 0)
    np.testing.assert_array_equal(av.pair_value(d**2, R, r), V)
    # the array forces of two points
    for x, c in zip(d, scalar, strict=True):
        pts = np.array([[0.0, 0.0], [x, 0.0]])
        np.testing.assert_array_equal(av.avoidance_forces(pts, R, r)[0], [c * -x, 0.0])
    # the body paths' V and c (d <= r covers overlaps, d < 0) and their distance along n
    Vb, cb = _potential_and_coefficient(np.array([-0.1 * r, *d]), np.full(len(d) + 1, R), np.full(len(d) + 1, r))
    np.testing.assert_array_equal(cb, [scalar[0], *scalar])
    np.testing.assert_array_equal(Vb, [np.inf, *V])
    fd = av.force_distance(np.array([-0.1 * r, *d]), r)
    assert np.all(fd > r) and np.all(fd[1:][d > r * np.sqrt(1 + ak.CLAMP)] == d[d > r * np.sqrt(1 + ak.CLAMP)])
    # the controller's point kernel: 2 point masses, no observer, v = 0, target 0, offsets 0, k, κ = 1:
    # τ_0 = −k (2 x_0 − x_1) − κ c (x_0 − x_1)
    k = 2.0
    raw = point_mass_fleet([[0.0, 0.0], [2.0 * R, 0.0]], R=R, r=r, k=k, b=1.0, observer={"type": "none"})
    spec, _ = build_fleet_spec(scenario(raw))
    law = FleetLaw(spec)
    for x, c in zip(d, scalar, strict=True):
        q = [np.array([0.0, 0.0]), np.array([x, 0.0])]
        law.load_agents(q, [np.zeros(2), np.zeros(2)])
        law.measure()
        law.torques(count=False)
        tau0 = law.tau[0]
        assert np.all(np.isfinite(tau0))
        np.testing.assert_allclose(tau0, -k * (2 * q[0] - q[1]) - c * (q[0] - q[1]), rtol=1e-12, atol=1e-12)


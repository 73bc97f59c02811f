"""The certified σ_min of fleet/mathematics/sigma_min.py: the pivot test against eigenvalues, boxes against
the configurations inside them, and the search against random configurations (and a raised bound caught)."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

import fleet
from fleet.mathematics import sigma_min as sm

WRIST = ["wrist_2_joint", "wrist_3_joint"]


@functools.cache
def _robot(name: str, locked: tuple[str, ...] = (), armature: float = 0.0):
    return fleet.Robot.load(name, locked_joints=list(locked), armature=armature)


@functools.cache
def _search(name: str, locked: tuple[str, ...] = ()):
    """One search per robot and test process (the 3-joint UR5 takes ~0.1 s)."""
    return sm.certify_sigma_min(_robot(name, locked).model, factor=0.95, max_boxes=5000)


def _lambda_min(rb, tree, angles: np.ndarray) -> np.ndarray:
    q0 = pin.neutral(rb.model)
    return np.array([np.linalg.eigvalsh(rb.mass_matrix(sm._configuration(rb.model, q0, tree.angles, x)))[0]
                     for x in angles])


@pytest.mark.parametrize("name,armature", [("ur5", 0.0), ("ur5", 0.01), ("kinova", 0.0)])
def test_the_pivot_test_at_a_point_is_exactly_the_eigenvalue_test(name, armature):
    # zero-width boxes: D_i > 0 for every i ⟺ λ_min(M(q)) > t (the pivots of M − tI, armature included)
    rb = _robot(name, (), armature)
    tree = sm.Tree.from_model(rb.model)
    rng = np.random.default_rng(3)
    x = rng.uniform(tree.lower, tree.upper, (40, len(tree.angles)))
    lam = _lambda_min(rb, tree, x)
    zero = np.zeros_like(x)
    assert all(sm.pivots_positive(tree, x[i:i + 1], zero[i:i + 1], 0.999 * lam[i])[0] for i in range(40))
    assert not any(sm.pivots_positive(tree, x[i:i + 1], zero[i:i + 1], 1.001 * lam[i])[0] for i in range(40))


def test_a_box_that_passes_holds_at_every_configuration_inside_it():
    rb = _robot("ur5")
    tree = sm.Tree.from_model(rb.model)
    rng = np.random.default_rng(4)
    centre = rng.uniform(-np.pi, np.pi, (60, 5))
    half = np.tile([0.06, 0.12, 0.4, 0.4, 1.0], (60, 1))
    t = 0.0150
    passed = sm.pivots_positive(tree, centre, half, t)
    assert 20 <= passed.sum() < 60  # the test is not trivial either way
    inside = centre[passed][:, None] + half[passed][:, None] * rng.uniform(-1, 1, (passed.sum(), 8, 5))
    assert _lambda_min(rb, tree, inside.reshape(-1, 5)).min() > t


def test_the_rotation_loss_bounds_every_rotation_within_the_half_width():
    # Rot(δ)ᵀLRot(δ) − L ⪰ −E(L, w) for |δ| ≤ w, with L an articulated inertia (indefinite)
    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 6))
    L = A @ A.T - 0.5 * np.eye(6)
    axis = np.array([0.0, 1.0, 0.0])
    for w in (0.05, 0.4, 2.0):
        E = sm._rotation_loss(L[None], axis, np.array([w]))[0]
        for d in rng.uniform(-w, w, 20):
            R = sm._rot(axis, np.array([d]))[0]
            assert np.linalg.eigvalsh(R.T @ L @ R - L + E)[0] >= -1e-12


@pytest.mark.parametrize("name,locked", [("two_link_arm", ()), ("ur5", ("wrist_1_joint", *WRIST)),
                                         ("ur5", ("elbow_joint",))])
def test_certified_sigma_min_is_below_lambda_min_and_near_the_attained_minimum(name, locked):
    rb = _robot(name, locked)
    res = _search(name, locked)
    rng = np.random.default_rng(6)
    eig = np.array([np.linalg.eigvalsh(rb.mass_matrix(rb.random_configuration(rng)))[0] for _ in range(300)])
    assert res.bound is not None and 0 < res.bound <= eig.min()
    # 0.95 × a value M attains, and that value is within 1 % of the sampled minimum
    assert res.bound == pytest.approx(0.95 * res.attained) and res.attained <= 1.01 * eig.min()
    # a bound raised by 10 % is caught by the same check (it exceeds a sampled eigenvalue)
    assert not 1.1 * res.bound <= eig.min()


def test_the_search_cannot_prove_a_level_above_an_attained_value():
    # factor 1.02: the box holding the attained minimum never passes, so no bound comes out
    res = sm.certify_sigma_min(_robot("two_link_arm").model, factor=1.02, max_boxes=2000)
    assert res.bound is None and res.boxes > 2000


def test_the_search_stops_at_its_budget_and_says_so():
    res = sm.certify_sigma_min(_robot("kinova").model, max_boxes=300)
    assert res.bound is None and res.boxes > 300 and res.attained > 0


@pytest.mark.slow
def test_the_six_joint_ur5_is_certified_near_its_sampled_minimum():
    rb = _robot("ur5")
    res = sm.certify_sigma_min(rb.model, factor=0.95, max_boxes=20_000)  # ~14 400 boxes, ~4.5 s
    rng = np.random.default_rng(7)
    eig = np.array([np.linalg.eigvalsh(rb.mass_matrix(rb.random_configuration(rng)))[0] for _ in range(500)])
    assert res.bound is not None and res.bound <= eig.min() <= 1.01 * res.attained

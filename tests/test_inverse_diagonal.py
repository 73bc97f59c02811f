"""The certified γ_k ≥ sup_q (M(q)⁻¹)_kk of fleet/mathematics/model_bounds.py (``certified_inverse_diagonal``):
the armature floor 1/(M⁻¹)_kk ≥ a_k against the mass matrix, the levels the search tries and their budgets, and
the arms of demos/mixed_fleet.toml (armature 0.1) certified for the reach certificate."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import fleet.mathematics.sigma_min as sm
from fleet.mathematics.model_bounds import INVERSE_DIAGONAL_FACTORS, LAST_LEVEL_BUDGET, certified_inverse_diagonal
from fleet.robot import Robot


def _sampled_sup(rb, n: int, seed: int) -> np.ndarray:
    """max over n random configurations within ±π of diag(M(q)⁻¹), shape (nv,): what γ must exceed."""
    model, data = rb.model, rb.model.createData()
    rng = np.random.default_rng(seed)
    out = np.zeros(model.nv)
    for _ in range(n):
        q = pin.neutral(model)
        q[:] = rng.uniform(-np.pi, np.pi, model.nq) if model.nq == model.nv else q
        out = np.maximum(out, np.diag(np.linalg.inv(pin.crba(model, data, q))))
    return out


def _recording(monkeypatch, fail=()):
    """Record every (joint, factor, budget) the search is called with; the factors in ``fail`` prove nothing."""
    calls, real = [], sm.certify_inverse_diagonal

    def search(model, k, factor=0.95, max_boxes=20_000, chunk=1024):
        calls.append((k, factor, max_boxes))
        if factor in fail:
            return sm.SigmaMinResult(None, np.inf, max_boxes)
        return real(model, k, factor=factor, max_boxes=max_boxes, chunk=chunk)

    monkeypatch.setattr(sm, "certify_inverse_diagonal", search)
    return calls


def test_a_large_armature_is_the_bound_and_no_search_is_run(monkeypatch):
    """M(q) = M_rigid(q) + diag(a), M_rigid ⪰ 0: 1/(M⁻¹)_kk = min_{x_k=1} xᵀMx ≥ a_k. With a = 2 kg m² on the
    two-link arm no level's target (≤ 0.7 × the attained 1/(M⁻¹)_kk) is above a_k: γ = 1/a, no search."""
    calls = _recording(monkeypatch)
    rb = Robot.load("two_link_arm", armature=2.0)
    gamma = certified_inverse_diagonal(rb)
    sup = _sampled_sup(rb, 500, 1)
    assert calls == [] and np.array_equal(gamma, [0.5, 0.5])
    assert np.all(sup <= gamma) and np.all(gamma <= 1.5 * sup)  # sound and near what M attains


def test_a_small_armature_leaves_the_search_its_levels_and_the_bound_is_sound(monkeypatch):
    calls = _recording(monkeypatch)
    rb = Robot.load("two_link_arm", armature=0.01)
    gamma = certified_inverse_diagonal(rb)
    sup = _sampled_sup(rb, 500, 2)
    assert [c[1] for c in calls] == [INVERSE_DIAGONAL_FACTORS[0]] * 2  # the first level proves both joints
    assert np.all(sup <= gamma) and np.all(gamma < 100.0) and np.all(gamma <= 2.5 * sup)


def test_the_last_level_gets_its_larger_budget_and_a_failed_search_falls_back_to_the_armature(monkeypatch):
    calls = _recording(monkeypatch, fail=INVERSE_DIAGONAL_FACTORS)  # no level proves anything
    rb = Robot.load("two_link_arm", armature=0.01)
    gamma = certified_inverse_diagonal(rb, max_evaluations=1000)
    last = int(1000 * LAST_LEVEL_BUDGET)
    assert calls == [(0, 0.7, 1000), (0, 0.45, last), (1, 0.7, 1000), (1, 0.45, last)]
    assert np.array_equal(gamma, [100.0, 100.0])
    calls.clear()
    assert certified_inverse_diagonal(Robot.load("two_link_arm"), max_evaluations=1000) is None  # nothing to fall on


@pytest.mark.slow
def test_the_mixed_cells_ur5_is_certified_with_the_last_levels_larger_budget():
    """demos/mixed_fleet.toml's UR5 (armature 0.1 on every joint): its shoulder pan (k = 0) needs 21 791 boxes at
    level 0.45 (~17 s, then on disk). The mixed cell's sampled runs themselves (the Panda's and the Kinova's
    σ_min searches give up after their whole budgets, ~25 s more) are measured with `fleet run` in
    docs/guarantees.md, not here: the suite's time."""
    ur5 = Robot.load("ur5", armature=0.1)
    gamma = certified_inverse_diagonal(ur5, 20_000)
    sup = _sampled_sup(ur5, 300, 3)
    assert np.all(sup <= gamma) and gamma[0] < 5.0 and gamma[5] == 10.0


def test_where_sigma_min_is_only_the_armatures_gamma_takes_its_floor_without_a_search(monkeypatch):
    """certified_arm_constants: an agent whose σ_min is its armature (the search gave up, as for the Panda and the
    Kinova) gets γ_k = 1/a_k and no inverse-diagonal search; one whose σ_min was proved above it keeps the search."""
    import types

    import fleet.io.certified_constants as cc
    from fleet.io.sampled import certified_arm_constants

    calls = _recording(monkeypatch)
    agent = types.SimpleNamespace(name="arm", robot=Robot.load("two_link_arm", armature=0.01))
    monkeypatch.setattr(cc, "agent_sigma_min_certified", lambda a: 0.01)  # a σ_min search that gave up
    (c,) = certified_arm_constants([agent], 0.5)
    assert calls == [] and np.array_equal(c.gamma, [100.0, 100.0]) and c.sigma == 0.01 and c.d_sup == 0.5
    assert np.array_equal(certified_inverse_diagonal(agent.robot, search=False), [100.0, 100.0]) and calls == []
    searched = []
    monkeypatch.setattr(cc, "agent_sigma_min_certified", lambda a: 0.02)  # proved above the armature
    monkeypatch.setattr(cc, "agent_inverse_diagonal_certified", lambda a, search=True: searched.append(search) or
                        [50.0, 50.0])
    assert certified_arm_constants([agent], 0.5)[0].gamma.tolist() == [50.0, 50.0] and searched == [True]

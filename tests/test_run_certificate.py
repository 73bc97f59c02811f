"""The sampled controller's certificate along the run (fleet/mathematics/hold_certificate.py,
fleet/controller/run_certificate.py): V_cert bounds V_col at every tick, the reach floor bounds every
distance, a too-small bound is caught by the same check, and the summary reports it."""

from __future__ import annotations

import dataclasses

import numpy as np
import oracle
import pytest
from helpers import point_mass_fleet, scenario

import fleet
import fleet.controller.run_certificate as rc_mod
import fleet.io.sampled as sampled_io
from fleet.errors import FleetError
from fleet.mathematics.hold_certificate import HoldConstants, pair_curvatures, window_bound

H = 0.004  # [s] control period of the seeded runs


def _constants(N: int, n: int, rng) -> HoldConstants:
    M = rng.uniform(0.5, 3.0, N)
    return HoldConstants(M_inv=np.array([np.eye(n) / m for m in M]), sigma_min=M, e_tick=rng.uniform(0, 1, N),
                         omega=rng.uniform(0, 5, N), k=2.0, lam_max=3.0, kappa=1.5, R=3.0, r=1.0)


def test_the_compiled_window_bound_matches_its_numpy_oracle():
    rng = np.random.default_rng(3)
    for _ in range(20):
        N, H = int(rng.integers(2, 6)), int(rng.integers(1, 4))
        c = _constants(N, 2, rng)
        X, V, grad = (rng.normal(scale=s, size=(N, 2)) for s in (2.0, 3.0, 5.0))
        Fs = rng.normal(scale=10.0, size=(H, N, 2))
        fast, slow = window_bound(c, 0.01, X, V, Fs, grad), oracle.window_bound(c, 0.01, X, V, Fs, grad)
        assert fast.pair == slow.pair and np.allclose(fast.reach, slow.reach, rtol=1e-12)
        assert np.allclose(fast.dv_int, slow.dv_int, rtol=1e-12)
        assert fast.potential == pytest.approx(slow.potential, rel=1e-12)
        assert fast.dV == pytest.approx(slow.dV, rel=1e-10) and fast.floor == pytest.approx(slow.floor, rel=1e-12)


def test_pair_curvature_bounds_the_barrier_hessian_by_finite_differences():
    """‖∇²V_ij(y)‖ ≤ the bound at any floor ≤ ‖y‖ (central differences of the kernel's gradient)."""
    from fleet.mathematics.avoidance import pair_gradient_coefficient

    R, r, rng = 3.0, 1.0, np.random.default_rng(0)
    for d in rng.uniform(1.05, 2.99, 40):
        y = d * np.array([np.cos(d * 7), np.sin(d * 7)])
        grad = lambda z: pair_gradient_coefficient(np.array([z @ z]), R, r)[0] * z  # noqa: E731
        Hs = np.array([(grad(y + 1e-6 * e) - grad(y - 1e-6 * e)) / 2e-6 for e in np.eye(2)])
        bound = pair_curvatures(np.array([d, d - 0.01]), R, r)[1]
        assert np.linalg.norm(Hs, 2) <= bound[0] * (1 + 1e-5) <= bound[1]
    assert pair_curvatures(np.array([1.0, 0.5, 3.0, 4.0]), R, r)[1].tolist() == [np.inf, np.inf, 0.0, 0.0]


def _collision_run(record=None, sensing=None):
    """Three point masses thrown at each other at 1/H Hz (the barrier acts hard), record_dt = H: every
    tick is a recorded sample. ``record`` (a list) collects every window's (X, V, Fs, grad, bound)."""
    h = H
    goal = [[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]]
    raw = point_mass_fleet([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]], R=3.0, r=1.0, b=2.0, k=1.0, duration=0.4,
                           dt=h / 4, record_dt=h, simulation={"control_rate": 1.0 / h},
                           observer={"type": "advanced", "L": 5.0, "r": "identity"},
                           disturbance=[{"type": "sine", "amplitude": [0.3, 0.2], "frequency": [2.0, 3.0]}])
    for a, c, v0 in zip(raw["agents"], goal, ([10.0, 1.0], [-12.0, 0.5], [0.5, -12.0]), strict=True):
        a["offset"], a["v0"] = c, v0
    if sensing:
        raw["sensing"] = sensing
    made = []
    orig_cert, orig_bound = sampled_io.run_certificate, rc_mod.window_bound

    def capture(*args):
        made.append(orig_cert(*args))
        return made[-1]

    def bound(c, h, X, V, Fs, grad, e_tick=None, allow=None):
        out = orig_bound(c, h, X, V, Fs, grad, e_tick=e_tick, allow=allow)
        if record is not None:
            record.append((dataclasses.replace(c, e_tick=e_tick), X.copy(), V.copy(), np.array(Fs), grad.copy(), out))
        return out

    sampled_io.run_certificate, rc_mod.window_bound = capture, bound
    try:
        res = fleet.simulate(scenario(raw))
    finally:
        sampled_io.run_certificate, rc_mod.window_bound = orig_cert, orig_bound
    return res, made[0]


def violations(times, v_cert, t, v_col, tol=1e-9) -> np.ndarray:
    """Ticks k where the recorded V_col(t_k) exceeds the certified V_cert,k (the check of both tests)."""
    idx = np.minimum(np.searchsorted(t, np.asarray(times) - 1e-12), len(t) - 1)
    on = np.abs(t[idx] - np.asarray(times)) < 1e-9
    return np.flatnonzero(on & (v_col[idx] > np.asarray(v_cert) + tol * np.maximum(1.0, np.abs(v_col[idx]))))


def test_the_run_certificate_bounds_v_col_and_every_distance_at_every_tick_and_a_wrong_one_is_caught():
    holds: list = []
    res, cert = _collision_run(holds)
    t, v_col, dmin = res.arrays["t"], res.arrays["V_col"], res.arrays["min_distance"]
    rep = res.summary["theory"]["sampled"]["run_certificate"]
    assert rep["holds"] and rep["ticks"] == len(cert.times) >= 100 and len(holds) == len(cert.times)
    assert res.summary["min_distance"] < 1.5  # the barrier acted hard (R = 3, r = 1)
    assert np.allclose(np.asarray(cert.times), t[: len(cert.times)], atol=1e-12)  # every tick is a sample
    assert violations(cert.times, cert.v_cert, t, v_col).size == 0
    # the discrete observer's recursion bounds ‖d_i(t_k) − d̂_i,k‖ at every tick: nothing assumed
    assert rep["observer_bound"].startswith("discrete") and rep["e_tick"] is None
    e_b = np.array(cert.e_ticks)
    assert np.all(res.arrays["e_norm"][: len(e_b)] <= e_b + 1e-12) and np.max(res.arrays["e_norm"]) > 0.5 * e_b.max()
    ob, S, wrong_e = cert.observer, cert.observer.e0.copy(), []  # a wrong recursion: the ι∫(q̇ − q̇_k) input dropped
    for _ in holds:
        wrong_e.append(S.copy())
        S = ob.q * S + ob.smooth
    assert np.any(res.arrays["e_norm"][: len(wrong_e)] > np.array(wrong_e) + 1e-12)
    # every distance at t_{k+1} is above hold k's reach floor (pairs beyond R: above R)
    floors = np.array([min(w[-1].floor, 3.0) for w in holds])
    assert np.all(dmin[1 : len(floors) + 1] >= floors[: len(dmin) - 1] - 1e-12)
    assert rep["reach_floor"] == pytest.approx(floors.min()) and rep["reach_floor"] > 1.0
    gap = np.asarray(cert.v_cert[1:]) - v_col[1 : len(cert.v_cert)]
    assert np.median(gap) < 0.05 * v_col[0]  # not a loose constant: the bound follows V_col
    # a deliberately wrong bound: the continuous law's terms only (no Bregman divergence of Φ, no residual)
    v_wrong = [cert.v_cert[0]]
    for k, (c, X, V, Fs, grad, _) in enumerate(holds[:-1]):
        wrong = dataclasses.replace(c, k=0.0, kappa=0.0, e_tick=np.zeros(3), omega=np.zeros(3))
        v_wrong.append(v_col[k] + window_bound(wrong, H, X, V, Fs, grad).dV)
    assert violations(cert.times, v_wrong, t, v_col).size > 0


def test_with_measurement_and_torque_delays_the_window_bound_still_holds_at_every_tick():
    """[sensing] delay_ticks = 1, torque_delay_ticks = 1 (exact values): each tick's window starts at the
    delayed measurement and runs through the torques actually applied."""
    holds: list = []
    res, cert = _collision_run(holds, sensing={"delay_ticks": 1, "torque_delay_ticks": 1})
    rep = res.summary["theory"]["sampled"]["run_certificate"]
    assert rep["holds"] and (rep["delay_ticks"], rep["torque_delay_ticks"]) == (1, 1)
    assert [len(w[3]) for w in holds[:3]] == [1, 2, 2]  # the window: the holds since the measured tick
    t, v_col = res.arrays["t"], res.arrays["V_col"]
    assert violations(cert.times, cert.v_cert, t, v_col).size == 0
    assert res.summary["min_distance"] >= rep["reach_floor"] > 1.0
    # two ticks of measurement delay at this closing speed: the window's reach no longer keeps r, and the
    # certificate says where instead of claiming the run
    th = _collision_run(sensing={"delay_ticks": 2})[0].summary["theory"]
    late = th["sampled"]["run_certificate"]
    assert not late["holds"] and "reach floor" in late["first_failure"]["reason"]
    names = {c["name"]: c for c in th["conditions"]}
    cond = names["sampled_period_guaranteed"]
    assert not cond["holds"] and "FAILED at tick" in cond["reason"]


def test_the_certificate_refuses_what_it_does_not_cover_and_reports_failures():
    raw = point_mass_fleet([[0.0, 0.0], [20.0, 0.0]], duration=0.1, dt=1e-3)
    spec = fleet.FleetController.from_scenario(scenario(raw)).spec
    with pytest.raises(FleetError, match="period"):
        rc_mod.RunCertificate(spec, 0.0, 0.1, 0.0)
    with pytest.raises(FleetError, match="e_tick"):
        rc_mod.RunCertificate(spec, 0.01, -1.0, 0.0)
    cert = rc_mod.RunCertificate(spec, 0.01, 0.1, 0.0)
    q, v = [np.zeros(2), np.array([20.0, 0.0])], [np.zeros(2), np.zeros(2)]
    cert.start(q, v)
    z = np.zeros((2, 2))
    cert.tick(0.0, q, v, z, z, z, z)
    cert.tick(0.05, q, v, z, z, z, z)  # held 0.05 s > the period 0.01 s
    rep = cert.report()
    assert not rep["holds"] and rep["first_failure"]["tick"] == 1 and "held" in rep["first_failure"]["reason"]
    near = rc_mod.RunCertificate(spec, 0.01, 0.1, 0.0)
    q2 = [np.zeros(2), np.array([10.05, 0.0])]  # r = 10: one hold at 10 units/s can close 0.1
    near.start(q2, v)
    near.tick(0.0, q2, [np.array([5.0, 0.0]), np.array([-5.0, 0.0])], z, z, z, z)
    assert "reach floor" in near.report()["first_failure"]["reason"]


def test_a_controller_on_its_own_loop_carries_the_certificate_like_a_real_arm():
    """No simulator: the caller integrates two point masses exactly under the held torque (d = 0, no
    observer, so e = 0) and feeds the controller; the certificate attached to it bounds the V_col the
    caller computes from the public formulas at every tick."""
    from fleet.mathematics.avoidance import avoidance_potential
    from fleet.mathematics.formation import formation_energy

    h = 0.01
    raw = point_mass_fleet([[0.0, 0.0], [2.5, 0.0]], R=3.0, r=1.0, b=1.0, k=2.0, observer={"type": "none"})
    raw["agents"][1]["offset"] = [2.5, 0.0]
    ctrl = fleet.FleetController.from_scenario(scenario(raw))
    ctrl.certificate = rc_mod.RunCertificate(ctrl.spec, h, 0.0, 0.0)
    spec = ctrl.spec
    M = np.array([a.robot.mass_matrix(a.q0) for a in spec.agents])
    X, V = np.array([[0.0, 0.0], [2.5, 0.0]]), np.array([[4.0, 0.0], [-4.0, 0.0]])
    ctrl.reset(list(X), list(V))
    v_col = []
    for k in range(60):
        tau = np.array(ctrl(k * h, list(X), list(V)))
        v_col.append(0.5 * float(np.einsum("ia,iab,ib->", V, M, V))
                     + formation_energy(X, spec.formation.target, spec.offsets, list(spec.graph.edges), spec.gains.k)
                     + avoidance_potential(X, 3.0, 1.0))
        a = np.linalg.solve(M, tau[..., None])[..., 0]  # constant over the hold: exact
        X, V = X + h * V + 0.5 * h * h * a, V + h * a
    cert = ctrl.certificate
    assert cert.report()["holds"] and min(np.linalg.norm(np.diff(X, axis=0)), cert.floor) > 1.0
    assert np.all(np.array(v_col) <= np.array(cert.v_cert) + 1e-9) and cert.floor < 2.0  # the barrier acted

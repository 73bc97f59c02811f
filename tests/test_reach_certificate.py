"""The reach certificate of the sampled controller on arms (fleet/mathematics/reach_bound.py,
fleet/controller/reach_certificate.py) and the certified model constants it stands on
(fleet/mathematics/model_bounds.py: point levers, the gravity Jacobian; fleet/mathematics/sigma_min.py:
sup (M⁻¹)_kk): each bound against what the dynamics really do, a deliberately wrong bound caught by the
same check, and the shipped UR5 demo guaranteed at 1 kHz."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from helpers import DEMOS

import fleet
import fleet.io.sampled as sampled_io
from fleet.mathematics.model_bounds import certified_inverse_diagonal, gravity_jacobian_bound, point_levers
from fleet.mathematics.reach_bound import ArmConstants, joint_travel
from fleet.mathematics.sigma_min import certify_inverse_diagonal, certify_sigma_min
from fleet.robot import Robot


def _angles(model, rng) -> np.ndarray:
    """A configuration within the limits (double_pendulum-style [0, 0] limits: ±π)."""
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    ok = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    return np.where(ok, rng.uniform(np.where(ok, lo, -np.pi), np.where(ok, hi, np.pi)), rng.uniform(-np.pi, np.pi))


@pytest.mark.parametrize("name", ["ur5", "panda", "two_link_arm"])
def test_the_gravity_jacobian_bound_holds_at_random_configurations_and_is_not_vacuous(name):
    model = Robot.load(name).model
    data = model.createData()
    L = gravity_jacobian_bound(model)
    rng = np.random.default_rng(1)
    worst = max(np.linalg.norm(pin.computeGeneralizedGravityDerivatives(model, data, _angles(model, rng)), 2)
                for _ in range(200))
    assert worst <= L <= 4.0 * worst  # sound, and within a small factor of what is attained


def test_point_levers_bound_every_frames_motion_along_straight_joint_paths():
    model = Robot.load("ur5").model
    data = model.createData()
    rng = np.random.default_rng(2)
    frames = [f for f in range(model.nframes) if model.frames[f].parentJoint > 0]
    for _ in range(200):
        f = int(rng.choice(frames))
        fr = model.frames[f]
        ell = point_levers(model, fr.parentJoint, float(np.linalg.norm(fr.placement.translation)))
        q0 = _angles(model, rng)
        q1 = q0 + rng.normal(scale=0.05, size=model.nq)
        p = []
        for q in (q0, q1):
            pin.framesForwardKinematics(model, data, q)
            p.append(data.oMf[f].translation.copy())
        assert np.linalg.norm(p[1] - p[0]) <= ell @ np.abs(q1 - q0) + 1e-12  # straight path: ∫|q̇_k| = |Δq_k|
    # a point beyond the frame (ρ larger than its offset) needs the larger levers
    assert np.all(point_levers(model, 6, 0.3) >= point_levers(model, 6, 0.1))


def test_the_inverse_diagonal_search_proves_a_bound_the_mass_matrix_keeps():
    rb = Robot.load("two_link_arm")
    model, data = rb.model, rb.model.createData()
    gamma = certified_inverse_diagonal(rb)
    rng = np.random.default_rng(3)
    attained = np.zeros(model.nv)
    for _ in range(500):
        Minv = np.linalg.inv(pin.crba(model, data, _angles(model, rng)))
        attained = np.maximum(attained, np.diag(Minv))
    assert np.all(attained <= gamma) and np.all(gamma <= 2.5 * attained)
    # a level above what M attains is never proved: the search stops at its budget
    res = certify_inverse_diagonal(model, 0, factor=1.05, max_boxes=2000)
    assert res.bound is None and res.attained <= 1.0 / attained[0] + 1e-12


def _true_window(rb, q0, v0, tau, d, T, steps=400):
    """RK4 of M q̈ + C q̇ + g = τ + d(s) over [0, T]: E(s) = ‖M^{1/2}q̇‖ at every step and ∫|q̇_k| (trapezoid
    of a fine grid, which the bound must exceed with room for the quadrature)."""
    model, data = rb.model, rb.model.createData()

    def f(s, y):
        q, v = y[: model.nq], y[model.nq:]
        return np.concatenate([v, pin.aba(model, data, q, v, tau + d(s))])

    h, y, s = T / steps, np.concatenate([q0, v0]), 0.0
    E, travel, prev = [], np.zeros(model.nv), np.abs(v0)
    for _ in range(steps):
        k1 = f(s, y)
        k2 = f(s + h / 2, y + h / 2 * k1)
        k3 = f(s + h / 2, y + h / 2 * k2)
        k4 = f(s + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        s += h
        q, v = y[: model.nq], y[model.nq:]
        E.append(math.sqrt(v @ pin.crba(model, data, q) @ v))
        travel += 0.5 * h * (prev + np.abs(v))
        prev = np.abs(v)
    return np.array(E), travel


def test_the_joint_travel_bound_holds_on_simulated_windows_and_a_velocity_only_bound_is_caught():
    """Random states, held torques and disturbances of norm ≤ d̄ on the two-link arm, over windows of 2 ms to
    20 ms: E(s) ≤ E* and ∫|q̇_k| ≤ B_k; the travel of the measured velocity alone (|q̇₀,k| T) is exceeded."""
    rb = Robot.load("two_link_arm")
    model, data = rb.model, rb.model.createData()
    sigma = certify_sigma_min(model).bound
    c = ArmConstants(sigma=sigma, gamma=certified_inverse_diagonal(rb), L_g=gravity_jacobian_bound(model), d_sup=3.0)
    rng = np.random.default_rng(4)
    naive_missed, tight = 0, []
    for _ in range(40):
        q0, v0 = _angles(model, rng), rng.normal(scale=2.0, size=model.nv)
        tau = rng.normal(scale=5.0, size=model.nv)
        u = rng.normal(size=model.nv)
        u, w = u / np.linalg.norm(u), rng.uniform(10, 200)

        def d(s, u=u, w=w):
            return 3.0 * u * np.cos(w * s)  # ‖d(s)‖ ≤ 3

        T = float(rng.choice([0.002, 0.005, 0.02]))
        g0 = pin.computeGeneralizedGravity(model, data, q0)
        tr = joint_travel(c, pin.crba(model, data, q0), v0, (tau - g0)[None], T)
        E, travel = _true_window(rb, q0, v0, tau, d, T)
        assert np.all(E <= tr.energy) and np.all(travel <= tr.B * (1 - 1e-6))
        tight.append(np.max(travel / tr.B))
        naive_missed += bool(np.any(travel > np.abs(v0) * T * (1 + 1e-6)))
    assert naive_missed > 0  # the same check fails a bound without the window's acceleration
    assert max(tight) > 0.2  # and the bound is not a loose constant


def _sampled_two_link(rate: float, duration: float = 0.6, levers_scale: float | None = None):
    """(result, certificate) of two_link_fleet (task space, bodies, pulses) at ``rate`` Hz, recorded every dt."""
    made = []
    orig = sampled_io.run_certificate

    def capture(*args):
        made.append(orig(*args))
        if levers_scale is not None:
            made[-1]._lever *= levers_scale
        return made[-1]

    sampled_io.run_certificate = capture
    try:
        res = fleet.simulate(fleet.load_scenario(DEMOS / "two_link_fleet.toml", [
            f"simulation.control_rate={rate}", f"simulation.duration={duration}", "simulation.record_dt=0.001"]))
    finally:
        sampled_io.run_certificate = orig
    return res, made[0]


def _window_violations(res, cert) -> int:
    """Ticks k whose reach floor is above a distance recorded in (t_k, t_{k+1}] (points or bodies), or whose
    joint travel bound is below |q(t_{k+1}) − q(t_k)|."""
    t, q = res.arrays["t"], np.concatenate(res.agent_arrays["q"], axis=1)  # (T, Σ nq): revolute, nq = nv
    series = [res.arrays["min_distance"], res.arrays["min_body_distance"]]
    bad, times = 0, np.asarray(cert.times)
    for k, (row, B) in enumerate(zip(cert.tick_floors, cert.travel, strict=True)):
        t1 = times[k + 1] if k + 1 < len(times) else t[-1]
        on = (t > times[k] + 1e-12) & (t <= t1 + 1e-12)
        for ci, s in enumerate(series):
            bad += int(np.any(s[on] < row[ci] - 1e-12))
        i0, i1 = np.searchsorted(t, times[k] - 1e-12), np.searchsorted(t, t1 - 1e-12)
        bad += int(np.any(np.abs(q[i1] - q[i0]) > B + 1e-12))
    return bad


def test_on_a_task_space_fleet_with_bodies_no_distance_goes_below_its_windows_floor():
    res, cert = _sampled_two_link(500.0)
    rep = res.summary["theory"]["sampled"]["run_certificate"]
    assert rep["kind"] == "reach" and rep["holds"] and rep["ticks"] == len(cert.tick_floors) == 301
    assert _window_violations(res, cert) == 0
    fl = rep["reach_floors"]
    assert 0.1 < fl["points"] <= res.summary["min_distance"] and 0.02 < fl["bodies"]
    names = {c["name"]: c for c in res.summary["theory"]["conditions"]}
    assert names["sampled_period_guaranteed"]["holds"]
    # a deliberately wrong certificate, blind to the motion during the hold (every mover's reach 0), is caught
    wrong_res, wrong = _sampled_two_link(500.0, levers_scale=0.0)
    assert _window_violations(wrong_res, wrong) > 0


def test_the_shipped_ur5_demo_is_guaranteed_at_1_khz_and_500_hz_but_not_claimed_at_250_hz():
    """docs/guarantees.md, "The reach certificate": the numbers of its table."""
    res = fleet.simulate(fleet.load_scenario(DEMOS / "ur5_fleet.toml", ["simulation.control_rate=1000"]))
    s = res.summary
    rep = s["theory"]["sampled"]["run_certificate"]
    assert rep["holds"] and rep["ticks"] == 8001 and s["guarantees_hold"]
    fl, radii = rep["reach_floors"], {"points": 0.1, "bodies": 0.01, "obstacles": 0.005, "joint_limits": 0.0}
    measured = {"points": s["min_distance"], "bodies": s["min_body_distance"]["value"],
                "obstacles": s["min_obstacle_distance"]["value"], "joint_limits": s["min_joint_limit_margin"]["value"]}
    for key, r in radii.items():
        assert r < fl[key] <= measured[key] + 1e-12, key
    assert fl["bodies"] > 0.5 * measured["bodies"]  # near what happens: 0.032 against 0.044
    late = fleet.simulate(fleet.load_scenario(DEMOS / "ur5_fleet.toml", [
        "simulation.control_rate=250", "simulation.duration=0.5"])).summary["theory"]["sampled"]["run_certificate"]
    assert not late["holds"] and "bodies: reach floor" in late["first_failure"]["reason"]


def test_a_controller_on_its_own_loop_carries_the_reach_certificate_like_a_real_arm():
    """No simulator: the caller's loop integrates the arms under the held torques (as a real cell's arms
    move) and the certificate, attached with the caller's own bound d̄, checks every hold."""
    from fleet.controller.reach_certificate import ReachCertificate
    from fleet.io.sampled import certified_arm_constants

    ctrl = fleet.FleetController.from_scenario(DEMOS / "two_link_fleet.toml")
    spec, h = ctrl.spec, 0.002
    ctrl.certificate = ReachCertificate(spec, h, certified_arm_constants(spec.agents, 0.0))
    q, v = [a.q0.copy() for a in spec.agents], [a.v0.copy() for a in spec.agents]
    models = [(a.robot.model, a.robot.model.createData()) for a in spec.agents]
    ctrl.reset(q, v)
    for k in range(100):
        tau = ctrl(k * h, q, v)
        for i, (model, data) in enumerate(models):  # 8 semi-implicit substeps of the held torque
            for _ in range(8):
                v[i] = v[i] + h / 8 * pin.aba(model, data, q[i], v[i], tau[i])
                q[i] = pin.integrate(model, q[i], v[i] * h / 8)
    rep = ctrl.certificate.report()
    assert rep["holds"] and rep["ticks"] == 100 and rep["kind"] == "reach"
    assert rep["reach_floors"]["points"] > 0.1 and rep["reach_floors"]["bodies"] > 0.02
    # a tick later than the period: the hold is certified again with the length it really had
    g = np.array([pin.computeGeneralizedGravity(m, d, qi) for (m, d), qi in zip(models, q, strict=True)])
    late = ReachCertificate(spec, h / 2, certified_arm_constants(spec.agents, 0.0))
    late.start(q, v)
    late.tick(0.0, q, v, g, g)
    late.tick(h, q, v, g, g)  # held h = 2 periods: still certified (the arms barely move in 2 ms)
    assert late.first_failure is None and late.late_holds == 1 and late.longest_hold == pytest.approx(h)
    late.tick(h + 1.0, q, v, np.zeros((4, 2)), g)  # held 1 s with no torque against gravity: not certified
    assert late.first_failure is not None and "the hold ran 1 s" in late.first_failure[2]
    assert late.report()["late_holds"] == 2 and not late.report()["holds"]

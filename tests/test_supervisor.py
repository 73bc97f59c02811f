"""The controller's supervisor: each trigger, the safe torque, no poisoning, never a NaN (hypothesis)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from helpers import point_mass_fleet, scenario
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fleet.controller.controller import FleetController
from fleet.controller.supervisor import JUMP_MARGIN, LIMIT_MARGIN, VELOCITY_FACTOR
from fleet.errors import FleetError
from fleet.io.build import build_system
from fleet.loop.simulation import simulate

H = 1e-3  # [s] control period of these tests


def _arms(**kw):
    """Two two-link arms (limits ±π rad, 4 rad/s, 60 / 30 N m) with an advanced observer, at rest."""
    raw = point_mass_fleet([[0.3, -0.5], [2.0, 1.2]], R=0.3, r=0.1, k=5.0, b=3.0,
                           observer={"type": "advanced", "L": 6.0},
                           disturbance=[{"type": "constant", "value": [1.0, -2.0]}], **kw)
    for a in raw["agents"]:
        a["robot"] = "two_link_arm"
    system = build_system(scenario(raw))[0]
    ctrl = FleetController(system.spec)
    q = [np.array(a.q0) for a in system.agents]
    v = [np.array([0.2, -0.1]), np.zeros(2)]
    ctrl.reset(q, v)
    return system, ctrl, q, v


def _safe(system, q, v):
    """g(q) − b q̇ clipped to the effort limits: the documented safe torque (oracle)."""
    out = []
    for a, qi, vi in zip(system.agents, q, v, strict=True):
        lim = np.asarray(a.robot.effort_limit, float)
        out.append(np.clip(a.robot.gravity(qi) - system.gains.b * vi, -lim, lim))
    return out


def _ticks(ctrl, q, v, n, t0=0.0):
    out = []
    for k in range(1, n + 1):
        out.append(ctrl(t0 + k * H, q, v))
    return out


@pytest.mark.parametrize(("where", "value", "why"), [
    ("q", np.nan, "not finite"), ("v", np.inf, "not finite"), ("v", -np.inf, "not finite"),
    ("v", 1e200, "magnitude"), ("q", 1e7, "magnitude"), ("v", 9.0, "velocity limit"),
])
def test_a_bad_measurement_gets_the_safe_torque_and_says_why_once(caplog, where, value, why):
    system, ctrl, q, v = _arms()
    _ticks(ctrl, q, v, 3)
    good = ctrl.torque
    bad_q, bad_v = [x.copy() for x in q], [x.copy() for x in v]
    (bad_q if where == "q" else bad_v)[0][1] = value
    with caplog.at_level(logging.WARNING, logger="fleet.controller"):
        for k in range(4, 7):  # three bad ticks in a row: one episode, one line
            tau = ctrl(k * H, bad_q, bad_v)
            for got, want in zip(tau, _safe(system, q, v), strict=True):  # at the last good measurement
                np.testing.assert_allclose(got, want, rtol=1e-12)
            assert ctrl.status == "holding"
    assert len([r for r in caplog.records if r.name == "fleet.controller"]) == 1
    assert ctrl.fault is not None and why in ctrl.fault.reason and ctrl.fault.agent == "a1"
    assert not ctrl.fault.latched and len(ctrl.faults) == 1
    # the next good tick is the law's again, finite and close to the torque before the glitch
    tau = ctrl(7 * H, q, v)
    assert ctrl.status == "ok"
    for got, before in zip(tau, good, strict=True):
        assert np.all(np.isfinite(got))
        np.testing.assert_allclose(got, before, atol=0.1)


def test_one_bad_tick_does_not_poison_the_next_the_observers_skip_it():
    """A controller a that saw a NaN at t1 = t0 + h and one, b, that never ticked at t1 differ at t2 = t0 + 2h
    only by the torque held over [t1, t2] (a: the safe one; b: the law's): the observers step from t0 to t2
    with the held torque's time average, so (backward Euler, (I + 2hL) δ⁺ = δ + 2h u(τ), u ∋ −L τ)
    d̂_a − d̂_b = −h (I + 2hL)⁻¹ L (τ_safe − τ_law) exactly."""
    system, a, q, v = _arms()
    _, b, _, _ = _arms()
    for c in (a, b):
        _ticks(c, q, v, 5)
    tau_law = a.torque
    nan_q = [x.copy() for x in q]
    nan_q[1][0] = np.nan
    before = a.d_hat
    tau_safe = a(6 * H, nan_q, v)
    for x, y in zip(a.d_hat, before, strict=True):
        np.testing.assert_array_equal(x, y)  # the bad tick left the observers as they were
    ta, tb = a(7 * H, q, v), b(7 * H, q, v)
    for x, y in zip(ta, tb, strict=True):  # 1 % apart: a held the safe torque over [t1, t2], b the law's
        assert np.all(np.isfinite(x))
        np.testing.assert_allclose(x, y, rtol=1e-2)
    L = 6.0 * np.eye(2)
    for x, y, ts, tl in zip(a.d_hat, b.d_hat, tau_safe, tau_law, strict=True):
        assert np.all(np.isfinite(x))
        want = -H * np.linalg.solve(np.eye(2) + 2 * H * L, L @ (ts - tl))
        np.testing.assert_allclose(x - y, want, rtol=1e-6, atol=1e-12)


def test_a_measurement_that_jumps_a_metre_gets_the_safe_torque():
    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0]], duration=0.2, observer={"type": "simple", "s": 20.0})
    system = build_system(scenario(raw))[0]
    ctrl = FleetController(system.spec)
    q = [np.array(a.q0) for a in system.agents]
    v = [np.zeros(2), np.zeros(2)]
    ctrl.reset(q, v)
    _ticks(ctrl, q, v, 2)
    jumped = [q[0] + [1.0, 0.0], q[1]]  # 1 m in 1 ms; the velocity limit is 100 m/s: reach 0.1 m + margin
    tau = ctrl(3 * H, jumped, v)
    assert "jumped 1" in ctrl.fault.reason and "farther than it can move" in ctrl.fault.reason
    for got, want in zip(tau, _safe(system, q, v), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)  # no gravity, at rest: zero
    small = [q[0] + [0.5 * JUMP_MARGIN, 0.0], q[1]]  # within the reach: accepted
    ctrl(4 * H, small, v)
    assert ctrl.status == "ok"


def _kinova():
    """One Kinova (continuous joints: nq = 9 > nv = 6) at mid-range, its controller reset at rest."""
    raw = point_mass_fleet([[0.0, 0.0, 0.0]], R=0.3, r=0.1, k=5.0, b=3.0, duration=0.2)
    raw["formation"]["space"] = "task"
    raw["formation"]["target"] = [0.3, 0.0, 0.5]
    from fleet.robot import Robot

    kinova = Robot.load("kinova")
    lo, hi = kinova.lower_position_limit, kinova.upper_position_limit
    mid = [0.5 * (lo[j.idx_q] + hi[j.idx_q]) if j.nq == 1 else 0.0 for j in list(kinova.model.joints)[1:]]
    q0 = kinova.q_from_angles(np.array(mid))  # inside the limits (the neutral q is not)
    raw["agents"][0] = {"name": "k1", "robot": "kinova", "armature": 0.02, "q0": q0.tolist()}
    raw["simulation"]["control_rate"] = 500.0  # sampled (the fixed-step stiffness check is for continuous runs)
    system = build_system(scenario(raw))[0]
    ctrl = FleetController(system.spec)
    a = system.agents[0]
    q, v = [np.array(a.q0)], [np.zeros(a.nv)]
    ctrl.reset(q, v)
    return system, ctrl, q, v


def test_a_continuous_joint_pair_of_norm_1000_is_refused_and_a_near_unit_one_normalised():
    system, ctrl, q, v = _kinova()
    a = system.agents[0]
    good = ctrl(H, q, v)
    cont = [j for j in range(1, a.robot.model.njoints) if a.robot.model.joints[j].nq == 2]
    iq = a.robot.model.joints[cont[0]].idx_q
    big = q[0].copy()
    big[iq : iq + 2] *= 1000.0
    tau = ctrl(2 * H, [big], v)
    assert "norm 1000" in ctrl.fault.reason
    assert np.max(np.abs(tau[0])) < 1e3 and np.all(np.isfinite(tau[0]))
    near = q[0].copy()
    near[iq : iq + 2] *= 1.01  # within 1 ± 0.1: normalised, the law's torque
    np.testing.assert_allclose(ctrl(3 * H, [near], v)[0], good[0], atol=1e-6)
    assert ctrl.status == "ok"
    # a continuous joint crossing θ = ±π moves 0.02 rad, not 2π − 0.02: no trip; 0.5 rad in 1 ms is a jump
    angles = a.robot.angles_from_q(q[0])
    j = a.robot.model.joints[cont[0]].idx_v
    for t, theta in [(6.0, np.pi - 0.01), (6.0 + H, -np.pi + 0.01)]:  # 6 s at 0.63 rad/s: the first move is in reach
        angles[j] = theta
        ctrl(t, [a.robot.q_from_angles(angles)], v)
        assert ctrl.status == "ok", ctrl.fault
    angles[j] += 0.5
    ctrl(6.0 + 2 * H, [a.robot.q_from_angles(angles)], v)
    assert ctrl.status == "holding" and "jumped 0.5" in ctrl.fault.reason


def test_a_non_finite_torque_latches_the_safe_torque_until_reset(monkeypatch):
    system, ctrl, q, v = _arms()
    _ticks(ctrl, q, v, 2)
    real = ctrl.law.torques

    def broken(*args, **kw):
        out = real(*args, **kw)
        tau = ctrl.law.tau.copy()
        tau[1, 0] = np.nan
        ctrl.law.hold_torques(tau)
        return out

    monkeypatch.setattr(ctrl.law, "torques", broken)
    tau = ctrl(3 * H, q, v)
    assert ctrl.status == "latched" and "not finite" in ctrl.fault.reason and ctrl.fault.agent == "a2"
    assert all(np.all(np.isfinite(t)) for t in tau) and all(np.all(np.isfinite(t)) for t in ctrl.torque)
    monkeypatch.setattr(ctrl.law, "torques", real)
    moving = [np.array([0.5, -0.2]), np.zeros(2)]
    tau = ctrl(4 * H, q, moving)  # still latched: the safe torque, damping the current velocity
    for got, want in zip(tau, _safe(system, q, moving), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12)
    ctrl.reset(q, v, t=5 * H)
    ctrl(6 * H, q, v)
    assert ctrl.status == "ok" and ctrl.supervisor.latched is None


def test_a_joint_beyond_its_limits_by_the_margin_latches():
    system, ctrl, q, v = _arms()
    _ticks(ctrl, q, v, 1)
    hi = float(system.agents[0].robot.upper_position_limit[0])
    qs = [np.array([hi + 0.5 * LIMIT_MARGIN, q[0][1]]), q[1]]
    ctrl(1.0, qs, v)  # 1 s later: the move is within reach (4 rad/s), the joint within the margin
    assert ctrl.status == "ok"
    qs = [np.array([hi + 1.5 * LIMIT_MARGIN, q[0][1]]), q[1]]
    tau = ctrl(1.1, qs, v)
    assert ctrl.status == "latched" and "beyond its limits" in ctrl.fault.reason
    for got, want in zip(tau, _safe(system, qs, v), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12)


def test_time_that_is_not_finite_and_a_bad_reset_are_refused():
    system, ctrl, q, v = _arms()
    for t in (np.nan, np.inf, "soon"):
        with pytest.raises(FleetError, match="time"):
            ctrl(t, q, v)
    ctrl(H, q, v)  # the refused ticks left nothing behind
    assert ctrl.status == "ok"
    for bad in (np.nan, np.inf, 1e300):
        qb = [x.copy() for x in q]
        qb[0][0] = bad
        with pytest.raises(FleetError, match="reset"):
            ctrl.reset(qb, v)
        with pytest.raises(FleetError, match="time"):
            ctrl.reset(q, v, t=np.nan)


def test_the_velocity_trigger_is_the_documented_factor_of_the_urdf_limit():
    system, ctrl, q, v = _arms()
    vmax = float(system.agents[0].robot.velocity_limit[0])
    ok_v = [np.array([0.99 * VELOCITY_FACTOR * vmax, 0.0]), v[1]]
    ctrl(H, q, ok_v)
    assert ctrl.status == "ok"
    ctrl(2 * H, q, [np.array([1.01 * VELOCITY_FACTOR * vmax, 0.0]), v[1]])
    assert ctrl.status == "holding"


_bad = st.sampled_from([np.nan, np.inf, -np.inf, 1e200, -1e300, 1e7])
_entry = st.one_of(st.floats(-0.01, 0.01), _bad)


@pytest.mark.parametrize("fleet", ["arms", "kinova"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_the_controller_never_returns_a_non_finite_torque(fleet, data):
    """Random ticks mixing good measurements with NaN, inf and huge entries (two-link arms, and a Kinova
    whose continuous joints take (cos, sin) pairs): every torque is finite, and a good tick after them is
    the law's again (status ok)."""
    system, ctrl, q, v = _FLEETS[fleet]()
    ctrl.reset(q, v)
    t = 0.0
    for _ in range(data.draw(st.integers(1, 8))):
        t += H
        dq = [np.array([data.draw(_entry) for _ in x]) for x in q]
        dv = [np.array([data.draw(_entry) for _ in x]) for x in v]
        tau = ctrl(t, [a + b for a, b in zip(q, dq, strict=True)], [a + b for a, b in zip(v, dv, strict=True)])
        assert all(np.all(np.isfinite(x)) for x in tau)
        assert all(np.all(np.isfinite(x)) for x in ctrl.d_hat)
    tau = ctrl(t + H, q, v)
    assert ctrl.status == "ok" and all(np.all(np.isfinite(x)) for x in tau)


_BUILT: dict = {}


def _built(name, make):
    def get():
        if name not in _BUILT:
            _BUILT[name] = make()
        return _BUILT[name]

    return get


_FLEETS = {"arms": _built("arms", _arms), "kinova": _built("kinova", _kinova)}


def test_a_trip_in_a_simulated_run_is_recorded_in_the_summary(tmp_path, capsys):
    """Position noise of 1 m on a point mass: measurements jump farther than the arm can move."""
    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0]], duration=0.05, dt=1e-3, simulation={"control_rate": 1000.0})
    raw["agents"][1]["sensing"] = {"position_noise": 1.0, "seed": 1}
    res = simulate(scenario(raw))
    sup = res.summary["supervisor"]
    assert sup["trips"] >= 1
    first = sup["faults"][0]
    assert first["agent"] == "a2" and "jumped" in first["reason"] and 0 <= first["time"] <= 0.05
    assert all(np.all(np.isfinite(t)) for t in res.agent_arrays["tau"])
    from fleet.cli.run import print_table

    print_table(res.summary, tmp_path, [])
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("supervisor"))
    assert f"{sup['trips']} trips; first at t = " in line and "agent 'a2'" in line


def test_the_supervisor_table_sets_its_bounds_and_a_run_uses_them():
    """[supervisor] max_velocity / jump_margin and [agents.supervisor]: the controller built from the scenario
    (FleetController.from_scenario, and the one a simulated run ticks) uses them; the 1 m jump of the test above
    passes with the URDF's 100 m/s and trips with max_velocity = 1 m/s."""
    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0]], duration=0.05, dt=1e-3, simulation={"control_rate": 1000.0},
                           observer={"type": "simple", "s": 20.0})
    raw["supervisor"] = {"jump_margin": 0.02, "limit_margin": 0.3}
    raw["agents"][0]["supervisor"] = {"max_velocity": [1.0, 2.0]}
    ctrl = FleetController.from_scenario(scenario(raw))
    sup = ctrl.supervisor
    np.testing.assert_array_equal(sup.agents[0].vmax, [1.0, 2.0])
    assert sup.jump_margin == 0.02 and np.all(np.isinf(sup.agents[1].vmax) | (sup.agents[1].vmax > 50))
    q, v = [np.zeros(2), np.array([30.0, 0.0])], [np.zeros(2), np.zeros(2)]
    ctrl.reset(q, v)
    ctrl(H, [q[0] + [1.5e-3 + 0.015, 0.0], q[1]], v)  # within 1 m/s · 1 ms + 0.02
    assert ctrl.status == "ok"
    ctrl(2 * H, [q[0] + [0.2, 0.0], q[1]], v)  # 0.18 m in 1 ms: more than 1 m/s allows
    assert "farther than it can move" in ctrl.fault.reason and ctrl.fault.agent == "a1"
    # the simulated run ticks the same controller: a sensing jump of 0.1 m trips it there too
    raw["agents"][0]["sensing"] = {"position_noise": 0.1, "seed": 2}
    assert simulate(scenario(raw)).summary["supervisor"]["trips"] >= 1


@pytest.mark.parametrize(("change", "key", "words"), [
    ({"agents": {0: {"supervisor": {"max_velocity": [1.0]}}}}, "agents[0].supervisor.max_velocity",
     "2 numbers for this robot, got 1"),
    ({"agents": {0: {"supervisor": {"max_velocity": [1.0, -1.0]}}}}, "agents[0].supervisor.max_velocity", "> 0"),
    ({"supervisor": {"jump_margin": 0.1}, "simulation": {"control_rate": 0.0}}, "supervisor",
     "simulation.control_rate > 0"),
])
def test_a_bad_supervisor_table_is_refused_by_its_key(change, key, words):
    from fleet.errors import ScenarioError

    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0]], duration=0.05, dt=1e-3, simulation={"control_rate": 1000.0})
    for name, value in change.items():
        if name == "agents":
            for i, extra in value.items():
                raw["agents"][i].update(extra)
        else:
            raw[name] = {**raw.get(name, {}), **value}
    with pytest.raises(ScenarioError) as err:
        build_system(scenario(raw))
    assert key in str(err.value) and words in str(err.value), str(err.value)

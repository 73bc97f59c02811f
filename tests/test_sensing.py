"""The [sensing] chain: quantisation, noise, differences, the filter, delays; where it may act; what it records."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import point_mass_fleet, scenario

from fleet.errors import ScenarioError
from fleet.io.build import build_system
from fleet.loop.sensing import AgentChain, SensingSpec
from fleet.loop.simulation import simulate
from fleet.robot import Robot


@pytest.fixture(scope="module")
def two_link():
    return Robot.load("two_link_arm")


def test_the_default_chain_is_ideal_and_every_key_off_is_needed():
    assert SensingSpec().ideal
    for key, value in [("encoder_bits", 19), ("position_noise", 1e-4), ("velocity", "difference"),
                       ("velocity_filter_hz", 100.0), ("velocity_noise", 1e-3), ("delay_ticks", 1),
                       ("torque_delay_ticks", 1)]:
        assert not SensingSpec(**{key: value}).ideal, key


def test_encoders_quantise_to_two_pi_over_two_to_the_bits(two_link, rng):
    chain = AgentChain(SensingSpec(encoder_bits=12), two_link, 1e-3, 0)
    q = rng.uniform(-3, 3, 2)
    qm, _ = chain.reset(q, np.zeros(2))
    step = 2 * math.pi / 2**12
    np.testing.assert_allclose(chain.quantum, step)
    np.testing.assert_allclose(qm / step, np.round(qm / step), atol=1e-9)  # on the grid
    assert np.all(np.abs(qm - q) <= step / 2 + 1e-15)  # the nearest grid point


def test_a_continuous_joint_is_quantised_in_its_angle_not_in_cos_sin(rng):
    kinova = Robot.load("kinova")
    chain = AgentChain(SensingSpec(encoder_bits=10), kinova, 1e-3, 0)
    angles = rng.uniform(-np.pi, np.pi, kinova.nv)
    qm, _ = chain.reset(kinova.q_from_angles(angles), np.zeros(kinova.nv))
    got = kinova.angles_from_q(qm)
    step = 2 * math.pi / 2**10
    assert np.all(np.abs((got - angles + np.pi) % (2 * np.pi) - np.pi) <= step / 2 + 1e-12)
    cont = chain.cont
    pairs = qm[chain.qi[cont]] ** 2 + qm[chain.qi[cont] + 1] ** 2
    np.testing.assert_allclose(pairs, 1.0, atol=1e-12)  # still a unit (cos, sin)


def test_prismatic_quantum_is_the_travel_over_two_to_the_bits():
    pm = Robot.load("planar_point_mass")  # two prismatic joints without finite limits: 1 m of travel
    chain = AgentChain(SensingSpec(encoder_bits=8), pm, 1e-3, 0)
    travel = pm.upper_position_limit - pm.lower_position_limit
    want = np.where(np.isfinite(travel) & (travel > 0), travel, 1.0) / 256
    np.testing.assert_allclose(chain.quantum, want)


def test_difference_velocity_is_the_backward_difference_and_the_filter_its_exact_low_pass(two_link):
    h, fc = 1e-3, 50.0
    spec = SensingSpec(velocity="difference", velocity_filter_hz=fc)
    chain = AgentChain(spec, two_link, h, 0)
    chain.reset(np.zeros(2), np.zeros(2))
    alpha = 1 - math.exp(-2 * math.pi * fc * h)
    w = np.array([0.7, -1.3])  # a constant velocity: q = w t
    vf = np.zeros(2)
    for k in range(1, 200):
        _, v = chain.measure(w * k * h, np.zeros(2))  # the measured-velocity input is ignored
        vf = vf + alpha * (w - vf)
        np.testing.assert_allclose(v, vf, rtol=1e-9)
    # the step response of the first-order filter: 1 − (1 − α)^k
    np.testing.assert_allclose(v, w * (1 - (1 - alpha) ** 199), rtol=1e-9)


def test_delays_shift_measurements_and_torques_by_whole_ticks(two_link, rng):
    chain = AgentChain(SensingSpec(delay_ticks=3, torque_delay_ticks=2), two_link, 1e-3, 0)
    qs = rng.normal(size=(10, 2))
    chain.reset(qs[0], np.zeros(2))
    got = [chain.measure(q, np.zeros(2))[0] for q in qs[1:]]
    np.testing.assert_allclose(got[0], qs[0])  # the first measurement fills the delay line
    for k in range(3, 9):
        np.testing.assert_allclose(got[k], qs[k + 1 - 3])
    taus = rng.normal(size=(6, 2))
    out = [chain.actuate(t) for t in taus]
    np.testing.assert_allclose(out[:3], [taus[0]] * 3)  # the first command until it comes through
    np.testing.assert_allclose(out[3:], taus[1:4])


def test_noise_is_seeded_per_agent_and_has_the_declared_sigma(two_link):
    spec = SensingSpec(position_noise=1e-3, velocity_noise=2e-2, seed=7)
    a, b, c = (AgentChain(spec, two_link, 1e-3, i) for i in (0, 0, 1))
    for ch in (a, b, c):
        ch.reset(np.zeros(2), np.zeros(2))
    ma = np.array([np.concatenate(a.measure(np.zeros(2), np.zeros(2))) for _ in range(4000)])
    mb = np.array([np.concatenate(b.measure(np.zeros(2), np.zeros(2))) for _ in range(4000)])
    mc = np.array([np.concatenate(c.measure(np.zeros(2), np.zeros(2))) for _ in range(4000)])
    np.testing.assert_array_equal(ma, mb)  # same seed, same agent: the same noise
    assert not np.allclose(ma, mc)  # another agent: another stream
    np.testing.assert_allclose(ma.std(axis=0), [1e-3, 1e-3, 2e-2, 2e-2], rtol=0.05)


def test_sensing_is_refused_in_a_continuous_run_with_one_line():
    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0]], duration=0.2)
    raw["sensing"] = {"encoder_bits": 16}
    with pytest.raises(ScenarioError, match="control_rate") as exc:
        build_system(scenario(raw))
    assert "sensing" in str(exc.value) and len(str(exc.value).splitlines()) == 1
    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0]], duration=0.2)
    raw["observer"] = {"filter_hz": 10.0}
    with pytest.raises(ScenarioError, match="observer.filter_hz"):
        build_system(scenario(raw))


@pytest.mark.parametrize(("key", "value"), [("encoder_bits", -1), ("velocity", "guessed"), ("delay_ticks", 1.5),
                                            ("position_noise", -1.0), ("velocity_filter_hz", math.inf),
                                            ("encoder_bits", 65), ("typo_bits", 3)])
def test_bad_sensing_values_are_refused_by_the_schema(key, value):
    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0]], duration=0.2, simulation={"control_rate": 100.0})
    raw["sensing"] = {key: value}
    with pytest.raises(ScenarioError, match="sensing"):
        scenario(raw)


def _sampled(sensing=None, agent_sensing=None, duration=0.3):
    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0]], duration=duration, dt=1e-3,
                           simulation={"control_rate": 1000.0},
                           disturbance=[{"type": "sine", "amplitude": [1.0, 0.5], "frequency": [1.0, 2.0]}],
                           observer={"type": "advanced", "L": 7.0})
    if sensing is not None:
        raw["sensing"] = sensing
    if agent_sensing is not None:
        raw["agents"][1]["sensing"] = agent_sensing
    return simulate(scenario(raw))


def test_an_ideal_sensing_table_changes_nothing_and_the_measurement_is_recorded():
    plain, ideal = _sampled(), _sampled(sensing={"seed": 3})
    for key in ("q", "v", "tau", "d_hat"):
        for a, b in zip(plain.agent_arrays[key], ideal.agent_arrays[key], strict=True):
            np.testing.assert_array_equal(a, b)
    for q, qm in zip(plain.agent_arrays["q"], plain.agent_arrays["q_measured"], strict=True):
        np.testing.assert_array_equal(q, qm)  # ideal: the controller measured the true state
    assert plain.summary["sensing"]["ideal"]
    cond = {c["name"]: c for c in plain.summary["theory"]["conditions"]}
    assert cond["sensing_is_ideal"]["holds"]


def test_a_per_agent_chain_acts_on_that_agent_only_and_the_summary_says_the_bounds_fail():
    res = _sampled(agent_sensing={"encoder_bits": 20, "velocity": "difference", "velocity_filter_hz": 100.0})
    assert res.ok and res.summary["supervisor"]["trips"] == 0
    qm, q = res.agent_arrays["q_measured"], res.agent_arrays["q"]
    np.testing.assert_array_equal(qm[0], q[0])
    step = 2000.0 / 2**20  # prismatic joints of 2000 m of travel (planar_point_mass.urdf)
    dev = np.abs(qm[1] - q[1])
    assert 0 < dev.max() <= step / 2 + 1e-12  # the recorded sample and its tick coincide: half a quantum
    cond = {c["name"]: c for c in res.summary["theory"]["conditions"]}
    assert not cond["sensing_is_ideal"]["holds"] and "velocity noise" in cond["sensing_is_ideal"]["reason"]
    rows = res.summary["sensing"]["agents"]
    assert rows[0]["observer_noise_rms"] is None and rows[1]["observer_noise_rms"] > 0


@pytest.mark.parametrize(("sensing", "observer"), [
    ({"velocity_noise": 0.01}, {}),
    ({"position_noise": 1e-4, "velocity": "difference"}, {"filter_hz": 20.0}),
])
def test_the_observer_noise_estimate_matches_the_closed_loop_for_white_noise(sensing, observer):
    """One two-link arm at rest under a constant d: what remains of ‖d − d̂‖ is the velocity noise passed
    through p = L M q̇; its rms over the second second agrees with the summary's estimate (within 15 %)."""
    raw = point_mass_fleet([[0.3, -0.5]], R=0.3, r=0.1, k=5.0, b=3.0, duration=2.0, dt=1e-3, record_dt=1e-3,
                           observer={"type": "advanced", "L": 20.0, **observer},
                           simulation={"control_rate": 1000.0},
                           disturbance=[{"type": "constant", "value": [1.0, -2.0]}])
    raw["agents"][0]["robot"] = "two_link_arm"
    raw["sensing"] = sensing
    res = simulate(scenario(raw))
    e = res.arrays["e_norm"][1000:, 0]
    estimate = res.summary["sensing"]["agents"][0]["observer_noise_rms"]
    assert np.sqrt(np.mean(e**2)) == pytest.approx(estimate, rel=0.15)


def test_the_filter_lag_bound_covers_a_filtered_sine():
    """d = a sin(w t) through F = 1/(1 + s/w_f): sup |d − F d| <= a w / w_f (the bound of filter_lag_bound),
    and it is nearly reached when w << w_f (the lag is then d'/w_f)."""
    from fleet.io.observer_filter import filter_lag_bound
    from fleet.plant.disturbances import Sine

    a, w, fc = 2.0, 1.5, 20.0
    d = Sine(np.array([a]), np.array([w]), np.array([0.0]))
    bound = filter_lag_bound(d, fc)
    assert bound == pytest.approx(a * w / (2 * np.pi * fc))
    h, wf = 1e-4, 2 * np.pi * fc
    t = np.arange(0, 20, h)
    x = a * np.sin(w * t)
    y = np.zeros_like(x)
    alpha = 1 - np.exp(-wf * h)
    for k in range(1, len(t)):
        y[k] = y[k - 1] + alpha * (x[k] - y[k - 1])
    err = np.max(np.abs(x - y)[len(t) // 2 :])
    assert 0.9 * bound < err <= bound * 1.001


def test_the_observer_filter_is_the_first_order_recursion_of_d_hat():
    from fleet.controller.controller import FleetController

    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0]], duration=0.2, observer={"type": "advanced", "L": 7.0},
                           disturbance=[{"type": "constant", "value": [1.0, -2.0]}])
    system = build_system(scenario(raw))[0]
    fc, h = 15.0, 1e-3
    ctrl = FleetController(system.spec, filters=[fc, 0.0])
    q = [np.array(a.q0) for a in system.agents]
    rng = np.random.default_rng(3)
    ctrl.reset(q, [np.zeros(2), np.zeros(2)])
    df = ctrl.applied_estimates()[0].copy()
    alpha = 1 - math.exp(-2 * math.pi * fc * h)
    for k in range(1, 50):
        v = [0.1 * rng.standard_normal(2), 0.1 * rng.standard_normal(2)]
        ctrl(k * h, q, v)
        d_hat = ctrl.d_hat
        df = df + alpha * (d_hat[0] - df)
        applied = ctrl.applied_estimates()
        np.testing.assert_allclose(applied[0], df, rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(applied[1], d_hat[1])  # agent 2 has no filter


@pytest.mark.parametrize(("override", "why"), [("sensing.position_noise=1e-6", "not ideal"),
                                               ("agents[1].sensing.delay_ticks=1", "delays")])
def test_the_guaranteed_sampling_period_is_not_claimed_under_a_non_ideal_chain(override, why):
    """demos/sampled_fleet.toml has a guaranteed period (theory.sampled, as fleet check prints it);
    any agent's delay or noise withdraws it."""
    from fleet.io.guarantees import sampled_theory
    from fleet.io.scenario import load_scenario

    def block(*sets):
        sc = load_scenario("demos/sampled_fleet.toml", list(sets))
        system, info = build_system(sc)
        return sampled_theory(sc, system, info["observers"])

    assert block()["meets"] is True
    out = block(override)
    assert out["max_period_s"] is None and why in out["condition"]

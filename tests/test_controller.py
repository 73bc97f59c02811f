"""FleetController: the interface, its observer update per tick, and the sampled loop."""

from __future__ import annotations

import numpy as np
import oracle
import pytest
import scipy.linalg
from helpers import PAPER_ADVANCED, PAPER_SIMPLE, point_mass_fleet, scenario, stacked

from fleet.controller.controller import FleetController
from fleet.errors import FleetError
from fleet.io.build import build_system
from fleet.io.scenario import load_scenario
from fleet.loop.simulation import simulate


def _arm_system(observer: dict):
    raw = point_mass_fleet(
        [[0.3, -0.5], [2.0, 1.2]],
        R=0.3,
        r=0.1,
        k=5.0,
        b=3.0,
        observer=observer,
        disturbance=[{"type": "constant", "value": [1.0, -2.0]}],
    )
    for a in raw["agents"]:
        a["robot"] = "two_link_arm"
    raw["agents"][1]["d_hat0"] = [0.5, 0.25]
    return build_system(scenario(raw))[0]


ADVANCED = {"type": "advanced", "L": [[6.0, 1.0], [0.0, 4.0]]}
SIMPLE = {"type": "simple", "s": 8.0}


# ----------------------------------------------------------------- interface
def test_controller_from_scenario_path_matches_continuous_law_at_start():
    ctrl = FleetController.from_scenario(str(PAPER_ADVANCED))
    system = build_system(load_scenario(PAPER_ADVANCED))[0]  # the simulator's loop, to compare with
    y = system.initial_state()
    qs, vs, _ = system.split(y)
    ctrl.reset([q.copy() for q in qs], [v.copy() for v in vs])
    for d_hat in ctrl.d_hat:
        np.testing.assert_allclose(d_hat, 0.0, atol=1e-12)  # d̂(0) = 0 as in the paper
    taus = ctrl(0.0, list(qs), list(vs))
    _, _, info = system.rates(0.0, y, record=True)
    for got, want in zip(taus, info["tau"], strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-13)
    taus[0][:] = 1e9  # the caller owns the returned arrays
    np.testing.assert_allclose(ctrl(0.0, list(qs), list(vs))[0], info["tau"][0], rtol=1e-13)


@pytest.mark.parametrize("observer", [SIMPLE, ADVANCED])
def test_controller_reset_sets_initial_estimates(observer):
    system = _arm_system(observer)
    ctrl = FleetController(system.spec)
    with pytest.raises(FleetError, match="reset"):
        ctrl(0.0, [a.q0 for a in system.agents], [a.v0 for a in system.agents])
    with pytest.raises(FleetError, match="reset"):
        _ = ctrl.d_hat
    ctrl.reset([a.q0 for a in system.agents], [np.array([0.2, -0.1]), np.zeros(2)])
    np.testing.assert_allclose(ctrl.d_hat[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(ctrl.d_hat[1], [0.5, 0.25], atol=1e-12)
    ctrl.d_hat[0][:] = 7.0  # a copy
    np.testing.assert_allclose(ctrl.d_hat[0], 0.0, atol=1e-12)


def test_controller_rejects_bad_measurements_and_time_going_back():
    system = _arm_system(SIMPLE)
    ctrl = FleetController(system.spec)
    q = [a.q0 for a in system.agents]
    v = [np.zeros(2), np.zeros(2)]
    with pytest.raises(FleetError, match="expected 2"):
        ctrl.reset(q[:1], v[:1])
    with pytest.raises(FleetError, match="shape"):
        ctrl.reset([np.zeros(3), q[1]], v)
    ctrl.reset(q, v)
    ctrl(1.0, q, v)
    with pytest.raises(FleetError, match="back in time"):
        ctrl(0.5, q, v)


# ----------------------------------------------------- observer update per tick
def _held_terms(a, q, v, tau, delta):
    """(A, u) of the observer ODE δ̇ = −A δ + u with (q, q̇, τ) held, from the nominal model (oracle)."""
    rb, obs = a.robot, a.observer
    M, nle = rb.mass_matrix(q), rb.nonlinear_effects(q, v)
    if obs.kind == "simple":
        A = obs.s * np.linalg.inv(M)
        return A, A @ (nle - tau - oracle.observer_p(obs, q, v))
    K = rb.mass_matrix_jacobian(q, v)
    L = np.array(obs.L)
    return L, oracle.advanced_delta_rate(obs, q, v, np.zeros(a.nv), tau, nle, M @ v, K)


@pytest.mark.parametrize("observer", [SIMPLE, ADVANCED])
def test_observer_tick_is_backward_euler_of_the_held_observer_ode(rng, observer):
    """One tick of h: (I + hA) δ⁺ = δ + h u with A, u of the nominal model at the held values."""
    system = _arm_system(observer)
    ctrl = FleetController(system.spec)
    q = [a.q0 + rng.normal(scale=0.3, size=2) for a in system.agents]
    v = [rng.normal(size=2) for _ in system.agents]
    ctrl.reset(q, v)
    taus = ctrl(0.0, q, v)
    deltas = [ctrl.law.delta[i, :2].copy() for i in range(2)]
    for h in (1e-3, 0.05, 2.0):
        ctrl.reset(q, v)
        ctrl(0.0, q, v)
        ctrl.law.delta_step(h)
        for i, a in enumerate(system.agents):
            A, u = _held_terms(a, q[i], v[i], taus[i], deltas[i])
            want = np.linalg.solve(np.eye(2) + h * A, deltas[i] + h * u)
            np.testing.assert_allclose(ctrl.law.delta[i, :2], want, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("observer", [SIMPLE, ADVANCED])
def test_observer_ticks_converge_to_the_exact_flow_at_first_order(rng, observer):
    """n ticks of T/n with everything held approach exp(−AT) δ + A⁻¹(I − exp(−AT)) u: error ∝ 1/n."""
    system = _arm_system(observer)
    ctrl = FleetController(system.spec)
    q = [a.q0 for a in system.agents]
    v = [rng.normal(size=2) for _ in system.agents]
    ctrl.reset(q, v)
    taus = ctrl(0.0, q, v)
    a = system.agents[0]
    delta0 = ctrl.law.delta[0, :2].copy()
    A, u = _held_terms(a, q[0], v[0], taus[0], delta0)
    T = 0.2
    E = scipy.linalg.expm(-A * T)
    exact = E @ delta0 + np.linalg.solve(A, (np.eye(2) - E) @ u)
    errors = []
    for n in (20, 40, 80):
        delta = ctrl.law.delta.copy()
        delta[0, :2] = delta0
        ctrl.law.set_delta(delta)  # and d̂ = δ + p at the held measurement
        tau = ctrl.law.tau.copy()
        tau[0, :2] = taus[0]
        ctrl.law.hold_torques(tau)
        for _ in range(n):
            ctrl.law.delta_step(T / n)
        errors.append(float(np.linalg.norm(ctrl.law.delta[0, :2] - exact)))
    assert errors[0] > 1e-8
    for e1, e2 in zip(errors, errors[1:], strict=False):
        assert 1.7 < e1 / e2 < 2.3  # first order


def test_observer_tick_is_stable_at_any_gain_and_rate(rng, monkeypatch):
    """A simple observer with s h / λ_min(M) > 10³ (explicit Euler would explode): with the
    measurement and τ held, tick after tick δ settles at the ODE's fixed point, where the
    estimate is the lumped disturbance that the held state implies: d̂ = C q̇ + g − τ (q̈ = 0).
    (A closed loop at such gains is refused by the build's stiffness check; the tick alone is tested.)"""
    import fleet.io.build

    monkeypatch.setattr(fleet.io.build, "_check_stiffness", lambda *a, **k: None)
    system = _arm_system({"type": "simple", "s": 2000.0})
    ctrl = FleetController(system.spec)
    q = [a.q0 for a in system.agents]
    v = [rng.normal(size=2) for _ in system.agents]
    ctrl.reset(q, v)
    taus = ctrl(0.0, q, v)
    law = ctrl.law
    lam = min(np.linalg.eigvalsh(a.robot.mass_matrix(a.q0))[0] for a in system.agents)
    h = 0.05
    assert 2000.0 * h / lam > 1e3
    for _ in range(30):
        law.delta_step(h)
    for i, a in enumerate(system.agents):
        d_hat = law.delta[i, :2] + law.p[i, :2]
        want = a.robot.nonlinear_effects(q[i], v[i]) - taus[i]
        np.testing.assert_allclose(d_hat, want, rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------- sampled loop
@pytest.mark.parametrize("path", [PAPER_ADVANCED, PAPER_SIMPLE])
def test_sampled_loop_converges_to_the_continuous_loop_at_first_order(path):
    """simulation.control_rate f at dt = 1 ms: the FleetController in the loop (zero-order hold)
    tracks the continuous closed loop, and halving the tick halves the difference."""
    common = ["simulation.duration=0.5", "simulation.dt=0.00025", "simulation.record_dt=0.01"]
    cont = simulate(load_scenario(path, common))
    diffs = []
    for rate in (500, 1000, 2000):
        samp = simulate(load_scenario(path, [*common, f"simulation.control_rate={rate}"]))
        assert cont.ok and samp.ok and samp.summary["control_rate"] == rate
        assert samp.summary["collision_free"]
        x_c, x_s = cont.arrays["x"], samp.arrays["x"]
        v_c, v_s = stacked(cont, "v"), stacked(samp, "v")
        assert np.abs(x_s - x_c).max() <= 1e-2 * np.abs(x_c).max()
        diffs.append(float(np.abs(v_s - v_c).max()))
    assert diffs[0] > 1e-9
    for d1, d2 in zip(diffs, diffs[1:], strict=False):
        assert 1.6 < d1 / d2 < 2.4, diffs  # first order in the tick


def test_sampled_run_builds_one_law_the_controllers(monkeypatch):
    """A sampled run closes through the FleetController's law: one FleetLaw is built (as for a
    continuous run), no second one to hold the plant's state."""
    from fleet.controller import law as law_module

    built = []
    init = law_module.FleetLaw.__init__

    def counting(self, spec):
        built.append(self)
        init(self, spec)

    monkeypatch.setattr(law_module.FleetLaw, "__init__", counting)
    common = ["simulation.duration=0.05", "simulation.dt=0.001", "simulation.record_dt=0.01"]
    samp = simulate(load_scenario(PAPER_SIMPLE, [*common, "simulation.control_rate=100"]))
    assert samp.ok and len(built) == 1
    cont = simulate(load_scenario(PAPER_SIMPLE, common))
    assert cont.ok and len(built) == 2


# ------------------------------------------------------------ API for real arms
def test_controller_doc_example_runs_as_written(monkeypatch):
    import re

    from helpers import REPO

    monkeypatch.chdir(REPO)
    text = (REPO / "docs" / "controller.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    env: dict = {}
    exec(compile(code, "docs/controller.md", "exec"), env)  # noqa: S102 - the documentation's own example
    assert len(env["tau_list"]) == 3 and all(t.shape == (6,) for t in env["tau_list"])
    assert all(np.all(np.isfinite(d)) for d in env["d_hat"])


def test_joint_names_locked_values_and_continuous_joint_angles(rng):
    from fleet.robot import Robot

    panda = Robot.load("panda", locked_joints=["panda_finger_joint1", "panda_finger_joint2"])
    assert panda.locked_joint_values == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    assert len(panda.joint_names) == panda.nv == 7
    kinova = Robot.load("kinova")
    assert kinova.nq > kinova.nv  # continuous joints as (cos, sin)
    angles = rng.uniform(-np.pi, np.pi, kinova.nv)
    q = kinova.q_from_angles(angles)
    np.testing.assert_allclose(kinova.angles_from_q(q), angles, atol=1e-12)
    # the same configuration as Pinocchio's integrate from the neutral one along the angles
    np.testing.assert_allclose(q, kinova.integrate(kinova.neutral(), angles), atol=1e-12)


def test_the_controller_takes_only_the_fleet_spec_and_its_outputs_are_read_only():
    import dataclasses

    system = _arm_system(SIMPLE)
    with pytest.raises(FleetError, match="FleetSpec"):
        FleetController(system)  # not the simulator's closed loop
    spec = system.spec
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.gains = None
    ctrl = FleetController(spec)
    assert ctrl.robots == tuple(a.robot for a in system.agents) and not hasattr(ctrl, "system")
    ctrl.reset([a.q0 for a in system.agents], [a.v0 for a in system.agents])
    for view in (ctrl.law.tau, ctrl.law.d_hat, ctrl.law.delta, ctrl.law.p, ctrl.law.points, ctrl.law.saturated,
                 spec.layout.flat_index, spec.layout.point_owner, spec.laplacian, spec.agents[0].q0):
        with pytest.raises(ValueError, match="read-only"):
            view[...] = 0


def test_layout_maps_flat_vectors_and_padded_rows_both_ways(rng):
    """A heterogeneous fleet (nv 2, 6 and 7; nq 8 for a continuous-joint arm): rows ↔ flat vectors."""
    from fleet.controller.layout import Layout

    lay = Layout.build(nq=[2, 6, 8], nv=[2, 6, 7], points=[1, 3, 2])
    assert (lay.N, lay.n, lay.nq_total, lay.nv_total, lay.P) == (3, 7, 16, 15, 6)
    assert not lay.uniform and not lay.euclidean
    assert lay.q_slices[2] == slice(8, 16) and lay.v_slices[1] == slice(2, 8)
    np.testing.assert_array_equal(lay.point_owner, [0, 1, 1, 1, 2, 2])
    np.testing.assert_array_equal(lay.point_index, [0, 1, 4, 6])
    flat = rng.normal(size=lay.nv_total)
    rows = np.zeros((lay.N, lay.n))
    for i, sl in enumerate(lay.v_slices):
        rows[i, : lay.nv[i]] = flat[sl]
    np.testing.assert_array_equal(lay.flatten(rows), flat)
    for got, want in zip(lay.rows(rows), lay.split_v(flat), strict=True):
        np.testing.assert_array_equal(got, want)
    assert Layout.build([3, 3], [3, 3], [1, 1]).uniform


def test_the_plant_and_the_controller_each_own_their_state():
    """The measurement step copies: changing the plant's state leaves the controller's input as measured."""
    system = build_system(load_scenario(PAPER_SIMPLE))[0]
    y = system.initial_state()
    system.rates(0.0, y)
    law, plant = system.law, system.plant
    points = law.points.copy()  # joint space: the measured q rows
    moved = y.copy()
    moved[: system.nq_total] += 1.0
    plant.set_state(moved)
    np.testing.assert_array_equal(law.points, points)
    np.testing.assert_array_equal(plant.Q, moved[: system.nq_total].reshape(plant.Q.shape))
    assert not np.shares_memory(plant.Q, law.points) and not np.shares_memory(plant.TAU, law.tau)


def test_evaluate_is_measure_then_torques_in_one_call(rng):
    """FleetLaw.evaluate (the kinematics copies and the law in one compiled call) gives bit for bit what
    measure() then torques() give: τ, d̂, δ̇ and the clipped-torque counts, at seeded states."""
    system = _arm_system(ADVANCED)
    law = system.law
    assert law._fused is not None  # the fused path is the one exercised here
    y0 = system.initial_state()
    for _ in range(3):
        y = y0 + 0.2 * rng.standard_normal(y0.shape)
        system.load(y)
        s0 = law.saturated.copy()
        d1 = law.evaluate(True, True)
        out1 = (law.tau.copy(), law.d_hat.copy(), law.delta_rate.copy(), law.saturated - s0)
        s0 = law.saturated.copy()
        law.measure()
        d2 = law.torques(True, True)
        out2 = (law.tau.copy(), law.d_hat.copy(), law.delta_rate.copy(), law.saturated - s0)
        assert d1 == d2
        for a, b in zip(out1, out2, strict=True):
            np.testing.assert_array_equal(a, b)

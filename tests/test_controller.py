"""FleetController: the interface, its exact observer update, and the sampled loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from helpers import PAPER_ADVANCED, PAPER_SIMPLE, point_mass_fleet, random_spd, scenario, stacked

from fleet.build import build_system
from fleet.controller import FleetController, _linear_flow
from fleet.errors import FleetError
from fleet.scenario import load_scenario
from fleet.simulation import simulate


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
    system = ctrl.system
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
    ctrl = FleetController(system)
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
    ctrl = FleetController(system)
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


# ------------------------------------------------------ exact observer update
def test_linear_flow_scalar_closed_form():
    for a, u, x0, h in [
        (3.0, 2.0, 1.0, 0.1),
        (20.0, -5.0, 4.0, 1e-3),
        (0.01, 1.0, 0.0, 50.0),
        (7.0, 0.0, 2.0, 10.0),
    ]:
        want = math.exp(-a * h) * x0 + (1 - math.exp(-a * h)) * u / a
        got = _linear_flow(np.array([[a]]), np.array([u]), np.array([x0]), h)
        assert got[0] == pytest.approx(want, rel=1e-12, abs=1e-14)


def test_linear_flow_matrix_closed_form_and_semigroup(rng):
    for A in (
        random_spd(rng, 3),
        np.array([[6.0, 1.0], [0.0, 4.0]]),
        np.array([[1.0, 2.0], [-2.0, 1.0]]),
    ):
        n = len(A)
        u, x0 = rng.normal(size=n), rng.normal(size=n)
        h = 0.37
        E = scipy.linalg.expm(-A * h)
        want = E @ x0 + np.linalg.solve(
            A, (np.eye(n) - E) @ u
        )  # ∫_0^h e^{-As} ds = A⁻¹(I − e^{-Ah})
        np.testing.assert_allclose(_linear_flow(A, u, x0, h), want, rtol=1e-10, atol=1e-12)
        two = _linear_flow(A, u, _linear_flow(A, u, x0, 0.1), 0.27)
        np.testing.assert_allclose(two, want, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("observer", [SIMPLE, ADVANCED])
def test_observer_update_is_exact_for_held_inputs(rng, observer):
    """With (q, q̇, τ) held over a tick, the controller's δ equals the solution of the
    continuous observer's ODE δ̇ = FleetSystem.delta_rate(...) (solved by scipy)."""
    system = _arm_system(observer)
    ctrl = FleetController(system)
    q = [a.q0 + rng.normal(scale=0.2, size=2) for a in system.agents]
    v = [rng.normal(size=2) for _ in system.agents]
    ctrl.reset(q, v)
    taus = ctrl(0.0, q, v)
    delta0 = [d.copy() for d in ctrl._delta]
    h = 0.05  # a slow tick: many observer time constants would break a naive Euler update
    ctrl(h, q, v)
    for i, a in enumerate(system.agents):
        mass = a.robot._mass_terms(q[i], v[i])

        def f(t, d, i=i, a=a, mass=mass):
            return system.delta_rate(a, q[i], v[i], d, taus[i], mass)

        sol = scipy.integrate.solve_ivp(
            f, (0.0, h), delta0[i], method="DOP853", rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(ctrl._delta[i], sol.y[:, -1], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(
            ctrl.d_hat[i], sol.y[:, -1] + system._p(a, q[i], v[i]), rtol=1e-9, atol=1e-9
        )


# ------------------------------------------------------------- sampled loop
@pytest.mark.parametrize(("path", "bound"), [(PAPER_ADVANCED, 0.05), (PAPER_SIMPLE, 1e-6)])
def test_fine_sampled_loop_agrees_with_continuous_loop(path, bound):
    """simulation.control_rate = 1000 Hz at dt = 1 ms: the FleetController in the loop
    (zero-order hold) tracks the continuous closed loop, states and observer errors."""
    common = ["simulation.duration=0.5", "simulation.dt=0.001", "simulation.record_dt=0.01"]
    cont = simulate(load_scenario(path, common))
    samp = simulate(load_scenario(path, [*common, "simulation.control_rate=1000"]))
    assert cont.ok and samp.ok
    assert samp.summary["control_rate"] == 1000
    x_c, x_s = cont.arrays["x"], samp.arrays["x"]
    assert np.abs(x_s - x_c).max() <= 2e-3 * np.abs(x_c).max()
    v_c, v_s = stacked(cont, "v"), stacked(samp, "v")
    assert np.abs(v_s - v_c).max() <= 1e-2 * np.abs(v_c).max()
    # the observers: d̂ follows the continuous observer (well inside the bound c ω = 0.71 / η)
    assert np.abs(samp.arrays["e_norm"] - cont.arrays["e_norm"]).max() <= bound
    assert samp.summary["collision_free"]

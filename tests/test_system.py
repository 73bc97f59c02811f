"""The closed loop (FleetSystem): state layout, control law (14), observer error dynamics,
the Lyapunov function (18) and its derivative (19), on point masses and two-link arms."""

from __future__ import annotations

import itertools

import numpy as np
import oracle
import pytest
from helpers import avoidance_gradient, avoidance_value, point_mass_fleet, scenario, stacked

from fleet.io.build import build_system
from fleet.loop.integrators import STEPPERS
from fleet.loop.simulation import simulate

AMP, FREQ, CONST = np.array([3.0, 2.0]), np.array([1.0, 2.0]), np.array([1.0, -0.5])


def _d(t):
    return CONST + AMP * np.sin(FREQ * t)


def _d_rate(t):
    return AMP * FREQ * np.cos(FREQ * t)


def arm_pair(
    observer: dict, disturbance: list, *, q0=((0.3, -0.5), (2.0, 1.2)), R=0.3, r=0.1, **kw
) -> dict:
    """Two two-link arms (with gravity) in joint space; far apart unless q0 says otherwise."""
    raw = point_mass_fleet(
        q0, R=R, r=r, k=5.0, b=3.0, observer=observer, disturbance=disturbance, **kw
    )
    for a in raw["agents"]:
        a["robot"] = "two_link_arm"
    return raw


SINE = [
    {"type": "constant", "value": CONST.tolist()},
    {"type": "sine", "amplitude": AMP.tolist(), "frequency": FREQ.tolist()},
]
CONSTANT = [{"type": "constant", "value": [2.0, -1.0]}]
ADVANCED = {"type": "advanced", "L": [[6.0, 1.0], [0.0, 4.0]], "r": "identity"}
SIMPLE = {"type": "simple", "s": 8.0}


@pytest.fixture(params=["rates", "oracle"])
def rates_of(request):
    """Both evaluations of ẏ: the simulator's (fleet.controller.law + fleet.plant.plant) and the per-agent oracle."""

    def get(system):
        if request.param == "oracle":
            return lambda t, y, record=False: oracle.rates(system, t, y, record)
        return system.rates

    return get


def _trajectory(system, duration=0.6, dt=1e-3, every=50):
    """States along an RK4 trajectory of the continuous closed loop, every ``every`` steps."""
    y, states = system.initial_state(), []
    for n in range(int(round(duration / dt)) + 1):
        t = n * dt
        k1 = system.rates(t, y)[0]
        if n % every == 0:
            states.append((t, y.copy()))
        y = STEPPERS["rk4"](system, t, y, dt, k1)
    return states


def _mdot_times_v(robot, q, v, h=1e-6):
    """Ṁ(q) q̇ = (∂(M q̇)/∂q) q̇ by a central difference of M along q̇ (oracle)."""
    return (robot.mass_matrix(q + h * v) - robot.mass_matrix(q - h * v)) @ v / (2 * h)


# ---------------------------------------------------------------- state layout
def test_initial_state_layout_and_initial_estimate():
    raw = arm_pair(ADVANCED, SINE)
    raw["agents"][0]["v0"] = [0.1, -0.2]
    raw["agents"][1]["d_hat0"] = [0.5, 0.25]
    system, _ = build_system(scenario(raw))
    y = system.initial_state()
    assert y.shape == (system.nq_total + 2 * system.nv_total,) == (12,)
    qs, vs, deltas = system.split(y)
    np.testing.assert_array_equal(np.concatenate(qs), [0.3, -0.5, 2.0, 1.2])
    np.testing.assert_array_equal(np.concatenate(vs), [0.1, -0.2, 0.0, 0.0])
    d_hats = oracle.estimates(system, qs, vs, deltas)
    np.testing.assert_allclose(d_hats[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(d_hats[1], [0.5, 0.25], atol=1e-12)


def test_rates_are_velocities_and_forward_dynamics(rates_of):
    system, _ = build_system(scenario(arm_pair(ADVANCED, SINE)))
    for t, y in _trajectory(system, duration=0.3, every=100):
        dy, _, info = rates_of(system)(t, y, record=True)
        qs, vs, _ = system.split(y)
        nv = system.nv_total
        np.testing.assert_array_equal(dy[:nv], np.concatenate(vs))
        for i, a in enumerate(system.agents):
            M = a.robot.mass_matrix(qs[i])
            qdd = np.linalg.solve(
                M, info["tau"][i] + _d(t) - a.robot.nonlinear_effects(qs[i], vs[i])
            )
            np.testing.assert_allclose(dy[nv:][system.v_slices[i]], qdd, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(info["d"][i], _d(t), rtol=1e-14)


# ------------------------------------------------------------ control law (14)
def _law_oracle(system, raw, qs, vs, d_hats, neighbors_only):
    """τ_i of (14) from the paper's formula (joint space, point masses: J = I, g = 0)."""
    X = np.array(qs)
    N = len(X)
    k, b = raw["control"]["k"], raw["control"]["b"]
    R, r = raw["formation"]["sensing_radius"], raw["formation"]["avoidance_radius"]
    target = np.array(raw["formation"]["target"])
    C = np.array([a.get("offset", [0.0] * X.shape[1]) for a in raw["agents"]])
    nbrs = {i: set() for i in range(N)}
    for i, j in system.edges:
        nbrs[i].add(j)
        nbrs[j].add(i)
    taus = []
    for i, a in enumerate(system.agents):
        f = k * (X[i] - target) if i == 0 else np.zeros(X.shape[1])
        f = f + k * sum(((X[i] - C[i]) - (X[j] - C[j]) for j in nbrs[i]), np.zeros(X.shape[1]))
        others = nbrs[i] if neighbors_only else set(range(N)) - {i}
        f = f + sum((avoidance_gradient(X[i], X[j], R, r) for j in others), np.zeros(X.shape[1]))
        nv = np.linalg.norm(vs[i])
        robust = a.robust_gain * vs[i] / nv if nv > 0 else 0.0
        taus.append(-b * vs[i] - f - d_hats[i] - robust)
    return taus


@pytest.mark.parametrize("avoid", ["all", "neighbors"])
def test_control_law_matches_paper_formula(rng, avoid, rates_of):
    pos = np.array([[0.0, 0.0], [12.0, 0.0], [6.0, 10.5], [-8.0, 9.0], [20.0, 8.0]])
    raw = point_mass_fleet(
        pos, edges=[(0, 1), (1, 2), (2, 3), (1, 4)], R=15.0, r=10.0, k=3.0, b=7.0
    )
    raw["formation"]["avoid"] = avoid
    raw["formation"]["target"] = [1.0, -2.0]
    for a, off in zip(raw["agents"], rng.normal(size=(5, 2)), strict=True):
        a["offset"] = off.tolist()
    raw["disturbance"] = [{"type": "constant", "value": [1.0, 2.0]}]
    system, _ = build_system(scenario(raw))
    y = system.initial_state()
    nq, nv = system.nq_total, system.nv_total
    y[nq : nq + nv] = rng.normal(size=nv)
    y[nq + 2] = y[nq + 3] = 0.0  # one agent at rest: robust term 0
    y[nq + nv :] = rng.normal(size=nv)
    qs, vs, deltas = system.split(y)
    _, _, info = rates_of(system)(0.0, y, record=True)
    d_hats = [deltas[i] + 20.0 * vs[i] for i in range(system.N)]  # simple observer, s = 20
    for got, d_hat in zip(info["d_hat"], d_hats, strict=True):
        np.testing.assert_allclose(got, d_hat, rtol=1e-13)
    expected = _law_oracle(system, raw, qs, vs, d_hats, avoid == "neighbors")
    close = [np.linalg.norm(pos[i] - pos[j]) < 15.0 for i, j in itertools.combinations(range(5), 2)]
    assert sum(close) >= 3  # the avoidance term is exercised
    for got, want in zip(info["tau"], expected, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11)


def test_control_law_compensates_gravity_on_arms():
    raw = arm_pair(SIMPLE, CONSTANT)
    system, _ = build_system(scenario(raw))
    y = system.initial_state()
    qs, vs, _ = system.split(y)
    _, _, info = system.rates(0.0, y, record=True)
    target = np.zeros(2)
    X = np.array(qs)
    for i, a in enumerate(system.agents):
        # at rest with d̂ = 0: τ = g(q) − k(α(x_i − x*) + Σ_j (x_i − x_j)), 1 edge, far apart
        f = 5.0 * ((X[i] - target) * (i == 0) + (X[i] - X[1 - i]))
        np.testing.assert_allclose(info["tau"][i], a.robot.gravity(qs[i]) - f, rtol=1e-12)
    raw["control"]["gravity_compensation"] = False
    system, _ = build_system(scenario(raw))
    _, _, info2 = system.rates(0.0, system.initial_state(), record=True)
    np.testing.assert_allclose(
        info["tau"][0] - info2["tau"][0], system.agents[0].robot.gravity(qs[0]), rtol=1e-12
    )


# --------------------------------------------------------- observer dynamics
@pytest.mark.parametrize(
    ("observer", "disturbance"), [(SIMPLE, CONSTANT), (SIMPLE, SINE), (ADVANCED, SINE)]
)
def test_observer_error_dynamics_on_two_link_arms(observer, disturbance, rates_of):
    """ė = ḋ − s M⁻¹ e (simple; = −s M⁻¹ e for constant d) and ė = −L e + ḋ (advanced).

    ė is computed from the closed loop's rates as ḋ − (δ̇ + ṗ), with ṗ = s q̈ (simple) or
    ṗ = L(Ṁq̇ + M q̈) + q̇ (advanced, r(q) = q), Ṁq̇ by finite differences of M(q).
    """
    system, _ = build_system(scenario(arm_pair(observer, disturbance)))
    nv = system.nv_total
    L = np.array(observer.get("L", np.eye(2)))
    checked = 0
    for t, y in _trajectory(system):
        dy = rates_of(system)(t, y)[0]
        qs, vs, deltas = system.split(y)
        for i, a in enumerate(system.agents):
            sl = system.v_slices[i]
            q, v, qdd, ddelta = qs[i], vs[i], dy[nv:][sl], dy[2 * nv :][sl]
            d, d_rate = a.disturbance(t), a.disturbance.rate(t)
            if disturbance is SINE:
                np.testing.assert_allclose(d_rate, _d_rate(t), rtol=1e-13, atol=1e-13)
            M = a.robot.mass_matrix(q)
            if observer is SIMPLE:
                e = d - (deltas[i] + 8.0 * v)
                e_rate = d_rate - (ddelta + 8.0 * qdd)
                expected = d_rate - 8.0 * np.linalg.solve(M, e)
            else:
                e = d - (deltas[i] + L @ M @ v + q)
                p_rate = L @ (_mdot_times_v(a.robot, q, v) + M @ qdd) + v
                e_rate = d_rate - (ddelta + p_rate)
                expected = -L @ e + d_rate
            scale = 1.0 + np.abs(expected).max() + np.abs(ddelta).max()
            np.testing.assert_allclose(e_rate, expected, rtol=0, atol=1e-7 * scale)
            checked += np.linalg.norm(v) > 1e-2  # the arms really move
    assert checked >= 10


@pytest.mark.parametrize(
    ("observer", "disturbance"), [(SIMPLE, CONSTANT), pytest.param(ADVANCED, SINE, marks=pytest.mark.slow)]
)
def test_observer_error_dynamics_along_simulated_trajectory(observer, disturbance):
    """Fourth-order central differences of the recorded e = d − d̂ against the error ODE.

    (s M⁻¹ reaches ~400/s on this arm, so the step is small and the stencil of high order.)
    """
    dt = 5e-4
    raw = arm_pair(observer, disturbance, duration=0.5, dt=dt)
    res = simulate(scenario(raw))
    assert res.ok
    system, _ = build_system(scenario(raw))
    e = stacked(res, "d") - stacked(res, "d_hat")  # (T, N, 2)
    q, v = stacked(res, "q"), stacked(res, "v")
    e_rate = (-e[4:] + 8 * e[3:-1] - 8 * e[1:-3] + e[:-4]) / (12 * dt)
    t = res.t[2:-2]
    L = np.array(observer.get("L", np.eye(2)))
    for i, a in enumerate(system.agents):
        for k in range(0, len(t), 25):
            qk, ek = q[k + 2, i], e[k + 2, i]
            d_rate = a.disturbance.rate(t[k])
            if observer is SIMPLE:
                want = d_rate - 8.0 * np.linalg.solve(a.robot.mass_matrix(qk), ek)
            else:
                want = -L @ ek + d_rate
            np.testing.assert_allclose(
                e_rate[k, i], want, rtol=0, atol=1e-4 * (1 + np.abs(want).max())
            )
    assert np.abs(v).max() > 0.1


def test_simple_observer_error_decays_with_rate_s_over_sigma_on_arms():
    """(7) with the corrected exponent: ||e(t)|| <= ||e(0)|| exp(−s t/σ̄), σ̄ = max ||M(q)||."""
    raw = arm_pair(SIMPLE, CONSTANT, duration=1.5, dt=1e-3, record_dt=1e-2)
    res = simulate(scenario(raw))
    system, _ = build_system(scenario(raw))
    robot = system.agents[0].robot
    np.testing.assert_allclose(
        robot.mass_matrix([0.0, 0.7]), robot.mass_matrix([2.0, 0.7])
    )  # M(q2) only
    sigma = max(
        np.linalg.eigvalsh(robot.mass_matrix([0.0, q2]))[-1]
        for q2 in np.linspace(-np.pi, np.pi, 721)
    )
    e = res.arrays["e_norm"]
    bound = e[0] * np.exp(-8.0 * res.t / sigma)[:, None]
    assert np.all(e <= bound * (1 + 1e-6) + 1e-12)
    # and the decay really is faster than for the lightest inertia (the bound is not vacuous)
    assert e[-1].max() < 1e-3 * e[0].max()


# ------------------------------------------------------------ Lyapunov (18)
def _v_col_oracle(system, raw, y):
    qs, vs, _ = system.split(y)
    k = raw["control"]["k"]
    R, r = raw["formation"]["sensing_radius"], raw["formation"]["avoidance_radius"]
    X = np.array(qs)
    kin = sum(0.5 * vs[i] @ a.robot.mass_matrix(qs[i]) @ vs[i] for i, a in enumerate(system.agents))
    form = (
        0.5
        * k
        * (
            np.sum((X[0] - np.array(raw["formation"]["target"])) ** 2)
            + sum(np.sum((X[i] - X[j]) ** 2) for i, j in system.edges)
        )
    )
    # ½ Σ_i Σ_{j≠i} V_ij = Σ over unordered pairs
    pot = sum(
        avoidance_value(np.linalg.norm(X[i] - X[j]), R, r)
        for i, j in itertools.combinations(range(len(X)), 2)
    )
    return kin, form, pot


def _close_arms(observer, disturbance):
    # joint-space distance 0.2 < R = 0.3: the avoidance potential is active
    return arm_pair(observer, disturbance, q0=((0.3, -0.5), (0.45, -0.37)))


def test_lyapunov_function_matches_eq_18(rng):
    raw = _close_arms(SIMPLE, CONSTANT)
    system, _ = build_system(scenario(raw))
    y = system.initial_state()
    nq, nv = system.nq_total, system.nv_total
    for _ in range(5):
        y[nq : nq + nv] = rng.normal(size=nv)
        kin, form, pot = _v_col_oracle(system, raw, y)
        assert system.lyapunov(y) == pytest.approx(kin + form + pot, rel=1e-12)
        assert kin > 0 and form > 0 and pot > 0


@pytest.mark.parametrize(("observer", "disturbance"), [(SIMPLE, CONSTANT), (ADVANCED, SINE)])
def test_lyapunov_derivative_is_eq_19(rng, observer, disturbance, rates_of):
    """Along the closed loop, exactly (P3, gravity compensated):

        V̇_col = −b Σ||q̇_i||² + Σ q̇_iᵀ e_i − Σ ρ_i ||q̇_i||.

    Hence V̇ <= −b||q̇||² whenever ||e_i|| <= ρ_i, which is (19). Checked on two arms
    within R of each other at random velocities and observer states.
    """
    raw = _close_arms(observer, disturbance)
    system, _ = build_system(scenario(raw))
    nq, nv = system.nq_total, system.nv_total
    b = raw["control"]["b"]
    for trial in range(6):
        y = system.initial_state()
        y[nq : nq + nv] = rng.normal(size=nv) * 0.5
        y[nq + nv :] += rng.normal(size=nv)
        t = 0.3 * trial
        dy, _, info = rates_of(system)(t, y, record=True)
        h = 1e-6
        v_dot = (
            system.lyapunov(system.advance(y, dy, h)) - system.lyapunov(system.advance(y, dy, -h))
        ) / (2 * h)
        _, vs, _ = system.split(y)
        want = 0.0
        for i, a in enumerate(system.agents):
            e = info["d"][i] - info["d_hat"][i]
            nvi = np.linalg.norm(vs[i])
            want += -b * nvi**2 + vs[i] @ e - a.robust_gain * nvi
        assert v_dot == pytest.approx(want, rel=1e-5, abs=1e-6 * system.lyapunov(y))
    assert (
        system.min_distance(system.kinematics(system.split(y)[0])[0])
        < raw["formation"]["sensing_radius"]
    )

"""The ultimate certificate (fleet/mathematics/certificate.py, limit_set.py, intervals.py,
fleet/io/certified.py): interval enclosures, the identities it rests on, and soundness
against simulated fleets (a deliberately smaller certificate is caught by the same check).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import DEMOS, point_mass_fleet, scenario

import fleet
from fleet.mathematics import certificate as cert
from fleet.mathematics import intervals
from fleet.mathematics.avoidance import pair_gradient_coefficient
from fleet.mathematics.intervals import Interval
from fleet.mathematics.limit_set import LimitSetProblem, _evaluate, _layout, _seeds, limit_set_bound


def test_interval_operations_enclose_their_values_at_random_points():
    rng = np.random.default_rng(0)
    a_lo, b_lo = rng.normal(0, 3, 500), rng.normal(0, 3, 500)
    A = Interval(a_lo, a_lo + rng.uniform(0, 2, 500))
    B = Interval(b_lo, b_lo + rng.uniform(0, 2, 500))
    P = Interval(np.abs(a_lo) + 0.1, np.abs(a_lo) + 1.0)
    for _ in range(20):
        x = A.lo + rng.uniform(0, 1, 500) * (A.hi - A.lo)
        y = B.lo + rng.uniform(0, 1, 500) * (B.hi - B.lo)
        p = P.lo + rng.uniform(0, 1, 500) * (P.hi - P.lo)
        assert np.all((A + B).contains(x + y)) and np.all((A - B).contains(x - y))
        assert np.all((A * B).contains(x * y)) and np.all(A.square().contains(x * x))
        assert np.all(P.reciprocal().contains(1.0 / p)) and np.all(P.sqrt().contains(np.sqrt(p)))
        assert np.all((A * 2.5 - 1.0).contains(x * 2.5 - 1.0))
    assert np.all(Interval(np.array([-1.0]), np.array([2.0])).square().lo == 0.0)


def test_compiled_outward_rounding_is_numpys_nextafter_bit_for_bit():
    """The intervals' one-ulp steps (compiled) equal np.nextafter on every class of double."""
    rng = np.random.default_rng(1)
    big, tiny = np.finfo(float).max, np.finfo(float).tiny
    edge = [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324, tiny, -tiny, big, -big, 1.0, -2.0, 1e-310]
    x = np.concatenate([edge, rng.normal(size=4000) * 10.0 ** rng.integers(-320, 300, 4000)])
    for step, towards in ((intervals._down, -np.inf), (intervals._up, np.inf)):
        with np.errstate(over="ignore"):
            want = np.nextafter(x, towards)
        cases = [(x, want), (x.reshape(-1, 2), want.reshape(-1, 2)), (x[::-3], want[::-3]), (x[:5], want[:5])]
        for arg, ref in cases:  # 1-D, 2-D, strided, below the compiled path's size
            got = step(arg)
            assert got.shape == ref.shape
            np.testing.assert_array_equal(got.view(np.int64), ref.view(np.int64))  # NaN included


def test_the_gradients_sum_to_the_master_term_the_pair_terms_cancel():
    """Σ_i ∇_iΦ = k(x_1 − x*) for a path graph with all-pairs avoidance (joint space)."""
    rng = np.random.default_rng(1)
    N, k, R, r = 5, 3.0, 2.0, 1.0
    X, target = rng.uniform(-2, 2, (N, 2)), rng.normal(size=2)
    edges = [(i, i + 1) for i in range(N - 1)]
    G = np.zeros_like(X)
    G[0] += k * (X[0] - target)
    for i, j in edges:
        G[i] += k * (X[i] - X[j])
        G[j] -= k * (X[i] - X[j])
    for i in range(N):
        for j in range(i + 1, N):
            d = X[i] - X[j]
            D = float(d @ d)
            if r * r < D < R * R:
                c = float(pair_gradient_coefficient(np.array(D), R, r))
                G[i] += c * d
                G[j] -= c * d
    assert np.allclose(G.sum(axis=0), k * (X[0] - target), atol=1e-9)


def test_averaged_error_bound_is_above_the_window_average_of_the_error_bound():
    J, T, s, sig = 2.0, 0.7, 4.0, 1.5
    lam = s / sig
    E = J / (1 - math.exp(-lam * T))  # the bound just after each jump, ultimately
    t = np.linspace(0, 200 * T, 2_000_001)
    e = E * np.exp(-lam * (t % T))
    bound = cert.averaged_error_bound(J, T, s, sig)
    assert bound == pytest.approx(E / (lam * T), rel=1e-12)  # (1/T) · ∫_0^∞ E e^{-λt} dt
    assert np.mean(e) <= bound and np.mean(e) == pytest.approx(J / (lam * T), rel=1e-4)
    assert cert.averaged_error_bound(0.0, T, s, sig) == 0.0


def test_pair_floor_and_virial_bound_from_their_definitions():
    R, r = 15.0, 10.0
    for T in (10.0, 300.0, 3000.0):
        d = cert.pair_floor(T, R, r, 1.0)
        assert cert._c_abs(d, R, r) * d >= T * (1 - 1e-6)  # below d_A a pair pushes more than T
        assert cert._c_abs(d * 1.001, R, r) * d * 1.001 < T
    dA = 10.3
    ds = np.linspace(dA, R, 20001)[:-1]
    assert 6 * np.max(np.array([cert._c_abs(x, R, r) for x in ds]) * ds**2) <= cert.virial_bound(dA, R, r, 1.0, 6)


def _paper_like_problem(B):
    k, vb = 10.0, 1.75e5
    edges = ((0, 1), (1, 2), (2, 3))
    pairs = tuple((i, j) for i in range(4) for j in range(i + 1, 4))
    F, dA = cert.formation_closed_form(vb, k, 1.0, 15.0, 10.0, B, 0.1206, 3, 6, True)
    box = np.sqrt(cert.hop_counts(4, edges)) * F
    return LimitSetProblem(k, 1.0, 15.0, 10.0, edges, pairs, np.zeros((4, 2)), B, float(B.sum()) / k, vb, dA, box), F


def test_limit_set_bound_is_above_every_equilibrium_and_below_the_closed_form():
    """The local minima of Φ are in 𝒜: the certified supremum is above each, and a smaller
    'certificate' (the largest of them × 0.9) is excluded by the same comparison."""
    p, F = _paper_like_problem(np.full(4, 10 / 7))
    free = _layout(p)
    pts = _seeds(p, free, 12)
    ok, form2, _ = _evaluate(p, free, pts, pts)
    assert ok.any()
    attained = math.sqrt(form2[ok].max())
    res = limit_set_bound(p, max_boxes=3000)
    assert attained <= res.formation and res.formation_attained <= res.formation
    assert not attained <= 0.9 * attained  # the check that catches a wrong (smaller) bound
    assert F < math.sqrt(2 * 1.75e5 / 10.0)  # the closed form improves on ½k‖SZ‖² ≤ V̄


# ------------------------------------------------------------------ soundness over random fleets
def _late_violations(res, master: float, formation: float) -> list[str]:
    """Where the last 5 % of the run (the certificate is a limit) leaves the certified set
    {‖x_1 − x*‖ ≤ master, ‖SZ‖ ≤ formation}."""
    t = res.arrays["t"]
    late = t >= 0.95 * t[-1]
    x1 = np.linalg.norm(res.arrays["x"][late, 0] - res.arrays["target"][late], axis=1)
    fe = res.arrays["formation_error"][late]
    out = []
    if x1.max() > master:
        out.append(f"master {x1.max():.4g} > {master:.4g}")
    if fe.max() > formation:
        out.append(f"formation {fe.max():.4g} > {formation:.4g}")
    return out


def _random_fleet(seed: int, space: str = "joint"):
    rng = np.random.default_rng(100 + seed)
    N = int(rng.integers(2, 4))
    r = float(rng.uniform(0.5, 1.5))
    R = r * float(rng.uniform(1.3, 2.0))
    pos = []
    while len(pos) < N:
        p = rng.uniform(-3 * R, 3 * R, 2)
        if all(np.linalg.norm(p - q) > 1.2 * r for q in pos):
            pos.append(p)
    if rng.integers(2):
        obs = {"type": "advanced", "L": float(rng.uniform(5, 10)), "r": "identity"}
        dist = [{"type": "sine", "amplitude": rng.uniform(0, 1, 2).tolist(),
                 "frequency": rng.uniform(0.5, 2, 2).tolist()}]
    else:
        obs = {"type": "simple", "s": float(rng.uniform(10, 30))}
        dist = [{"type": "pulses", "low": -0.5, "high": 0.5, "period": 0.7}]
    raw = point_mass_fleet(pos, graph="path", R=R, r=r, b=float(rng.uniform(4, 8)), k=float(rng.uniform(2, 6)),
                           observer=obs, disturbance=dist, duration=20.0, dt=2e-3, record_dt=0.02, seed=seed)
    if space == "task":
        raw["formation"]["space"] = "task"
        raw["formation"]["target"] = [0.0, 0.0, 0.0]
    return scenario(raw)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_random_joint_space_fleets_end_inside_their_certificate_and_the_all_time_bound(seed):
    res = fleet.simulate(_random_fleet(seed))
    th = res.summary["theory"]
    c = th["certified"]
    assert c["guaranteed"], c["reason"]
    assert _late_violations(res, c["master_error"], c["formation_error"]) == []
    x, v = res.arrays["x"], np.stack(res.agent_arrays["v"], axis=1)
    goal = res.arrays["target"][:, None] + res.arrays["offsets"] - res.arrays["offsets"][0]
    xi = np.sqrt(np.sum((x - goal) ** 2, axis=(1, 2)) + np.sum(v**2, axis=(1, 2)))
    assert xi.max() <= th["state_bound"]
    # a deliberately wrong certificate (half the measured late maxima) is caught by the same check
    ms = c["measured"]
    assert len(_late_violations(res, 0.5 * ms["master_error_late_max"], 0.5 * ms["formation_error_late_max"])) == 2


@pytest.mark.slow
def test_a_task_space_fleet_has_no_certificate_and_keeps_its_floor():
    res = fleet.simulate(_random_fleet(0, "task"))
    th = res.summary["theory"]
    assert th["certified"]["master_error"] is None and "task space" in th["certified"]["reason"]
    assert th["nu"] is None and th["g"] is None and "Cartesian" in th["task_space_note"]
    assert res.summary["min_distance"] >= th["r_bar"]
    assert np.max(res.arrays["V_col"]) <= th["V_col_bound"] * (1 + 1e-9)


def test_limit_set_bound_matches_a_fine_grid_for_two_agents():
    """N = 2 (one free coordinate after the rotation): 𝒜 is {s : |k s + κ c(s²) s| ≤ B_2,
    the same ≤ B_1 + kμ, Φ ≤ V̄, s ≥ d_floor}; its supremum of s² + μ² on a fine grid is below the
    certified bound and within the tolerance of it."""
    k, R, r, B = 2.0, 3.0, 1.0, np.array([0.3, 0.4])
    mu = float(B.sum()) / k
    p = LimitSetProblem(k, 1.0, R, r, ((0, 1),), ((0, 1),), np.zeros((2, 2)), B, mu, 50.0, 1.0 + 1e-6,
                        np.array([0.0, 8.0]))
    s = np.linspace(1.0 + 1e-6, 8.0, 2_000_001)
    c = np.where(s < R, 4 * (R * R - r * r) * (s * s - R * R) / (s * s - r * r) ** 3, 0.0)
    g = k * s + c * s
    V = np.where(s < R, ((R * R - s * s) / (s * s - r * r)) ** 2, 0.0)
    feasible = (np.abs(g) <= B[1]) & (np.abs(g) <= B[0] + k * mu) & (0.5 * k * s * s + V <= 50.0)
    true_sup = math.sqrt(np.max(s[feasible]) ** 2 + mu * mu)
    res = limit_set_bound(p, tol=1e-3, max_boxes=20_000)
    assert res.complete and true_sup <= res.formation <= true_sup * 1.002


@pytest.mark.parametrize("name", ["two_link_arm", "ur5", "panda", "planar_point_mass"])
def test_certified_sigma_max_bounds_the_mass_matrix_at_random_configurations(name):
    from fleet.mathematics.model_bounds import certified_sigma_max

    rb = fleet.Robot.load(name)
    sigma, how = certified_sigma_max(rb)
    rng = np.random.default_rng(3)
    Ms = np.array([rb.mass_matrix(rb.random_configuration(rng)) for _ in range(200)])
    assert np.max(np.linalg.eigvalsh(Ms)[:, -1]) <= sigma
    assert np.max(np.trace(Ms, axis1=1, axis2=2)) <= sigma * (1 + 1e-12) or how.startswith("exact")


@pytest.mark.parametrize("name", ["two_link_arm", "ur5", "planar_point_mass"])
def test_certified_coriolis_bound_is_above_the_sampled_one(name):
    from fleet.mathematics.model_bounds import coriolis_bound

    rb = fleet.Robot.load(name)
    kc = coriolis_bound(rb.model)
    rng = np.random.default_rng(4)
    for _ in range(100):
        q = rb.random_configuration(rng)
        v = rng.normal(size=rb.nv)
        assert np.linalg.norm(rb.coriolis_matrix(q, v), 2) <= kc * np.linalg.norm(v) + 1e-12


def test_a_large_fleet_gets_the_closed_forms_only():
    pos = [[12.0 * i, 0.0] for i in range(8)]
    res = fleet.simulate(scenario(point_mass_fleet(pos, R=3.0, r=1.0, duration=0.05, record_dt=0.01)))
    c = res.summary["theory"]["certified"]
    assert c["branch_and_bound"] is None and "closed forms only: 13 coordinates" in c["reason"]
    assert c["formation_error"] == c["formation_closed_form"] and c["master_error"] == sum(c["error_budgets"]) / 10.0


def test_observer_error_against_a_zero_bound_uses_a_tolerance_that_names_itself(capsys, tmp_path):
    """ω = 0 (constant d, advanced observer): the bound c·ω is 0 and the error ends at round-off."""
    from fleet.cli.run import print_table

    raw = point_mass_fleet([[-20.0, 0.0], [20.0, 0.0]], duration=10.0, observer={"type": "advanced", "L": 7.0,
                                                                                 "r": "identity"},
                           disturbance=[{"type": "constant", "value": [1.0, 1.0]}])
    s = fleet.simulate(scenario(raw)).summary
    assert s["observer_error_bound"] == [0.0, 0.0] and s["observer_error_bound_tolerance"] == 1e-9
    assert all(0.0 <= e <= 1e-9 for e in s["observer_error_late_max"])
    assert s["observer_error_within_bound"] == [True, True]
    print_table(s, tmp_path, [])
    out = capsys.readouterr().out
    assert "EXCEEDS" not in out
    if max(s["observer_error_late_max"]) > 0:
        assert "ok (within tolerance 1e-09)" in out


def test_a_point_of_the_advanced_demos_limit_set_with_a_large_formation_error():
    """A witness that sup over 𝒜 of ‖SZ‖ is ≥ 43.2 for the paper's advanced demo (found by a longer
    best-first run of the branch-and-bound): a near-collinear chain, not an equilibrium, with every
    ‖∇_iΦ‖ ≤ B_i = 10/7, checked here from the definitions. So 2.3× the measured 18.8 is what any
    bound on 𝒜 gives, and the certified 45-47 is within ~8 % of sup 𝒜."""
    k, R, r, B = 10.0, 15.0, 10.0, 10.0 / 7.0
    y = np.array([[0.0, 0.0], [20.9682360, 0.0], [-10.5107575, 0.0323915315], [10.4580923, -0.0137046524]])
    edges = [(0, 1), (1, 2), (2, 3)]

    def grad_without_master(X):
        G = np.zeros_like(X)
        for i, j in edges:
            G[i] += k * (X[i] - X[j])
            G[j] -= k * (X[i] - X[j])
        for i in range(4):
            for j in range(i + 1, 4):
                d = X[i] - X[j]
                D = float(d @ d)
                if D < R * R:
                    c = 4 * (R * R - r * r) * (D - R * R) / (D - r * r) ** 3
                    G[i] += c * d
                    G[j] -= c * d
        return G

    m = -grad_without_master(y)[0] / k  # x_1 − x*: the master's own force balanced
    X = y + m  # x* = 0
    G = grad_without_master(X)
    G[0] += k * X[0]
    assert np.all(np.linalg.norm(G, axis=1) <= B)
    SZ = math.sqrt(float(X[0] @ X[0]) + sum(float((X[i] - X[j]) @ (X[i] - X[j])) for i, j in edges))
    assert SZ > 43.2 and np.linalg.norm(X[0]) <= 4 * B / k
    V = [((R * R - D) / (D - r * r)) ** 2 for i in range(4) for j in range(i + 1, 4)
         if (D := float((X[i] - X[j]) @ (X[i] - X[j]))) < R * R]
    assert 0.5 * k * SZ**2 + sum(V) <= 1.75e5  # Φ ≤ V̄
    p, _ = _paper_like_problem(np.full(4, B))
    assert limit_set_bound(p, max_boxes=2000).formation >= SZ  # the certificate cannot be below it


@pytest.mark.parametrize("name", ["two_link_arm", "planar_point_mass"])
def test_certified_sigma_min_is_below_the_mass_matrix_eigenvalues(name):
    from fleet.mathematics.model_bounds import certified_sigma_min

    rb = fleet.Robot.load(name)
    sig = certified_sigma_min(rb)
    rng = np.random.default_rng(5)
    eig = np.linalg.eigvalsh(np.array([rb.mass_matrix(rb.random_configuration(rng)) for _ in range(300)]))[:, 0]
    assert sig is not None and 0 < sig <= eig.min()
    assert sig >= 0.9 * eig.min()  # 0.95 × an attained value (fleet/mathematics/sigma_min.py): not trivially small


def test_certified_sigma_min_is_none_past_its_budget():
    from fleet.mathematics.model_bounds import certified_sigma_min

    # a UR5 needs ~14 400 boxes (fleet/mathematics/sigma_min.py); 200 do not prove it
    assert certified_sigma_min(fleet.Robot.load("ur5"), max_evaluations=200) is None


def test_cell_barriers_are_named_and_exclude_the_certificate():
    from fleet.io.certified import cell_barriers

    sc = fleet.load_scenario(DEMOS / "cell_fixture.toml")
    names = cell_barriers(sc.cfg)
    assert names and set(names) <= {"obstacles", "self_collision", "joint_limits"}
    assert cell_barriers(fleet.load_scenario(DEMOS / "paper_simple_do.toml").cfg) == []

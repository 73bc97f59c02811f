"""The theory block of the summary against the mathematics (fleet/theory.py, fleet/guarantees.py).

Every constant is recomputed here from its definition (paper (2), (22), (25)-(30), SPEC
section 2, docs/guarantees.md) and every bound is checked against the run it claims to bound.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import DEMOS, PAPER_ADVANCED, PAPER_SIMPLE, point_mass_fleet, scenario, shipped_demo_run

import fleet
from fleet.cli.run import print_table
from fleet.mathematics import theory


def _cond(s: dict, name: str) -> dict:
    return next(c for c in s["theory"]["conditions"] if c["name"] == name)


def _xi(res) -> np.ndarray:
    """‖ξ(t)‖ written out: ξ = [X − goal; Ẋ] with goal_i = x* + c_i − c_1 (here x* = 0, c = 0)."""
    x, v = res.arrays["x"], np.stack(res.agent_arrays["v"], axis=1)
    goal = res.arrays["target"][:, None] + res.arrays["offsets"] - res.arrays["offsets"][0]
    return np.sqrt(np.sum((x - goal) ** 2, axis=(1, 2)) + np.sum(v**2, axis=(1, 2)))


def _pair_V(d, R, r):
    """Avoidance function (2) of a distance d in (r, R)."""
    return (min(0.0, (d * d - R * R) / (d * d - r * r))) ** 2


def _bisect(f, lo, hi, n=200):
    """Root of an increasing f on [lo, hi] by bisection."""
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


# ------------------------------------------------------------------ the paper's demos
@pytest.fixture(scope="module", params=[PAPER_SIMPLE, PAPER_ADVANCED], ids=["simple", "advanced"])
def paper(request):
    return shipped_demo_run(request.param.stem)[1]


def test_paper_r_bar_is_the_lyapunov_floor_and_the_run_respects_it(paper):
    s, th = paper.summary, paper.summary["theory"]
    R, r = s["sensing_radius"], s["avoidance_radius"]
    assert th["r_bar_source"].startswith("lyapunov")
    assert th["V_col_initial"] == pytest.approx(paper.arrays["V_col"][0])
    # d_V: one pair's V_ij alone equals the bound on V_col (W = 0: d(0) = 0 = d̂(0))
    assert th["transient_energy"] == 0.0
    d_v = _bisect(lambda d: th["V_col_bound"] - _pair_V(d, R, r), r + 1e-12, R)
    assert th["r_bar"] == pytest.approx(d_v, rel=1e-9)
    assert r < th["r_bar"] <= s["min_distance"] <= np.min(paper.arrays["min_distance"])
    assert np.max(paper.arrays["V_col"]) <= th["V_col_bound"] * (1 + 1e-12)


def test_paper_c3_nu_and_g_from_the_definitions(paper):
    s, th = paper.summary, paper.summary["theory"]
    N, R, r, b, k = 4, 15.0, 10.0, 10.0, 10.0
    S0 = np.array([[1, 0, 0, 0], [1, -1, 0, 0], [0, 1, -1, 0], [0, 0, 1, -1]], float)  # x1 and the path 1~2~3~4
    S = np.kron(S0, np.eye(2))
    lam = np.linalg.eigvalsh(S.T @ S)
    assert th["lambda_min_StS"] == pytest.approx(lam[0]) and th["lambda_min_StS"] == pytest.approx(0.1206, abs=1e-4)
    assert th["lambda_max_StS"] == pytest.approx(lam[-1]) and th["lambda_max_StS"] == pytest.approx(3.532, abs=1e-3)
    c3 = 0.5 * min(b, k * lam[0])
    assert th["c3"] == pytest.approx(c3)
    rb = th["r_bar"]
    g = 4 * R * (R**2 - r**2) * (R**2 - rb**2) / (rb**2 - r**2) ** 3  # (22), corrected
    assert th["g"] == pytest.approx(g)
    obs = s["agents"][0]["observer"]
    eta = obs["eta"] if obs["type"] == "simple" else obs["c"] * obs["omega"]
    nu = 2 * math.sqrt(N) / c3 * math.sqrt((N * g) ** 2 + (2 * eta + N * g) ** 2)  # (30)
    assert th["nu"] == pytest.approx(nu)


def test_paper_ultimate_bound_from_the_definitions(paper):
    th = paper.summary["theory"]
    N, b, k = 4, 10.0, 10.0
    lam_lo, lam_hi, c3, g = th["lambda_min_StS"], th["lambda_max_StS"], th["c3"], th["g"]
    mb = th["mass_bounds"]
    assert mb["exact"] and mb["sigma_min"] == mb["sigma_max"] == 1.0 and mb["k_C"] == 0.0  # unit point masses
    sl, sh, kc, eps = mb["sigma_min"], mb["sigma_max"], mb["k_C"], th["eps"]
    z_max = math.sqrt(2 * th["V_col_bound"] / (k * lam_lo))
    assert th["formation_radius"] == pytest.approx(z_max)
    # ε admissible: A(z) − c3 B(z) ⪰ 0 for every ‖Z‖ = z, and c1 > 0
    a = sh + 3 * kc
    for z in np.linspace(0.0, z_max, 50):
        A = np.array([[b - eps * a, -eps * b / (2 * (1 + z))], [-eps * b / (2 * (1 + z)), eps * k * lam_lo / (1 + z)]])
        Bm = np.diag([1.0, eps / (1 + z)])
        assert np.linalg.eigvalsh(A - c3 * Bm)[0] >= -1e-12
    c1 = 0.5 * min(sl - eps * sh, k * lam_lo - eps * sh)
    c2 = 0.5 * max(sh * (1 + eps), k * lam_hi + eps * sh)
    assert c1 > 0 and th["c1"] == pytest.approx(c1) and th["c2"] == pytest.approx(c2)
    rho = max(a_["observer"]["robust_gain"] for a_ in paper.summary["agents"])
    e_bar = max(th["observer_error_bounds"])
    assert e_bar >= np.max(paper.arrays["e_norm"])  # the observer bound bounds the run
    f1 = N**1.5 * g
    f2 = f1 + math.sqrt(N) * (rho + e_bar)
    radius = math.sqrt(f1**2 + eps * f2**2) / (c3 * math.sqrt(eps / (1 + z_max)))
    assert th["nu_decrease"] == pytest.approx(radius)
    assert th["ultimate_bound"] == pytest.approx(math.sqrt(c2 / c1) * radius)


def test_paper_state_inside_its_bounds_and_every_condition_holds(paper):
    s, th = paper.summary, paper.summary["theory"]
    xi = _xi(paper)
    assert th["measured"]["xi_norm_final"] == pytest.approx(xi[-1])
    assert xi[-1] <= th["ultimate_bound"]
    assert np.max(xi) <= th["state_bound"]  # V_col ≤ V̄ bounds ‖ξ‖ for all t (800 here; the run peaks at ~234)
    assert th["ultimate_bound_guaranteed"] is True and s["guarantees_hold"] is True
    assert all(c["holds"] for c in th["conditions"]), [c for c in th["conditions"] if not c["holds"]]


def test_decrease_radius_really_gives_a_decrease():
    """Right-hand side of (27) with A, B written out is < 0 at random points beyond ν_ε."""
    rng = np.random.default_rng(3)
    b, k, lam_lo, lam_hi = 10.0, 10.0, 0.1206, 3.53
    mb = theory.MassBounds(0.8, 2.0, 0.5, False, "test")
    c3 = theory.c3_choice(b, k, lam_lo)
    f1, f2, z_max = 50.0, 80.0, 40.0
    ub = theory.ultimate_bound(b, k, lam_lo, lam_hi, mb, c3, f1, f2, z_max)
    a = mb.sigma_max + 3 * mb.k_C
    for _ in range(2000):
        z = rng.uniform(0, z_max)
        n = ub.radius * rng.uniform(1.0, 3.0)
        if z > n:
            continue
        xd = math.sqrt(n * n - z * z)
        beta = ub.eps / (1 + z)
        w = np.array([xd, z])
        A = np.array([[b - ub.eps * a, -ub.eps * b / (2 * (1 + z))], [-ub.eps * b / (2 * (1 + z)), beta * k * lam_lo]])
        assert -w @ A @ w + w @ np.diag([1.0, beta]) @ np.array([f1, f2]) < 0


def test_distance_floor_inverts_the_avoidance_function():
    R, r = 15.0, 10.0
    for v in (0.0, 1e-3, 1.0, 175000.0):
        d = theory.distance_floor(v, R, r)
        assert r < d <= R and _pair_V(d, R, r) == pytest.approx(v, rel=1e-9, abs=1e-15)
    assert theory.gradient_bound_at(R, r, R) == 0.0


# ------------------------------------------------------------------ random joint-space fleets
def _random_fleet(seed: int):
    rng = np.random.default_rng(seed)
    N, m = int(rng.integers(2, 5)), int(rng.choice([2, 3]))
    r = float(rng.uniform(0.5, 2.0))
    R = r * float(rng.uniform(1.3, 2.5))
    pos = []
    while len(pos) < N:  # start more than 1.2 r apart, close enough that the ring R matters
        p = rng.uniform(-2.5 * R, 2.5 * R, m)
        if all(np.linalg.norm(p - q) > 1.2 * r for q in pos):
            pos.append(p)
    advanced = bool(rng.integers(2))
    if advanced:
        obs = {"type": "advanced", "L": float(rng.uniform(3, 10)), "r": "identity"}
        dist = [{"type": "sine", "amplitude": rng.uniform(0, 2, m).tolist(),
                 "frequency": rng.uniform(0.5, 2, m).tolist()}]
    else:
        obs = {"type": "simple", "s": float(rng.uniform(5, 30))}
        dist = [{"type": "constant", "value": rng.uniform(-2, 2, m).tolist()},
                {"type": "pulses", "low": -1.0, "high": 1.0, "period": 0.7}]
    raw = point_mass_fleet(
        pos, graph=str(rng.choice(["path", "ring", "star", "complete"])), R=R, r=r,
        b=float(rng.uniform(2, 15)), k=float(rng.uniform(1, 15)), observer=obs, disturbance=dist,
        duration=1.5, dt=1e-3, record_dt=0.01, seed=seed,
        robot="planar_point_mass" if m == 2 else "point_mass_3d",
    )
    for a in raw["agents"]:
        a["v0"] = rng.normal(0, 3, m).tolist()  # kinetic energy pushes pairs towards d_V
        if advanced and rng.integers(2):
            a["d_hat0"] = rng.normal(0, 2, m).tolist()  # an observer transient: W > 0
    return scenario(raw)


@pytest.mark.parametrize("seed", range(6))
def test_random_joint_space_fleet_stays_inside_the_reported_bounds(seed):
    res = fleet.simulate(_random_fleet(seed))
    s, th = res.summary, res.summary["theory"]
    assert s["status"] == "completed"
    assert th["r_bar"] <= s["min_distance"]
    assert np.max(res.arrays["V_col"]) <= th["V_col_bound"] * (1 + 1e-9)
    xi = _xi(res)
    assert np.max(xi) <= th["state_bound"] and xi[-1] <= th["ultimate_bound"]
    assert _cond(s, "observer_error_covered")["holds"] and th["ultimate_bound_guaranteed"], th["conditions"]


def test_an_observer_transient_is_counted_in_the_bound_on_v_col():
    """Advanced observer with d̂(0) far from d(0): V_col rises, but not above V_col(0) + W."""
    raw = point_mass_fleet([[-6.0, 0.0], [6.0, 0.0]], b=2.0, k=0.5, R=15.0, r=10.0, duration=1.5,
                           observer={"type": "advanced", "L": 4.0, "r": "identity"},
                           disturbance=[{"type": "sine", "amplitude": [1.0, 1.0], "frequency": [1.0, 1.0]}])
    raw["formation"]["target"] = [-6.0, 0.0]
    raw["agents"][1]["offset"] = [12.0, 0.0]  # the goal is the start: V_col(0) comes from the pair alone
    raw["agents"][0]["d_hat0"] = [40.0, 0.0]
    res = fleet.simulate(scenario(raw))
    th, v = res.summary["theory"], res.arrays["V_col"]
    e0, rho = 40.0, 0.25 * math.sqrt(2.0)  # ‖d(0) − d̂(0)‖, c ω = ω/λ with ω = √2
    W = (e0 - rho) ** 2 / (8 * 2.0 * 4.0)
    assert th["transient_energy"] == pytest.approx(W)
    assert v.max() > v[0] * 1.01  # V_col is not monotone during the transient
    assert v.max() <= th["V_col_bound"] == pytest.approx(v[0] + W)
    assert "transient" in _cond(res.summary, "observer_error_covered")["reason"]


# ------------------------------------------------------------------ runs whose conditions fail
def test_failed_conditions_are_named_in_the_summary_and_the_table(capsys, tmp_path):
    sc = fleet.load_scenario(DEMOS / "ur5_fleet.toml",
                             ["simulation.duration=0.3", "control.torque_limits=true", "control.k=4000.0"])
    s = fleet.simulate(sc).summary
    th = s["theory"]
    sat = _cond(s, "no_saturation")
    assert not sat["holds"] and "saturated" in sat["reason"] and s["guarantees_hold"] is False
    assert not _cond(s, "joint_space")["holds"] and "task space" in _cond(s, "joint_space")["reason"]
    assert th["ultimate_bound"] is None and th["ultimate_bound_guaranteed"] is False
    assert "task space" in th["ultimate_bound_reason"]
    assert th["transient_energy"] > 0 and "transient" in _cond(s, "observer_error_covered")["reason"]
    print_table(s, tmp_path, [])
    out = capsys.readouterr().out
    assert "collision avoidance: NOT guaranteed (fails: no_saturation)" in out
    assert "NO          no_saturation:" in out and "joint_space (ultimate bound): task space" in out
    assert "note        observer_error_covered: a1: transient" in out


def test_simple_observer_with_a_smooth_disturbance_boundary_layer_and_user_r_bar():
    raw = point_mass_fleet([[-20.0, 0.0], [20.0, 0.0], [0.0, 20.0]], duration=1.0,
                           disturbance=[{"type": "sine", "amplitude": [1.0, 1.0], "frequency": [3.0, 3.0]}],
                           control={"boundary_layer": 5.0})
    raw["formation"]["r_bar"] = 14.9
    res = fleet.simulate(scenario(raw))
    s, th = res.summary, res.summary["theory"]
    obs = _cond(s, "observer_error_covered")
    assert not obs["holds"] and "piecewise-constant" in obs["reason"]
    assert not _cond(s, "no_boundary_layer")["holds"] and s["guarantees_hold"] is False
    assert th["r_bar_source"].startswith("user") and th["r_bar"] == 14.9
    assert not _cond(s, "above_r_bar")["holds"] and s["min_distance"] < 14.9
    assert th["ultimate_bound"] is None and th["ultimate_bound_guaranteed"] is False


def test_arms_in_joint_space_sampled_control_neighbours_only_and_no_gravity_compensation():
    raw = point_mass_fleet([[0.0, 0.5], [1.5, 0.5], [3.0, -0.5]], R=0.8, r=0.3, duration=0.3, robot="two_link_arm",
                           control={"gravity_compensation": False}, simulation={"control_rate": 200.0})
    raw["formation"]["avoid"] = "neighbors"
    res = fleet.simulate(scenario(raw))
    s, th = res.summary, res.summary["theory"]
    failing = {c["name"] for c in th["conditions"] if not c["holds"]}
    # the two-link arm's σ_min, σ_max and k_C are certified for every q (fleet/mathematics/model_bounds.py)
    assert failing == {"continuous_control", "gravity_compensated", "all_pairs_avoid"}
    assert s["guarantees_hold"] is False and "200 Hz" in _cond(s, "continuous_control")["reason"]
    mb = th["mass_bounds"]
    assert not mb["exact"] and mb["certified"] and mb["k_C"] > 0 and 0 < mb["sigma_min"] < mb["sigma_max"]
    assert mb["sigma_min_certified"] <= mb["sigma_min_sampled"] and mb["k_C_certified"] >= mb["k_C_sampled"]
    # the sampled bounds do bound M along the run
    M = [fleet.Robot.load("two_link_arm").mass_matrix(q) for q in res.agent_arrays["q"][0][::10]]
    eig = np.linalg.eigvalsh(np.array(M))
    assert mb["sigma_min"] <= eig.min() and eig.max() <= mb["sigma_max"]
    assert th["ultimate_bound"] > 0 and th["ultimate_bound_guaranteed"] is False
    assert th["ultimate_bound_reason"].startswith("fails: ")


def test_paper_certified_late_bounds_are_sound_and_within_the_targets(paper):
    """theory.certified: above what the run does late, and within 4x (master) and 3x (formation) of it;
    the all-time bound from the single inequality ½σ_min‖Ẋ‖² + ½kλ_min‖Z‖² ≤ V̄."""
    th = paper.summary["theory"]
    c, ms = th["certified"], th["certified"]["measured"]
    assert c["guaranteed"] and c["from_time"] is None
    t = paper.arrays["t"]
    late = t >= t[-1] / 2
    x1 = np.linalg.norm(paper.arrays["x"][late, 0] - paper.arrays["target"][late], axis=1)
    assert ms["master_error_late_max"] == pytest.approx(x1.max())
    assert ms["formation_error_late_max"] == pytest.approx(paper.arrays["formation_error"][late].max())
    assert ms["master_error_late_max"] <= c["master_error"] <= 4 * ms["master_error_late_max"]
    assert ms["formation_error_late_max"] <= c["formation_error"] <= 3 * ms["formation_error_late_max"]
    assert ms["xi_norm_late_max"] <= c["state_error"]
    assert c["branch_and_bound"]["attained_in_set"] <= c["formation_error"] <= c["formation_closed_form"]
    # master: Σ(ρ_i + ē_i)/k from the budgets written out
    assert c["master_error"] == pytest.approx(sum(c["error_budgets"]) / paper.summary["gains"]["k"])
    lam = th["lambda_min_StS"]
    assert th["state_bound"] == pytest.approx(math.sqrt(2 * th["V_col_bound"] / min(1.0, 10.0 * lam)))

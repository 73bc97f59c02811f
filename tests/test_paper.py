"""The paper's claims (Section III, IV) on its two demos and on random fleets.

Each demo is simulated once per session (RK4, dt = 1 ms, as shipped; helpers.shipped_demo_run) and every
claim is checked on that one result:

- no pair ever closer than r (Fig. 3; Lemmas 2, 3),
- V_col of (18) never increases ((19)) and hence bounds the closest approach,
- the simple observer's error decays at least like exp(−s t/σ̄) between the
  pulses' jumps and stays within η (Fig. 4a; (7), (8)),
- the advanced observer's error stays within c ω = 5/7 after its transient
  (Fig. 4b; (12)),
- the agents end in a bounded region around the master, which is near its
  target (Figs. 1-2; Theorems 1, 2).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from helpers import (
    PAPER_ADVANCED,
    PAPER_SIMPLE,
    point_mass_fleet,
    random_connected_edges,
    scenario,
    shipped_demo_run,
    stacked,
)

from fleet.loop.simulation import simulate


@pytest.fixture(scope="module")
def simple_run():
    return shipped_demo_run(PAPER_SIMPLE.stem)


@pytest.fixture(scope="module")
def advanced_run():
    return shipped_demo_run(PAPER_ADVANCED.stem)


@pytest.fixture(params=["simple", "advanced"])
def demo(request, simple_run, advanced_run):
    return simple_run if request.param == "simple" else advanced_run


def _pair_distances(x: np.ndarray) -> np.ndarray:
    """(T, pairs) distances between every two agents."""
    return np.stack(
        [
            np.linalg.norm(x[:, i] - x[:, j], axis=1)
            for i, j in itertools.combinations(range(x.shape[1]), 2)
        ],
        1,
    )


def _closest_approach_bound(V0: float, R: float, r: float) -> float:
    """Smallest d with V_ij(d) <= V0.

    ((R² − d²)/(d² − r²))² <= V0 ⇔ d² >= (R² + r²√V0)/(1 + √V0).
    """
    s = math.sqrt(V0)
    return math.sqrt((R * R + r * r * s) / (1.0 + s))


# ------------------------------------------------------------ both demos
def test_demo_runs_as_the_paper_describes(demo):
    sc, res = demo
    s = res.summary
    assert res.ok, res.error
    assert s["avoidance_radius"] == 10.0 and s["sensing_radius"] == 15.0
    assert [a["robot"] for a in s["agents"]] == ["planar_point_mass"] * 4
    assert s["edges"] == [[0, 1], [1, 2], [2, 3]]
    x0 = res.arrays["x"][0]
    np.testing.assert_array_equal(
        np.sort(np.abs(x0), axis=None), np.full(8, 50.0)
    )  # square of side 100
    assert sc.cfg.control.b == 10.0 and sc.cfg.control.k == 10.0


def test_no_pair_ever_comes_within_r(demo):
    _, res = demo
    s, r = res.summary, res.summary["avoidance_radius"]
    assert s["collision_free"] is True
    assert s["min_distance"] > r
    assert np.all(res.arrays["min_distance"] > r)
    dist = _pair_distances(res.arrays["x"])
    assert dist.min() > r
    np.testing.assert_allclose(dist.min(axis=1), res.arrays["min_distance"], rtol=1e-12)
    assert dist.min() < s["sensing_radius"]  # the avoidance term did act


def test_collision_lyapunov_function_never_increases(demo):
    """(19): V̇_col <= −b||q̇||² <= 0 when ||e_i|| <= ρ_i.

    Simple observer: ρ = η covers the initial error and every jump. Advanced: e(0) = 0
    (d(0) = 0 = d̂(0)), so ||e(t)|| <= c sup||ḋ|| = ρ for all t and (19) holds as well.
    """
    _, res = demo
    V = res.arrays["V_col"]
    assert V[0] == pytest.approx(res.summary["V_col_initial"])
    assert np.all(np.isfinite(V))
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < 0.02 * V[0]


def test_closest_approach_respects_the_lyapunov_bound(demo):
    """V_ij <= V_col(t) <= V_col(0) bounds every distance from below, strictly above r."""
    _, res = demo
    s = res.summary
    bound = _closest_approach_bound(
        res.arrays["V_col"][0], s["sensing_radius"], s["avoidance_radius"]
    )
    assert s["avoidance_radius"] < bound <= s["min_distance"]


def test_agents_gather_in_a_bounded_region_around_the_master(demo):
    _, res = demo
    s, x, t = res.summary, res.arrays["x"], res.t
    N, R = x.shape[1], s["sensing_radius"]
    late = t >= t[-1] / 2
    to_master = np.linalg.norm(x - x[:, :1], axis=2)
    assert to_master[late].max() <= (N - 1) * R  # within a chain of sensing radii of the master
    assert s["final_spread"] < 0.25 * to_master[0].max()
    assert s["formation_error_final"] < 0.15 * s["formation_error_initial"]
    # Theorems 1/2: ||E|| <= ||S|| √(c2/c1) ν with c2/c1 >= 1 unknown; the run even stays
    # below ||S|| ν (the c2 = c1 value), and far below the initial formation error.
    th = s["theory"]
    assert res.arrays["formation_error"][late].max() <= th["S_norm"] * th["nu"]


def test_master_ends_near_its_target(demo):
    """Σ_i of the forces of (14) is k(x_1 − x*): averaged over a late window,
    k||x̄_1 − x*|| <= Σ_i (ρ_i + max||e_i|| + ||Δq̇_i||/Δt + b max||q̇_i||)."""
    sc, res = demo
    s, x, t = res.summary, res.arrays["x"], res.t
    target = np.array(s["target"])
    assert np.linalg.norm(x[-1, 0] - target) < 0.05 * np.linalg.norm(x[0, 0] - target)
    win = t >= 0.75 * t[-1]
    v = stacked(res, "v")[win]
    e = res.arrays["e_norm"][win]
    b, k = sc.cfg.control.b, sc.cfg.control.k
    rho = np.array([a["observer"]["robust_gain"] for a in s["agents"]])
    slack = np.linalg.norm(v[-1] - v[0], axis=1) / (t[win][-1] - t[win][0]) + b * np.linalg.norm(
        v, axis=2
    ).max(0)
    bound = (rho + e.max(axis=0) + slack).sum()
    assert k * np.linalg.norm(x[win, 0].mean(axis=0) - target) <= bound


# ----------------------------------------------------------- simple DO
def test_simple_observer_error_decays_at_rate_s_over_sigma_between_jumps(simple_run):
    sc, res = simple_run
    s, t = res.summary, res.t
    rate = sc.cfg.observer.s / 1.0
    assert all(
        a["observer"]["sigma_max"] == pytest.approx(1.0) for a in s["agents"]
    )  # σ̄ = 1: M = I
    d = stacked(res, "d")
    e_vec = d - stacked(res, "d_hat")
    e = res.arrays["e_norm"]
    jumps = np.flatnonzero(np.any(d[1:] != d[:-1], axis=(1, 2))) + 1
    period = sc.cfg.disturbance[0].period
    assert len(jumps) == math.floor(t[-1] / period + 1e-9)  # multiples of the period in (0, T]
    # the pulses jump at the multiples of their period (first sample with the new value)
    np.testing.assert_allclose(t[jumps], period * np.arange(1, len(jumps) + 1), atol=1e-9)
    # "up to integration error": RK4 multiplies e by R(−s h) = Σ_{k<=4} (−s h)^k/k! per step,
    # slightly more than exp(−s h) (by (s h)^5/120 ≈ 3e-11 here)
    h = sc.cfg.simulation.dt
    z = -rate * h
    rk4_excess = (1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) / math.exp(z)
    assert 1.0 < rk4_excess < 1 + 1e-10
    for start, stop in zip([0, *jumps], [*jumps, len(t)], strict=True):
        tau = t[start:stop] - t[start]
        steps = np.round(tau / h)
        bound = e[start] * (np.exp(-rate * tau) * rk4_excess**steps)[:, None]
        assert np.all(e[start:stop] <= bound * (1 + 1e-9) + 1e-12), f"segment from t = {t[start]}"
        # and without the RK4 allowance the claim holds up to a relative 1e-6
        assert np.all(e[start:stop] <= e[start] * np.exp(-rate * tau)[:, None] * (1 + 1e-6) + 1e-12)
        if start > 0:  # a jump moves e by the jump of d (plus the small decay since t_j−)
            jump = np.linalg.norm(d[start] - d[start - 1], axis=1)
            assert np.all(e[start] <= np.linalg.norm(e_vec[start - 1], axis=1) + jump + 1e-9)
            assert np.all(e[start] >= jump - np.linalg.norm(e_vec[start - 1], axis=1) - 0.1 * jump)
    assert e[jumps - 1].max() < 1e-6 * e.max()  # converged before each jump: exp(−s T) is tiny


def test_simple_observer_error_stays_within_eta(simple_run):
    """(7)-(8): ||e_i(t)|| <= η_i for all t; η_1 covers d_1 = [5, 5] + d_uni."""
    sc, res = simple_run
    s = res.summary
    eta = np.array(s["observer_error_bound"])
    assert np.all(res.arrays["e_norm"] <= eta)
    assert s["observer_error_within_bound"] == [True] * 4
    assert eta[0] == pytest.approx(math.hypot(8.0, 8.0), rel=1e-6)  # sup||d_1|| = ||[5+3, 5+3]||
    assert eta[1:] == pytest.approx(
        [math.hypot(6.0, 6.0)] * 3, rel=1e-6
    )  # the largest jump, 6 per axis
    assert s["theory"]["observer_total_bound"] == pytest.approx(2 * eta.max())  # (8): √N η
    rho = [a["observer"]["robust_gain"] for a in s["agents"]]
    assert rho == pytest.approx(eta.tolist())  # (14) with β = 1: ρ_i = η_i


# --------------------------------------------------------- advanced DO
def test_advanced_observer_error_within_c_omega_after_transient(advanced_run):
    _, res = advanced_run
    s, t, e = res.summary, res.t, res.arrays["e_norm"]
    bound = 5.0 / 7.0
    for a in s["agents"]:
        assert a["observer"]["c"] == pytest.approx(1.0 / 7.0) and a["observer"][
            "omega"
        ] == pytest.approx(5.0)
    assert s["observer_error_bound"] == pytest.approx([bound] * 4)
    assert e[t > 2.0].max() <= bound
    assert e.max() <= bound  # here even from t = 0: e(0) = 0
    # bounded, not convergent (Fig. 4b): the error keeps a sizeable fraction of the bound
    assert e[t > t[-1] / 2].max() > 0.5 * bound
    assert s["observer_error_within_bound"] == [True] * 4
    assert s["theory"]["observer_total_bound"] == pytest.approx(2 * bound)  # (13): √N ρ ω


# --------------------------------------------------------- random fleets
def _random_fleet(seed: int) -> tuple[dict, str]:
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(2, 7))
    r = float(rng.uniform(0.5, 2.0))
    R = r * float(rng.uniform(1.2, 2.0))
    side = r * (1.5 + 1.5 * math.sqrt(n))
    pos = []
    while len(pos) < n:  # outside Ω: every pair more than r apart (with a margin)
        p = rng.uniform(-side, side, size=2)
        if all(np.linalg.norm(p - o) > 1.05 * r for o in pos):
            pos.append(p)
    kind = "simple" if seed % 2 == 0 else "advanced"
    per_agent = {}
    for i in range(n):
        terms = [{"type": "constant", "value": rng.uniform(-3, 3, size=2).tolist()}]
        if kind == "simple":
            lo = float(rng.uniform(-3, 0))
            terms.append(
                {
                    "type": "pulses",
                    "low": lo,
                    "high": lo + float(rng.uniform(0.5, 4)),
                    "period": float(rng.uniform(0.3, 1.0)),
                    "seed": int(rng.integers(1000)),
                }
            )
        else:
            terms.append(
                {
                    "type": "sine",
                    "amplitude": rng.uniform(0, 3, size=2).tolist(),
                    "frequency": rng.uniform(0.2, 3, size=2).tolist(),
                }
            )
        per_agent[i] = terms
    observer = (
        {"type": "simple", "s": float(rng.uniform(5, 30))}
        if kind == "simple"
        else {"type": "advanced", "L": rng.uniform(3, 10, size=2).tolist()}
    )
    raw = point_mass_fleet(
        pos,
        edges=random_connected_edges(rng, n),
        b=float(rng.uniform(2, 20)),
        k=float(rng.uniform(2, 20)),
        R=R,
        r=r,
        observer=observer,
        agent_disturbances=per_agent,
        duration=3.0,
        dt=2e-3,
        record_dt=0.01,
        seed=seed,
        target=rng.uniform(-side, side, size=2),
    )
    raw["agents"][0]["v0"] = rng.normal(size=2).tolist()
    return raw, kind


@pytest.mark.slow
def test_random_fleets_never_collide():
    engaged = 0
    for seed in range(20):
        raw, kind = _random_fleet(seed)
        res = simulate(scenario(raw, f"random_fleet_{seed}.toml"))
        s, r, R = (
            res.summary,
            raw["formation"]["avoidance_radius"],
            raw["formation"]["sensing_radius"],
        )
        label = f"fleet {seed} ({kind}, N = {len(raw['agents'])})"
        assert res.ok, f"{label}: {res.error}"
        assert s["collision_free"] is True, label
        assert s["min_distance"] > r and np.all(res.arrays["min_distance"] > r), label
        V, e = res.arrays["V_col"], res.arrays["e_norm"]
        if kind == "simple":  # ρ = η >= ||e|| for all t: (19) holds
            assert np.max(np.diff(V)) <= 1e-7 * V[0], label
            assert np.all(e <= np.array(s["observer_error_bound"])), label
        # Any observer: V̇ <= Σ(−b||q̇_i||² + ||q̇_i|| ||e_i||) <= Σ||e_i||²/(4b), so
        # V(t) <= V(0) + ∫Σ||e_i||²/(4b): finite energy, hence no collision (the
        # argument behind Lemma 3, whose proof the paper leaves out; with the advanced
        # observer and e(0) ≠ 0, ρ = cω does not cover the transient and V may rise).
        b = raw["control"]["b"]
        gain = np.concatenate(
            [[0.0], np.cumsum(np.diff(res.t) * 0.5 * (e[1:] ** 2 + e[:-1] ** 2).sum(1))]
        ) / (4 * b)
        assert np.all(V <= V[0] + 1.01 * gain + 1e-9 * V[0]), label
        assert s["min_distance"] >= _closest_approach_bound(V.max(), R, r) * (1 - 1e-6), label
        engaged += s["min_distance"] < R
    assert engaged >= 10  # most fleets really used the avoidance term

"""simulate(): determinism, integrator order, bookkeeping, divergence and interruption."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from helpers import PAPER_SIMPLE, REPO, point_mass_fleet, scenario, stacked

from fleet.io.scenario import load_scenario
from fleet.loop.simulation import simulate

SHORT = ["simulation.duration=2.0", "simulation.dt=0.002", "simulation.record_dt=0.01"]
TIMING_KEYS = {"wall_time_s", "real_time_factor"}


def _assert_same_run(a, b):
    assert a.arrays.keys() == b.arrays.keys()
    for key in a.arrays:
        assert np.array_equal(a.arrays[key], b.arrays[key], equal_nan=True), key
    assert a.agent_arrays.keys() == b.agent_arrays.keys()
    for key in a.agent_arrays:
        for x, y in zip(a.agent_arrays[key], b.agent_arrays[key], strict=True):
            assert np.array_equal(x, y), key
    sa = {k: v for k, v in a.summary.items() if k not in TIMING_KEYS}
    sb = {k: v for k, v in b.summary.items() if k not in TIMING_KEYS}
    assert sa == sb


@pytest.fixture(scope="module")
def short_simple_run():
    return simulate(load_scenario(PAPER_SIMPLE, SHORT))


def test_same_scenario_twice_gives_bit_identical_results(short_simple_run):
    again = simulate(load_scenario(PAPER_SIMPLE, SHORT))
    _assert_same_run(short_simple_run, again)


def test_seed_changes_the_pulses_and_nothing_else(short_simple_run):
    other = simulate(load_scenario(PAPER_SIMPLE, [*SHORT, "simulation.seed=7"]))
    d0, d1 = stacked(short_simple_run, "d"), stacked(other, "d")
    assert not np.array_equal(d0, d1)
    # same bounds on the pulses: the same η, the same robust gains
    assert other.summary["observer_error_bound"] == short_simple_run.summary["observer_error_bound"]


def test_bookkeeping_of_a_run(short_simple_run):
    s, res = short_simple_run.summary, short_simple_run
    assert s["status"] == "completed" and res.ok and res.error is None
    assert s["steps"] == 1000 and s["dt"] == 0.002 and s["integrator"] == "rk4"
    assert s["evaluations"] == 4 * 1000 + 1  # 4 per RK4 step (k1 reused for the sample)
    assert s["sim_time_s"] == pytest.approx(2.0)
    np.testing.assert_allclose(res.t, np.arange(201) * 0.01, atol=1e-12)
    assert s["samples"] == len(res.t) == 201
    # joint space: the tracked points are the configurations
    np.testing.assert_array_equal(res.arrays["x"], stacked(res, "q"))
    e = np.linalg.norm(stacked(res, "d") - stacked(res, "d_hat"), axis=2)
    np.testing.assert_allclose(res.arrays["e_norm"], e, rtol=1e-12, atol=1e-12)
    # the summary's min distance covers every step, so it is at most the recorded one
    assert s["min_distance"] <= res.arrays["min_distance"].min() + 1e-12
    assert s["collision_free"] == (s["min_distance"] > s["avoidance_radius"])
    assert s["observer_error_final"] == pytest.approx(res.arrays["e_norm"][-1].tolist())


def test_semi_implicit_euler_counts_one_evaluation_per_step():
    sc = load_scenario(
        PAPER_SIMPLE,
        [*SHORT, "simulation.integrator=semi_implicit_euler", "simulation.duration=0.5"],
    )
    s = simulate(sc).summary
    assert s["evaluations"] == s["steps"] + 1 == 251


def _smooth_fleet(dt: float, integrator: str):
    """A smooth closed loop (no robust term, no contact with the avoidance region)."""
    raw = point_mass_fleet(
        [[0.0, 0.0], [60.0, 30.0], [-40.0, 50.0]],
        k=2.0,
        duration=1.0,
        dt=dt,
        record_dt=0.5,
        observer={"type": "advanced", "L": [7.0, 7.0], "robust_gain": 0.0},
        disturbance=[{"type": "sine", "amplitude": [3.0, 2.0], "frequency": [1.0, 2.0]}],
        simulation={"integrator": integrator},
    )
    res = simulate(scenario(raw))
    assert res.ok and res.summary["min_distance"] > 15.0
    return np.concatenate(
        [
            stacked(res, "q")[-1].ravel(),
            stacked(res, "v")[-1].ravel(),
            stacked(res, "d_hat")[-1].ravel(),
        ]
    )


@pytest.mark.parametrize(("integrator", "order"), [("rk4", 4), ("semi_implicit_euler", 1)])
def test_integrator_converges_with_its_order(integrator, order):
    ref = _smooth_fleet(1e-3 / 4, "rk4")
    err = [np.abs(_smooth_fleet(dt, integrator) - ref).max() for dt in (0.02, 0.01)]
    ratio = err[0] / err[1]
    assert 2**order * 0.7 < ratio < 2**order * 1.4, (err, ratio)


def test_scipy_reference_integrator_agrees_with_rk4():
    raw = point_mass_fleet(
        [[0.0, 0.0], [12.0, 5.0], [-6.0, 11.0]],
        duration=1.0,
        dt=1e-3,
        record_dt=0.1,
        observer={"type": "advanced", "L": [7.0, 7.0]},
        control={"boundary_layer": 0.05},
        disturbance=[{"type": "sine", "amplitude": [3.0, 2.0], "frequency": [1.0, 2.0]}],
    )
    rk4 = simulate(scenario(raw))
    raw["simulation"].update(integrator="scipy", rtol=1e-10, atol=1e-10)
    ref = simulate(scenario(raw))
    assert ref.ok and rk4.ok
    scale = np.abs(ref.arrays["x"]).max()
    np.testing.assert_allclose(rk4.arrays["x"], ref.arrays["x"], rtol=0, atol=1e-6 * scale)
    assert rk4.summary["min_distance"] < 15.0  # avoidance engaged


# --------------------------------------------------------- failing runs
def test_diverging_run_stops_with_time_and_agent_and_keeps_its_samples():
    sc = load_scenario(
        PAPER_SIMPLE, ["control.k=1e6", "simulation.dt=0.01", "simulation.duration=2.0"]
    )
    res = simulate(sc)
    assert res.status == "diverged" and not res.ok
    m = re.search(r"diverged at t = ([0-9.]+) s: agent '(a[1-4])'", res.error)
    assert m, res.error
    t_div = float(m.group(1))
    s = res.summary
    assert s["status"] == "diverged" and s["error"] == res.error
    assert 0 < t_div < 2.0 and s["steps"] == round(t_div / 0.01)
    assert s["sim_time_s"] == pytest.approx(t_div)
    assert 0 < len(res.t) < 201 and res.t[-1] <= t_div + 1e-12
    assert np.all(np.isfinite(res.arrays["x"][:5]))
    cert = s["theory"]["certified"]  # a limit the run never reached: closed forms, no branch-and-bound
    assert cert["branch_and_bound"] is None and "did not complete" in cert["reason"]


def test_interrupted_run_keeps_its_samples():
    sc = load_scenario(PAPER_SIMPLE, SHORT)

    def progress(t):
        if t >= 0.5:
            raise KeyboardInterrupt

    res = simulate(sc, progress=progress)
    assert res.status == "interrupted" and "interrupted" in res.error
    assert res.t[-1] == pytest.approx(0.5) and len(res.t) == 51
    assert res.summary["status"] == "interrupted"


def test_on_sample_sees_every_recorded_sample():
    seen = []
    sc = load_scenario(PAPER_SIMPLE, [*SHORT, "simulation.duration=0.2"])
    res = simulate(
        sc, on_sample=lambda t, qs, pts: seen.append((t, [q.copy() for q in qs], pts.copy()))
    )
    assert [t for t, _, _ in seen] == pytest.approx(res.t.tolist())
    np.testing.assert_array_equal(np.array([p for _, _, p in seen]), res.arrays["points"])


def test_summary_of_completed_run_is_json_clean(short_simple_run):
    def walk(o):
        if isinstance(o, dict):
            for v in o.values():
                walk(v)
        elif isinstance(o, list):
            for v in o:
                walk(v)
        elif isinstance(o, float):
            assert math.isfinite(o)

    walk({k: v for k, v in short_simple_run.summary.items() if k != "real_time_factor"})


def test_finite_blow_up_is_reported_as_divergence(tmp_path):
    """A state beyond simulation.divergence_limit stops the run like a NaN does."""
    from fleet.io.scenario import load_scenario
    from fleet.loop.simulation import simulate

    demo = Path(__file__).resolve().parents[1] / "demos" / "paper_advanced_do.toml"
    res = simulate(load_scenario(demo, ["simulation.duration=1.0", "simulation.divergence_limit=49.0"]))
    assert res.status == "diverged"
    assert "divergence_limit" in res.error and "'a1'" in res.error
    assert res.summary["collision_free"] is False


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_divergence_check_of_the_rates_finds_any_non_finite_entry(bad):
    """The loop's ``all_finite`` is False exactly when some entry is NaN or ±inf (wherever it sits)."""
    from fleet.controller.kernels import all_finite

    k = np.linspace(-1e300, 1e300, 12)
    assert all_finite(k) and all_finite(np.zeros(0))
    for i in (0, 5, 11):
        kb = k.copy()
        kb[i] = bad
        assert not all_finite(kb)


def test_blow_up_check_is_the_largest_magnitude_against_the_limit():
    """``any_beyond(y, L)`` is ``max |y_i| > L`` for finite y, seeded random states either side of L."""
    from fleet.controller.kernels import any_beyond

    rng = np.random.default_rng(7)
    for _ in range(20):
        y = rng.normal(scale=10.0, size=30)
        L = float(np.max(np.abs(y)))
        assert not any_beyond(y, L) and any_beyond(y, np.nextafter(L, 0.0))
        assert any_beyond(y, 0.5 * L) == (np.max(np.abs(y)) > 0.5 * L)


@pytest.mark.parametrize("extra", [["simulation.duration=0.5"], ["control.k=1e6", "simulation.dt=0.01"]])
def test_semi_implicit_euler_without_assembled_rates_is_the_same_run(extra, monkeypatch):
    """The loop's fused step (``FleetSystem.sie_stepper``) against the step from ``rates``' ẏ: the same run
    bit for bit, a diverging one included (same time, message, samples and evaluation count)."""
    from fleet.io.build import build_system
    from fleet.loop.system import FleetSystem

    sc = load_scenario(PAPER_SIMPLE, [*SHORT, "simulation.integrator=semi_implicit_euler", *extra])
    assert build_system(sc)[0].sie_stepper() is not None  # the fleet takes the fused step
    fused = simulate(sc)
    monkeypatch.setattr(FleetSystem, "sie_stepper", lambda self: None)
    plain = simulate(sc)
    assert fused.status == plain.status and fused.error == plain.error
    assert (fused.status == "diverged") == ("control.k=1e6" in extra)
    _assert_same_run(fused, plain)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_fused_semi_implicit_euler_step_is_the_step_and_refuses_non_finite_rates(bad):
    """``sie_next(y, a, d, h, nv)`` equals ``sie_update(y, [q̇ of y, a, d], h, nv)`` bit for bit, and is None
    exactly when an entry of that ẏ is NaN or ±inf."""
    from fleet.controller.kernels import sie_next, sie_update

    rng = np.random.default_rng(5)
    nv, h = 4, 1e-3
    y, a, d = rng.normal(size=3 * nv), rng.normal(size=nv), rng.normal(size=nv)
    k1 = np.concatenate([y[nv : 2 * nv], a, d])
    np.testing.assert_array_equal(sie_next(y, a, d, h, nv), sie_update(y, k1, h, nv))
    np.testing.assert_array_equal(sie_update(y, k1, h, nv)[:nv], y[:nv] + h * (k1[:nv] + h * a))
    for which, i in ((0, nv + 1), (1, 0), (2, nv - 1)):  # a bad q̇ (in y), q̈, δ̇
        args = [y.copy(), a.copy(), d.copy()]
        args[which][i] = bad
        assert sie_next(*args, h, nv) is None
    y_bad_q = y.copy()
    y_bad_q[0] = bad  # q is not part of ẏ: still a step (and not finite)
    assert sie_next(y_bad_q, a, d, h, nv) is not None


_CLOCK_CHECK = """
import sys, time
from numba.core.registry import CPUDispatcher
import fleet.loop.simulation as sim_mod
from fleet.io.scenario import load_scenario

def signatures():
    return {f"{n}.{a}": set(o.signatures) for n, m in list(sys.modules.items()) if n.startswith("fleet.") and m
            for a, o in list(vars(m).items()) if isinstance(o, CPUDispatcher)}

marks, real = [], time.perf_counter
class Clock:
    def __getattr__(self, name):
        return getattr(time, name)
    def perf_counter(self):
        marks.append(signatures())
        return real()
sim_mod.time = Clock()
sim_mod.simulate(load_scenario(sys.argv[1], ["simulation.duration=0.02", *sys.argv[2:]]))
start, end = marks[0], marks[-1]
print(sorted(k for k in end if end[k] - start.get(k, set())))
"""


@pytest.mark.parametrize(("demo", "extra"), [
    ("paper_advanced_do.toml", ["simulation.control_rate=1000.0"]),  # sampled, with the run certificate
    ("ur5_fleet.toml", ["simulation.integrator=semi_implicit_euler"]),  # the fused SIE step, bodies and cell
    ("two_link_fleet.toml", []),  # RK4
    ("two_link_fleet.toml", ["simulation.control_rate=500.0"]),  # sampled arms: the reach certificate's kernels
])
def test_nothing_is_compiled_while_the_clock_runs(demo, extra):
    """wall_time_s is the loop's: every kernel the loop calls is compiled (or loaded from the cache) before
    the clock starts, in a fresh process (no kernel typed yet). On a cold cache the first tick of a sampled
    run had compiled the certificate's and the supervisor's kernels inside the clock (1.7 s of a 0.02 s run)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _CLOCK_CHECK, str(REPO / "demos" / demo), *extra],
                         capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout + out.stderr

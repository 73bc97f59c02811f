"""The sampled-controller bound (fleet/mathematics/sampled_guarantee.py, fleet/io/sampled.py):
the injected power bounds what a zero-order-hold run adds to V_col, and `fleet check` reports it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from helpers import DEMOS, REPO, point_mass_fleet, scenario

import fleet
from fleet.mathematics.sampled_guarantee import SampledData, max_period, power


def _data(**kw) -> SampledData:
    base = dict(v_bar=10.0, duration=5.0, N=3, b=2.0, k=1.0, kappa=1.0, R=3.0, r=1.0, lam_max=3.0,
                sigma_min=1.0, rho=np.full(3, 0.1), omega=np.zeros(3),
                d_sup=np.full(3, 0.5), z_max=5.0)
    base.update(kw)
    return SampledData(**base)


def test_power_grows_with_the_period_and_max_period_meets_the_energy_budget():
    s = _data()
    hs = np.geomspace(1e-8, 1e-1, 30)
    p = np.array([power(s, h, 2 * s.v_bar) for h in hs])
    fin = np.isfinite(p)  # P = inf once h >= 2b/H: the dissipation no longer absorbs the curvature
    assert fin[0] and np.all(np.diff(p[fin]) > 0) and np.all(fin[: fin.sum()])
    g = max_period(s)
    assert g.max_period_s is not None and g.max_period_s > 0
    budget = s.v_bar / s.duration
    assert power(s, g.max_period_s, g.level) <= budget < power(s, g.max_period_s * 1.01, g.level)
    assert power(s, 0.0, 2 * s.v_bar) == 0.0  # the dissipation absorbs every term as h -> 0
    assert max_period(_data(v_bar=0.0)).max_period_s is None  # no energy budget at all


def test_every_step_of_a_sampled_run_obeys_the_one_step_energy_bound():
    """ΔV_k ≤ −h(b − ½Hh)w_k² + hw_kβ + hγ at every control step of a zero-order-hold run
    (h below 2b/H), w_k = ‖x_{k+1} − x_k‖/h measured: the dissipation term makes the bound
    negative while the fleet moves, so a wrong constant would show there."""
    from fleet.mathematics.sampled_guarantee import step_bound

    h = 0.004
    goal = [[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]]  # the formation's goal, pairs beyond R: V_col(0) = kinetic only
    raw = point_mass_fleet(goal, R=3.0, r=1.0, b=6.0, k=1.0, duration=0.4, dt=h / 4, record_dt=h,
                           simulation={"control_rate": 1.0 / h},
                           observer={"type": "advanced", "L": 5.0, "r": "identity"})
    for a, c, v0 in zip(raw["agents"], goal, ([1.5, 0.5], [-1.5, 0.3], [0.2, -1.6]), strict=True):
        a["offset"], a["v0"] = c, v0
    sc = scenario(raw)
    res = fleet.simulate(sc)
    s, level = sampled_constants_of_run(sc, res.summary)
    v, x = res.arrays["V_col"], res.arrays["x"]
    w = np.linalg.norm((x[1:] - x[:-1]).reshape(len(x) - 1, -1), axis=1) / h
    dv = np.diff(v)
    bound = np.array([step_bound(s, h, level, wk) for wk in w])
    assert np.all(np.maximum.accumulate(v) <= level)
    assert np.all(dv <= bound), (dv - bound).max()
    assert np.sum(bound < 0) >= 10  # while the fleet moves the bound is negative: not trivially loose


def test_fleet_check_says_whether_the_control_rate_meets_the_guaranteed_period():
    out = subprocess.run([sys.executable, "-m", "fleet", "check", str(DEMOS / "paper_advanced_do.toml"),
                          "--set", "simulation.control_rate=1000.0"], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "sampled control: avoidance guaranteed a priori for periods <=" in out.stdout
    assert "run certificate: every hold is checked tick by tick during the run" in out.stdout
    assert "control_rate 1000 Hz (period 0.001 s) does NOT meet it" in out.stdout
    task = subprocess.run([sys.executable, "-m", "fleet", "check", str(DEMOS / "mixed_fleet.toml")],
                          capture_output=True, text=True, cwd=REPO)
    assert "sampled control: no a-priori period (none: task space" in task.stdout


@pytest.mark.slow
def test_the_sampled_demo_runs_at_a_guaranteed_period_and_keeps_its_floor():
    """demos/sampled_fleet.toml: zero-order hold at 6250 Hz, below max_period_s; every distance stays
    above d_V(2V̄) and V_col below 2V̄, and the collision-avoidance guarantee holds for the sampled run."""
    res = fleet.simulate(fleet.load_scenario(DEMOS / "sampled_fleet.toml", ["simulation.duration=1.0"]))
    s, th = res.summary, res.summary["theory"]
    sp = th["sampled"]
    assert sp["meets"] and 1.0 / sp["control_rate"] <= sp["max_period_s"]
    assert s["min_distance"] >= sp["floor"] > s["avoidance_radius"]
    assert s["min_distance"] < s["sensing_radius"]  # the barrier acted
    assert np.max(res.arrays["V_col"]) <= sp["level"]
    assert s["guarantees_hold"] and th["certified"]["master_error"] is None
    names = {c["name"]: c for c in th["conditions"]}
    assert names["sampled_period_guaranteed"]["holds"]
    assert "a priori: period" in names["sampled_period_guaranteed"]["reason"]
    assert sp["run_certificate"]["holds"] and sp["run_certificate"]["reach_floor"] <= s["min_distance"]
    assert names["continuous_control"]["needed_for"] == ["ultimate_bound"]


def sampled_constants_of_run(sc, summary: dict):
    """(SampledData, level V₁) of a finished run, from its scenario and summary (tests check the
    one-step bound of :mod:`fleet.mathematics.sampled_guarantee` on a run with them)."""
    from fleet.io.build import build_system
    from fleet.io.guarantees import (
        fleet_kc_certified,
        fleet_sigma_certified,
        mass_bounds,
        observer_cover,
        sample_mass,
    )
    from fleet.io.sampled import sampled_constants

    system, extra = build_system(sc)
    infos = extra["observers"]
    covers = [observer_cover(a, i, system.gains.b) for a, i in zip(system.agents, infos, strict=True)]
    th = summary["theory"]
    mb = mass_bounds(sample_mass(system.agents, None), fleet_sigma_certified(system.agents),
                     fleet_kc_certified(system.agents))
    data = sampled_constants(sc, system, infos, covers, th["V_col_bound"], th["lambda_min_StS"],
                             th["lambda_max_StS"], mb)
    return data, 2.0 * th["V_col_bound"]

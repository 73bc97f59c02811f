"""The sampled-controller bound (fleet/mathematics/sampled_guarantee.py, fleet/io/sampled.py):
the injected power bounds what a zero-order-hold run adds to V_col, and `fleet check` reports it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from helpers import DEMOS, REPO, point_mass_fleet, scenario

import fleet
from fleet.mathematics.sampled_guarantee import SampledData, max_period, power


def _data(**kw) -> SampledData:
    base = dict(v_bar=10.0, duration=5.0, N=3, b=2.0, k=1.0, kappa=1.0, R=3.0, r=1.0, lam_max=3.0,
                sigma_min=1.0, k_C=0.0, e_bar=np.full(3, 0.1), rho=np.full(3, 0.1), omega=np.zeros(3),
                d_sup=np.full(3, 0.5), z_max=5.0)
    base.update(kw)
    return SampledData(**base)


def test_power_grows_with_the_period_and_max_period_meets_the_energy_budget():
    s = _data()
    hs = np.geomspace(1e-8, 1e-1, 30)
    p = [power(s, h, 2 * s.v_bar) for h in hs]
    assert np.all(np.diff(p) > 0)
    g = max_period(s)
    assert g.max_period_s is not None and g.max_period_s > 0
    budget = s.v_bar / s.duration
    assert power(s, g.max_period_s, g.level) <= budget < power(s, g.max_period_s * 1.01, g.level)
    # the held robust term alone over budget: no period at all
    assert max_period(_data(rho=np.full(3, 50.0))).max_period_s is None


def test_a_sampled_run_that_gains_energy_stays_below_the_energy_the_bound_allows():
    """A stiff formation, light damping and a 40 ms hold: the hold pumps energy into V_col (it rises),
    and V_col(t) ≤ V̄ + t P(h) while V_col ≤ 2V̄ (the level the constants are computed on)."""
    raw = point_mass_fleet([[-30.0, 0.0], [30.0, 0.0]], R=3.0, r=1.0, b=0.2, k=40.0, duration=1.0,
                           simulation={"control_rate": 25.0}, observer={"type": "advanced", "L": 5.0,
                                                                        "r": "identity"},
                           disturbance=[{"type": "sine", "amplitude": [0.3, 0.3], "frequency": [1.0, 1.0]}])
    raw["formation"]["target"] = [-30.0, 0.0]
    raw["agents"][1]["offset"] = [59.0, 0.0]
    res = fleet.simulate(scenario(raw))
    sp, th = res.summary["theory"]["sampled"], res.summary["theory"]
    v, t = res.arrays["V_col"], res.arrays["t"]
    assert np.max(v) > 1.5 * v[0]  # the hold injects energy
    inside = np.maximum.accumulate(v) <= sp["level"]
    assert np.all(v[inside] <= th["V_col_bound"] + t[inside] * sp["power_at_control_period"])


def test_fleet_check_says_whether_the_control_rate_meets_the_guaranteed_period():
    out = subprocess.run([sys.executable, "-m", "fleet", "check", str(DEMOS / "paper_advanced_do.toml"),
                          "--set", "simulation.control_rate=1000.0"], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "sampled control: avoidance guaranteed for periods <=" in out.stdout
    assert "control_rate 1000 Hz (period 0.001 s) does NOT meet it" in out.stdout
    task = subprocess.run([sys.executable, "-m", "fleet", "check", str(DEMOS / "mixed_fleet.toml")],
                          capture_output=True, text=True, cwd=REPO)
    assert "sampled control: no guaranteed period (none: task space" in task.stdout

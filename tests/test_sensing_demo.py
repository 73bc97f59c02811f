"""demos/ur5_fleet_realistic.toml: the UR5 demo through a real cell's sensing (README's table)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.io.scenario import load_scenario
from fleet.loop.simulation import simulate

DEMO = "demos/ur5_fleet_realistic.toml"


def _max_torque_ratio(res) -> float:
    lims = [np.asarray(a["effort_limit"]) for a in res.summary["agents"]]
    return max(float(np.max(np.abs(t) / lim)) for t, lim in zip(res.agent_arrays["tau"], lims, strict=True))


def test_a_short_realistic_run_measures_on_the_encoder_grid_without_trips():
    res = simulate(load_scenario(DEMO, ["simulation.duration=0.3"]))
    assert res.ok and res.summary["supervisor"]["trips"] == 0
    step = 2 * math.pi / 2**19
    for qm, q, v, vm in zip(res.agent_arrays["q_measured"], res.agent_arrays["q"], res.agent_arrays["v"],
                            res.agent_arrays["v_measured"], strict=True):
        np.testing.assert_allclose(qm / step, np.round(qm / step), atol=1e-6)  # on the 19-bit grid
        assert np.max(np.abs(qm - q)) < 0.01  # one tick late and quantised: close to the truth
        assert 0 < np.max(np.abs(vm - v)) < 0.5
    rows = res.summary["sensing"]["agents"]
    assert all(r["worst_joint"] == "wrist_3_joint" and r["phase_margin_deg"] > 30 for r in rows)


@pytest.mark.slow
def test_the_realistic_demo_is_collision_free_converges_and_stays_within_the_effort_limits():
    res = simulate(load_scenario(DEMO))
    s = res.summary
    assert res.ok and s["collision_free"] and s["supervisor"]["trips"] == 0
    assert s["min_distance"] > s["avoidance_radius"]
    body = s["min_body_distance"]
    assert body["value"] > body["avoidance_radius"]
    assert s["formation_error_final"] < 0.05 * s["formation_error_initial"]
    assert _max_torque_ratio(res) < 1.0
    assert all(s["observer_error_within_bound"])  # with observer.filter_hz = 20: the lag-widened bound

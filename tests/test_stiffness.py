"""Stiff observers and damping: refused with the numbers and fixes, and the fixes work."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
from helpers import point_mass_fleet, scenario, write_scenario

from fleet.errors import ScenarioError
from fleet.io.build import STIFFNESS_LIMIT, build_system
from fleet.loop.simulation import simulate


def _three_link(**kw) -> dict:
    """One shipped three_link_arm at the documented defaults: simple observer s = 20, dt = 1 ms."""
    raw = point_mass_fleet([[0.3, -0.4, 0.2]], R=0.3, r=0.1, k=5.0, b=3.0, duration=0.3, dt=1e-3,
                           observer={"type": "simple", "s": 20.0}, **kw)
    raw["agents"][0]["robot"] = "three_link_arm"
    return raw


def test_stiff_simple_observer_is_refused_by_fleet_check_with_the_fixes(tmp_path):
    path = write_scenario(tmp_path, _three_link())
    out = subprocess.run([sys.executable, "-m", "fleet", "check", str(path)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    msg = out.stderr.strip()
    assert len(msg.splitlines()) == 1 and "observer.s" in msg and "too stiff" in msg
    lam = float(re.search(r"h·λ = ([0-9.]+)", msg).group(1))
    assert lam > STIFFNESS_LIMIT["rk4"]
    # each suggested fix, applied, gives a scenario that builds and runs to the end
    gain = float(re.search(r"a gain <= ([0-9.e-]+)", msg).group(1))
    dt = float(re.search(r"simulation.dt <= ([0-9.e-]+) s", msg).group(1))
    arm = float(re.search(r"armature >= ([0-9.e-]+)", msg).group(1))
    fixes = [_three_link(), _three_link(), _three_link()]
    fixes[0]["observer"]["s"] = 0.99 * gain
    fixes[1]["simulation"]["dt"] = 0.99 * dt
    fixes[1]["simulation"]["record_dt"] = 100 * 0.99 * dt
    fixes[2]["agents"][0]["armature"] = arm
    for raw in fixes:
        res = simulate(scenario(raw))
        assert res.ok, res.error
        assert np.all(np.isfinite(res.arrays["e_norm"]))


def test_the_unchecked_stiff_run_would_diverge_and_the_message_names_the_observer(monkeypatch):
    """Without the check the same run blows up within a few steps, and the error says it is the observer."""
    import fleet.io.build as build

    monkeypatch.setattr(build, "_check_stiffness", lambda *a, **k: None)
    res = simulate(scenario(_three_link()))
    assert res.status == "diverged" and res.summary["sim_time_s"] < 0.1
    assert "observer" in res.error


@pytest.mark.parametrize(("key", "value", "where"), [("L", 4000.0, "observer.L"), ("b", 600.0, "control.b")])
def test_stiff_advanced_observer_and_damping_are_refused(key, value, where):
    raw = _three_link()
    raw["agents"][0]["armature"] = 0.01
    if key == "L":
        raw["observer"] = {"type": "advanced", "L": value, "r": "zero"}
    else:
        raw["control"]["b"] = value
    with pytest.raises(ScenarioError, match="too stiff") as err:
        build_system(scenario(raw))
    assert err.value.key == where


def test_the_message_names_every_agent_that_needs_the_fix_and_the_fixes_work():
    """Two stiff arms: one line naming both, with an armature for each; applying both builds."""
    raw = point_mass_fleet([[0.3, -0.4, 0.2], [-0.3, 0.4, 0.2]], R=0.3, r=0.1, k=5.0, b=3.0, duration=0.3,
                           dt=1e-3, observer={"type": "simple", "s": 20.0})
    for ag in raw["agents"]:
        ag["robot"] = "three_link_arm"
    with pytest.raises(ScenarioError, match="too stiff") as err:
        build_system(scenario(raw))
    msg = str(err.value)
    assert "agents 'a1' (three_link_arm), 'a2' (three_link_arm)" in msg
    need = {int(i): float(v) for v, i in re.findall(r"armature >= ([0-9.e-]+) on agents\[(\d)\]\.armature", msg)}
    assert set(need) == {0, 1}
    raw["agents"][0]["armature"] = need[0]
    with pytest.raises(ScenarioError, match="for agent 'a2'"):  # fixing only the first is not enough
        build_system(scenario(raw))
    raw["agents"][1]["armature"] = need[1]
    build_system(scenario(raw))

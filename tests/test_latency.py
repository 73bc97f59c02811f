"""The latency guard: the damping loop's phase margin (closed forms), refusals by fleet check, fixes that work."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest
from helpers import point_mass_fleet, scenario

from fleet.controller import latency as lat
from fleet.errors import ScenarioError
from fleet.io.build import build_system
from fleet.loop.sensing import SensingSpec
from fleet.loop.simulation import simulate

UR5 = "demos/ur5_fleet.toml"
REALISTIC = ["simulation.control_rate=1000", "sensing.encoder_bits=19", 'sensing.velocity="difference"',
             "sensing.velocity_filter_hz=100", "sensing.torque_delay_ticks=1"]


def test_without_a_filter_the_margin_is_the_delay_equation_s_exact_condition():
    """v̇ = −λ v(t − T) is stable iff λT < π/2: φ = π/2 − λT."""
    for lam, T in [(10.0, 0.01), (175.0, 0.006), (3.0, 0.5)]:
        assert lat.phase_margin(lam, T) == pytest.approx(math.pi / 2 - lam * T, rel=1e-12)
    assert lat.tolerated_latency(175.0) == pytest.approx((math.pi / 2 - lat.PHASE_MARGIN) / 175.0, rel=1e-12)


def test_the_crossover_has_unit_loop_gain_and_the_filter_costs_its_phase(rng):
    for _ in range(20):
        lam, fc, T = rng.uniform(1, 500), rng.uniform(5, 500), rng.uniform(0, 0.01)
        wf = 2 * math.pi * fc
        wc = lat.crossover(lam, wf)
        G = lam / (1j * wc) * np.exp(-1j * wc * T) / (1 + 1j * wc / wf)
        assert abs(G) == pytest.approx(1.0, rel=1e-9)
        assert lat.phase_margin(lam, T, fc) == pytest.approx(math.pi + np.angle(G * np.exp(1j * wc * T))
                                                             - wc * T, rel=1e-9, abs=1e-12)


def test_the_latency_of_a_chain_counts_delays_hold_and_difference():
    h = 1e-3
    assert SensingSpec().latency(h) == pytest.approx(0.5 * h)  # the zero-order hold alone
    spec = SensingSpec(delay_ticks=2, torque_delay_ticks=1, velocity="difference")
    assert spec.latency(h) == pytest.approx(4 * h)


def _check(*sets):
    args = [sys.executable, "-m", "fleet", "check", UR5]
    for s in sets:
        args += ["--set", s]
    return subprocess.run(args, capture_output=True, text=True, timeout=300)


def test_six_ticks_of_delay_on_the_ur5_demo_are_refused_with_the_joint_the_numbers_and_every_agent():
    out = _check(*REALISTIC, "sensing.delay_ticks=6")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    msg = out.stderr.strip()
    assert len(msg.splitlines()) == 1
    assert "sensing.delay_ticks" in msg and "'wrist_3_joint'" in msg and "'a1', 'a2', 'a3'" in msg
    lam = float(re.search(r"= ([0-9.]+) rad/s", msg).group(1))
    assert lam == pytest.approx(175.07, rel=1e-3)  # b / M_66 of the UR5's wrist
    margin = float(re.search(r"phase margin of (-?[0-9.]+)°", msg).group(1))
    assert margin < 30
    for fix in ("armature >=", "control.b <=", "simulation.control_rate >="):
        assert fix in msg


def test_the_realistic_chain_passes_the_guard():
    system, _ = build_system(_ur5("sensing.delay_ticks=1"))  # no ScenarioError
    margins = [j.margin for a in system.agents
               for j in lat.joint_latencies(a.robot, a.q0, 3.0, SensingSpec(delay_ticks=1, torque_delay_ticks=1,
                                                                            velocity="difference").latency(1e-3),
                                            100.0)]
    assert min(margins) == pytest.approx(math.radians(45.88), abs=1e-3)  # the wrist, the README's 46°


def _ur5(*sets):
    from fleet.io.scenario import load_scenario

    return load_scenario(UR5, [*REALISTIC, *sets])


def test_each_suggested_fix_passes_the_guard():
    with pytest.raises(ScenarioError) as exc:
        build_system(_ur5("sensing.delay_ticks=6"))
    msg = str(exc.value)
    arm = float(re.search(r"armature >= ([0-9.e-]+)", msg).group(1))
    b = float(re.search(r"control.b <= ([0-9.e-]+)", msg).group(1))
    rate = float(re.search(r"control_rate >= ([0-9.e-]+)", msg).group(1))
    build_system(_ur5("sensing.delay_ticks=6", f"control.b={b}"))
    build_system(_ur5("sensing.delay_ticks=6", *[f"agents[{i}].armature=[0, 0, 0, 0, 0, {arm}]" for i in range(3)]))
    build_system(_ur5("sensing.delay_ticks=6", f"simulation.control_rate={math.ceil(rate)}",
                      f"simulation.dt={1 / math.ceil(rate)}", f"simulation.record_dt={10 / math.ceil(rate)}"))


def test_only_the_agents_that_need_it_are_named():
    raw = point_mass_fleet([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0]], duration=0.2, b=10.0,
                           simulation={"control_rate": 100.0})
    raw["agents"][1]["sensing"] = {"delay_ticks": 20}
    raw["agents"][2]["sensing"] = {"delay_ticks": 20}
    with pytest.raises(ScenarioError, match="agents 'a2', 'a3'") as exc:
        build_system(scenario(raw))
    assert "agents[1].sensing.delay_ticks" in str(exc.value) and "'a1'" not in str(exc.value)


@pytest.mark.slow
def test_beyond_the_guard_the_ur5_demo_does_lose_its_wrists():
    """What the guard stands for: 5 + 1 ticks (φ = 7°) oscillate, 4 + 1 (φ = 17°) do not (monkeypatched guard)."""
    import fleet.io.build as build

    mp = pytest.MonkeyPatch()
    mp.setattr(build, "check_latency", lambda *a, **k: None)
    try:
        bad = simulate(_ur5("sensing.delay_ticks=5", "simulation.duration=2"))
        ok = simulate(_ur5("sensing.delay_ticks=4", "simulation.duration=2"))
    finally:
        mp.undo()
    assert bad.summary["formation_error_final"] > 10 * ok.summary["formation_error_final"]
    assert ok.summary["formation_error_final"] < 0.05


def test_a_slow_velocity_filter_is_refused_with_the_cut_off_that_passes():
    with pytest.raises(ScenarioError, match="velocity_filter_hz >=") as exc:
        build_system(_ur5("sensing.delay_ticks=1", "sensing.velocity_filter_hz=20"))
    fc = float(re.search(r"velocity_filter_hz >= ([0-9.e-]+)", str(exc.value)).group(1))
    assert 20 < fc < 100
    build_system(_ur5("sensing.delay_ticks=1", f"sensing.velocity_filter_hz={fc}"))
    lam = 3.0 / float(re.search(r"= 3 / ([0-9.e-]+) =", str(exc.value)).group(1))
    latency = SensingSpec(delay_ticks=1, torque_delay_ticks=1, velocity="difference").latency(1e-3)
    assert lat.phase_margin(lam, latency, fc) >= lat.PHASE_MARGIN  # the fix holds by the guard's own measure
    assert lat.phase_margin(lam, latency, 0.99 * fc) < lat.PHASE_MARGIN + math.radians(0.5)  # and is near its edge

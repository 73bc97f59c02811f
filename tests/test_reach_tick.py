"""The reach certificate's compiled tick (fleet/controller/reach_tick.py) against its numpy form
(tests/oracle.py, ``ReachCertificateOracle``), on every tick of short sampled runs replayed into both in lockstep:
ur5_fleet at 1 kHz as
shipped, two_link_fleet at 500 Hz with ``[self_collision]``, ``[joint_limits]`` and a wall, and in joint space
(0.1 s); then the same ticks with one hold run late (the late-hold recheck), with one torque so large that the
window fails, with a joint measured inside its limit's clearance.

Tolerance 1e-12 (m, rad, √(kg m²) rad/s), not bitwise: δ = ℓ B is a BLAS product in numpy and a plain sum in the
kernel (measured differences ≤ 6e-17). The failure messages, ``first_failure``, the counts and ``report()``'s
keys must be equal exactly (its numbers to 1e-12)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from helpers import DEMOS
from oracle import ReachCertificateOracle
from test_reach_kernels import _joint_space_two_link

import fleet
import fleet.io.sampled as sampled_io

TOL = 1e-12  # module docstring
WALL = 'obstacles=[{name="wall", shape="box", size=[0.1, 2.0, 2.0], position=[1.5, 0.0, 0.0], ' \
       'sensing_radius=0.05, avoidance_radius=0.01}]'
RUNS = {
    "ur5_fleet": ("ur5_fleet", 1000.0, 0.03, []),
    "two_link_cell": ("two_link_fleet", 500.0, 0.06, ["self_collision={enabled=true}",
                                                      "joint_limits={clearance=0.05}", WALL]),
    "mixed_fleet": ("mixed_fleet", 1000.0, 0.02, []),  # UR5, Panda, Kinova: nv 6, 7, 7 (padded buffers)
    "two_link_joint_space": ("two_link_fleet", 500.0, 0.1, None),  # x_i = q_i: δ of an agent is ‖B_i‖₂
}


@functools.cache
def _recorded(key: str):
    """(certificate, its tick calls (t, q, v, τ)) of a short sampled run."""
    demo, rate, duration, extra = RUNS[key]
    made, orig, calls = [], sampled_io.run_certificate, []

    def capture(*args):
        cert = orig(*args)
        tick = cert.tick

        def recording(t, q, v, tau, g, *rest, **kw):
            calls.append((float(t), [np.array(x) for x in q], [np.array(x) for x in v], np.array(tau)))
            return tick(t, q, v, tau, g, *rest, **kw)

        cert.tick = recording
        made.append(cert)
        return cert

    sampled_io.run_certificate = capture
    try:
        fleet.simulate(_joint_space_two_link(rate) if extra is None else fleet.load_scenario(
            DEMOS / f"{demo}.toml", [f"simulation.control_rate={rate}", f"simulation.duration={duration}", *extra]))
    finally:
        sampled_io.run_certificate = orig
    assert made and not isinstance(made[0], str) and calls
    return made[0], calls


def _same(fast, slow, where):
    assert len(fast.tick_floors) == len(slow.tick_floors) and len(fast.travel) == len(slow.travel), where
    for a, b in zip(fast.tick_floors + fast.travel, slow.tick_floors + slow.travel, strict=True):
        assert np.array_equal(np.isinf(a), np.isinf(b)) and np.allclose(a, b, rtol=0, atol=TOL), where
    assert fast.floors.keys() == slow.floors.keys() and fast.margins.keys() == slow.margins.keys(), where
    for k in fast.floors:
        for x, y in ((fast.floors[k], slow.floors[k]), (fast.margins[k], slow.margins[k])):
            assert x == y or abs(x - y) <= TOL, (where, k, x, y)
    assert fast.first_failure == slow.first_failure, where
    assert math.isclose(fast.max_travel, slow.max_travel, abs_tol=TOL), where
    assert math.isclose(fast.max_energy, slow.max_energy, abs_tol=TOL), where
    assert (fast.late_holds, fast.longest_hold) == (slow.late_holds, slow.longest_hold), where


def _replay(key, late=None, boost=None, late_by=0.5, q_at=None, delays=None):
    """Both certificates through the recorded ticks, compared after each; ``late``: tick whose hold runs
    1 + ``late_by`` periods (every later time shifted); ``boost``: (tick, factor) scaling that tick's torque;
    ``q_at``: (tick, agent, joint, value) replacing one joint of that tick's measurement; ``delays``: (D, D_τ)
    for both certificates instead of the run's."""
    cert, calls = _recorded(key)
    D = (cert.delay_ticks, cert.torque_delay_ticks) if delays is None else delays
    fast = type(cert)(cert.spec, cert.period, cert.constants, *D)
    slow = ReachCertificateOracle(cert.spec, cert.period, cert.constants, *D)
    assert type(fast) is not type(slow)
    for c in (fast, slow):
        c.start(calls[0][1], calls[0][2])
    shift = 0.0
    for k, (t, q, v, tau) in enumerate(calls):
        if late is not None and k == late + 1:
            shift = late_by * cert.period
        if boost is not None and k == boost[0]:
            tau = boost[1] * tau
        if q_at is not None and k == q_at[0]:
            q = [x.copy() for x in q]
            q[q_at[1]][q_at[2]] = q_at[3]
        for c in (fast, slow):
            c.tick(t + shift, q, v, tau, np.zeros_like(tau))
        _same(fast, slow, (key, k))
    rf, rs = fast.report(), slow.report()
    assert rf.keys() == rs.keys() and rf["first_failure"] == rs["first_failure"]
    for name in rf:
        if isinstance(rf[name], dict) and name != "first_failure":
            assert rf[name].keys() == rs[name].keys()
            assert all(np.allclose(rf[name][x], rs[name][x], rtol=0, atol=TOL) for x in rf[name] if rf[name][x]
                       is not None) and all((rf[name][x] is None) == (rs[name][x] is None) for x in rf[name])
        elif isinstance(rf[name], float):
            assert math.isclose(rf[name], rs[name], abs_tol=TOL), name
        else:
            assert rf[name] == rs[name], name
    return fast


CERTIFIED = ["ur5_fleet", "two_link_cell", "two_link_joint_space"]


@pytest.mark.parametrize("key", CERTIFIED)  # mixed_fleet (nv 6, 7, 7) is left out: its constants' searches ~30 s
def test_the_compiled_tick_is_the_numpy_one_on_every_tick(key):
    fast = _replay(key)
    assert fast.report()["holds"] and len(fast.tick_floors) == len(_recorded(key)[1])
    if key == "two_link_cell":  # every class is there and was measured
        assert {"points", "bodies", "obstacles", "self", "joint_limits"} <= set(fast.floors)
        assert all(math.isfinite(f) for f in fast.floors.values())


@pytest.mark.parametrize("key", CERTIFIED)
def test_a_late_hold_is_rechecked_alike(key):
    fast = _replay(key, late=5)
    assert fast.late_holds == 1 and fast.longest_hold == pytest.approx(1.5 * fast.period)


@pytest.mark.parametrize("key", CERTIFIED)
def test_a_failing_tick_fails_alike_with_the_same_message(key):
    fast = _replay(key, boost=(7, 3e3))
    ff = fast.first_failure
    assert ff is not None and ff[0] == 7 and "reach floor" in ff[2] and not fast.report()["holds"]


@pytest.mark.parametrize("key", CERTIFIED)
def test_a_late_hold_too_long_to_certify_fails_alike(key):
    fast = _replay(key, late=5, late_by=400.0)
    ff = fast.first_failure
    assert fast.late_holds == 1 and ff is not None and ff[0] == 5 and ff[2].startswith("the hold ran "), ff


@pytest.mark.parametrize("value", [math.pi - 0.03, -math.pi + 0.03])
def test_a_joint_limit_failure_names_the_joint_alike(value):
    """A measured joint 0.03 rad from its limit (±π), inside the clearance 0.05: that tick fails on it."""
    fast = _replay("two_link_cell", q_at=(4, 1, 0, value))
    ff = fast.first_failure
    assert ff is not None and ff[0] == 4 and ff[2].startswith("joint_limits: reach floor "), ff
    assert ff[2].endswith("<= 0.05 (a2 joint1)"), ff


@pytest.mark.parametrize("key", CERTIFIED)
def test_delayed_windows_of_several_holds_alike(key):
    """Measurement delay 2 and torque delay 1: windows of up to three holds, with a late one (the joint-space
    fleet fails at tick 3 on its bodies before it)."""
    fast = _replay(key, delays=(2, 1), late=6)
    ff = fast.first_failure
    assert fast.report()["delay_ticks"] == 2
    assert fast.late_holds == 1 if ff is None else (ff[0] <= 6 and "reach floor" in ff[2]), ff

"""The reach certificate (fleet/controller/reach_certificate.py) over seeded random fleets of the two-link arm:
task and joint space, bodies, a box obstacle at a tip, joint limits and own links in some, sine and pulse
disturbances, control rates from 200 Hz to 2 kHz, every distance recorded at every dt. Where the certificate
holds, no recorded distance of any class in (t_k, t_{k+1}] goes below tick k's floor and no joint moves more than
its travel bound; where it fails, it names its tick and class; some floor comes within a small factor of what
happens; and certificates made deliberately wrong (every mover's reach 0, or d̄ dropped while a disturbance acts)
are caught by the same check."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import scenario

import fleet
import fleet.io.sampled as sampled_io
from fleet.controller.reach_certificate import ReachCertificate
from fleet.errors import ScenarioError
from fleet.io.fleet_spec import build_fleet_spec

DT = 0.0005  # [s] integration and recording step: every control rate below ticks on it
RATES = (200.0, 250.0, 400.0, 500.0, 1000.0, 2000.0)  # [Hz]
SERIES = {"points": "min_distance", "bodies": "min_body_distance", "obstacles": "min_obstacle_distance",
          "self": "min_self_distance", "joint_limits": "min_joint_limit_margin"}  # the recorded series per class


def _tip(base, yaw, q) -> np.ndarray:
    """World position [m] of a two-link arm's tip (links 0.5 m, 0.4 m in its base's x-z plane; base yaw ``yaw``)."""
    r = 0.5 * math.cos(q[0]) + 0.4 * math.cos(q[0] + q[1])
    z = 0.5 * math.sin(q[0]) + 0.4 * math.sin(q[0] + q[1])
    return np.array([base[0] + r * math.cos(yaw), base[1] + r * math.sin(yaw), z])


def _disturbance(rng) -> list:
    """A sine (amplitude ≤ 3 N m per joint, up to 30 rad/s) or pulses (±3 N m, every 30 to 200 ms)."""
    if rng.random() < 0.5:
        return [{"type": "sine", "amplitude": [float(a) for a in rng.uniform(0.5, 3.0, 2)],
                 "frequency": float(rng.uniform(1.0, 30.0)), "phase": float(rng.uniform(0.0, 2 * math.pi))}]
    a = float(rng.uniform(0.5, 3.0))
    return [{"type": "pulses", "low": -a, "high": a, "period": float(rng.uniform(0.03, 0.2)),
             "seed": int(rng.integers(1000))}]


def random_fleet(seed: int, duration: float = 0.25, at_goal: bool = False):
    """The validated scenario and the raw table of :func:`random_draw` for ``seed``: the first of its draws
    that starts clear (no body or box within its avoidance radius)."""
    for attempt in range(20):
        raw = random_draw(np.random.default_rng([seed, attempt]), seed, duration, at_goal)
        try:
            sc = scenario(raw)
            build_fleet_spec(sc)  # the start checks of bodies, the box and the limits
            return sc, raw
        except ScenarioError:
            continue
    raise AssertionError(f"seed {seed}: no clear start in 20 draws")


def random_draw(rng, seed: int, duration: float, at_goal: bool) -> dict:
    """A raw scenario of 2 or 3 two-link arms on a circle, facing its centre (module docstring). ``at_goal``:
    joint space, every arm at rest at its goal, apart from the others (the first hold's known forces vanish)."""
    N = int(rng.integers(2, 4))
    joint = at_goal or bool(rng.random() < 0.4)
    limits, own = bool(rng.random() < 0.5), bool(rng.random() < 0.5)  # [joint_limits], [self_collision]
    radius = float(rng.uniform(0.6, 0.8))
    yaws = 2 * np.pi * np.arange(N) / N + rng.uniform(-0.2, 0.2, N)
    # joint-space goals: arms reaching in; at the goal: raised over their bases, 0.4 rad apart in q_2 (> R)
    target = [float(rng.uniform(1.6, 2.0)), float(rng.uniform(-0.9, -0.5))] if at_goal else \
        [float(rng.uniform(0.9, 1.6)), float(rng.uniform(-1.8, -0.8))]
    ring, turn = float(rng.uniform(0.1, 0.15)), float(rng.uniform(0.0, 2 * np.pi))  # task-space offsets [m], [rad]
    agents = []
    for i in range(N):
        base = [radius * math.cos(yaws[i]), radius * math.sin(yaws[i]), 0.0]
        q0 = [float(rng.uniform(0.8, 1.8)), float(rng.uniform(-2.2, -0.6))]
        if limits and not own and i == 0:  # folded: joint 2 within 0.4 rad of its limit −π (not with own links:
            # folded, the tip is at the base, in the self barrier's stiff zone; see the box below)
            q0[1] = -float(rng.uniform(2.75, 2.95))
        if joint:
            offset = [0.0, 0.4 * i] if at_goal else [float(x) for x in rng.uniform(-0.3, 0.3, 2)]
        else:
            a = turn + 2 * np.pi * i / N
            offset = [ring * math.cos(a), ring * math.sin(a), 0.0]
        ag = {"name": f"a{i + 1}", "robot": "two_link_arm", "q0": q0, "offset": offset,
              "base": {"position": base, "rpy": [0.0, 0.0, float(yaws[i] + math.pi)]}}
        if at_goal or rng.random() < 0.6:
            ag["disturbance"] = _disturbance(rng)
        agents.append(ag)
    if at_goal:
        for ag in agents:
            ag["q0"] = [t + c - c0 for t, c, c0 in zip(target, ag["offset"], agents[0]["offset"], strict=True)]
    if joint:
        formation = {"space": "joint", "target": target, "sensing_radius": 0.3, "avoidance_radius": 0.1,
                     "avoidance_gain": float(rng.uniform(0.02, 0.2))}
        k = float(rng.uniform(5.0, 40.0))
    else:
        centre = rng.uniform(-0.05, 0.05, 2)  # [m] where the tips meet, 0.3 to 0.5 m up
        target = [float(centre[0] + agents[0]["offset"][0]), float(centre[1] + agents[0]["offset"][1]),
                  float(rng.uniform(0.3, 0.5))]
        formation = {"space": "task", "target": target,
                     "graph": "ring" if N > 2 else "path", "sensing_radius": 0.2, "avoidance_radius": 0.1,
                     "avoidance_gain": 0.05}
        k = float(rng.uniform(20.0, 120.0))
    # a 6 cm box beside agent 1's tip, 2.5 to 4.5 cm from its tip sphere: within R_obs = 5 cm at the start, but
    # not so near r_obs that the barrier throws the tip faster than the plant's RK4 step resolves (the property
    # is the ODE's: a tip started 1.4 cm from the box at gain 0.7 leaves at 400 rad/s and the 0.5 ms step breaks)
    tip = _tip(agents[0]["base"]["position"], agents[0]["base"]["rpy"][2], agents[0]["q0"])
    n = np.zeros(3)
    n[int(rng.integers(3))] = 1.0 if rng.random() < 0.5 else -1.0
    box = {"name": "box", "shape": "box", "size": [0.06, 0.06, 0.06],
           "position": [float(x) for x in tip + n * (0.07 + rng.uniform(0.025, 0.045))],
           "sensing_radius": 0.05, "avoidance_radius": 0.005, "gain": float(rng.uniform(0.05, 0.5))}
    raw = {"name": f"random_{seed}",
           "simulation": {"duration": duration, "dt": DT, "record_dt": DT, "control_rate": float(rng.choice(RATES)),
                          "seed": seed},
           "formation": formation, "control": {"b": float(rng.uniform(1.0, 4.0)), "k": k},
           "observer": {"type": "simple", "s": 20.0},
           "supervisor": {"max_velocity": 100.0},  # the law acts on every hold (no safe torque)
           "bodies": {"sensing_radius": 0.08, "avoidance_radius": 0.02, "gain": 1.0},
           "obstacles": [] if at_goal else [box],
           "disturbance": [{"type": "sine", "amplitude": float(rng.uniform(0.2, 2.0)),
                            "frequency": float(rng.uniform(1.0, 20.0))}],
           "agents": agents}
    if limits:
        raw["joint_limits"] = {"margin": 0.2, "clearance": 0.05}
    if own:  # the tip sphere against its own upper arm: near when the arm is folded
        raw["self_collision"] = {"sensing_radius": 0.05, "avoidance_radius": 0.01, "srdf": "none"}
    return raw


def run(sc, wrong=None):
    """(result, certificate) of a sampled run; ``wrong(cert)`` returns the certificate to use instead."""
    made = []
    orig = sampled_io.run_certificate

    def capture(*args):
        cert = orig(*args)
        made.append(cert if wrong is None or isinstance(cert, str) else wrong(cert))
        return made[-1]

    sampled_io.run_certificate = capture
    try:
        res = fleet.simulate(sc)
    finally:
        sampled_io.run_certificate = orig
    return res, made[0]


def windows(res, cert):
    """Per tick k the certificate's floors and the recorded values over (t_k, t_{k+1}]: yields (k, class, floor,
    seen) for every class of ``cert.classes`` with a recorded series and the joint limits (seen: the smallest
    sample), and (k, "travel", B, |q(t_{k+1}) − q(t_k)|) for the joints' travel (revolute: nq = nv)."""
    t, q = res.arrays["t"], np.concatenate(res.agent_arrays["q"], axis=1)
    names = [c.name for c in cert.classes] + ["joint_limits"]
    series = {c: res.arrays[SERIES[c]] for c in names}
    times = np.asarray(cert.times)
    for k, (row, B) in enumerate(zip(cert.tick_floors, cert.travel, strict=False)):
        t1 = times[k + 1] if k + 1 < len(times) else t[-1]
        on = (t > times[k] + 1e-12) & (t <= t1 + 1e-12)
        for ci, c in enumerate(names):
            if c in series and math.isfinite(row[ci]) and on.any():
                yield k, c, float(row[ci]), float(np.min(series[c][on]))
        i0, i1 = np.searchsorted(t, times[k] - 1e-12), np.searchsorted(t, t1 - 1e-12)
        yield k, "travel", B, np.abs(q[i1] - q[i0])


def violations(res, cert) -> list:
    """The (tick, class) whose floor is above a recorded value of its window, or whose travel bound is exceeded."""
    out = []
    for k, c, bound, seen in windows(res, cert):
        if np.any(seen > bound + 1e-12) if c == "travel" else seen < bound - 1e-12:
            out.append((k, c))
    return out


SEEDS = (0, 34, 39, 5, 11, 7)  # held: 0 (joint space), 34, 39; failing: 5 (points), 11 (bodies), 7 (obstacles)


@pytest.fixture(scope="module")
def runs():
    """(seed, raw, result, certificate) of the seeded random fleets, run once for the module. The seeds are draws
    whose supervisor never trips (a trip replaces the law's torque). Of seeds 0-39 two trip, both after their
    certificate failed at tick 0, with a joint past its limit or at 280 rad/s; with stiffer starts (a tip 1.4 cm
    from the box) the plant's 0.5 ms RK4 step stops resolving such motion (126 rad in one 2.5 ms hold), and the
    recorded motion is no longer the ODE's that the certificate bounds."""
    out = []
    for seed in SEEDS:
        sc, raw = random_fleet(seed)
        res, cert = run(sc)
        assert res.summary["supervisor"]["trips"] == 0, seed  # the law's torque on every hold, as certified
        out.append((seed, raw, res, cert))
    return out


def test_no_recorded_distance_leaves_its_windows_floor_where_the_certificate_holds(runs):
    held = [(seed, res, cert) for seed, _, res, cert in runs if cert.first_failure is None]
    assert len(held) == 3
    for seed, res, cert in held:
        assert cert.report()["holds"] and len(cert.tick_floors) == len(cert.times), seed
        assert violations(res, cert) == [], seed
        checked = {c for _, c, _, _ in windows(res, cert)}
        assert {"points", "bodies", "obstacles", "joint_limits", "travel"} <= checked, seed
    # the box acts (every run goes within R_obs of it) and own links are checked in some
    assert max(float(np.min(res.arrays["min_obstacle_distance"])) for _, res, _ in held) < 0.05
    assert any("self" in {c for _, c, _, _ in windows(res, cert)} for _, res, cert in held)
    assert {raw["formation"]["space"] for seed, raw, _, cert in runs if cert.first_failure is None} == {"joint", "task"}


def test_a_failing_certificate_names_its_tick_and_class_and_its_earlier_windows_still_hold(runs):
    failed = [(seed, res, cert) for seed, _, res, cert in runs if cert.first_failure is not None]
    assert failed
    for seed, res, cert in failed:
        k, t, reason = cert.first_failure
        cls = reason.split(":")[0]
        assert cls in SERIES and "reach floor" in reason, (seed, reason)
        assert k == len(cert.tick_floors) - 1 and t == cert.times[k], seed  # the failing tick's row is the last
        row = cert.tick_floors[k][([c.name for c in cert.classes] + ["joint_limits"]).index(cls)]
        assert float(reason.split("reach floor ")[1].split(" <=")[0]) == pytest.approx(row, rel=1e-5), seed
        assert not cert.report()["holds"]
        assert violations(res, cert) == [], seed  # every floor computed, the failing tick's included, is sound


def test_some_floor_comes_within_a_small_factor_of_what_happens(runs):
    """The drop a floor allows in a window, d(t_k) − floor_k, against the drop recorded, d(t_k) − min d over the
    window; and the travel bound B_k against |q(t_{k+1}) − q(t_k)|: the largest ratio over the runs."""
    ratio: dict = {}
    for _, _, res, cert in runs:
        t = res.arrays["t"]
        for k, c, bound, seen in windows(res, cert):
            if c == "travel":
                r = float(np.max(seen / bound))
            else:
                at = res.arrays[SERIES[c]][np.searchsorted(t, cert.times[k] - 1e-12)]
                r = (at - seen) / (at - bound) if at > bound else 0.0
            ratio[c] = max(ratio.get(c, 0.0), r)
    assert ratio["travel"] > 0.5 and ratio["points"] > 0.25  # measured: 0.654 and 0.325
    assert max(ratio["bodies"], ratio["obstacles"], ratio["joint_limits"]) > 0.15  # 0.105, 0.181, 0.200


def test_a_certificate_blind_to_the_motion_during_the_hold_is_caught(runs):
    """Every mover's reach set to 0: the floors become the distances at the ticks, which the runs go below."""
    def blind(cert):
        cert._lever *= 0.0
        return cert

    res, cert = run(random_fleet(25)[0])  # a task-space fleet at 250 Hz whose certificate holds
    assert cert.first_failure is None and violations(res, cert) == []
    res, wrong = run(random_fleet(25)[0], wrong=blind)
    bad = violations(res, wrong)
    assert "points" in {c for _, c in bad} and "travel" not in {c for _, c in bad}  # B itself is not touched


def test_a_certificate_that_drops_the_disturbance_bound_is_caught():
    """Arms at rest at their joint-space goals, apart: the first hold's known forces vanish, so with d̄ = 0 the
    travel bound is 0 while the disturbance moves the joints; with its d̄ the same check passes."""
    sc, raw = random_fleet(3, duration=0.05, at_goal=True)

    def no_disturbance(cert):
        return ReachCertificate(cert.spec, cert.period, [dataclasses.replace(c, d_sup=0.0) for c in cert.constants],
                                cert.delay_ticks, cert.torque_delay_ticks)

    res, cert = run(sc)
    assert cert.first_failure is None and violations(res, cert) == []
    res, wrong = run(sc, wrong=no_disturbance)
    bad = violations(res, wrong)
    assert (0, "travel") in bad

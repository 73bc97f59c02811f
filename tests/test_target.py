"""The moving target (fleet/controller/target.py): paths, the feedforward, set_target, [formation.path]."""

from __future__ import annotations

import numpy as np
import oracle
import pytest
from helpers import REPO

from fleet.controller.target import PINV_DAMPING, TargetPath, feedforward
from fleet.errors import FleetError, ScenarioError
from fleet.io.build import build_system
from fleet.io.scenario import load_scenario
from fleet.robot.robot import Robot

MASTER = """
[simulation]
duration = 1.0
dt = 0.001
[formation]
space = "joint"
{formation}
sensing_radius = 0.2
avoidance_radius = 0.1
[control]
b = 4.0
k = 60.0
[observer]
type = "none"
[[agents]]
name = "a1"
robot = "two_link_arm"
q0 = [0.3, -0.4]
"""


def _scenario(tmp_path, formation: str = 'target = [0.3, -0.4]', extra: str = ""):
    path = tmp_path / "master.toml"
    path.write_text(MASTER.format(formation=formation) + extra)
    return load_scenario(path)


# ------------------------------------------------------------------ TargetPath
def test_linear_path_is_piecewise_linear_and_holds_outside():
    p = TargetPath([1.0, 3.0, 4.0], [[0.0, 0.0], [2.0, 4.0], [2.0, 5.0]], "linear")
    x, v, a = p(2.0)
    np.testing.assert_allclose(x, [1.0, 2.0])
    np.testing.assert_allclose(v, [1.0, 2.0])
    np.testing.assert_allclose(a, 0.0)
    np.testing.assert_allclose(p(3.5)[1], [0.0, 1.0])
    for t, x_end in ((0.0, [0.0, 0.0]), (9.0, [2.0, 5.0])):  # before the first and after the last: holds
        x, v, a = p(t)
        np.testing.assert_allclose(x, x_end)
        assert not v.any() and not a.any()


def test_cubic_path_through_the_waypoints_clamped_and_its_derivatives_are_consistent():
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.5, 1.5, 5))
    pts = rng.normal(size=(5, 3))
    p = TargetPath(t, pts, "cubic")
    for k in range(5):
        np.testing.assert_allclose(p(t[k])[0], pts[k], atol=1e-12)
    for end in (t[0] + 1e-9, t[-1] - 1e-9):
        assert np.linalg.norm(p(end)[1]) < 1e-6  # clamped: zero velocity at both ends
    h = 1e-6
    for s in np.linspace(t[0] + 0.1, t[-1] - 0.1, 7):
        x, v, a = p(s)
        np.testing.assert_allclose((p(s + h)[0] - p(s - h)[0]) / (2 * h), v, atol=1e-6)
        np.testing.assert_allclose((p(s + h)[1] - p(s - h)[1]) / (2 * h), a, atol=1e-5)


@pytest.mark.parametrize(("times", "points", "what"), [
    ([0.0], [[1.0]], "at least 2 waypoints"),
    ([0.0, 1.0, 1.0], [[0.0], [1.0], [2.0]], "strictly increasing"),
    ([-1.0, 1.0], [[0.0], [1.0]], ">= 0"),
    ([0.0, 1.0], [[0.0], [np.nan]], "finite"),
    ([0.0, 1e-310], [[0.0], [1.0]], "not finite: waypoints too close"),
    ([0.0, 1.0], [[-1e308], [1e308]], "not finite"),
])
@pytest.mark.parametrize("interpolation", ["linear", "cubic"])
def test_bad_paths_are_refused(times, points, what, interpolation):
    with pytest.raises(FleetError, match=what):
        TargetPath(times, points, interpolation)


# ------------------------------------------------------------ the feedforward
def test_desired_acceleration_is_the_time_derivative_of_the_desired_velocity():
    """q̈_d = d/dt (J⁺(q) ẋ*(t)) along a motion q(t), ẋ*(t), by central differences (UR5, task space)."""
    rb = Robot.load("ur5")
    rng = np.random.default_rng(0)
    q0, v = rb.random_configuration(rng), rng.normal(size=6)
    xd0, xdd = rng.normal(size=3) * 0.1, rng.normal(size=3)

    def qd_at(s):
        q = q0 + s * v
        return oracle.desired_joint_motion(rb.frame_jacobian(q, "tool0"),
                                           rb.frame_jacobian_time_variation(q, v, "tool0"), xd0 + s * xdd, xdd,
                                           PINV_DAMPING)

    h = 1e-6
    numeric = (qd_at(h)[0] - qd_at(-h)[0]) / (2 * h)
    np.testing.assert_allclose(qd_at(0.0)[1], numeric, atol=1e-6 * max(1.0, np.abs(numeric).max()))
    J = rb.frame_jacobian(q0, "tool0")
    np.testing.assert_allclose(J @ qd_at(0.0)[0], xd0, atol=1e-4)  # J q̇_d = ẋ* up to the damping λ


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_feedforward_equals_the_readable_one(seed):
    """fleet.controller.target's kernel against tests/oracle.py: task space (UR5 at a rotated base, ρ > 0, ε > 0
    or 0) and joint space (two-link arm)."""
    from fleet.robot.placement import Placement

    rng = np.random.default_rng(seed)
    ur5 = Robot.load("ur5", base=Placement.from_rpy([0.3, 0.0, 0.1], [0.0, 0.4, 1.0]))
    arm = Robot.load("two_link_arm")
    for rb, frame, m in ((ur5, "tool0", 3), (arm, None, 2)):
        q, v = rb.random_configuration(rng), rng.normal(size=rb.nv)
        xd, xdd = rng.normal(size=m) * 0.1, rng.normal(size=m)
        rho, eps = (0.0, 0.0) if seed == 0 else (float(rng.uniform(0.1, 2.0)), [0.0, 0.3][seed % 2])
        got = feedforward(rb, frame, q, v, xd, xdd, b=2.5, rho=rho, eps=eps)
        want = oracle.feedforward(rb, frame, q, v, xd, xdd, 2.5, rho, eps, PINV_DAMPING)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


def test_frame_jacobian_time_variation_matches_finite_differences():
    rb = Robot.load("ur5")
    rng = np.random.default_rng(1)
    q, v = rb.random_configuration(rng), rng.normal(size=6)
    h = 1e-6
    numeric = (rb.frame_jacobian(q + h * v, "tool0") - rb.frame_jacobian(q - h * v, "tool0")) / (2 * h)
    np.testing.assert_allclose(rb.frame_jacobian_time_variation(q, v, "tool0"), numeric, atol=1e-8)


def _sine_waypoints(duration: float, step: float = 0.05) -> str:
    """x*(t) = c + A sin(ω t) (joint space, two joints) as cubic waypoints every ``step`` [s] (spline error ~1e-6)."""
    c, A, w = np.array([0.3, -0.4]), np.array([0.3, 0.2]), 2.0
    rows = [[float(t), *(c + A * np.sin(w * t)).tolist()] for t in np.arange(0.0, duration + 1e-9, step)]
    return repr(rows)


def _track(tmp_path, feedforward: bool, duration: float = 4.0) -> np.ndarray:
    """‖q_1(t) − x*(t)‖ of a run along the sine (continuous loop, RK4 at 2 ms)."""
    from fleet.loop.simulation import simulate

    text = PATH.format(interp="cubic", wp=_sine_waypoints(duration)) + f"feedforward = {str(feedforward).lower()}\n"
    sc = _scenario(tmp_path, formation="", extra=text)
    res = simulate(load_scenario(sc.source, [f"simulation.duration={duration}", "simulation.dt=0.002",
                                             "simulation.record_dt=0.01"]))
    return np.linalg.norm(res.arrays["x"][:, 0] - res.arrays["target"], axis=1)


def test_feedforward_makes_the_tracking_error_of_a_sinusoid_decay_to_zero(tmp_path):
    """A master alone in joint space, no disturbance: with the feedforward the error obeys the PD+ dynamics
    M q̃̈ + (C + b) q̃̇ + k q̃ = 0 and decays; without it the master lags by about b ẋ*/k for ever."""
    with_ff, without = _track(tmp_path, True), _track(tmp_path, False)
    second = 100  # samples (record_dt = 0.01 s)
    assert without[-second:].mean() > 0.02  # no feedforward: a lasting lag of ~0.03 rad (peaks 0.055)
    assert with_ff[-second:].max() < 1e-3 * without[-second:].max()  # with it: ~3e-6 rad
    assert with_ff[-second:].max() < 1e-2 * with_ff[:second].max()  # the start's transient has decayed


# ------------------------------------------------------------------ set_target
def test_set_target_moves_the_target_and_keeps_the_observers(tmp_path):
    from fleet import FleetController

    sc = load_scenario(REPO / "demos" / "paper_advanced_do.toml", ["simulation.control_rate=100.0"])
    ctrl = FleetController.from_scenario(sc)
    q0, v0 = ctrl.initial_state
    ctrl.reset(q0, v0)
    tau0 = ctrl(0.0, q0, v0)
    ctrl(0.01, q0, v0)
    delta = np.array(ctrl.law.delta)
    ctrl.set_target([5.0, -3.0])
    np.testing.assert_array_equal(ctrl.law.delta, delta)  # observers keep their state
    np.testing.assert_allclose(ctrl.target, [5.0, -3.0])
    tau = ctrl(0.02, q0, v0)
    ctrl2 = FleetController.from_scenario(sc)
    ctrl2.reset(q0, v0)
    ctrl2(0.0, q0, v0)
    ctrl2(0.01, q0, v0)
    tau_fixed = ctrl2(0.02, q0, v0)
    k = sc.cfg.control.k
    shift = k * (np.array([5.0, -3.0]) - np.array(sc.cfg.formation.target or [0.0, 0.0]))
    np.testing.assert_allclose(tau[0] - tau_fixed[0], shift, atol=1e-9)  # -k (x - x*) moved by k Δx*
    np.testing.assert_allclose(tau[1], tau_fixed[1], atol=1e-12)  # followers do not see x* directly
    assert tau0[0].shape == (2,)
    with pytest.raises(FleetError, match="velocity must be 2 finite numbers"):
        ctrl.set_target([0.0, 0.0], velocity=[1.0, np.nan])


# --------------------------------------------------------------- [formation.path]
PATH = """[formation.path]
interpolation = "{interp}"
waypoints = {wp}
"""


@pytest.mark.parametrize(("wp", "key", "what"), [
    ("[[0.0, 0.3, -0.4], [1.0, 0.4]]", "formation.path.waypoints[1]", r"\[t, q1..q2\]"),
    ("[[0.0, 0.3, -0.4], [0.0, 0.4, -0.4]]", "formation.path.waypoints", "strictly increasing"),
    ("[[0.0, 0.3, -0.4]]", "formation.path.waypoints", "at least 2"),
])
def test_bad_formation_paths_name_the_key(tmp_path, wp, key, what):
    with pytest.raises(ScenarioError, match=what) as info:
        build_system(_scenario(tmp_path, formation="", extra=PATH.format(interp="linear", wp=wp)))
    assert info.value.key == key


def test_target_and_path_together_are_refused(tmp_path):
    text = PATH.format(interp="cubic", wp="[[0.0, 0.3, -0.4], [1.0, 0.4, -0.4]]")
    with pytest.raises(ScenarioError, match="not both"):
        build_system(_scenario(tmp_path, extra=text))


def test_a_run_along_a_path_records_the_target(tmp_path):
    from fleet.loop.simulation import simulate

    wp = "[[0.0, 0.3, -0.4], [0.2, 0.3, -0.4], [0.8, 0.5, -0.2]]"
    sc = _scenario(tmp_path, formation="", extra=PATH.format(interp="cubic", wp=wp))
    res = simulate(sc)
    path = TargetPath([0.0, 0.2, 0.8], [[0.3, -0.4], [0.3, -0.4], [0.5, -0.2]], "cubic")
    t = res.arrays["t"]
    assert res.arrays["target"].shape == (len(t), 2)
    np.testing.assert_allclose(res.arrays["target"], path.sample(t), atol=1e-12)
    tr = res.summary["tracking"]
    assert tr["feedforward"] and tr["interpolation"] == "cubic"
    err = np.linalg.norm(res.arrays["x"][:, 0] - res.arrays["target"], axis=1)
    assert tr["error_mean"] == pytest.approx(err.mean()) and tr["error_max"] == pytest.approx(err.max())
    fixed = next(c for c in res.summary["theory"]["conditions"] if c["name"] == "fixed_target")
    assert not fixed["holds"] and fixed["needed_for"] == ["ultimate_bound"]


@pytest.mark.slow
def test_fleet_run_along_a_path_draws_the_target(tmp_path):
    """`fleet run` writes figures/target.png when the target moves (and not when it is fixed)."""
    import subprocess
    import sys

    wp = "[[0.0, 0.3, -0.4], [0.1, 0.3, -0.4], [0.4, 0.5, -0.2]]"
    sc = _scenario(tmp_path, formation="", extra=PATH.format(interp="linear", wp=wp))
    from fleet.cli.main import main

    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}
    argv = ["run", sc.source, "--set", "simulation.duration=0.5"]
    proc = subprocess.run([sys.executable, "-m", "fleet", *argv, "--out", str(tmp_path / "moving")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    fixed = ["--set", "formation.path.waypoints=[[0.0, 0.3, -0.4], [0.5, 0.3, -0.4]]"]
    assert main([*argv, "--out", str(tmp_path / "fixed"), "--quiet", *fixed]) == 0  # in-process: same command
    assert (tmp_path / "moving" / "figures" / "target.png").stat().st_size > 10_000
    assert not (tmp_path / "fixed" / "figures" / "target.png").exists()  # a path that does not move: no figure


def test_the_controllers_feedforward_is_m_qdd_plus_c_qd_plus_b_qd(tmp_path):
    """set_target with ẋ*, ẍ* (joint space, ρ = 0): τ − τ(fixed target) = M(q) ẍ* + C(q, q̇) ẋ* + b ẋ* exactly."""
    from fleet import FleetController

    sc = load_scenario(_scenario(tmp_path).source, ["simulation.control_rate=1000.0"])
    rb = Robot.load("two_link_arm")
    q, v = np.array([0.2, 0.5]), np.array([0.7, -0.4])
    xd, xdd = np.array([0.3, -0.2]), np.array([1.5, 0.8])
    taus = []
    for vel, acc in ((None, None), (xd, xdd)):
        ctrl = FleetController.from_scenario(sc)
        ctrl.reset([q], [v])
        ctrl.set_target([0.1, 0.1], velocity=vel, acceleration=acc)
        taus.append(ctrl(0.0, [q], [v])[0])
    expected = rb.mass_matrix(q) @ xdd + rb.coriolis_matrix(q, v) @ xd + sc.cfg.control.b * xd
    np.testing.assert_allclose(taus[1] - taus[0], expected, atol=1e-12)


def test_a_sampled_run_along_a_path_tracks_like_the_continuous_one(tmp_path):
    """The FleetController follows [formation.path] tick by tick: at 500 Hz within 1 mrad of the continuous run."""
    from fleet.loop.simulation import simulate

    wp = "[[0.0, 0.3, -0.4], [0.1, 0.3, -0.4], [0.9, 0.6, -0.1]]"
    sc = _scenario(tmp_path, formation="", extra=PATH.format(interp="cubic", wp=wp))
    cont = simulate(sc)
    samp = simulate(load_scenario(sc.source, ["simulation.control_rate=500.0"]))
    np.testing.assert_allclose(samp.arrays["target"], cont.arrays["target"], atol=1e-12)
    gap = np.abs(samp.arrays["x"] - cont.arrays["x"]).max()
    assert gap < 1e-3, gap
    assert samp.summary["tracking"]["error_max"] < 0.5 * simulate(
        load_scenario(sc.source, ["simulation.control_rate=500.0", "formation.path.feedforward=false"])
    ).summary["tracking"]["error_max"]


def test_the_benchs_circle_is_a_circle_at_the_stated_speed():
    """fleet bench's ur5_circle_tracking path: radius 0.1 m, 0.05 m/s, from the given start, on the circle (to
    1e-6 m away from the clamped ends, 1e-4 m near them), at rest at both ends."""
    from fleet.bench import tracking as tr

    start = np.array([0.1, 0.0, 0.3])
    rows = np.array(tr.circle_waypoints(start, 1.0))
    path = TargetPath(rows[:, 0], rows[:, 1:], "cubic")
    centre = start - [tr.RADIUS, 0.0, 0.0]
    np.testing.assert_allclose(rows[0, 1:], start)
    t = np.linspace(rows[0, 0], rows[-1, 0], 2001)
    radius = np.linalg.norm(path.sample(t) - centre, axis=1)
    inner = (t > t[0] + 0.1 * (t[-1] - t[0])) & (t < t[-1] - 0.1 * (t[-1] - t[0]))
    np.testing.assert_allclose(radius[inner], tr.RADIUS, atol=1e-6)
    np.testing.assert_allclose(radius, tr.RADIUS, atol=1e-4)
    mid = t[inner]
    speed = np.array([np.linalg.norm(path(s)[1]) for s in mid])
    np.testing.assert_allclose(speed, tr.SPEED, rtol=1e-3)
    assert rows[-1, 0] - rows[0, 0] == pytest.approx(2 * np.pi * tr.RADIUS / tr.SPEED)
    assert not path(rows[0, 0])[1].any() and np.allclose(path(rows[-1, 0] - 1e-9)[1], 0.0, atol=1e-6)


@pytest.mark.slow
def test_the_tracking_bench_runs_both_cases_quickly():
    """`fleet bench --quick --case ur5_circle_tracking`: both runs complete; a smoke test sets no target."""
    from fleet.bench import tracking as tr
    from fleet.bench.simulation import repository

    targets: list = []
    out = tr.run_tracking_cases(["ur5_circle_tracking"], repository, True, targets)
    rows = out["ur5_circle_tracking"]
    assert [r["feedforward"] for r in rows] == [True, False]
    assert all(r["status"] == "completed" and r["samples"] > 10 for r in rows)
    assert targets == []


@pytest.mark.parametrize(("ff", "joint", "bodies", "interpolation", "avoidance_kept"), [
    (True, True, False, "cubic", True),
    (False, True, False, "cubic", False),  # the target's motion pumps k (x_1 - x*)·ẋ* into V_col
    (True, False, False, "cubic", False),  # task space: J J⁺ ≠ I
    (True, True, True, "cubic", False),  # bodies: their potential is not translation-invariant in q
    (True, True, False, "linear", False),  # ẋ* jumps at the waypoints: so does s, and W
])
def test_what_a_moving_target_keeps(ff, joint, bodies, interpolation, avoidance_kept):
    """The condition fixed_target: never for the ultimate bound, for the avoidance only in the one proven case."""
    from types import SimpleNamespace

    from fleet.io.guarantees import _fixed_target

    path = TargetPath([0.5, 1.5], [[0.0, 0.0], [1.0, 1.0]], interpolation)
    system = SimpleNamespace(path=path, feedforward=ff, joint_space=joint, bodies=object() if bodies else None)
    c = _fixed_target(system).as_dict()
    assert not c["holds"]
    assert c["needed_for"] == (["ultimate_bound"] if avoidance_kept else ["collision_avoidance", "ultimate_bound"])
    fixed = _fixed_target(SimpleNamespace(path=None)).as_dict()
    assert fixed["holds"]

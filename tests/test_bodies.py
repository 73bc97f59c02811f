"""Body avoidance (fleet.bodies): stand-in shapes, body distances, gradients, the broad phase, validation.

Oracles: closed-form segment and sphere distances for the two-link arm's capsules,
central finite differences for every gradient, coal on every pair for the broad phase.
"""

from __future__ import annotations

import math
import tomllib

import coal
import numpy as np
import pytest
from helpers import DEMOS

from fleet.bodies import BodyAvoidance, PairOverride, body_distance, min_body_distance, robot_bodies
from fleet.bodies import pairs as pairs_module
from fleet.bodies.kinematics import BodyKinematics
from fleet.bodies.shapes import capsule_for, enclosing_capsule
from fleet.cli.main import main
from fleet.errors import RobotError, ScenarioError
from fleet.robot.placement import Placement
from fleet.robot.robot import Robot

FINGERS = ["panda_finger_joint1", "panda_finger_joint2"]


# ------------------------------------------------------------------ oracles
def segment_distance(p0, p1, q0, q1) -> float:
    """min over s, t in [0, 1] of |p(s) - q(t)|: a convex quadratic on a box, minimised exactly.

    The minimum is the interior stationary point (if inside) or lies on an edge,
    where it is the clamped 1-D minimiser.
    """
    u, v, w = p1 - p0, q1 - q0, p0 - q0

    def f(s, t):
        return float(np.linalg.norm(w + s * u - t * v))

    cands = []
    A = np.array([[u @ u, -(u @ v)], [-(u @ v), v @ v]])
    if abs(np.linalg.det(A)) > 1e-14:
        s, t = np.linalg.solve(A, [-(u @ w), v @ w])
        if 0 <= s <= 1 and 0 <= t <= 1:
            cands.append(f(s, t))
    for s in (0.0, 1.0):
        t = np.clip((v @ (w + s * u)) / (v @ v), 0, 1) if v @ v > 0 else 0.0
        cands.append(f(s, t))
    for t in (0.0, 1.0):
        s = np.clip(-(u @ (w - t * v)) / (u @ u), 0, 1) if u @ u > 0 else 0.0
        cands.append(f(s, t))
    return min(cands)


def two_link(position, yaw) -> Robot:
    return Robot.load("two_link_arm", base=Placement.from_rpy(position, [0.0, 0.0, yaw]))


def arm_segments(robot: Robot, q) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The axes of the two-link arm's link cylinders (radius 0.03 m) from its frames."""
    j1, j2, ee = (robot.frame_position(q, f) for f in ("link1", "link2", "ee"))
    return {"link1_0": (j1, j2), "link2_0": (j2, ee)}


# --------------------------------------------------------------- stand-ins
def test_enclosing_capsule_contains_every_point_and_touches_one(rng):
    for _ in range(5):
        pts = rng.normal(size=(40, 3)) * rng.uniform(0.01, 0.3, size=3) + rng.normal(size=3)
        radius, half, H = enclosing_capsule(pts)
        a, b = H[:3, :3] @ [0, 0, -half] + H[:3, 3], H[:3, :3] @ [0, 0, half] + H[:3, 3]
        d = np.array([segment_distance(p, p, a, b) for p in pts])
        assert d.max() <= radius + 1e-12
        assert d.max() >= radius - 1e-9  # the radius is attained: no slack


def test_cylinder_becomes_capsule_of_same_axis_and_box_corners_are_inside():
    shape, H, kind = capsule_for(coal.Cylinder(0.03, 0.5), "c")
    assert kind == "capsule" and shape.radius == 0.03 and shape.halfLength == pytest.approx(0.25)
    assert np.array_equal(H, np.eye(4))
    shape, H, _ = capsule_for(coal.Box(0.4, 0.1, 0.2), "b")
    corners = np.array([[x, y, z] for x in (-0.2, 0.2) for y in (-0.05, 0.05) for z in (-0.1, 0.1)])
    a, b = H[:3, :3] @ [0, 0, -shape.halfLength] + H[:3, 3], H[:3, :3] @ [0, 0, shape.halfLength] + H[:3, 3]
    assert max(segment_distance(c, c, a, b) for c in corners) <= shape.radius + 1e-12
    assert abs(H[:3, 2] @ [1, 0, 0]) == pytest.approx(1.0)  # along the longest edge


def test_sources_of_bodies():
    assert robot_bodies(Robot.load("ur5")).origin == "collision"
    two = robot_bodies(Robot.load("two_link_arm"))
    assert two.origin == "visual" and two.names == ("base_0", "link1_0", "link2_0", "ee_0")
    assert "fitted to its visual geometry" in two.description


def _strip_geometry(src: str, tmp_path, drop_links: bool = False):
    import re

    text = open(src).read()
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
    if drop_links:  # every joint at the origin of its parent: nothing to fit
        text = re.sub(r'<origin xyz="[^"]*"/>', '<origin xyz="0 0 0"/>', text)
    path = tmp_path / ("nothing.urdf" if drop_links else "bare.urdf")
    path.write_text(text)
    return path


def test_link_segments_stand_in_without_geometry(tmp_path):
    path = _strip_geometry(Robot.load("two_link_arm").source.urdf, tmp_path)
    rb = Robot.load(str(path))
    bodies = robot_bodies(rb, link_radius=0.02)
    assert bodies.origin == "links" and len(bodies.bodies) == 2
    assert {round(2 * b.shape.halfLength, 9) for b in bodies.bodies} == {0.5, 0.4}
    assert all(b.shape.radius == 0.02 for b in bodies.bodies)
    assert "link segments" in bodies.description


def test_robot_with_no_geometry_at_all_is_refused(tmp_path):
    path = _strip_geometry(Robot.load("planar_point_mass").source.urdf, tmp_path, drop_links=True)
    with pytest.raises(RobotError, match="no body to keep apart"):
        robot_bodies(Robot.load(str(path)))


# ------------------------------------------------------- closed-form checks
def test_two_link_capsule_distances_match_closed_form(rng):
    a, b = two_link([0.4, 0.0, 0.0], math.pi), two_link([-0.4, 0.15, 0.0], 0.0)
    ba = BodyAvoidance([a, b], ["a", "b"], sensing_radius=0.3, avoidance_radius=0.01)
    names = [s.names for s in ba.sets]
    for _ in range(20):
        qs = [a.random_configuration(rng), b.random_configuration(rng)]
        res = ba.distances(qs)
        sa, sb = arm_segments(a, qs[0]), arm_segments(b, qs[1])
        ee = (a.frame_position(qs[0], "ee"), b.frame_position(qs[1], "ee"))
        for i, j, d in zip(res.first, res.second, res.distance, strict=True):
            (_, la), (_, lb) = ba.pairs.local(i), ba.pairs.local(j)
            na, nb = names[0][la], names[1][lb]
            if na in sa and nb in sb:
                assert d == pytest.approx(segment_distance(*sa[na], *sb[nb]) - 0.06, abs=1e-9)
            elif na == nb == "ee_0":
                assert d == pytest.approx(np.linalg.norm(ee[0] - ee[1]) - 0.08, abs=1e-9)


def _ur5_panda():
    ur5 = Robot.load("ur5", base=Placement.from_rpy([0.45, 0.0, 0.0], [0.0, 0.0, 3.1]))
    panda = Robot.load("panda", base=Placement.from_rpy([-0.35, 0.1, 0.0], [0.0, 0.0, 0.3]), locked_joints=FINGERS)
    return ur5, panda


def _fd(f, q, h=1e-6):
    return np.array([(f(q + h * e) - f(q - h * e)) / (2 * h) for e in np.eye(len(q))])


@pytest.mark.parametrize("shape", ["capsule", "convex"])
def test_distance_gradient_matches_finite_differences(shape, rng):
    robots = _ur5_panda()
    kin = [BodyKinematics(r, robot_bodies(r, shape)) for r in robots]
    for _ in range(4):
        qa, qb = (r.random_configuration(rng) for r in robots)
        a, b = int(rng.integers(len(kin[0].bodies.bodies))), int(rng.integers(len(kin[1].bodies.bodies)))
        w, ga, gb = body_distance(kin[0], qa, a, kin[1], qb, b)
        assert w.distance == pytest.approx(np.linalg.norm(w.point_a - w.point_b), abs=1e-9)
        assert w.distance == pytest.approx(w.normal @ (w.point_a - w.point_b), abs=1e-9)
        fa = _fd(lambda q, qb=qb, a=a, b=b: body_distance(kin[0], q, a, kin[1], qb, b)[0].distance, qa)
        fb = _fd(lambda q, qa=qa, a=a, b=b: body_distance(kin[0], qa, a, kin[1], q, b)[0].distance, qb)
        np.testing.assert_allclose(ga, fa, atol=1e-6)
        np.testing.assert_allclose(gb, fb, atol=1e-6)


def _close_configurations(ba, robots, rng, count):
    out = []
    while len(out) < count:
        qs = [r.random_configuration(rng) for r in robots]
        _, info = ba.generalized_forces(qs)
        if info.active and math.isfinite(info.potential):
            out.append(qs)
    return out


def test_generalized_forces_are_the_gradient_of_the_potential(rng):
    robots = _ur5_panda()
    ba = BodyAvoidance(robots, ["u", "p"], sensing_radius=0.15, avoidance_radius=0.01, gain=0.5)
    for qs in _close_configurations(ba, robots, rng, 3):
        forces, info = ba.generalized_forces(qs)
        for i in range(2):
            def pot(q, i=i, qs=qs):
                return ba.potential([q if k == i else qs[k] for k in range(2)])

            np.testing.assert_allclose(forces[i], _fd(pot, qs[i]), rtol=1e-5, atol=1e-6 * (1 + info.potential))


def _all_pairs_reference(ba, qs):
    """min distance and Σ κ V over every pair from the independent all-pairs path."""
    from fleet.mathematics.avoidance import pair_value

    res = ba.distances(qs)
    R, r, g = (M[res.first, res.second] for M in (ba.pairs.R, ba.pairs.r, ba.pairs.gain))
    V = sum(g[k] * float(pair_value(res.distance[k] ** 2, R[k], r[k])) for k in range(len(R)))
    return res, V


@pytest.mark.parametrize("kdtree", [False, True])
def test_broad_phase_keeps_every_pair_within_R(kdtree, rng, monkeypatch):
    if kdtree:
        monkeypatch.setattr(pairs_module, "KDTREE_MIN_BODIES", 1)
    robots = _ur5_panda()
    ba = BodyAvoidance(robots, ["u", "p"], sensing_radius=0.2, avoidance_radius=0.01, gain=0.5)
    for _ in range(10):
        qs = [r.random_configuration(rng) for r in robots]
        _, info = ba.generalized_forces(qs)
        res, V = _all_pairs_reference(ba, qs)
        within = res.distance < 0.2
        assert info.active == int(within.sum())
        assert info.candidates >= info.active
        if within.any():
            assert info.min_distance == pytest.approx(res.distance.min(), abs=1e-9)
        assert info.potential == pytest.approx(V, rel=1e-9)


def test_pair_overrides_change_radii_and_disable_pairs():
    a, b = two_link([0.4, 0.0, 0.0], math.pi), two_link([-0.4, 0.15, 0.0], 0.0)
    over = [PairOverride(("a", "b"), ("ee_0", "ee_0"), sensing_radius=0.5, avoidance_radius=0.2),
            PairOverride(("b", "a"), ("base_0", "base_0"), enabled=False)]
    ba = BodyAvoidance([a, b], ["a", "b"], sensing_radius=0.3, avoidance_radius=0.01, overrides=over)
    ea, eb = 3, 4 + 3
    assert ba.pairs.R[ea, eb] == ba.pairs.R[eb, ea] == 0.5 and ba.pairs.r[ea, eb] == 0.2
    assert not ba.pairs.enabled[0, 4] and ba.pairs.enabled[0, 5]
    assert len(ba.pairs.I) == 16 - 1
    q = [np.zeros(2), np.zeros(2)]
    assert len(ba.distances(q).distance) == 15 and len(ba.distances(q, enabled_only=False).distance) == 16
    with pytest.raises(ScenarioError, match="no body 'nope'"):
        BodyAvoidance([a, b], ["a", "b"], sensing_radius=0.3, avoidance_radius=0.01,
                      overrides=[PairOverride(("a", "b"), ("nope", "ee_0"))])


def test_an_agent_left_out_has_no_bodies_and_no_force():
    a, b = two_link([0.4, 0.0, 0.0], math.pi), two_link([-0.4, 0.0, 0.0], 0.0)  # overlapping arms
    ba = BodyAvoidance([a, b], ["a", "b"], sensing_radius=0.3, avoidance_radius=0.01, include=[True, False])
    forces, info = ba.generalized_forces([np.zeros(2), np.zeros(2)])
    assert ba.sets[1].bodies == () and ba.sets[1].origin == "excluded"
    assert info.candidates == 0 and info.potential == 0.0
    assert all(np.array_equal(f, np.zeros(2)) for f in forces)
    assert ba.closest([np.zeros(2), np.zeros(2)]) == (math.inf, None)


def test_capsules_contain_the_convex_hulls(rng):
    """Capsule stand-ins contain the hulls, so their distance is never larger (seeded UR5-Panda cells)."""
    robots = _ur5_panda()
    caps = BodyAvoidance(robots, ["u", "p"], sensing_radius=0.2, avoidance_radius=0.01)
    hull = BodyAvoidance(robots, ["u", "p"], sensing_radius=0.2, avoidance_radius=0.01, shape="convex")
    for _ in range(5):
        qs = [r.random_configuration(rng) for r in robots]
        dc, dh = caps.distances(qs).distance, hull.distances(qs).distance
        assert np.all(dc <= dh + 1e-9)


def test_overlap_gives_infinite_potential_and_the_clamped_finite_force():
    """d <= r (here overlap, d < 0): V = inf, and the force of the clamped coefficient
    (mathematics.avoidance_kernel), the same in the compiled body kernel and the coal path."""
    a, b = two_link([0.4, 0.0, 0.0], math.pi), two_link([-0.4, 0.0, 0.0], 0.0)  # arms along one line
    ba = BodyAvoidance([a, b], ["a", "b"], sensing_radius=0.3, avoidance_radius=0.01)
    forces, info = ba.generalized_forces([np.zeros(2), np.zeros(2)])
    assert info.min_distance < 0 and info.potential == math.inf
    assert np.all(np.isfinite(forces[0])) and np.all(np.isfinite(forces[1]))
    assert np.abs(forces[0]).max() > 1e20  # the barrier's push saturates any torque limit
    coal, coal_info = ba.generalized_forces_coal([np.zeros(2), np.zeros(2)])
    assert coal_info.potential == math.inf
    for f, g in zip(forces, coal, strict=True):
        np.testing.assert_allclose(f, g, rtol=1e-6)


def test_min_body_distance_over_a_trajectory():
    a, b = two_link([0.6, 0.0, 0.0], math.pi), two_link([-0.6, 0.2, 0.0], 0.0)
    ba = BodyAvoidance([a, b], ["a", "b"], sensing_radius=0.3, avoidance_radius=0.01)
    t = np.linspace(0.0, 1.0, 11)
    lift = np.abs(t - 0.6)[:, None] * np.array([1.5, 0.0])  # both arms level at t = 0.6
    value, pair, when = min_body_distance(ba, t, [lift, lift.copy()])
    assert when == pytest.approx(0.6)
    # level arms: parallel links 0.2 m apart; each tip sphere (0.04 m) beside the other's link1 (0.03 m)
    assert value == pytest.approx(0.2 - 0.04 - 0.03, abs=1e-9)
    assert {pair[1], pair[3]} == {"ee_0", "link1_0"}
    each = [ba.closest([q, q]) for q in lift]
    assert value == min(d for d, _ in each)


# ------------------------------------------------------------- scenarios
def _without_bodies(text: str) -> str:
    """A demo's text without its ``[bodies]`` table (from its header to the next table header)."""
    out, skip = [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("["):
            skip = line.split("#")[0].strip() == "[bodies]"
        if not skip:
            out.append(line)
    return "".join(out)


def _scenario(tmp_path, bodies: str, demo: str = "ur5_fleet.toml"):
    path = tmp_path / demo
    path.write_text(_without_bodies((DEMOS / demo).read_text()) + "\n[bodies]\n" + bodies)
    return str(path)


def test_fleet_check_lists_stand_ins(tmp_path, capsys):
    path = _scenario(tmp_path, "sensing_radius = 0.1\navoidance_radius = 0.02\n", "two_link_fleet.toml")
    assert main(["check", path]) == 0
    out = capsys.readouterr().out
    assert "two_link_arm: no collision bodies; 4 capsule/sphere fitted to its visual geometry stand in" in out


@pytest.mark.parametrize(
    ("bodies", "fragments"),
    [
        ("sensing_radius = 0.1\navoidance_radius = 0.1\n", ["bodies.avoidance_radius", "r_body = 0.1"]),
        ("sensing_radius = 0.4\navoidance_radius = 0.26\n",
         ["agents:", "agent 'a1' body 'wrist_2_link_0'", "agent 'a3' body 'forearm_link_0'", "0.2519 m apart"]),
        ("sensing_radius = 0.1\navoidance_radius = 0.02\n[[bodies.pairs]]\nagents = ['a1', 'a9']\n",
         ["bodies.pairs[0].agents", "unknown agent 'a9'", "a1, a2, a3"]),
        ("sensing_radius = 0.1\navoidance_radius = 0.02\n[[bodies.pairs]]\nagents = ['a1', 'a2']\n"
         "sensing_radius = 0.01\n", ["bodies.pairs[0]", "R_body = 0.01"]),
        ("sensing_radius = 0.1\navoidance_radius = 0.02\nshape = 'mesh'\n", ["bodies.shape", "capsule"]),
    ],
)
def test_bad_body_keys_exit_2_with_one_line(tmp_path, capsys, bodies, fragments):
    path = _scenario(tmp_path, bodies)
    assert main(["check", path]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and path in err
    for f in fragments:
        assert f in err


def test_robot_without_geometry_in_a_scenario_exits_2(tmp_path, capsys):
    urdf = _strip_geometry(Robot.load("planar_point_mass").source.urdf, tmp_path, drop_links=True)
    text = (DEMOS / "paper_simple_do.toml").read_text().replace('robot = "planar_point_mass"', f'robot = "{urdf}"')
    path = tmp_path / "bare.toml"
    path.write_text(text + "\n[bodies]\nsensing_radius = 5.0\navoidance_radius = 1.0\n")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "agents[0].robot" in err and "no body to keep apart" in err and err.count("\n") == 1
    # leaving the robots out of body avoidance is the fix the message names
    path.write_text(text + "\n[bodies]\nsensing_radius = 5.0\navoidance_radius = 1.0\nagents = []\n")
    assert main(["check", str(path)]) == 0


def test_demo_initial_configurations_are_apart():
    """The arm demos start with every body pair more than 0.02 m apart (both stand-ins)."""
    from fleet.io.build import build_system
    from fleet.io.scenario import load_scenario

    for demo in ("ur5_fleet.toml", "two_link_fleet.toml"):
        raw = tomllib.loads((DEMOS / demo).read_text())
        assert "bodies" in raw  # the demos have body avoidance on (issue 12); checked here with other radii
        assert "bodies" not in tomllib.loads(_without_bodies((DEMOS / demo).read_text()))
        sc = load_scenario(DEMOS / demo, ["bodies.sensing_radius=0.1", "bodies.avoidance_radius=0.02"])
        system, extra = build_system(sc)
        d, pair = extra["bodies"].closest([a.q0 for a in system.agents])
        assert d > 0.02 and pair is not None

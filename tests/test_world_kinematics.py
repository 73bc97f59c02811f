"""The one kinematics pass per agent (fleet.robot.world_kinematics) against independent Pinocchio calls.

A mixed fleet (UR5, Panda with locked fingers, Kinova with (cos, sin) joints, a two-link arm) at seeded
random configurations: M, ∂(M q̇)/∂q, g(q), the frames' world positions and Jacobians, the joint
placements and joint Jacobians gathered in one compiled call equal the robots' own checked methods
(which make their own Pinocchio calls on the base-frame models) to 1e-12 relative; the gravity is also
the gradient of the potential energy (central differences). The compiled body path bound to the
controller's pass gives the forces of the body avoidance's standalone path.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from fleet.robot.placement import Placement
from fleet.robot.robot import Robot
from fleet.robot.world_kinematics import FleetKinematics

FINGERS = ["panda_finger_joint1", "panda_finger_joint2"]


@pytest.fixture(scope="module")
def fleet():
    robots = [
        Robot.load("ur5", base=Placement.from_rpy([0.35, 0.0, 0.1], [0.0, 0.0, np.pi])),
        Robot.load("panda", base=Placement.from_rpy([-0.2, 0.3, 0.0], [0.1, 0.0, -1.0]), locked_joints=FINGERS),
        Robot.load("kinova", base=Placement.from_rpy([-0.2, -0.3, 0.0], [0.0, 0.0, 1.0])),
        Robot.load("two_link_arm", base=Placement.from_rpy([1.0, 0.0, 0.5], [0.3, 0.2, 0.0])),
    ]
    frames = [["tool0", "wrist_1_link"], ["panda_hand"], ["j2s6s200_end_effector"], [robots[3].default_frame]]
    qs = [rb.neutral() for rb in robots]
    vs = [np.zeros(rb.nv) for rb in robots]
    fids = [[rb.frame_id(f) for f in fs] for rb, fs in zip(robots, frames, strict=True)]
    everything = [range(1, rb.model.njoints) for rb in robots]
    kin = FleetKinematics(robots, qs, vs, joints=everything, mass=[True] * 4, frames=fids, gravity=[True] * 4)
    return robots, frames, qs, vs, kin


def _random(robots, qs, vs, rng):
    for rb, q, v in zip(robots, qs, vs, strict=True):
        m = rb.model
        q[...] = pin.randomConfiguration(m, np.maximum(m.lowerPositionLimit, -3.0),
                                         np.minimum(m.upperPositionLimit, 3.0))
        v[...] = rng.standard_normal(rb.nv)


def _close(a, b):
    b = np.asarray(b)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, float(np.abs(b).max())))


def test_pass_equals_independent_calls(fleet):
    robots, frames, qs, vs, kin = fleet
    assert kin.live  # the views follow the Data (checked when built)
    rng = np.random.default_rng(3)
    n = kin.MK.shape[2]
    for _ in range(5):
        _random(robots, qs, vs, rng)
        kin.run()
        p = 0
        for i, (rb, q, v) in enumerate(zip(robots, qs, vs, strict=True)):
            k = rb.nv
            _close(kin.MK[i, :k, :k], rb.mass_matrix(q))
            _close(kin.MK[i, n : n + k, :k], rb.mass_matrix_jacobian(q, v))
            _close(kin.G[i, :k], rb.gravity(q))
            assert not kin.G[i, k:].any() and not kin.MK[i, :k, k:].any()
            for f in frames[i]:
                _close(kin.points[p], rb.frame_position(q, f))
                _close(kin.point_jacobians[p, :3, :k], rb.frame_jacobian(q, f))
                p += 1
            world = rb.world_model()
            data = world.createData()
            pin.computeJointJacobians(world, data, q)
            _close(kin.jacobians[:, kin.v_offsets[i] : kin.v_offsets[i + 1]], data.J)
            for j in range(1, world.njoints):
                s = kin.slot(i, j)
                _close(kin.rotations[s], data.oMi[j].rotation)
                _close(kin.origins[s], data.oMi[j].translation)
        assert kin.slot(0, 0) == kin.world_slot and np.array_equal(kin.rotations[-1], np.eye(3))


def test_gravity_is_the_gradient_of_the_potential_energy(fleet):
    robots, _, qs, vs, kin = fleet
    rng = np.random.default_rng(5)
    _random(robots, qs, vs, rng)
    kin.run()
    for i, (rb, q) in enumerate(zip(robots, qs, strict=True)):
        model, data = rb.model, rb.model.createData()
        h = 1e-6
        fd = np.empty(rb.nv)
        for c in range(rb.nv):
            e = np.zeros(rb.nv)
            e[c] = h
            up = pin.computePotentialEnergy(model, data, pin.integrate(model, q, e))
            down = pin.computePotentialEnergy(model, data, pin.integrate(model, q, -e))
            fd[c] = (up - down) / (2 * h)
        np.testing.assert_allclose(kin.G[i, : rb.nv], fd, rtol=0, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_agents_with_nothing_to_place_make_no_call():
    robots = [Robot.load("planar_point_mass"), Robot.load("two_link_arm")]
    qs, vs = [rb.neutral() for rb in robots], [np.zeros(rb.nv) for rb in robots]
    kin = FleetKinematics(robots, qs, vs, mass=[False, True])
    assert kin.active == [False, True] and len(kin._jobs) == 1
    qs[1][...] = [0.3, -0.7]
    vs[1][...] = [1.0, 2.0]
    kin.run()
    _close(kin.MK[1, :2, :2], robots[1].mass_matrix(qs[1]))
    assert not kin.jacobians[:, :2].any()


def test_body_path_bound_to_the_controllers_pass_equals_its_own():
    """demos/ur5_fleet.toml without its table obstacle (body avoidance alone): the law's body forces (read
    from its kinematics pass) against the body avoidance's standalone path where body pairs are within R_body."""
    from fleet.controller.controller import FleetController
    from fleet.io.scenario import load_scenario

    ctrl = FleetController.from_scenario(load_scenario("demos/ur5_fleet.toml", ["obstacles=[]"]))
    law, ba = ctrl.law, ctrl.spec.bodies
    assert law._body_path is not None and law._body_path.kin is law.kinematics
    rng = np.random.default_rng(7)
    q0, v0 = ctrl.initial_state
    active = 0
    for _ in range(20):
        qs = [q + 0.6 * rng.standard_normal(q.shape) for q in q0]
        ctrl.reset(qs, v0)
        want, info = ba.generalized_forces(qs)
        got = [law._EXT[i, : len(f)] for i, f in enumerate(want)]
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        assert law.body_info == info
        active += info.active
    assert active > 0  # some configurations had forces


def test_cell_barriers_read_the_controllers_pass():
    """demos/ur5_fleet.toml with its table obstacle (the cell's barriers): the law hands its own kinematics
    pass, slots mapped, to the fused cell kernel; the forces equal the cell's standalone evaluation."""
    from fleet.controller.controller import FleetController

    ctrl = FleetController.from_scenario("demos/ur5_fleet.toml")
    law, cell = ctrl.law, ctrl.spec.bodies
    assert law._cell_state is not None and law._body_path is None
    rng = np.random.default_rng(11)
    q0, v0 = ctrl.initial_state
    for _ in range(10):
        qs = [q + 0.6 * rng.standard_normal(q.shape) for q in q0]
        ctrl.reset(qs, v0)
        want, info = cell.generalized_forces(qs)
        for i, w in enumerate(want):
            np.testing.assert_array_equal(law._EXT[i, : len(w)], w)
        assert law.body_info == info


def test_the_fast_gather_is_live_for_a_fleet_with_cos_sin_joints():
    """The Kinova's (cos, sin) joints: the build-time check runs at valid configurations, so the
    gather keeps its views (a failed check would re-take them at every evaluation, correct but slow)."""
    from helpers import DEMOS

    from fleet.io.build import build_system
    from fleet.io.scenario import load_scenario

    system, _ = build_system(load_scenario(DEMOS / "mixed_fleet.toml"))
    kin = system.law.kinematics
    assert any(r.nq != r.nv for r in kin.robots)
    assert kin.live and kin.check()


def test_gravity_from_the_subtrees_equals_the_sum_over_bodies():
    """g(q) per subtree (the RNEA pass's composite inertias) against per body (no mass terms: a Jacobian pass)
    and ``computeGeneralizedGravity``, on a revolute, an unaligned revolute and a prismatic robot."""
    rng = np.random.default_rng(7)
    base = Placement.from_rpy([0.3, 0.1, 0.2], [0.1, 0.2, 0.3])
    for name in ("ur5", "two_link_arm", "robots/point_mass_3d.urdf"):
        rb = Robot.load(name, base=base)
        q, v = rb.neutral(), np.zeros(rb.nv)
        q2, v2 = q.copy(), v.copy()
        subtree = FleetKinematics([rb], [q], [v], mass=[True], gravity=[True])
        bodies = FleetKinematics([rb], [q2], [v2], mass=[False], gravity=[True])
        assert subtree.live and bodies.live
        assert len(subtree._subtree_terms) == rb.nv and not bodies._subtree_terms  # the two paths
        for _ in range(5):
            _random([rb], [q], [v], rng)
            q2[...] = q
            subtree.run()
            bodies.run()
            _close(subtree.G[0], bodies.G[0])
            _close(subtree.G[0], pin.computeGeneralizedGravity(rb.model, rb.model.createData(), q))

"""Locking joints by joint name (fleet.robot.locking), where a link carries the same name."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from fleet import Robot, RobotError
from fleet.robot import catalog
from fleet.robot.locking import reduced_model


def test_so100_gripper_joint_locks_though_a_link_is_named_gripper():
    full = pin.buildModelFromUrdf(str(catalog.resolve("so100").urdf))
    assert {f.type for f in full.frames if f.name == "gripper"} == {pin.FrameType.BODY, pin.FrameType.JOINT}
    robot = Robot.load("so100", locked_joints=["gripper"])
    assert robot.nv == 5 and "gripper" not in robot.joint_names
    assert "gripper" in robot.frame_names  # the link keeps its name
    # the arm's dynamics are the full model's with the gripper held at 0: M of the first 5 joints
    q_full = pin.neutral(full)
    M_full = pin.crba(full, full.createData(), q_full)
    M_full = np.triu(M_full) + np.triu(M_full, 1).T
    np.testing.assert_allclose(robot.mass_matrix(robot.neutral()), M_full[:5, :5], rtol=1e-12, atol=1e-15)
    assert robot.visual_model().ngeoms > 0  # the visuals are reduced the same way


def test_a_link_name_is_not_a_joint_to_lock():
    with pytest.raises(RobotError, match="no joint 'Base' to lock; joints: shoulder_pan") as info:
        Robot.load("so100", locked_joints=["Base"])
    assert "gripper" in str(info.value)


def test_reduction_does_not_touch_the_given_model():
    full = pin.buildModelFromUrdf(str(catalog.resolve("so100").urdf))
    names = list(full.names)
    reduced, geoms = reduced_model(full, ["gripper"], "so100", [pin.GeometryModel()])
    assert list(full.names) == names and reduced.nv == full.nv - 1 and len(geoms) == 1

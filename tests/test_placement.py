"""Base placements: p_world = R p_base + t, with R a proper rotation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from fleet import Placement, RobotError
from fleet.robot.placement import IDENTITY, ROTATION_TOLERANCE


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    return pin.Quaternion(*(q / np.linalg.norm(q))).toRotationMatrix()


def test_apply_is_rotation_then_translation(rng):
    R, t = random_rotation(rng), rng.standard_normal(3)
    pl = Placement(t, R)
    pts = rng.standard_normal((5, 3))
    np.testing.assert_allclose(pl.apply(pts), pts @ R.T + t, atol=1e-15)
    np.testing.assert_allclose(pl.apply(pts[0]), R @ pts[0] + t, atol=1e-15)
    se3 = pl.to_se3()
    np.testing.assert_allclose(se3.act(pts[1]), pl.apply(pts[1]), atol=1e-15)


def test_identity_is_the_default():
    assert Placement() == IDENTITY
    np.testing.assert_array_equal(IDENTITY.apply([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0])


def test_rpy_is_z_y_x(rng):
    roll, pitch, yaw = rng.uniform(-np.pi, np.pi, 3)

    def rot(axis, a):
        return pin.AngleAxis(a, np.eye(3)[axis]).matrix()

    pl = Placement.from_rpy((1.0, 2.0, 3.0), (roll, pitch, yaw))
    np.testing.assert_allclose(pl.rotation, rot(2, yaw) @ rot(1, pitch) @ rot(0, roll), atol=1e-14)
    np.testing.assert_array_equal(pl.position, [1.0, 2.0, 3.0])


def test_quaternion_is_x_y_z_w():
    # 90 degrees about z: x -> y
    s = np.sqrt(0.5)
    pl = Placement.from_quaternion(quaternion=(0.0, 0.0, s, s))
    np.testing.assert_allclose(pl.apply([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)


def test_rotation_is_proper_and_nearly_orthonormal_input_is_projected(rng):
    R = random_rotation(rng)
    exact = Placement(rotation=R)
    np.testing.assert_array_equal(exact.rotation, R)  # already orthonormal: kept as given
    noisy = R + 0.1 * ROTATION_TOLERANCE * rng.standard_normal((3, 3))
    pl = Placement(rotation=noisy)
    np.testing.assert_allclose(pl.rotation.T @ pl.rotation, np.eye(3), atol=1e-15)
    assert np.linalg.det(pl.rotation) == pytest.approx(1.0, abs=1e-14)  # a few ulps of rounding in det
    np.testing.assert_allclose(pl.rotation, R, atol=10 * ROTATION_TOLERANCE)


def test_arrays_are_read_only_copies():
    p, r = np.array([1.0, 2.0, 3.0]), np.eye(3)
    pl = Placement(p, r)
    p[0] = 99.0
    assert pl.position[0] == 1.0
    with pytest.raises(ValueError):
        pl.position[0] = 5.0
    with pytest.raises(ValueError):
        pl.rotation[0, 0] = 5.0


def test_equality_and_hash():
    a = Placement.from_rpy((1.0, 0.0, 0.0), (0.1, 0.2, 0.3))
    b = Placement.from_rpy((1.0, 0.0, 0.0), (0.1, 0.2, 0.3))
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != Placement.from_rpy((1.0, 0.0, 0.0), (0.1, 0.2, 0.4))
    assert a != "placement"


@pytest.mark.parametrize(
    ("rotation", "pattern"),
    [
        (2.0 * np.eye(3), r"not a rotation matrix .*det = 8"),  # scaled
        (np.diag([1.0, 1.0, -1.0]), r"not a rotation matrix .*det = -1"),  # reflection
        (np.eye(4), r"3x3 matrix, got shape \(4, 4\)"),
        (np.full((3, 3), np.nan), r"must be finite"),
        ([["a"] * 3] * 3, r"must be numbers"),
    ],
)
def test_bad_rotation_is_refused(rotation, pattern):
    with pytest.raises(RobotError, match=pattern):
        Placement(rotation=rotation)


@pytest.mark.parametrize("position", [(0.0, 1.0), (0.0, np.inf, 0.0), "here"])
def test_bad_position_is_refused(position):
    with pytest.raises(RobotError, match="base position"):
        Placement(position=position)


@pytest.mark.parametrize("quaternion", [(0, 0, 0, 2), (0, 0, 1), (np.nan, 0, 0, 1), (0, 0, 0, 0)])
def test_bad_quaternion_is_refused(quaternion):
    with pytest.raises(RobotError, match=r"quaternion must be 4 finite numbers \(x, y, z, w\)"):
        Placement.from_quaternion(quaternion=quaternion)


@pytest.mark.parametrize("rpy", [(0.0, 1.0), (np.nan, 0.0, 0.0)])
def test_bad_rpy_is_refused(rpy):
    with pytest.raises(RobotError, match=r"rpy must be 3 finite angles \[rad\]"):
        Placement.from_rpy(rpy=rpy)

r"""World placements of one robot's bodies and the Jacobians of points fixed to them.

A :class:`BodyKinematics` owns a copy of the robot's model with the base
placement built into the joints attached to the root, so that Pinocchio's
joint placements ``oMi`` and ``LOCAL_WORLD_ALIGNED`` Jacobians are world
quantities, and its own ``data`` (nothing is shared with the robot's buffers).

For a point :math:`p` fixed to the body of joint k (world coordinates),

.. math::  \dot p = v_k + \omega_k \times (p - o_k)
           \;\Rightarrow\; J_p = J_{v,k} - [p - o_k]_\times J_{\omega,k}
           \quad \text{(3, nv)},

with :math:`(J_{v,k}, J_{\omega,k})` the world-aligned Jacobian of joint k at its
origin :math:`o_k`.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..robot import Robot
from .robot_bodies import BodySet

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _world_model(robot: Robot) -> pin.Model:
    """A copy of the robot's model whose root joints carry the base placement."""
    model = robot.model.copy()
    base = pin.SE3(np.array(robot.base.rotation), np.array(robot.base.position))
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = base * model.jointPlacements[j]
    return model


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x (3, 3) with [v]x w = v x w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class BodyKinematics:
    """Kinematics of one robot's bodies (:class:`~fleet.bodies.robot_bodies.BodySet`).

    Args:
        robot: the robot (base placement included).
        bodies: its bodies.

    Attributes:
        nv: the robot's number of velocities.
        joints: the distinct moving joints that carry bodies, shape (K,).
        slot: per body, its row in :meth:`joint_frames` (``-1``: fixed to the base), shape (B,).
        local: body shape frames in their joint frames (world for fixed bodies), (B, 4, 4).
        centre: bounding-sphere centres in the same frames, (B, 3).
        radius: bounding-sphere radii [m], (B,).
    """

    def __init__(self, robot: Robot, bodies: BodySet):
        self.robot, self.bodies = robot, bodies
        self.model = _world_model(robot)
        self.data = self.model.createData()
        self.nv = self.model.nv
        jb = np.array([b.joint for b in bodies.bodies], dtype=np.intp)
        self.joints = np.unique(jb[jb > 0])
        where = {int(j): k for k, j in enumerate(self.joints)}
        self.slot = np.array([where.get(int(j), -1) for j in jb], dtype=np.intp)
        self.local = np.stack([b.local for b in bodies.bodies]) if bodies.bodies else np.zeros((0, 4, 4))
        self.centre = np.array([b.centre for b in bodies.bodies]).reshape(-1, 3)
        self.radius = np.array([b.radius for b in bodies.bodies], dtype=float)
        pin.forwardKinematics(self.model, self.data, pin.neutral(self.model))
        # numpy views into data.oMi (read right after forward(); copied before leaving this class)
        self.rotation_views = [self.data.oMi[int(j)].rotation for j in self.joints]
        self.translation_views = [self.data.oMi[int(j)].translation for j in self.joints]
        self._jac_q: np.ndarray | None = None
        # support[j, k]: velocity k moves the body of joint j (k belongs to j or one of its ancestors)
        self.support = np.zeros((self.model.njoints, self.nv), dtype=bool)
        for j in range(1, self.model.njoints):
            self.support[j] = self.support[self.model.parents[j]]
            jm = self.model.joints[j]
            self.support[j, jm.idx_v : jm.idx_v + jm.nv] = True

    def world_jacobians(self, q: np.ndarray) -> np.ndarray:
        r"""Every joint's motion subspace in the world frame at q, shape (6, nv) (a copy).

        Column k is :math:`(v_O, \omega)` of joint k's unit motion, :math:`v_O` the
        velocity of the body point at the world origin; a point p of the body of
        joint j then moves with :math:`J_p = (J_v - [p]_\times J_\omega)` restricted
        to the columns ``support[j]``.
        """
        pin.computeJointJacobians(self.model, self.data, q)
        self._jac_q = np.array(q, copy=True)
        return np.array(self.data.J)

    def forward(self, q: np.ndarray) -> None:
        """Forward kinematics at q (nq,): refreshes what :meth:`joint_frames` reads."""
        pin.forwardKinematics(self.model, self.data, q)
        self._jac_q = None

    def joint_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (K, 3, 3) and origins (K, 3) of :attr:`joints` after :meth:`forward` (copies)."""
        return np.array(self.rotation_views).reshape(-1, 3, 3), np.array(self.translation_views).reshape(-1, 3)

    def placements(self, q: np.ndarray) -> np.ndarray:
        """World placements (B, 4, 4) of every body's shape frame at configuration q (nq,)."""
        self.forward(q)
        R, t = self.joint_frames()
        H = self.local.copy()
        moving = self.slot >= 0
        Hj = np.tile(np.eye(4), (int(moving.sum()), 1, 1))
        Hj[:, :3, :3], Hj[:, :3, 3] = R[self.slot[moving]], t[self.slot[moving]]
        H[moving] = Hj @ self.local[moving]
        return H

    def point_jacobian(self, q: np.ndarray, body: int, point: np.ndarray) -> np.ndarray:
        r"""World-aligned Jacobian (3, nv) of the world point ``point`` (3,) moving with body ``body``.

        Zero for bodies fixed to the base. Joint Jacobians are computed once per q
        (the last q passed here), so several points of one configuration are cheap.
        """
        joint = self.bodies.bodies[body].joint
        if joint == 0:
            return np.zeros((3, self.nv))
        if self._jac_q is None or not np.array_equal(self._jac_q, q):
            pin.computeJointJacobians(self.model, self.data, q)
            self._jac_q = np.array(q, copy=True)
        J = pin.getJointJacobian(self.model, self.data, joint, _LWA)
        origin = self.data.oMi[joint].translation
        return J[:3] - skew(point - origin) @ J[3:]

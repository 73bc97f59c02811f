r"""Distance between two bodies of two robots, its witness points and its gradient.

For body a of robot i and body b of robot j (world placements from
:class:`~fleet.bodies.kinematics.BodyKinematics`), coal gives the distance
:math:`d` and the witness points :math:`p_a, p_b` with :math:`d = \|p_a - p_b\|`
(signed: negative depth for overlapping bodies). With the unit normal
:math:`n = (p_a - p_b)/\|p_a - p_b\|` pointing from b's witness to a's,

.. math::  \frac{\partial d}{\partial q_i} = n^T J_a(q_i), \qquad
           \frac{\partial d}{\partial q_j} = -n^T J_b(q_j),

where :math:`J_a` is the world-aligned Jacobian of the point of body a at
:math:`p_a` (:meth:`BodyKinematics.point_jacobian`). This is the derivative of
d wherever the witness points are unique and d > 0 (convex bodies: d is then
differentiable, and the witness points' own motion along the surfaces is
tangent, orthogonal to n). See ``docs/bodies.md`` for where it is not.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np

from .kinematics import BodyKinematics


def _transform(H: np.ndarray) -> coal.Transform3s:
    return coal.Transform3s(H[:3, :3], H[:3, 3])


@dataclass(frozen=True, eq=False)
class Witness:
    """Result of one body-pair distance query.

    Attributes:
        distance: d [m] (negative: penetration depth of overlapping bodies).
        point_a: witness point on body a, world frame [m], shape (3,).
        point_b: witness point on body b, world frame [m], shape (3,).
        normal: unit vector (3,) from b's witness towards a's (for d <= 0, coal's
            contact normal, oriented the same way: moving a along it separates).
    """

    distance: float
    point_a: np.ndarray
    point_b: np.ndarray
    normal: np.ndarray


class DistanceQuery:
    """Reusable coal request and result buffers for shape-to-shape distances."""

    def __init__(self) -> None:
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        self._res = coal.DistanceResult()

    def __call__(self, shape_a, H_a: np.ndarray, shape_b, H_b: np.ndarray) -> Witness:
        """Distance between ``shape_a`` placed at ``H_a`` (4, 4) and ``shape_b`` at ``H_b``."""
        return self.between(shape_a, _transform(H_a), shape_b, _transform(H_b))

    def between(self, shape_a, T_a: coal.Transform3s, shape_b, T_b: coal.Transform3s) -> Witness:
        res = self._res
        res.clear()
        d = float(coal.distance(shape_a, T_a, shape_b, T_b, self._req, res))
        pa, pb = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2())
        diff = pa - pb
        norm = float(np.sqrt(diff @ diff))
        if d > 0.0 and norm > 1e-12:
            n = diff / norm
        else:  # touching or overlapping: coal's normal points from a to b
            n = -np.array(res.normal)
            n /= max(float(np.linalg.norm(n)), 1e-300)
        return Witness(d, pa, pb, n)


def distance_gradients(
    kin_i: BodyKinematics, q_i: np.ndarray, a: int, kin_j: BodyKinematics, q_j: np.ndarray, b: int, w: Witness
) -> tuple[np.ndarray, np.ndarray]:
    """(∂d/∂q_i (nv_i,), ∂d/∂q_j (nv_j,)) of a pair's distance from its witness."""
    g_i = w.normal @ kin_i.point_jacobian(q_i, a, w.point_a)
    g_j = -(w.normal @ kin_j.point_jacobian(q_j, b, w.point_b))
    return g_i, g_j


def body_distance(
    kin_i: BodyKinematics, q_i: np.ndarray, a: int, kin_j: BodyKinematics, q_j: np.ndarray, b: int
) -> tuple[Witness, np.ndarray, np.ndarray]:
    """Distance, witness and gradients of body a of robot i and body b of robot j.

    Args:
        kin_i, kin_j: the two robots' body kinematics (different robots).
        q_i, q_j: their configurations, shapes (nq_i,), (nq_j,).
        a, b: body indices in ``kin_i.bodies`` and ``kin_j.bodies``.

    Returns:
        (witness, ∂d/∂q_i of shape (nv_i,), ∂d/∂q_j of shape (nv_j,)).
    """
    H_a = kin_i.placements(q_i)[a]
    H_b = kin_j.placements(q_j)[b]
    w = DistanceQuery()(kin_i.bodies.bodies[a].shape, H_a, kin_j.bodies.bodies[b].shape, H_b)
    return (w, *distance_gradients(kin_i, q_i, a, kin_j, q_j, b, w))

r"""The paper's avoidance function (2) on distances between the bodies of different robots.

For a body pair (a of agent i, b of agent j, i ≠ j) at distance :math:`d(q_i, q_j)`
[m], with radii :math:`R_{ab} > r_{ab} > 0` and gain :math:`\kappa_{ab}`,

.. math::  V_{ab} = \Big(\min\Big\{0, \frac{d^2 - R^2}{d^2 - r^2}\Big\}\Big)^2, \qquad
           \frac{\partial V_{ab}}{\partial q_i} = \frac{dV}{dd}\,\frac{\partial d}{\partial q_i}
           = c(d^2)\, d\; n^T J_a(q_i),

with :math:`c(d^2) = 4(R^2 - r^2)(d^2 - R^2)/(d^2 - r^2)^3` the coefficient of
:func:`fleet.mathematics.avoidance.pair_gradient_coefficient` (so that
:math:`\partial V/\partial x = c\,(x_i - x_j)` for points, and
:math:`dV/dd = c\,d`) and :math:`\partial d/\partial q` from
:mod:`fleet.bodies.distance`. :meth:`BodyAvoidance.generalized_forces` returns,
per agent, :math:`\sum_{\text{pairs}} \kappa_{ab}\,\partial V_{ab}/\partial q_i`
(nv_i,): the control law *subtracts* it from τ_i, like the point avoidance terms,
and adds :math:`\sum \kappa_{ab} V_{ab}` to its Lyapunov function.

A pair at :math:`d \le r` (overlap included) has :math:`V = +\infty` and a NaN
force, so a simulator stops with a non-finite torque, as for points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from ..mathematics.avoidance import force_distance, pair_gradient_coefficient, pair_value
from ..robot import Robot
from .capsule_path import CapsulePath, compiled_shapes
from .checks import GeometryPlacements
from .info import BodyInfo, JointState, Pair
from .kinematics import BodyKinematics
from .pairs import PairOverride, PairTable
from .robot_bodies import LINK_RADIUS, BodySet, excluded, robot_bodies


@dataclass(frozen=True)
class BodyDistances:
    """Distances of every enabled inter-robot body pair (see :meth:`BodyAvoidance.distances`).

    Attributes:
        first, second: global body indices of the pairs, shape (K,) each, first < second.
        distance: d [m], shape (K,).
    """

    first: np.ndarray
    second: np.ndarray
    distance: np.ndarray


def _potential_and_coefficient(d: np.ndarray, R: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """V (K,) and c (K,) of :mod:`fleet.mathematics.avoidance` for per-pair radii; d <= r gives inf and
    the clamped coefficient (:mod:`fleet.mathematics.avoidance_kernel`)."""
    d2 = np.where(d > r, d * d, 0.0)  # overlapping bodies (d < 0) are inside r as well
    if R.min() == R.max() and r.min() == r.max():  # one pair of radii (no per-pair override)
        return pair_value(d2, R[0], r[0]), pair_gradient_coefficient(d2, R[0], r[0])
    V, c = np.empty_like(d), np.empty_like(d)
    for Rk, rk in set(zip(R.tolist(), r.tolist(), strict=True)):
        m = (R == Rk) & (r == rk)
        V[m] = pair_value(d2[m], Rk, rk)
        c[m] = pair_gradient_coefficient(d2[m], Rk, rk)
    return V, c


class BodyAvoidance:
    """Avoidance between the bodies of different robots of a fleet.

    Args:
        robots: one robot per agent (base placements included).
        names: agent names, one per robot.
        sensing_radius: R_body [m].
        avoidance_radius: r_body [m], ``0 < r_body < R_body``.
        gain: κ_body (> 0) multiplying every V_ab.
        shape: stand-in shapes, ``"capsule"`` or ``"convex"`` (:mod:`fleet.bodies.shapes`).
        link_radius: radius [m] of link-segment capsules for URDFs without geometry.
        overrides: per-pair parameters (:class:`~fleet.bodies.pairs.PairOverride`).
        include: per agent, whether its bodies take part (default: all). An agent left
            out has no bodies; :meth:`generalized_forces` still takes (and returns) one
            entry per agent, zero for it.
        inter_robot: ``False``: no pair of different robots avoids (the bodies, their kinematics and
            :meth:`joint_state` still serve obstacles and self-collision, :mod:`fleet.bodies.cell`).

    Raises:
        RobotError: a robot without any geometry to stand in for its bodies.
        ScenarioError: bad radii, gain or override.
    """

    def __init__(
        self,
        robots: Sequence[Robot],
        names: Sequence[str],
        *,
        sensing_radius: float,
        avoidance_radius: float,
        gain: float = 1.0,
        shape: str = "capsule",
        link_radius: float = LINK_RADIUS,
        overrides: Sequence[PairOverride] = (),
        include: Sequence[bool] | None = None,
        inter_robot: bool = True,
    ):
        if include is None:
            include = [True] * len(robots)
        self.sets: tuple[BodySet, ...] = tuple(
            robot_bodies(rb, shape, link_radius) if inc else excluded(rb)
            for rb, inc in zip(robots, include, strict=True)
        )
        self.kinematics = tuple(BodyKinematics(rb, s) for rb, s in zip(robots, self.sets, strict=True))
        self.names = tuple(names)
        owner = np.concatenate([np.full(len(s.bodies), i) for i, s in enumerate(self.sets)]).astype(np.intp)
        self.radii = np.concatenate([k.radius for k in self.kinematics])
        self.pairs = PairTable(owner, self.radii, [s.names for s in self.sets], self.names, sensing_radius,
                               avoidance_radius, gain, overrides, inter_robot)
        self.shapes = tuple(b.shape for s in self.sets for b in s.bodies)
        self._req, self._res = coal.DistanceRequest(), coal.DistanceResult()
        self._req.enable_signed_distance = True
        self._functors: dict[tuple[int, int], coal.ComputeDistance] = {}
        self._geometry: list[GeometryPlacements] | None = None
        # global arrays over every body: joint row (last row: the world, for bodies fixed to a base)
        start = np.cumsum([0] + [len(k.joints) for k in self.kinematics])
        world = int(start[-1])
        self._slot = np.concatenate([np.where(k.slot >= 0, k.slot + s0, world)
                                     for k, s0 in zip(self.kinematics, start, strict=False)]).astype(np.intp)
        self.local = np.concatenate([k.local for k in self.kinematics])
        self.joint = np.concatenate([[b.joint for b in s.bodies] for s in self.sets]).astype(np.intp)
        # per body: the columns of the stacked velocity (Σ nv_i) that move it
        self.v_offsets = np.cumsum([0] + [k.nv for k in self.kinematics])
        self._support = np.zeros((len(self.joint), int(self.v_offsets[-1])))
        for b, (i, j) in enumerate(zip(owner.tolist(), self.joint.tolist(), strict=True)):
            lo, hi = self.v_offsets[i], self.v_offsets[i + 1]
            self._support[b, lo:hi] = self.kinematics[i].support[j]
        self.centre = np.concatenate([k.centre for k in self.kinematics])
        self._rotation_views = [v for k in self.kinematics for v in k.rotation_views] + [np.eye(3)]
        self._translation_views = [v for k in self.kinematics for v in k.translation_views] + [np.zeros(3)]
        for name in ("local", "joint", "centre", "v_offsets"):
            getattr(self, name).flags.writeable = False
        # capsule and sphere stand-ins: the compiled path (fleet.bodies.capsule_path) on a kinematics pass of
        # its own (fleet.robot.world_kinematics) for standalone calls; convex hulls: coal
        self.compiled: CapsulePath | None = None
        self.own_pass = None  # fleet.robot.world_kinematics.FleetKinematics of the compiled path
        if compiled_shapes(self.shapes):
            from ..robot.world_kinematics import FleetKinematics

            self._q = [np.array(rb.neutral()) for rb in robots]
            self._v = [np.zeros(rb.nv) for rb in robots]
            self.own_pass = FleetKinematics(robots, self._q, self._v, joints=self.joints())
            self.compiled = CapsulePath(self, self.own_pass)

    def load_configurations(self, qs: Sequence[np.ndarray]) -> None:
        """Copy per-agent configurations (nq_i,) into the q buffers of the own kinematics pass (``own_pass``)."""
        for dst, src in zip(self._q, qs, strict=True):
            np.copyto(dst, src)

    def joints(self) -> list[list[int]]:
        """Per agent the ids of the moving joints that carry its bodies (what a kinematics pass must place)."""
        return [[int(j) for j in k.joints] for k in self.kinematics]

    def bind(self, kinematics, tau: np.ndarray | None = None) -> CapsulePath:
        """The compiled path reading another :class:`~fleet.robot.world_kinematics.FleetKinematics` pass (a
        controller's, run at each evaluation before :meth:`CapsulePath.evaluate`); it covers these agents in
        order and at least :meth:`joints`. ``tau`` (Σ nv,) receives the forces.

        Raises:
            ValueError: stand-ins that are not all capsules or spheres (they take the coal path).
        """
        if self.compiled is None:
            raise ValueError("only capsule and sphere stand-ins have a compiled path to bind")
        return CapsulePath(self, kinematics, tau)

    @property
    def moving(self) -> np.ndarray:
        """Global indices of the bodies some joint moves (bodies fixed to a base take no part in the cell)."""
        return np.flatnonzero(self._slot != len(self._rotation_views) - 1).astype(np.int64)

    def moved_by(self, body: int) -> np.ndarray:
        """(Σ nv,) bool: the velocity columns (the fleet's stacked q̇) that move global body ``body``."""
        return self._support[body] > 0

    def joint_state(self, qs: Sequence[np.ndarray]) -> JointState:
        """One kinematics pass (joint placements and world joint Jacobians) that every barrier reads."""
        if self.compiled is not None:
            return self.compiled.joint_state(qs)
        for k, q in zip(self.kinematics, qs, strict=True):
            pin.computeJointJacobians(k.model, k.data, q)
        J = np.concatenate([np.array(k.data.J).reshape(6, k.nv) for k in self.kinematics], axis=1)
        return JointState(np.array(self._rotation_views), np.array(self._translation_views), J)

    def world_placements(self, state: JointState, bodies: np.ndarray) -> np.ndarray:
        """World placements (len(bodies), 4, 4) of some bodies' shape frames from a :meth:`joint_state`."""
        Rj, tj = state.rotation[self._slot[bodies]], state.origin[self._slot[bodies]]
        L = self.local[bodies]
        H = np.tile(np.eye(4), (len(bodies), 1, 1))
        H[:, :3, :3] = Rj @ L[:, :3, :3]
        H[:, :3, 3] = (Rj @ L[:, :3, 3, None])[:, :, 0] + tj
        return H

    def wrench_forces(self, state: JointState, bodies: np.ndarray, p: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Σ_k J_{p_k}ᵀ f_k (Σ nv_i,) for world forces f_k (K, 3) at points p_k (K, 3) of ``bodies`` (K,)
        (see :meth:`_accumulate`), from the Jacobians of a :meth:`joint_state`."""
        W = np.empty((len(f), 6))
        W[:, :3] = f
        W[:, 3:] = np.cross(p, f)
        return ((W @ state.jacobian) * self._support[bodies]).sum(axis=0)

    @property
    def N(self) -> int:
        """Number of agents."""
        return len(self.kinematics)

    def _pair_name(self, a: int, b: int) -> Pair:
        (ia, na), (ib, nb) = self.pairs.name(a), self.pairs.name(b)
        return ia, na, ib, nb

    def _frames(self, qs: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Forward kinematics of every agent: joint rotations (K+1, 3, 3), origins (K+1, 3), body centres (B, 3).

        Row K is the identity: the "joint" of the bodies fixed to a base (their frames are world frames).
        """
        for k, q in zip(self.kinematics, qs, strict=True):
            k.forward(q)
        R = np.array(self._rotation_views)
        t = np.array(self._translation_views)
        slot = self._slot
        return R, t, (R[slot] @ self.centre[:, :, None])[:, :, 0] + t[slot]

    def _transforms(self, R: np.ndarray, t: np.ndarray, bodies: np.ndarray) -> dict[int, coal.Transform3s]:
        """coal transforms of the world shape frames of some bodies (global indices)."""
        Rj, tj = R[self._slot[bodies]], t[self._slot[bodies]]
        L = self.local[bodies]
        Rb = Rj @ L[:, :3, :3]
        tb = (Rj @ L[:, :3, 3, None])[:, :, 0] + tj
        return {b: coal.Transform3s(Rb[k], tb[k]) for k, b in enumerate(bodies.tolist())}

    def _narrow(self, R: np.ndarray, t: np.ndarray, A: np.ndarray, B: np.ndarray):
        """coal on the candidate pairs: distances (K,), witnesses on a and b (K, 3), normals b -> a (K, 3)."""
        tf = self._transforms(R, t, np.unique(np.concatenate([A, B])))
        req, res, fun = self._req, self._res, self._functors
        d, pa, pb, contact = [], [], [], {}
        for k, (a, b) in enumerate(zip(A.tolist(), B.tolist(), strict=True)):
            f = fun.get((a, b))
            if f is None:
                f = fun[(a, b)] = coal.ComputeDistance(self.shapes[a], self.shapes[b])
            res.clear()
            dk = f(tf[a], tf[b], req, res)
            d.append(dk)
            pa.append(res.getNearestPoint1())
            pb.append(res.getNearestPoint2())
            if not dk > 0.0:  # touching or overlapping: witnesses coincide, take coal's normal (a -> b)
                contact[k] = -np.array(res.normal)
        d_arr, pa_arr, pb_arr = np.array(d), np.array(pa), np.array(pb)
        d, pa, pb = d_arr, pa_arr, pb_arr  # type: ignore[assignment]
        diff = pa_arr - pb_arr
        norm = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        n = diff / np.where(norm > 0.0, norm, 1.0)[:, None]
        for k, nk in contact.items():
            n[k] = nk / max(float(np.linalg.norm(nk)), 1e-300)
        return d, pa, pb, n

    def _accumulate(self, qs, bodies: np.ndarray, p: np.ndarray, f: np.ndarray) -> np.ndarray:
        r"""Σ_k J_{p_k}ᵀ f_k over contact points p_k (3,) of ``bodies`` with world forces f_k (3,).

        All agents at once: with the joints' world motion subspaces side by side,
        :math:`J = [J_1 \cdots J_N]` (6, Σ nv_i), and each point's wrench
        :math:`w_k = (f_k, p_k \times f_k)` about the world origin,
        :math:`\tau = \sum_k (w_k^T J) \odot s_k` with :math:`s_k` the columns that move
        the body of point k. Returns the stacked (Σ nv_i,) vector.
        """
        W = np.empty((len(f), 6))
        W[:, :3] = f
        W[:, 3] = p[:, 1] * f[:, 2] - p[:, 2] * f[:, 1]
        W[:, 4] = p[:, 2] * f[:, 0] - p[:, 0] * f[:, 2]
        W[:, 5] = p[:, 0] * f[:, 1] - p[:, 1] * f[:, 0]
        J = np.concatenate([k.world_jacobians(q) for k, q in zip(self.kinematics, qs, strict=True)], axis=1)
        return ((W @ J) * self._support[bodies]).sum(axis=0)

    def generalized_forces(self, qs: Sequence[np.ndarray]) -> tuple[list[np.ndarray], BodyInfo]:
        """Per agent :math:`\\sum \\kappa\\,\\partial V_{ab}/\\partial q_i` (nv_i,) and a :class:`BodyInfo`.

        Capsule and sphere stand-ins take the compiled path (:mod:`fleet.bodies.capsule_path`),
        convex hulls :meth:`generalized_forces_coal`; both give the same result (to rounding).

        Args:
            qs: per-agent configurations, shapes (nq_i,).
        """
        if self.compiled is not None:
            return self.compiled.generalized_forces(qs)
        return self.generalized_forces_coal(qs)

    def generalized_forces_coal(self, qs: Sequence[np.ndarray]) -> tuple[list[np.ndarray], BodyInfo]:
        """:meth:`generalized_forces` through coal for every shape (the oracle of the compiled path)."""
        R, t, centres = self._frames(qs)
        A, B = self.pairs.candidates(centres)
        forces = [np.zeros(k.nv) for k in self.kinematics]
        if len(A) == 0:
            return forces, BodyInfo(math.inf, None, 0.0, 0, 0)
        d, pa, pb, n = self._narrow(R, t, A, B)
        R_ab, r_ab, kappa = self.pairs.R[A, B], self.pairs.r[A, B], self.pairs.gain[A, B]
        V, c = _potential_and_coefficient(d, R_ab, r_ab)
        act = d < R_ab
        if act.any():
            # κ dV/dd n: ∂(κV)/∂q_i = fᵀ J_a, ∂(κV)/∂q_j = -fᵀ J_b
            f = (kappa * c * force_distance(d, r_ab))[act, None] * n[act]
            tau = self._accumulate(qs, np.concatenate([A[act], B[act]]), np.concatenate([pa[act], pb[act]]),
                                   np.concatenate([f, -f]))
            off = self.v_offsets
            forces = [tau[off[i] : off[i + 1]] for i in range(len(self.kinematics))]
        m = int(np.argmin(d))
        info = BodyInfo(float(d[m]), self._pair_name(int(A[m]), int(B[m])), float((kappa * V).sum()),
                        len(A), int(act.sum()))
        return forces, info

    def potential(self, qs: Sequence[np.ndarray]) -> float:
        """:math:`\\sum \\kappa_{ab} V_{ab}` (exact: pairs beyond R_body contribute 0)."""
        return self.generalized_forces(qs)[1].potential

    def distances(self, qs: Sequence[np.ndarray], enabled_only: bool = True) -> BodyDistances:
        """Distances of every enabled inter-robot body pair, without the broad phase.

        An independent path for checks: the world placements come from Pinocchio's
        ``updateGeometryPlacements`` on the robots' own models times their base
        placements (not from :class:`BodyKinematics`), and coal is called on every pair.

        Args:
            qs: per-agent configurations, shapes (nq_i,).
            enabled_only: ``False`` also measures the pairs disabled in ``[[bodies.pairs]]``.
        """
        if self._geometry is None:
            self._geometry = [GeometryPlacements(k) for k in self.kinematics]
        H = np.concatenate([g(q) for g, q in zip(self._geometry, qs, strict=True)])
        if enabled_only:
            A, B = self.pairs.I, self.pairs.J
        else:
            own = self.pairs.owner
            A, B = (x.astype(np.intp) for x in np.nonzero(np.triu(own[:, None] != own[None, :], 1)))
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        tf = [coal.Transform3s(h[:3, :3], h[:3, 3]) for h in H]
        d = np.empty(len(A))
        for k, (a, b) in enumerate(zip(A.tolist(), B.tolist(), strict=True)):
            res.clear()
            d[k] = coal.distance(self.shapes[a], tf[a], self.shapes[b], tf[b], req, res)
        return BodyDistances(A.copy(), B.copy(), d)

    def pair_witness(self, qs: Sequence[np.ndarray], a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        """World witness points (3,), (3,) on bodies a and b (global indices), by the path of :meth:`distances`.

        For overlapping bodies, coal's points of deepest penetration.
        """
        if self._geometry is None:
            self._geometry = [GeometryPlacements(k) for k in self.kinematics]
        (ia, ka), (ib, kb) = self.pairs.local(a), self.pairs.local(b)
        Ha, Hb = self._geometry[ia](qs[ia])[ka], self._geometry[ib](qs[ib])[kb]
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        req.enable_signed_distance = True
        coal.distance(self.shapes[a], coal.Transform3s(Ha[:3, :3], Ha[:3, 3]), self.shapes[b],
                      coal.Transform3s(Hb[:3, :3], Hb[:3, 3]), req, res)
        return np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2())

    def closest(self, qs: Sequence[np.ndarray]) -> tuple[float, Pair | None]:
        """(smallest distance of :meth:`distances` [m], its pair), ``(inf, None)`` without pairs."""
        res = self.distances(qs)
        if len(res.distance) == 0:
            return math.inf, None
        k = int(np.argmin(res.distance))
        return float(res.distance[k]), self._pair_name(int(res.first[k]), int(res.second[k]))

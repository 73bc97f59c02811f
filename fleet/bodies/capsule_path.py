r"""The compiled path of :class:`~fleet.bodies.avoidance.BodyAvoidance` for capsule and sphere stand-ins.

Per evaluation: one ``pinocchio.computeJointJacobians`` per agent with bodies (it
places the joints, ``oMi``, and fills the world joint Jacobians ``J``, both read
through numpy views set up once), two gathers of those views, and one call of
:func:`fleet.bodies.capsule_kernel.capsule_forces` (placements, broad phase,
segment-segment distances, witness points, forces through the point Jacobians).
Convex-hull stand-ins (``shape = "convex"``) keep the coal path: their distances
need GJK/EPA, which is coal's job.

The broad phase tests every enabled pair's bounding spheres inside the kernel (a few
ns per pair: the narrow phase and the forces, ~100 ns per pair, only for the pairs
that pass). ``brute = False`` hands the kernel the pairs of the k-d tree
(:meth:`PairTable.candidates`) instead; measured slower up to 16 UR5s (Python-level
tree queries), it is kept for much larger fleets.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import coal
import numpy as np
import pinocchio as pin

from .capsule_kernel import ACTIVE, ARGMIN, CANDIDATES, MIN_D, POTENTIAL, capsule_forces
from .info import JointState

if TYPE_CHECKING:
    from .avoidance import BodyAvoidance


def compiled_shapes(shapes) -> bool:
    """Whether every stand-in is a capsule or a sphere (the shapes :mod:`~fleet.bodies.capsule_kernel` handles)."""
    return all(isinstance(s, (coal.Capsule, coal.Sphere)) for s in shapes)


class CapsulePath:
    """Compiled generalised forces of a :class:`BodyAvoidance` whose stand-ins are all capsules or spheres.

    Args:
        ba: the body avoidance (its kinematics, pair table and body arrays are shared, not copied).
    """

    def __init__(self, ba: BodyAvoidance):
        self.ba = ba
        B = len(ba.shapes)
        half = np.array([float(s.halfLength) if isinstance(s, coal.Capsule) else 0.0 for s in ba.shapes])
        self.rad = np.array([float(s.radius) for s in ba.shapes])
        L = ba._local.reshape(B, 4, 4)
        self.ends = np.ascontiguousarray(np.stack([L[:, :3, 3] - half[:, None] * L[:, :3, 2],
                                                   L[:, :3, 3] + half[:, None] * L[:, :3, 2]], axis=1).reshape(B, 2, 3))
        self.slot = np.ascontiguousarray(ba._slot, dtype=np.int64)
        self.cen = np.ascontiguousarray(ba._centre.reshape(B, 3))
        self.rho = np.ascontiguousarray(ba.radii, dtype=float)
        self.support = np.ascontiguousarray(ba._support != 0.0)  # (B, nv)
        off = np.asarray(ba._v_offsets, dtype=np.int64)
        owner = ba.pairs.owner
        self.cols = np.ascontiguousarray(np.stack([off[owner], off[owner + 1]], axis=1).reshape(B, 2), dtype=np.int64)
        P = ba.pairs
        # every enabled pair's bounding spheres are tested in the kernel (a few ns per pair); measured faster
        # than the k-d tree of the coal path up to 16 UR5s (128 bodies, 7680 pairs): 100 µs against 350 µs
        self.brute = True
        self.I, self.J = P.I.astype(np.int64), P.J.astype(np.int64)
        self.R, self.r, self.g = (np.ascontiguousarray(M[P.I, P.J], dtype=float) for M in (P.R, P.r, P.gain))
        self.thr = self.R + self.rho[self.I] + self.rho[self.J]
        for k in ba.kinematics:  # data.J is a view into Pinocchio's buffer: make sure it is sized
            pin.computeJointJacobians(k.model, k.data, pin.neutral(k.model))
        self._J_views = [k.data.J for k in ba.kinematics]
        self.nv = int(ba._v_offsets[-1])
        self.stats = np.zeros(5)
        self._names = [ba.pairs.name(b) for b in range(B)]
        self._offsets = [(int(lo), int(hi)) for lo, hi in zip(ba._v_offsets[:-1], ba._v_offsets[1:], strict=True)]
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from Numba's cache) the kernel now, with the argument types of the evaluations."""
        self.evaluate([pin.neutral(k.model) for k in self.ba.kinematics])

    def _pairs(self, Rot: np.ndarray, Tr: np.ndarray):
        if self.brute:
            return self.I, self.J, self.thr, self.R, self.r, self.g
        ba = self.ba
        slot = ba._slot
        centres = (Rot[slot] @ ba._centre[:, :, None])[:, :, 0] + Tr[slot]
        A, B = ba.pairs.candidates(centres)
        P = ba.pairs
        R = P.R[A, B]
        return (A.astype(np.int64), B.astype(np.int64), R + self.rho[A] + self.rho[B], R, P.r[A, B],
                P.gain[A, B])

    def joint_state(self, qs) -> JointState:
        """One kinematics pass: every agent's joint placements and world joint Jacobians (what every barrier reads)."""
        ba = self.ba
        for k, q in zip(ba.kinematics, qs, strict=True):
            if len(k.joints):
                pin.computeJointJacobians(k.model, k.data, q)
        Rot = np.concatenate(ba._rotation_views).reshape(-1, 3, 3)  # concatenate: the cheapest gather of views
        Tr = np.concatenate(ba._translation_views).reshape(-1, 3)
        return JointState(Rot, Tr, np.concatenate(self._J_views, axis=1))

    def evaluate(self, qs, state: JointState | None = None):
        """Kinematics (unless ``state`` is given) and one kernel call: (tau (nv,), dist (K,), witnesses (K, 3, 3),
        pairs (A, B), stats (5,)).

        ``dist`` is +inf for pairs the broad phase dropped; ``witnesses[k]`` holds p_a, p_b and n (b → a).
        """
        Rot, Tr, J = state if state is not None else self.joint_state(qs)
        A, B, thr, R, r, g = self._pairs(Rot, Tr)
        tau = np.empty(self.nv)
        dist = np.empty(len(A))
        wit = np.empty((len(A), 3, 3))
        capsule_forces(Rot, Tr, self.slot, self.ends, self.cen, self.rho, self.rad, A, B, thr, R, r, g, J,
                       self.support, self.cols, tau, dist, wit, self.stats)
        return tau, dist, wit, (A, B), self.stats

    def generalized_forces(self, qs, state: JointState | None = None):
        """As :meth:`BodyAvoidance.generalized_forces` (per-agent forces (nv_i,) and a ``BodyInfo``)."""
        tau, _, _, (A, B), st = self.evaluate(qs, state)
        forces = [tau[lo:hi] for lo, hi in self._offsets]
        return forces, self.info(st, A, B)

    def info(self, st, A, B):
        """The ``BodyInfo`` of an :meth:`evaluate`'s stats (5,) and pairs (A, B)."""
        from .info import BodyInfo  # (a function-level import kept from before; no cycle)

        if st[CANDIDATES] == 0:
            return BodyInfo(math.inf, None, 0.0, 0, 0)
        m = int(st[ARGMIN])
        return BodyInfo(float(st[MIN_D]), (*self._names[A[m]], *self._names[B[m]]), float(st[POTENTIAL]),
                        int(st[CANDIDATES]), int(st[ACTIVE]))

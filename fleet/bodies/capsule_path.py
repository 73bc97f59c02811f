r"""The compiled path of :class:`~fleet.bodies.avoidance.BodyAvoidance` for capsule and sphere stand-ins.

Per evaluation: one call of :func:`fleet.bodies.capsule_kernel.capsule_forces`
(placements, broad phase, segment-segment distances, witness points, forces through
the point Jacobians) on the world joint placements and joint Jacobians of a
:class:`fleet.robot.world_kinematics.FleetKinematics` pass — the controller's own
(:meth:`BodyAvoidance.bind`: the placements and Jacobians its RNEA-derivatives pass
already computed are read, not recomputed) or the body avoidance's own (standalone
calls). Nothing is allocated per evaluation. Convex-hull stand-ins (``shape =
"convex"``) keep the coal path: their distances need GJK/EPA, which is coal's job.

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

from ..mathematics.bound_call import bind, entry
from .capsule_kernel import ACTIVE, ARGMIN, CANDIDATES, MIN_D, POTENTIAL, capsule_forces, capsule_forces_bound
from .info import BodyInfo, JointState

if TYPE_CHECKING:
    from ..robot.world_kinematics import FleetKinematics
    from .avoidance import BodyAvoidance


def compiled_shapes(shapes) -> bool:
    """Whether every stand-in is a capsule or a sphere (the shapes :mod:`~fleet.bodies.capsule_kernel` handles)."""
    return all(isinstance(s, (coal.Capsule, coal.Sphere)) for s in shapes)


class CapsulePath:
    """Compiled generalised forces of a :class:`BodyAvoidance` whose stand-ins are all capsules or spheres.

    Args:
        ba: the body avoidance (its pair table and public body arrays are read, not copied).
        kinematics: the pass whose placements and joint Jacobians are read; it must cover ``ba``'s agents
            in order and every joint that carries a body (:meth:`BodyAvoidance.joints`).
        tau: the (Σ nv,) output of the forces (default: an array of this object's own).

    Attributes:
        tau: Σ κ ∂V/∂q of the last :meth:`evaluate`, agents side by side (agent i from ``ba.v_offsets[i]``).
        dist, witnesses: per enabled pair its distance [m] (+inf where the broad phase dropped it) and its
            witness points p_a, p_b and normal n (b → a), (K,) and (K, 3, 3).
        stats: (5,) the kernel's summary (:data:`~fleet.bodies.capsule_kernel.MIN_D` ...).
    """

    def __init__(self, ba: BodyAvoidance, kinematics: FleetKinematics, tau: np.ndarray | None = None):
        self.ba, self.kin = ba, kinematics
        B = len(ba.shapes)
        half = np.array([float(s.halfLength) if isinstance(s, coal.Capsule) else 0.0 for s in ba.shapes])
        self.rad = np.array([float(s.radius) for s in ba.shapes])
        L = ba.local.reshape(B, 4, 4)
        self.ends = np.ascontiguousarray(np.stack([L[:, :3, 3] - half[:, None] * L[:, :3, 2],
                                                   L[:, :3, 3] + half[:, None] * L[:, :3, 2]], axis=1).reshape(B, 2, 3))
        owner = ba.pairs.owner
        self.slot = np.array([kinematics.slot(int(i), int(j)) for i, j in zip(owner, ba.joint, strict=True)],
                             dtype=np.int64)
        self.cen = np.ascontiguousarray(ba.centre.reshape(B, 3))
        self.rho = np.ascontiguousarray(ba.radii, dtype=float)
        self.support = np.ascontiguousarray(kinematics.support[self.slot])  # (B, Σ nv)
        off = np.asarray(ba.v_offsets, dtype=np.int64)
        if not np.array_equal(off, kinematics.v_offsets):
            raise ValueError("the kinematics pass does not cover the body avoidance's agents in order")
        self.cols = np.ascontiguousarray(np.stack([off[owner], off[owner + 1]], axis=1).reshape(B, 2), dtype=np.int64)
        P = ba.pairs
        # every enabled pair's bounding spheres are tested in the kernel (a few ns per pair); measured faster
        # than the k-d tree of the coal path up to 16 UR5s (128 bodies, 7680 pairs): 100 µs against 350 µs
        self.brute = True
        self.I, self.J = P.I.astype(np.int64), P.J.astype(np.int64)
        self.R, self.r, self.g = (np.ascontiguousarray(M[P.I, P.J], dtype=float) for M in (P.R, P.r, P.gain))
        self.thr = self.R + self.rho[self.I] + self.rho[self.J]
        self.nv = int(off[-1])
        self.tau = np.zeros(self.nv) if tau is None else tau
        if self.tau.shape != (self.nv,):
            raise ValueError(f"tau must have shape ({self.nv},), got {self.tau.shape}")
        self.dist = np.empty(len(self.I))
        self.witnesses = np.empty((len(self.I), 3, 3))
        self.stats = np.zeros(5)
        self._names = [ba.pairs.name(b) for b in range(B)]
        self._offsets = [(int(lo), int(hi)) for lo, hi in zip(off[:-1], off[1:], strict=True)]
        self._args = (self.slot, self.ends, self.cen, self.rho, self.rad)
        self.pairs = (self.I, self.J)
        kin = kinematics  # brute force: every argument of the kernel is fixed, bound once
        self._brute_call = (kin.rotations, kin.origins, *self._args, self.I, self.J, self.thr, self.R, self.r, self.g,
                            kin.jacobians, self.support, self.cols, self.tau, self.dist, self.witnesses, self.stats)
        self._brute_bound = bind(*self._brute_call)  # one object a call (fleet.mathematics.bound_call)
        self._brute_entry = entry(capsule_forces_bound, self._brute_bound)
        self.evaluate()  # compile (or load from Numba's cache) the kernel now

    def _pairs(self):
        if self.brute:
            return self.I, self.J, self.thr, self.R, self.r, self.g
        ba, kin = self.ba, self.kin
        Rot, Tr = kin.rotations, kin.origins
        centres = (Rot[self.slot] @ self.cen[:, :, None])[:, :, 0] + Tr[self.slot]
        A, B = ba.pairs.candidates(centres)
        P = ba.pairs
        R = P.R[A, B]
        return (A.astype(np.int64), B.astype(np.int64), R + self.rho[A] + self.rho[B], R, P.r[A, B],
                P.gain[A, B])

    def evaluate(self, qs=None, state: JointState | None = None):
        """One kernel call on the kinematics' current pass: ``tau``, ``dist``, ``witnesses``, ``stats``.

        With ``qs`` (per-agent configurations; the body avoidance's own pass only): that pass first (unless
        ``state``, a :meth:`joint_state` of these qs, is given), and the call returns copies
        ``(tau (nv,), dist (K,), witnesses (K, 3, 3), pairs (A, B), stats (5,))`` (the cell's barriers).
        """
        if qs is not None:
            if state is None:
                self.joint_state(qs)
            self.evaluate()
            return self.tau.copy(), self.dist.copy(), self.witnesses.copy(), self.pairs, self.stats.copy()
        if self.brute:
            self._brute_entry(self._brute_bound)
            return
        kin = self.kin
        A, B, thr, R, r, g = self._pairs()
        if len(A) != len(self.dist):
            self.dist, self.witnesses = np.empty(len(A)), np.empty((len(A), 3, 3))
        self.pairs = (A, B)
        capsule_forces(kin.rotations, kin.origins, *self._args, A, B, thr, R, r, g, kin.jacobians,
                       self.support, self.cols, self.tau, self.dist, self.witnesses, self.stats)

    def joint_state(self, qs) -> JointState:
        """The body avoidance's own kinematics pass at qs: joint placements and world joint Jacobians (what
        every barrier of the cell reads; slots numbered like ``BodyAvoidance._slot``). The arrays are the
        pass's own, overwritten by the next pass."""
        ba = self.ba
        if self.kin is not ba.own_pass:
            raise ValueError("joint_state runs the body avoidance's own pass; this path reads another one")
        ba.load_configurations(qs)
        self.kin.run()
        return JointState(self.kin.rotations, self.kin.origins, self.kin.jacobians)

    def generalized_forces(self, qs, state: JointState | None = None):
        """As :meth:`BodyAvoidance.generalized_forces` (per-agent forces (nv_i,) and a ``BodyInfo``)."""
        self.evaluate(qs, state)
        return self.forces(), self.info()

    def info(self, st=None, A=None, B=None) -> BodyInfo:
        """What the last :meth:`evaluate` saw (or the ``BodyInfo`` of given stats (5,) and pairs (A, B))."""
        st = self.stats if st is None else st
        if st[CANDIDATES] == 0:
            return BodyInfo(math.inf, None, 0.0, 0, 0)
        m = int(st[ARGMIN])
        if A is None or B is None:
            A, B = self.pairs
        return BodyInfo(float(st[MIN_D]), (*self._names[A[m]], *self._names[B[m]]), float(st[POTENTIAL]),
                        int(st[CANDIDATES]), int(st[ACTIVE]))

    def forces(self) -> list[np.ndarray]:
        """Per agent its (nv_i,) slice of ``tau`` (copies)."""
        return [self.tau[lo:hi].copy() for lo, hi in self._offsets]

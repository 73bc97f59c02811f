r"""The barrier (2) between the bodies of one robot (self-collision).

The pairs of robot i: every two of its bodies (:mod:`fleet.bodies.robot_bodies`)
except

- pairs on one joint, or on a joint and its parent (adjacent links touch by design);
- pairs of two bodies no joint moves (their distance is constant);
- pairs its SRDF disables (``<disable_collisions link1= link2=>``, applied with
  Pinocchio's ``removeCollisionPairs`` on the URDF's collision model): ``srdf =
  "auto"`` looks for one (example-robot-data's ``srdf/`` folder of the robot,
  then ``<urdf stem>.srdf`` beside the URDF or in ``../srdf/``), a path uses that
  file, ``"none"`` uses none.

For a pair (a, b) of robot i at distance d with witnesses :math:`p_a, p_b` and
normal n (from b to a), :math:`\partial d/\partial q_i = n^T (J_{p_a} - J_{p_b})`:
the inter-robot formula with both Jacobians from one robot, and so the same
compiled kernel (:func:`fleet.bodies.capsule_kernel.capsule_forces`) on the same
shared joint state, or coal for convex-hull stand-ins.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np

from ..errors import RobotError
from ..mathematics.avoidance import force_distance
from ..robot import Robot
from .capsule_kernel import ACTIVE, ARGMIN, CANDIDATES, MIN_D, POTENTIAL, capsule_forces
from .checks import GeometryPlacements
from .info import JointState


def find_srdf(robot: Robot) -> Path | None:
    """The SRDF that ships with a robot, or None (``srdf = "auto"``)."""
    src = robot.source
    urdf = Path(src.urdf)
    cands = []
    if src.origin == "example-robot-data":
        try:
            import example_robot_data.robots_loader as rl

            lo = rl.ROBOTS.get(src.name)
            if lo is not None and getattr(lo, "srdf_filename", None):
                cands += [urdf.parent.parent / "srdf" / lo.srdf_filename]
        except ImportError:  # pragma: no cover - example-robot-data is a dependency
            pass
    cands += [urdf.with_suffix(".srdf"), urdf.parent.parent / "srdf" / (urdf.stem + ".srdf")]
    return next((c for c in cands if c.is_file()), None)


def srdf_disabled(robot: Robot, srdf: Path) -> set[frozenset[str]]:
    """Pairs of geometry names whose collision the SRDF disables (``pin.removeCollisionPairs``)."""
    import pinocchio as pin

    urdf = str(robot.source.urdf)
    model = pin.buildModelFromUrdf(urdf)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        geom = pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.COLLISION, list(robot.source.package_dirs))
    geom.addAllCollisionPairs()
    names = [g.name for g in geom.geometryObjects]
    before = {frozenset((names[p.first], names[p.second])) for p in geom.collisionPairs}
    try:
        pin.removeCollisionPairs(model, geom, str(srdf))
    except (RuntimeError, ValueError) as exc:
        raise RobotError(f"robot '{robot.name}': SRDF '{srdf}' could not be read: {exc}") from None
    after = {frozenset((names[p.first], names[p.second])) for p in geom.collisionPairs}
    return before - after


def self_pairs(bodies, robots, srdf: str = "auto") -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(I, J) global body indices (I < J) of every self-collision pair, and one line per robot saying where
    its pairs come from (see the module docstring)."""
    I, J, lines = [], [], []  # noqa: E741 (the pair index arrays, as in fleet.bodies.pairs)
    for i, (rb, kin) in enumerate(zip(robots, bodies.kinematics, strict=True)):
        bl = kin.bodies.bodies
        if not bl:
            continue
        parents = kin.model.parents
        path = None if srdf == "none" else (find_srdf(rb) if srdf == "auto" else Path(srdf))
        if path is not None and not path.is_file():
            raise RobotError(f"SRDF '{path}' does not exist")
        disabled = srdf_disabled(rb, path) if path is not None else set()
        off = int(bodies.pairs.offsets[i])
        n_adj = n_srdf = 0
        for a in range(len(bl)):
            for b in range(a + 1, len(bl)):
                ja, jb = bl[a].joint, bl[b].joint
                if ja == jb or parents[ja] == jb or parents[jb] == ja:
                    n_adj += 1
                    continue
                if frozenset((bl[a].name, bl[b].name)) in disabled:
                    n_srdf += 1
                    continue
                I.append(off + a)
                J.append(off + b)
        n = sum(1 for x in I if bodies.pairs.owner[x] == i)
        src = f"SRDF {path.name} disables {n_srdf}" if path is not None else "no SRDF"
        lines.append(f"{rb.name} ({bodies.names[i]}): {n} self-collision pairs ({n_adj} adjacent left out, {src})")
    return np.array(I, dtype=np.int64), np.array(J, dtype=np.int64), lines


@dataclass(frozen=True)
class SelfInfo:
    """What one evaluation saw: smallest distance [m] (inf if no pair passed the broad phase), Σ κ V,
    candidates and active pairs; :attr:`closest` names the pair (agent index, body a, body b), or None."""

    min_distance: float
    potential: float
    candidates: int
    active: int
    pair: tuple[int, int] | None = None  # global body indices of the closest pair
    namer: Callable[[int, int], tuple[int, str, str]] | None = field(default=None, repr=False, compare=False)

    @property
    def closest(self) -> tuple[int, str, str] | None:
        return None if self.pair is None or self.namer is None else self.namer(*self.pair)


class SelfAvoidance:
    """The barrier (2) on the self-collision pairs of every robot of a fleet.

    Args:
        bodies: the fleet's :class:`~fleet.bodies.avoidance.BodyAvoidance` (shapes, placements, joint state).
        robots: one robot per agent.
        sensing_radius, avoidance_radius, gain: R_self > r_self > 0 [m], κ_self > 0.
        srdf: ``"auto"``, ``"none"`` or a path (module docstring).
    """

    def __init__(self, bodies, robots, *, sensing_radius: float, avoidance_radius: float, gain: float = 1.0,
                 srdf: str = "auto"):
        self.bodies = bodies
        self.R, self.r, self.gain = float(sensing_radius), float(avoidance_radius), float(gain)
        self.I, self.J, self.description = self_pairs(bodies, robots, srdf)
        self.left_out: list[tuple[int, str, str]] = []  # pairs dropped by fleet.bodies.cell_config (contact at t=0)
        self._setup()

    def restrict(self, keep: np.ndarray) -> None:
        """Keep only the pairs where ``keep`` (K,) is True."""
        self.I, self.J = self.I[keep], self.J[keep]
        self._setup()

    def _setup(self) -> None:
        bodies = self.bodies
        K = len(self.I)
        self._R, self._r, self._g = np.full(K, self.R), np.full(K, self.r), np.full(K, self.gain)
        self._geometry: list[GeometryPlacements] | None = None
        self._req, self._res = coal.DistanceRequest(), coal.DistanceResult()
        self._req.enable_signed_distance = True
        cp = bodies.compiled
        if cp is not None:
            self._thr = self.R + cp.rho[self.I] + cp.rho[self.J]
            self._tau, self._dist = np.empty(cp.nv), np.empty(K)
            self._wit, self._stats = np.empty((K, 3, 3)), np.zeros(5)

    def pair_name(self, a: int, b: int) -> tuple[int, str, str]:
        (i, na), (_, nb) = self.bodies.pairs.name(int(a)), self.bodies.pairs.name(int(b))
        return i, na, nb

    def describe(self, a: int, b: int) -> str:
        i, na, nb = self.pair_name(a, b)
        return f"agent '{self.bodies.names[i]}' bodies '{na}' and '{nb}'"

    def forces(self, state: JointState) -> tuple[np.ndarray, SelfInfo]:
        """κ Σ ∂V_ab/∂q (Σ nv_i,) over the self pairs and a :class:`SelfInfo`, from a shared joint state.

        The compiled path returns its own buffer (overwritten by the next call): copy to keep it."""
        cp = self.bodies.compiled
        if cp is None:
            return self.forces_coal(state)
        if len(self.I) == 0:
            return np.zeros(cp.nv), SelfInfo(math.inf, 0.0, 0, 0)
        st = self._stats
        capsule_forces(state.rotation, state.origin, cp.slot, cp.ends, cp.cen, cp.rho, cp.rad, self.I, self.J,
                       self._thr, self._R, self._r, self._g, state.jacobian, cp.support, cp.cols, self._tau,
                       self._dist, self._wit, st)
        m = int(st[ARGMIN])
        pair = (int(self.I[m]), int(self.J[m])) if m >= 0 else None
        return self._tau, SelfInfo(float(st[MIN_D]), float(st[POTENTIAL]), int(st[CANDIDATES]), int(st[ACTIVE]),
                                   pair, self.pair_name)

    def forces_coal(self, state: JointState) -> tuple[np.ndarray, SelfInfo]:
        """:meth:`forces` through coal on every pair within the broad phase (the oracle of the compiled path)."""
        ba = self.bodies
        nv = int(ba.v_offsets[-1])
        slot = ba._slot
        c = (state.rotation[slot] @ ba.centre[:, :, None])[:, :, 0] + state.origin[slot]
        gap = np.linalg.norm(c[self.I] - c[self.J], axis=1) - ba.radii[self.I] - ba.radii[self.J]
        keep = gap < self.R
        A, B = self.I[keep], self.J[keep]
        if len(A) == 0:
            return np.zeros(nv), SelfInfo(math.inf, 0.0, 0, 0)
        Ha, Hb = ba.world_placements(state, A), ba.world_placements(state, B)
        d, pa, pb, n = np.empty(len(A)), np.empty((len(A), 3)), np.empty((len(A), 3)), np.empty((len(A), 3))
        req, res = self._req, self._res
        for k, (a, b) in enumerate(zip(A.tolist(), B.tolist(), strict=True)):
            res.clear()
            d[k] = coal.distance(ba.shapes[a], coal.Transform3s(Ha[k, :3, :3], Ha[k, :3, 3]), ba.shapes[b],
                                 coal.Transform3s(Hb[k, :3, :3], Hb[k, :3, 3]), req, res)
            pa[k], pb[k] = res.getNearestPoint1(), res.getNearestPoint2()
            diff = pa[k] - pb[k]
            norm = float(np.linalg.norm(diff))
            n[k] = diff / norm if d[k] > 0 and norm > 1e-12 else -np.array(res.normal)
        from .avoidance import _potential_and_coefficient

        V, cf = _potential_and_coefficient(d, np.full(len(A), self.R), np.full(len(A), self.r))
        act = d < self.R
        tau = np.zeros(nv)
        if act.any():
            f = (self.gain * cf * force_distance(d, self.r))[act, None] * n[act]
            tau = ba.wrench_forces(state, np.concatenate([A[act], B[act]]), np.concatenate([pa[act], pb[act]]),
                                   np.concatenate([f, -f]))
        m = int(np.argmin(d))
        return tau, SelfInfo(float(d[m]), float(self.gain * V.sum()), len(A), int(act.sum()),
                             (int(A[m]), int(B[m])), self.pair_name)

    def distances(self, qs) -> np.ndarray:
        """Distances (K,) [m] of every self pair by the independent path (Pinocchio geometry placements,
        one coal call per pair, no broad phase)."""
        ba = self.bodies
        if self._geometry is None:
            self._geometry = [GeometryPlacements(k) for k in ba.kinematics]
        H = np.concatenate([g(q) for g, q in zip(self._geometry, qs, strict=True)])
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        req.enable_signed_distance = True
        out = np.empty(len(self.I))
        for k, (a, b) in enumerate(zip(self.I.tolist(), self.J.tolist(), strict=True)):
            res.clear()
            out[k] = coal.distance(ba.shapes[a], coal.Transform3s(H[a, :3, :3], H[a, :3, 3]), ba.shapes[b],
                                   coal.Transform3s(H[b, :3, :3], H[b, :3, 3]), req, res)
        return out

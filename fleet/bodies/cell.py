r"""Every barrier of the cell composed into one term of the control law (14).

The classes (each one barrier of the form (2) on a distance, see ``docs/cell.md``):

- bodies of different robots (:class:`~fleet.bodies.avoidance.BodyAvoidance`, ``[bodies]``);
- bodies against static obstacles (:class:`~fleet.bodies.obstacles.ObstacleAvoidance`, ``[[obstacles]]``);
- bodies of one robot (:class:`~fleet.bodies.self_collision.SelfAvoidance`, ``[self_collision]``);
- joints against their limits (:class:`~fleet.bodies.joint_limits.JointLimitBarrier`, ``[joint_limits]``).

Each has the same shape: distances and their Jacobians in, generalised forces
:math:`\sum \kappa\,\partial V/\partial q` and the potential :math:`\sum \kappa V` out.
:meth:`CellBarriers.generalized_forces` runs the fleet's kinematics once
(:meth:`BodyAvoidance.joint_state`) and hands the same joint state to every body
term; the law subtracts the sum from τ (its external-force rows) and the potential
of every class joins V_col, so :math:`\dot V_{col} \le -b\|\dot q\|^2` covers them all.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .info import NO_PAIR, BodyInfo, JointState


class CellBarriers:
    """The composed barriers of a fleet (the law's ``bodies`` term).

    Args:
        bodies: the fleet's bodies (inter-robot pairs possibly disabled), or None when no body term is on.
        obstacles, self_collision, joint_limits: the other terms, or None.
        inter_robot: whether the inter-robot body pairs take part (``[bodies]`` on).

    With capsule and sphere stand-ins every class runs in one compiled call
    (:class:`fleet.bodies.cell_kernel.FusedCell`), otherwise term by term (coal for convex hulls).
    """

    def __init__(self, bodies=None, *, obstacles=None, self_collision=None, joint_limits=None,
                 inter_robot: bool = True):
        self.bodies, self.obstacles, self.self_collision, self.joint_limits = (
            bodies, obstacles, self_collision, joint_limits)
        self.inter_robot = inter_robot and bodies is not None
        if bodies is not None:
            off = bodies.v_offsets
        else:
            off = np.cumsum([0] + list(joint_limits.nv_per_agent))
        self._offsets = [(int(a), int(b)) for a, b in zip(off[:-1], off[1:], strict=True)]
        self._nv = self._offsets[-1][1] if self._offsets else 0
        self._last: dict = {}
        self._fused = None
        if bodies is not None and bodies.compiled is not None:  # capsules: every class in one compiled call
            from .cell_kernel import FusedCell

            self._fused = FusedCell(self)

    @property
    def last(self) -> dict:
        """The last evaluation's info per class (``"bodies"``, ``"obstacles"``, ``"self"``, ``"joint_limits"``,
        ``"obstacle_points"``), built when read (valid until the next evaluation)."""
        if self._fused is not None:
            return self._fused.infos()
        return self._last

    @property
    def terms(self) -> dict:
        """The classes that are on, by name."""
        out = {"bodies": self.bodies if self.inter_robot else None, "obstacles": self.obstacles,
               "self": self.self_collision, "joint_limits": self.joint_limits}
        return {k: v for k, v in out.items() if v is not None}

    def bind_pass(self, rotations: np.ndarray, origins: np.ndarray, jacobians: np.ndarray, slots: np.ndarray,
                  q_flat: np.ndarray, tau: np.ndarray):
        """A callable ``run()`` writing :meth:`generalized_forces` (all agents, flat (Σ nv,)) into ``tau`` from a
        controller's kinematics pass in one compiled call (``run.info()``: its :class:`BodyInfo`), or None
        where the classes are not all compiled (see :meth:`fleet.bodies.cell_kernel.FusedCell.bind_pass`)."""
        if self._fused is None or not self._fused.binds():
            return None
        return self._fused.bind_pass(rotations, origins, jacobians, slots, q_flat, tau)

    def generalized_forces(self, qs: Sequence[np.ndarray], state: JointState | None = None
                           ) -> tuple[list[np.ndarray], BodyInfo]:
        """Per agent Σ over every class of κ ∂V/∂q_i (nv_i,), and the inter-robot :class:`BodyInfo`
        (its ``potential`` is the sum over every class).

        ``state``: the joint state of these qs from a controller's kinematics pass (slots numbered as
        :meth:`BodyAvoidance.joint_state`'s); without it the bodies' own pass runs.
        """
        if self._fused is not None:
            return self._fused(qs, state)
        total = 0.0
        info = NO_PAIR
        tau = None
        if self.bodies is not None:
            ba = self.bodies
            state = ba.joint_state(qs) if state is None else state
            if self.inter_robot and ba.compiled is not None:  # a fresh array: the buffer the others add to
                tau, _, _, (A, B), st = ba.compiled.evaluate(qs, state)
                info = ba.compiled.info(st, A, B)
            elif self.inter_robot:
                f, info = ba.generalized_forces_coal(qs)
                tau = np.concatenate(f)
            else:
                tau = np.zeros(self._nv)
            if self.inter_robot:
                self._last["bodies"] = info
                total += info.potential
            if self.obstacles is not None:
                _, ti = self.obstacles.forces(state, tau)
                self._last["obstacles"] = ti
                total += ti.potential
            if self.self_collision is not None:
                t, ti = self.self_collision.forces(state)
                np.add(tau, t, out=tau)
                self._last["self"] = ti
                total += ti.potential
        if tau is None:
            tau = np.zeros(self._nv)
        if self.obstacles is not None and self.obstacles.points is not None:  # agents without bodies: their points
            t, ti = self.obstacles.points.forces(qs)
            np.add(tau, t, out=tau)
            self._last["obstacle_points"] = ti
            total += ti.potential
        if self.joint_limits is not None:
            _, ti = self.joint_limits.forces_flat(np.concatenate(qs), tau)
            self._last["joint_limits"] = ti
            total += ti.potential
        forces = [tau[a:b] for a, b in self._offsets]
        return forces, BodyInfo(info.min_distance, info.closest, total, info.candidates, info.active)

    def potential(self, qs: Sequence[np.ndarray]) -> float:
        """Σ over every class of κ V (the cell's part of V_col)."""
        return self.generalized_forces(qs)[1].potential


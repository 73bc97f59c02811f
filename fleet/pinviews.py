r"""Pinocchio's results read in place: views of each agent's Data, gathered by one kernel.

One call per agent, ``computeRNEADerivatives(model, data, q, 0, q̇)`` on the
zero-gravity world model of :meth:`fleet.robot.Robot._world_zero_gravity`,
leaves in ``data`` everything an evaluation with the advanced observer needs
before the torques:

- ``data.dtau_dq`` = ∂(M(q) q̇)/∂q and ``data.M`` = M(q) (RNEA at zero velocity
  with acceleration q̇ computes τ = M(q) q̇);
- the forward kinematics of q: ``data.oMi`` (joint placements in the world)
  and ``data.J`` (the world-frame joint Jacobians, 6 × nv).

The arrays the bindings return for these members are views of the Data's
memory, which Pinocchio allocates once (``createData``) and overwrites on
every call. Copying each out after every call costs a Python call per array
(about 0.3 µs each, five or more per agent); instead :class:`MassFrameViews`
notes where these arrays live (address, shape and strides, a table of int64)
and :func:`fleet.kernels.gather` copies them all into the stacked buffers in
one call, computing each point's world position and world-aligned Jacobian on
the way (what ``updateFramePlacement`` and ``getFrameJacobian(...,
LOCAL_WORLD_ALIGNED)`` compute).

This reads memory the Python objects do not guard, so:

- each agent gets a Data of its own, and the :class:`MassFrameViews` keeps
  every Data alive as long as itself (the addresses stay valid: Pinocchio
  never reallocates a Data's fixed-size members);
- that the arrays really are the Data's memory, and that the calls overwrite
  it in place, is a property of the bindings, not of Pinocchio's documented
  API: :meth:`MassFrameViews.works` checks it at two configurations against
  independent calls when a fleet is built, and the caller copies instead when
  it fails.

Only robots with nq = nv use this path (see :class:`fleet.stacked.StackedLoop`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import kernels


class MassFrameViews:
    """The Data of several agents read in place, and the one call that gathers it.

    Args:
        MK: the stacked [M; ∂(M q̇)/∂q] buffer (N, 2n, n) written by :meth:`gather`.
        Pb, J6: the points' world positions (P, 3) and world-aligned Jacobians (P, 6, n).
    """

    def __init__(self, MK: np.ndarray, Pb: np.ndarray, J6: np.ndarray):
        self.MK, self.Pb, self.J6 = MK, Pb, J6
        self.jobs: list = []  # per agent: the RNEA-derivatives call
        self._agents: list[tuple] = []  # (row, robot, model, data, q, v)
        self._points: list[tuple] = []  # (point index, agent slot, frame id, parent joint, offset, support)

    def add(self, row: int, robot, q: np.ndarray, v: np.ndarray, points: list[tuple[int, int]]) -> None:
        """Agent ``row`` (nq = nv), reading q, q̇ from the arrays q, v at call time.

        Args:
            points: (point index p, frame id) of each of its avoidance points
                (empty in joint space).
        """
        if robot.nq != robot.nv:
            raise ValueError("MassFrameViews needs nq = nv")
        model, _ = robot._world_zero_gravity()
        data = model.createData()  # its own: the views must not be overwritten by another agent's call
        zero, rnead = np.zeros(robot.nv), pin.computeRNEADerivatives

        def job():
            rnead(model, data, q, zero, v)

        slot = len(self._agents)
        self._agents.append((row, robot, model, data, q, v))
        self.jobs.append(job)
        for p, fid in points:
            frame = model.frames[fid]
            j = frame.parentJoint
            support = np.zeros(self.J6.shape[2], dtype=np.int64)
            for s in model.supports[j]:
                if s > 0:
                    iv, nv = model.joints[s].idx_v, model.joints[s].nv
                    support[iv : iv + nv] = 1
            self._points.append((p, slot, fid, j, np.array(frame.placement.translation), support))

    def build(self) -> None:
        """Note where the arrays live (after :meth:`add` of every agent); :meth:`gather` is usable from now on."""
        for job in self.jobs:  # fills every Data once
            job()
        views = []
        for _, _, _, data, _, _ in self._agents:
            views += [data.dtau_dq, data.M, data.J]
        for _, slot, _, j, _, _ in self._points:
            data = self._agents[slot][3]
            views += [data.oMi[j].rotation, data.oMi[j].translation[:, None]]
        self._table = np.array([_describe(a) for a in views], dtype=np.int64).reshape(-1, 6)
        self._rows = np.array([a[0] for a in self._agents], dtype=np.int64)
        self._prow = np.array([(p[0], p[1]) for p in self._points], dtype=np.int64).reshape(-1, 2)
        self._off = np.array([p[4] for p in self._points], dtype=float).reshape(-1, 3)
        self._sup = np.array([p[5] for p in self._points], dtype=np.int64).reshape(-1, self.J6.shape[2])

    def gather(self) -> None:
        """Copy the Data's arrays into MK, Pb, J6 (after the jobs of the current evaluation)."""
        kernels.gather(self._table, self._rows, self._prow, self._off, self._sup, self.MK, self.Pb, self.J6)

    def works(self, rng: np.random.Generator | None = None) -> bool:
        """True when the views follow the Data: two configurations checked against independent calls.

        Each agent's q, q̇ arrays are set to its current values and then to a
        perturbed configuration, the jobs and :meth:`gather` run, and the
        gathered M, ∂(M q̇)/∂q, point positions and Jacobians are compared with
        fresh Pinocchio calls on a Data of their own; q, q̇ are restored.
        """
        rng = rng or np.random.default_rng(0)
        saved = [(q.copy(), v.copy()) for (_, _, _, _, q, v) in self._agents]
        n = self.MK.shape[2]
        ok = True
        try:
            for trial in range(2):
                for _, _, _, _, q, v in self._agents:
                    if trial:
                        q += 0.3 * rng.standard_normal(q.shape)
                        v[...] = rng.standard_normal(v.shape)
                for job in self.jobs:
                    job()
                self.gather()
                for slot, (i, robot, model, _, q, v) in enumerate(self._agents):
                    data = model.createData()
                    k = robot.nv
                    dq, _, M = pin.computeRNEADerivatives(model, data, q, np.zeros(k), v)
                    ok &= _close(self.MK[i, :k, :k], M) and _close(self.MK[i, n : n + k, :k], dq)
                    for p, s, fid, _, _, _ in self._points:
                        if s == slot:
                            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
                            x = pin.updateFramePlacement(model, data, fid).translation
                            ok &= _close(self.Pb[p], x) and _close(self.J6[p, :, :k], J)
        finally:
            for (q0, v0), (_, _, _, _, q, v) in zip(saved, self._agents, strict=True):
                q[...], v[...] = q0, v0
        return bool(ok)


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal up to rounding (1e-12 of the larger entry, at least 1e-12)."""
    b = np.asarray(b)
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    return bool(np.all(np.isfinite(a))) and float(np.max(np.abs(a - b), initial=0.0)) <= 1e-12 * scale


def _describe(a: np.ndarray) -> list[int]:
    """(address, rows, columns, row stride, column stride, extent) of a 2-D float64 array; strides in elements."""
    if a.dtype != np.float64 or a.ndim != 2 or any(s % 8 for s in a.strides):
        raise ValueError(f"not a 2-D float64 array of whole-element strides: {a.dtype}, {a.strides}")
    s0, s1 = a.strides[0] // 8, a.strides[1] // 8
    if min(s0, s1) < 0:
        raise ValueError("negative strides")
    extent = (a.shape[0] - 1) * s0 + (a.shape[1] - 1) * s1 + 1
    return [a.__array_interface__["data"][0], a.shape[0], a.shape[1], s0, s1, extent]

r"""One kinematics pass per agent and evaluation, read by every term: :class:`FleetKinematics`.

An evaluation of the controller needs, per agent, M(q) and ∂(M(q)q̇)/∂q (the
advanced observer), the world positions and Jacobians of its tracked frames
(task space), and the world placements and joint Jacobians of the links that
carry bodies (body, obstacle and self-collision barriers). One Pinocchio call
per agent computes all of it: ``computeRNEADerivatives`` of the zero-gravity
model with the base built in (:meth:`fleet.robot.Robot.world_pass`) runs the
forward kinematics and fills the world joint Jacobians on its way (or, without
mass terms, one ``computeJointJacobians``). :meth:`FleetKinematics.run` makes
these calls and then copies what the terms read out of the robots' ``Data``
in **one compiled call** (:func:`gather`), into arrays this object owns:

- ``rotations`` (S + 1, 3, 3) and ``origins`` (S + 1, 3): the world placement
  :math:`(R_s, o_s)` of each requested joint (its *slot* s, :meth:`slot`); the
  last slot is the world itself (identity), for what is fixed to a base;
- ``jacobians`` (6, Σ nv): every agent's world joint Jacobians side by side
  (agent i's columns from ``v_offsets[i]``), column k the twist
  :math:`(v_O, \omega)` of joint k's unit motion with :math:`v_O` the velocity
  of the body point at the world origin; a point p fixed to a body then moves
  with :math:`J_p = J_v - [p]_\times J_\omega` over the columns that move that
  body (``support``);
- the mass terms into the caller's ``MK`` (N, 2n, n) = [M; ∂(M q̇)/∂q] rows;
- the tracked frames into the caller's ``points`` (P, 3) and ``point_jacobians``
  (P, 6, n): for frame f on joint j at :math:`{}^j t_f`,

  .. math::  p_f = R_j\,{}^j t_f + o_j, \qquad
             J_f[:, c] = \begin{bmatrix} J_v[:, c] + J_\omega[:, c] \times p_f \\ J_\omega[:, c]
             \end{bmatrix} \ \text{(c moving joint j; 0 elsewhere)},

  which is what ``updateFramePlacement`` and ``getFrameJacobian(...,
  LOCAL_WORLD_ALIGNED)`` return;
- the generalised gravity into the caller's ``G`` (N, n) rows, from the same
  placements: with :math:`m_b` and :math:`{}^j c_b` the mass and centre of mass of
  the body of joint j, :math:`c_b = R_j\,{}^j c_b + o_j` and :math:`\vec g` the
  gravity in the world,

  .. math::  g(q) = -\sum_b J_{c_b}^T m_b \vec g, \qquad
             g_c = -\sum_{b:\ c \text{ moves } b} \big(m_b \vec g \cdot J_v[:, c]
             + (c_b \times m_b \vec g) \cdot J_\omega[:, c]\big),

  the gradient of the potential energy :math:`-\sum_b m_b \vec g \cdot c_b`
  (``computeGeneralizedGravity`` is the oracle, ``tests/test_world_kinematics.py``),
  so that g(q) costs no Pinocchio call of its own. Gathering the bodies b that
  column c of joint j moves into the subtree of j, of constant mass
  :math:`m_j = \sum_{b \in j} m_b` and world centre of mass :math:`c_j`, the same sum
  reads :math:`g_c = -(m_j \vec g \cdot J_v[:, c] + (c_j \times m_j \vec g) \cdot J_\omega[:, c])`.
  Where the pass is the world model's ``computeRNEADerivatives`` it leaves
  :math:`c_j` in its composite inertias (``oYcrb[j].lever``), and g(q) is one such
  *term* per joint read from them; elsewhere one term per body, its centre from its
  joint's placement. :func:`gather` sums the terms, each over its columns.

The copies read numpy views of the ``Data`` members (taken once, kept inside this
module, read only right after the pass that refreshed them); every number that
leaves is a copy. That the views follow the ``Data`` is a property of the
bindings, so :meth:`FleetKinematics.check` compares everything gathered with
independent Pinocchio calls at two configurations when the object is built; if
it fails, every run takes the views afresh from the ``Data`` attributes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np
import pinocchio as pin
from numba import typed, types

from ..mathematics.bound_call import bind, entry

_jit = numba.njit(cache=True, nogil=True, boundscheck=False)
_VIEW = types.Array(types.float64, 2, "A")


@_jit
def gather(views, agents, slots, frames, frame_t, frame_support, terms, term_mass, term_lever, gravity_world,
           rotations, origins, jacobians, MK, points, point_jacobians, term_columns, G):  # pragma: no cover - compiled
    r"""Copy one pass's results out of the robots' ``Data`` (see the module docstring).

    Args:
        views: typed list of 2-D float64 views of the ``Data`` members.
        agents: (N, 6) int64 per agent: view of J, view of M (-1: none), view of ∂(M q̇)/∂q, first column
            in ``jacobians``, nv, row in ``MK``.
        slots: (S, 3) int64 per slot: view of R (3, 3), view of o (3, 1), agent.
        frames: (P, 3) int64 per tracked frame: its row in ``points``, its joint's slot, agent.
        frame_t: (P, 3) ``{}^j t_f``; frame_support: (P, n) int64, 1 where column c moves the frame.
        terms: (T, 3) int64 per gravity term (module docstring): the view of its subtree's world centre of
            mass (3, 1) or -1 for a body's term, its joint's slot (a body's term), agent; term_mass (T,) [kg];
            term_lever (T, 3) a body's centre of mass in its joint frame; gravity_world (N, 3) [m/s²].
        term_columns: (T, Σ nv) bool, the columns each term acts on (a body's: those that move it; a
            subtree's: its joint's own); G: (N, n) the gravity torques' rows (written for agents with terms).
    """
    n = MK.shape[2]
    for a in range(agents.shape[0]):
        if agents[a, 0] < 0:  # no pass for this agent
            continue
        Jv = views[agents[a, 0]]
        c0, k = agents[a, 3], agents[a, 4]
        for r in range(6):
            for c in range(k):
                jacobians[r, c0 + c] = Jv[r, c]
        if agents[a, 1] >= 0:
            M, dM, i = views[agents[a, 1]], views[agents[a, 2]], agents[a, 5]
            for r in range(k):
                for c in range(k):
                    MK[i, r, c] = M[r, c]
                    MK[i, n + r, c] = dM[r, c]
    for s in range(slots.shape[0]):
        R, o = views[slots[s, 0]], views[slots[s, 1]]
        for r in range(3):
            origins[s, r] = o[r, 0]
            for c in range(3):
                rotations[s, r, c] = R[r, c]
    for e in range(frames.shape[0]):
        p, s, a = frames[e, 0], frames[e, 1], frames[e, 2]
        t0, t1, t2 = frame_t[e, 0], frame_t[e, 1], frame_t[e, 2]
        for r in range(3):
            points[p, r] = rotations[s, r, 0] * t0 + rotations[s, r, 1] * t1 + rotations[s, r, 2] * t2 + origins[s, r]
        px, py, pz = points[p, 0], points[p, 1], points[p, 2]
        c0, k = agents[a, 3], agents[a, 4]
        for c in range(n):
            if c < k and frame_support[e, c]:
                wx, wy, wz = jacobians[3, c0 + c], jacobians[4, c0 + c], jacobians[5, c0 + c]
                point_jacobians[p, 0, c] = jacobians[0, c0 + c] + (wy * pz - wz * py)
                point_jacobians[p, 1, c] = jacobians[1, c0 + c] + (wz * px - wx * pz)
                point_jacobians[p, 2, c] = jacobians[2, c0 + c] + (wx * py - wy * px)
                point_jacobians[p, 3, c], point_jacobians[p, 4, c], point_jacobians[p, 5, c] = wx, wy, wz
            else:
                for r in range(6):
                    point_jacobians[p, r, c] = 0.0
    for a in range(agents.shape[0]):  # the agents whose g(q) is asked for: zero their rows first
        if agents[a, 6]:
            for c in range(n):
                G[agents[a, 5], c] = 0.0
    for b in range(terms.shape[0]):
        w, s, a = terms[b, 0], terms[b, 1], terms[b, 2]
        m = term_mass[b]
        if w >= 0:  # a subtree's centre of mass, from the pass's composite inertias
            cv = views[w]
            px, py, pz = cv[0, 0], cv[1, 0], cv[2, 0]
        else:  # a body's, placed by its joint
            lx, ly, lz = term_lever[b, 0], term_lever[b, 1], term_lever[b, 2]
            px = rotations[s, 0, 0] * lx + rotations[s, 0, 1] * ly + rotations[s, 0, 2] * lz + origins[s, 0]
            py = rotations[s, 1, 0] * lx + rotations[s, 1, 1] * ly + rotations[s, 1, 2] * lz + origins[s, 1]
            pz = rotations[s, 2, 0] * lx + rotations[s, 2, 1] * ly + rotations[s, 2, 2] * lz + origins[s, 2]
        fx, fy, fz = m * gravity_world[a, 0], m * gravity_world[a, 1], m * gravity_world[a, 2]
        mx, my, mz = py * fz - pz * fy, pz * fx - px * fz, px * fy - py * fx  # p × m g
        c0, k, i = agents[a, 3], agents[a, 4], agents[a, 5]
        for c in range(k):
            if term_columns[b, c0 + c]:
                G[i, c] -= (fx * jacobians[0, c0 + c] + fy * jacobians[1, c0 + c] + fz * jacobians[2, c0 + c]
                            + mx * jacobians[3, c0 + c] + my * jacobians[4, c0 + c] + mz * jacobians[5, c0 + c])


@_jit
def gather_bound(b):  # pragma: no cover - compiled
    """:func:`gather` with its arguments bound (:class:`fleet.mathematics.bound_call.Bound`): one object per call."""
    gather(*b.args)


def _support(model: pin.Model, joint: int) -> np.ndarray:
    """(nv,) bool: the velocities that move the body of ``joint`` (its own and its ancestors')."""
    out = np.zeros(model.nv, dtype=bool)
    for j in model.supports[joint]:
        if j > 0:
            jm = model.joints[j]
            out[jm.idx_v : jm.idx_v + jm.nv] = True
    return out


class FleetKinematics:
    """The kinematics pass of a fleet's evaluation, and the arrays every term reads (module docstring).

    Args:
        robots: per agent its robot (base placement included).
        qs, vs: per agent the caller's q (nq_i,) and q̇ (nv_i,) arrays, read when :meth:`run` is called.
        joints: per agent the joint ids whose world placements are wanted (besides the frames' joints).
        mass: per agent whether the pass computes M and ∂(M q̇)/∂q (into ``MK[row]``).
        frames: per agent its tracked frame ids (their rows in ``points``: in order, agent by agent).
        gravity: per agent whether g(q) is computed (into ``G[row]``; from the subtrees where the pass leaves
            them, else every joint with mass gets a slot).
        MK: (N, 2n, n) the caller's mass-term rows (default: arrays of this object's own, as for the next).
        points, point_jacobians: (P, 3) and (P, 6, n) the caller's frame outputs.
        G: (N, n) the caller's gravity rows.

    Attributes:
        rotations, origins, jacobians: see the module docstring (this object's own arrays).
        world_slot: the last slot (identity, zero origin): what is fixed to a base.
        v_offsets: (N + 1,) first column of each agent in ``jacobians``.
        support: (S + 1, Σ nv) bool, the columns that move each slot's joint (none for the world slot).
        active: per agent whether it has a pass (an agent with nothing to place makes no call).
        live: whether the views follow the ``Data`` (:meth:`check` at construction).
    """

    def __init__(self, robots: Sequence, qs: Sequence[np.ndarray], vs: Sequence[np.ndarray], *,
                 joints: Sequence[Sequence[int]] | None = None, mass: Sequence[bool] | None = None,
                 frames: Sequence[Sequence[int]] | None = None, gravity: Sequence[bool] | None = None,
                 MK: np.ndarray | None = None, points: np.ndarray | None = None,
                 point_jacobians: np.ndarray | None = None, G: np.ndarray | None = None):
        self.robots = tuple(robots)
        self._qs, self._vs = list(qs), list(vs)
        N = len(self.robots)
        mass = [False] * N if mass is None else [bool(m) for m in mass]
        frames = [()] * N if frames is None else [tuple(int(f) for f in fs) for fs in frames]
        wanted = [set() for _ in range(N)] if joints is None else [{int(j) for j in js if j > 0} for js in joints]
        self.models = [rb.world_model() for rb in self.robots]
        gravity = [False] * N if gravity is None else [bool(g) for g in gravity]
        heavy = [[j for j in range(1, m.njoints) if m.inertias[j].mass > 0.0] for m in self.models]
        for i, fs in enumerate(frames):
            wanted[i].update(int(self.models[i].frames[f].parentJoint) for f in fs)
            wanted[i].discard(0)
        # an agent with nothing to place (no mass terms, frames or joints) gets no pass: its columns stay 0
        self.active = [bool(mass[i] or frames[i] or wanted[i] or gravity[i]) for i in range(N)]
        self._jobs: list = []
        self._views: list[dict | None] = []
        for i, rb in enumerate(self.robots):
            job, views = rb.world_pass(qs[i], vs[i], mass=mass[i]) if self.active[i] else (None, None)
            if job is not None:
                self._jobs.append(job)
            self._views.append(views)
        # g(q) per subtree where the pass leaves the subtrees' centres of mass, else per body (module docstring)
        subtree = [gravity[i] and views is not None and "lever" in views for i, views in enumerate(self._views)]
        for i in range(N):
            if gravity[i] and not subtree[i]:
                wanted[i].update(heavy[i])
        nvs = [m.nv for m in self.models]
        self.v_offsets = np.cumsum([0, *nvs]).astype(np.int64)
        n = max(nvs) if MK is None else MK.shape[2]
        self.MK = np.zeros((N, 2 * n, n)) if MK is None else MK
        P = sum(len(fs) for fs in frames)
        self.points = np.zeros((P, 3)) if points is None else points
        self.point_jacobians = np.zeros((P, 6, n)) if point_jacobians is None else point_jacobians
        self.G = np.zeros((N, n)) if G is None else G
        self._slot: dict[tuple[int, int], int] = {}
        slot_list: list[tuple[int, int]] = []
        for i in range(N):
            for j in sorted(wanted[i]):
                self._slot[(i, j)] = len(slot_list)
                slot_list.append((i, j))
        S = len(slot_list)
        self.world_slot = S
        self.rotations = np.zeros((S + 1, 3, 3))
        self.rotations[S] = np.eye(3)
        self.origins = np.zeros((S + 1, 3))
        self.jacobians = np.zeros((6, int(self.v_offsets[-1])))
        self.support = np.zeros((S + 1, int(self.v_offsets[-1])), dtype=bool)
        for s, (i, j) in enumerate(slot_list):
            self.support[s, self.v_offsets[i] : self.v_offsets[i + 1]] = _support(self.models[i], j)
        self._gravity = gravity
        self._agents = np.zeros((N, 7), dtype=np.int64)
        self._slots = np.zeros((S, 3), dtype=np.int64)
        self._slot_list, self._mass = slot_list, mass
        fr, ft, fsup = [], [], []
        self._frame_ids: list[tuple[int, int, int]] = []  # (row, agent, frame id)
        p = 0
        for i, fs in enumerate(frames):
            for f in fs:
                frame = self.models[i].frames[f]
                j = int(frame.parentJoint)
                fr.append((p, self.slot(i, j), i))  # a frame on the base: the world slot
                ft.append(np.array(frame.placement.translation))
                sup = np.zeros(n, dtype=np.int64)
                sup[: nvs[i]] = _support(self.models[i], j)
                fsup.append(sup)
                self._frame_ids.append((p, i, f))
                p += 1
        self._frames = np.array(fr, dtype=np.int64).reshape(-1, 3)
        self._frame_t = np.array(ft, dtype=float).reshape(-1, 3)
        self._frame_support = np.array(fsup, dtype=np.int64).reshape(-1, n)
        # g(q) = -Σ_c over the terms (a subtree or a body: mass m, world centre of mass p) of J_pᵀ m g_world
        gt: list[tuple[int, int, int]] = []
        gm: list[float] = []
        gl: list[np.ndarray] = []
        gw = np.zeros((N, 3))
        self._subtree_terms: list[tuple[int, int, int]] = []  # (term, agent, joint): their views in _view_list
        cols = []
        for i in range(N):
            if not gravity[i]:
                continue
            base = np.array(self.robots[i].model.gravity.linear)  # gravity in the base frame
            gw[i] = np.array(self.robots[i].base.rotation) @ base
            m, lo = self.models[i], self.v_offsets[i]
            if subtree[i]:
                for j, mj in enumerate(subtree_masses(m)):
                    if j == 0 or mj <= 0.0:
                        continue
                    self._subtree_terms.append((len(gt), i, j))
                    gt.append((-1, self.world_slot, i))  # its view is set by _view_list
                    gm.append(mj)
                    gl.append(np.zeros(3))
                    col = np.zeros(int(self.v_offsets[-1]), dtype=bool)
                    col[lo + m.joints[j].idx_v : lo + m.joints[j].idx_v + m.joints[j].nv] = True
                    cols.append(col)
                continue
            for j in heavy[i]:
                gt.append((-1, self._slot[(i, j)], i))
                gm.append(float(m.inertias[j].mass))
                gl.append(np.array(m.inertias[j].lever))
                cols.append(self.support[self._slot[(i, j)]])
        self._terms = np.array(gt, dtype=np.int64).reshape(-1, 3)
        self._term_mass = np.array(gm, dtype=float)
        self._term_lever = np.array(gl, dtype=float).reshape(-1, 3)
        self._term_columns = np.array(cols, dtype=bool).reshape(-1, int(self.v_offsets[-1]))
        self._gravity_world = gw
        self._list = self._view_list(self._views)
        self._args = (self._list, self._agents, self._slots, self._frames, self._frame_t, self._frame_support,
                      self._terms, self._term_mass, self._term_lever, self._gravity_world, self.rotations,
                      self.origins, self.jacobians, self.MK, self.points, self.point_jacobians, self._term_columns,
                      self.G)
        self._bind()
        self.live = True
        self.live = self.check()

    def _view_list(self, views: list[dict | None]):
        """The typed list of views :func:`gather` reads, and the index tables into it."""
        out = typed.List.empty_list(_VIEW)
        for i, vw in enumerate(views):
            if vw is None:
                self._agents[i] = (-1, -1, -1, self.v_offsets[i], 0, i, 0)
                continue
            self._agents[i, 6] = self._gravity[i]
            self._agents[i, 0] = len(out)
            out.append(vw["J"])
            if self._mass[i]:
                self._agents[i, 1] = len(out)
                out.append(vw["M"])
                self._agents[i, 2] = len(out)
                out.append(vw["dM"])
            else:
                self._agents[i, 1:3] = -1
            self._agents[i, 3], self._agents[i, 4], self._agents[i, 5] = self.v_offsets[i], vw["J"].shape[1], i
        for s, (i, j) in enumerate(self._slot_list):
            vi = views[i]
            if vi is None:  # a slot belongs to an agent with something to place: it has views
                raise ValueError(f"agent {i} has a joint slot but no kinematics pass")
            self._slots[s] = (len(out), len(out) + 1, i)
            out.append(vi["rotation"][j])
            out.append(vi["translation"][j])
        for t, i, j in self._subtree_terms:
            self._terms[t, 0] = len(out)
            out.append(views[i]["lever"][j])  # type: ignore[index]
        return out

    def _bind(self) -> None:
        """Bind :func:`gather`'s arguments once (one boxed object a call instead of 18 arguments)."""
        self._bound = bind(*self._args)
        self._gather = entry(gather_bound, self._bound)

    @property
    def bound(self):
        """:func:`gather`'s arguments (a :class:`fleet.mathematics.bound_call.Bound`), for a compiled caller
        that runs the copies itself right after :attr:`jobs` (only while :attr:`live`)."""
        return self._bound

    @property
    def jobs(self) -> tuple:
        """The pass's Pinocchio calls (one per active agent), without the copies."""
        return tuple(self._jobs)

    def slot(self, agent: int, joint: int) -> int:
        """The row of agent ``agent``'s joint ``joint`` in ``rotations``/``origins`` (joint 0: the world slot)."""
        return self.world_slot if joint == 0 else self._slot[(agent, int(joint))]

    def run(self) -> None:
        """The pass (one Pinocchio call per agent) and the one gather: refreshes every output."""
        for job in self._jobs:
            job()
        self.gather()

    def gather(self) -> None:
        """Only the copies (after the jobs of this evaluation)."""
        if not self.live:  # the views did not follow the Data: take them afresh (the pass runs again)
            self._list = self._view_list([rb.world_pass(q, v, mass=m)[1] if act else None for rb, q, v, m, act in
                                          zip(self.robots, self._qs, self._vs, self._mass, self.active, strict=True)])
            self._args = (self._list, *self._args[1:])
            self._bind()
        self._gather(self._bound)

    def check(self, rng: np.random.Generator | None = None) -> bool:
        """Whether the gathered arrays equal independent Pinocchio calls (to 1e-12) at two configurations.

        The agents' q, q̇ arrays get the neutral configuration, then random ones (their values are
        restored afterwards). Not the buffers' current values: before a first measurement they hold
        zeros, which is no configuration for (cos, sin) joints (there RNEA and CRBA disagree).
        """
        rng = rng or np.random.default_rng(0)
        ok = True
        saved = [(q.copy(), v.copy()) for q, v in zip(self._qs, self._vs, strict=True)]
        try:
            for trial in range(2):
                for q, v, m in zip(self._qs, self._vs, self.models, strict=True):
                    if trial:
                        q[...] = pin.randomConfiguration(m, -np.pi * np.ones(m.nq), np.pi * np.ones(m.nq))
                        v[...] = rng.standard_normal(m.nv)
                    else:
                        q[...], v[...] = pin.neutral(m), 0.0
                self.run()
                ok &= self._matches()
        finally:
            for (q0, v0), q, v in zip(saved, self._qs, self._vs, strict=True):
                q[...], v[...] = q0, v0
            self.run()
        return bool(ok)

    def _matches(self) -> bool:
        """The outputs against fresh calls on a ``Data`` of their own (:meth:`check`)."""
        ok = True
        n = self.MK.shape[2]
        lwa = pin.LOCAL_WORLD_ALIGNED
        for i, (q, v, m) in enumerate(zip(self._qs, self._vs, self.models, strict=True)):
            if not self.active[i]:
                continue
            d = m.createData()
            pin.computeJointJacobians(m, d, q)
            ok &= _close(self.jacobians[:, self.v_offsets[i] : self.v_offsets[i + 1]], d.J)
            for (a, j), s in self._slot.items():
                if a == i:
                    ok &= _close(self.rotations[s], d.oMi[j].rotation) and _close(self.origins[s], d.oMi[j].translation)
            for p, a, f in self._frame_ids:
                if a == i:
                    k = m.nv
                    ok &= _close(self.points[p], pin.updateFramePlacement(m, d, f).translation)
                    ok &= _close(self.point_jacobians[p, :, :k], pin.getFrameJacobian(m, d, f, lwa))
            if self._gravity[i]:
                ok &= _close(self.G[i, : m.nv], self.robots[i].gravity(q))
            if self._mass[i]:
                k = m.nv
                rb = self.robots[i]
                ok &= _close(self.MK[i, :k, :k], rb.mass_matrix(q))
                ok &= _close(self.MK[i, n : n + k, :k], rb.mass_matrix_jacobian(q, v))
        return bool(ok)


def subtree_masses(model: pin.Model) -> np.ndarray:
    """(njoints,) [kg] the mass of the subtree of each joint (its body and all below): constant in q."""
    out = np.array([model.inertias[j].mass for j in range(model.njoints)], dtype=float)
    for j in range(model.njoints - 1, 0, -1):  # a parent's id is below its children's
        out[model.parents[j]] += out[j]
    return out


def _close(a: np.ndarray, b) -> bool:
    """Equal up to rounding (1e-12 of the larger entry, at least 1e-12), and finite."""
    b = np.asarray(b)
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    return bool(np.all(np.isfinite(a))) and float(np.max(np.abs(a - b), initial=0.0)) <= 1e-12 * scale

r"""The robot's unchecked fast paths: closures over the caller's buffers, for the plant and the controller.

:class:`FastPaths` is a mixin of :class:`fleet.robot.Robot`. Each ``*_job`` method
returns a callable that reads q, q̇ (and τ) from arrays the *caller* owns, at call
time, makes the Pinocchio calls on the robot's own models and ``Data``, and copies
the results (``np.copyto`` from Pinocchio's documented ``Data`` attributes and
return values) into output arrays the caller owns. Nothing returned aliases a
``Data`` buffer, and no argument is validated: q (nq,), v and τ (nv,), float64,
C-contiguous. ``tests/test_fastpath.py`` checks every job against the public,
checked methods of :class:`~fleet.robot.Robot`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pinocchio as pin


class FastPaths:
    """Closure builders and structural facts used by the simulator's and controller's hot loops."""

    _model: pin.Model
    _data: pin.Data
    _model0: pin.Model
    _data0: pin.Data

    # --------------------------------------------------------- structure
    @property
    def constant_mass(self) -> bool:
        """M(q) is constant by the structure of the model (every joint prismatic): then C = 0."""
        return self._constant_mass()  # type: ignore[attr-defined]

    @property
    def gravity_free(self) -> bool:
        """g(q) ≡ 0 by the structure of the model (prismatic joints orthogonal to gravity)."""
        return self._gravity_free()  # type: ignore[attr-defined]

    def shares_dynamics(self, other) -> bool:
        """The same Pinocchio model (joints, inertias, armature, gravity in the base frame): one batched call."""
        return self._shares_dynamics(other)  # type: ignore[attr-defined]

    def dynamics_model(self) -> pin.Model:
        """The model for batched calls (``pin.ModelPool`` copies it). Do not mutate."""
        return self._model

    # -------------------------------------------------------------- jobs
    def forward_dynamics_job(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, out: np.ndarray) -> Callable:
        """A callable writing q̈ = aba(q, q̇, τ) into ``out`` (nv,)."""
        model, data, aba, copyto = self._model, self._data, pin.aba, np.copyto

        def job() -> None:
            copyto(out, aba(model, data, q, v, tau))

        return job

    def points_job(self, q: np.ndarray, frames: Sequence[tuple[int, np.ndarray]]) -> Callable:
        """A callable writing the world position of each frame id into its (3,) output."""
        model, data = self._world_zero_gravity()  # type: ignore[attr-defined]
        fk, place, copyto = pin.forwardKinematics, pin.updateFramePlacement, np.copyto
        frames = list(frames)

        def job() -> None:
            fk(model, data, q)
            for f, p_out in frames:
                copyto(p_out, place(model, data, f).translation)

        return job

    def terms_job(
        self,
        q: np.ndarray,
        v: np.ndarray,
        *,
        mass: tuple[np.ndarray, np.ndarray] | None = None,
        M: np.ndarray | None = None,
        nle: np.ndarray | None = None,
        gravity: np.ndarray | None = None,
        frames: Sequence[tuple[int, np.ndarray, np.ndarray]] = (),
    ) -> Callable:
        r"""A callable for the model terms a controller needs at the measured (q, q̇).

        Args:
            mass: ``(M_out, K_out)`` (nv, nv): M(q) and :math:`\partial(M(q)\dot q)/\partial q`, from one
                ``computeRNEADerivatives`` of the zero-gravity model at zero velocity and
                acceleration q̇ (there rnea(q, 0, q̇) = M(q) q̇).
            M: M_out (nv, nv) from ``crba`` (when ``mass`` is not asked).
            nle: nle_out (nv,) for C(q, q̇) q̇ + g(q).
            gravity: g_out (nv,) for g(q).
            frames: ``(frame id, p_out (3,), J_out (6, nv))``: the world position and the world-aligned
                Jacobian (linear rows first) of each frame, base placement included. After ``mass`` the
                kinematics its RNEA pass left are reused (both on the model with the base built in).
        """
        model, data = self._model, self._data
        model0w, data0w = self._world_zero_gravity()  # type: ignore[attr-defined]
        # (cos, sin) joints (nq ≠ nv): mass terms from the base-frame model (see Robot.mass_matrix_jacobian)
        nq_eq_nv = model.nq == model.nv
        dyn, dyn_data = (model0w, data0w) if nq_eq_nv else (self._model0, self._data0)
        kin_from_rnea = mass is not None and nq_eq_nv
        zero = np.zeros(model.nv)
        rnead, crba, nle_call, grav = pin.computeRNEADerivatives, pin.crba, pin.nonLinearEffects, \
            pin.computeGeneralizedGravity
        joint_J, get_J, place, lwa = pin.computeJointJacobians, pin.getFrameJacobian, pin.updateFramePlacement, \
            pin.LOCAL_WORLD_ALIGNED
        copyto = np.copyto
        M_out, K_out = mass if mass is not None else (None, None)
        frames = list(frames)

        def job() -> None:
            if M_out is not None and K_out is not None:
                dq, _, Mq = rnead(dyn, dyn_data, q, zero, v)  # aliases of dyn_data: copied at once
                copyto(K_out, dq)
                copyto(M_out, Mq)
            elif M is not None:
                copyto(M, crba(model, data, q))
            if frames:
                if not kin_from_rnea:
                    joint_J(model0w, data0w, q)
                for f, p_out, J_out in frames:
                    copyto(J_out, get_J(model0w, data0w, f, lwa))
                    copyto(p_out, place(model0w, data0w, f).translation)
            if nle is not None:
                copyto(nle, nle_call(model, data, q, v))
            if gravity is not None:
                copyto(gravity, grav(model, data, q))

        return job

    def world_pass(self, q: np.ndarray, v: np.ndarray, *, mass: bool) -> tuple[Callable, dict]:
        r"""The one kinematics pass of an evaluation at the caller's (q, q̇), and the ``Data`` members it refreshes.

        ``mass``: one ``computeRNEADerivatives`` of the zero-gravity model at zero velocity and acceleration
        q̇ (M(q), :math:`\partial(M(q)\dot q)/\partial q`, and the forward kinematics with the joint
        Jacobians on the way); else one ``computeJointJacobians``. Both on the model with the base built in,
        so that the joint placements ``oMi`` and the joint Jacobians ``J`` (6, nv: column k the world twist
        (v_O, ω) of joint k's unit motion, v_O at the world origin) are world quantities. For (cos, sin)
        joints (nq ≠ nv) the mass terms come from the base-frame model and the kinematics from a
        ``computeJointJacobians`` of the world model.

        Returns ``(job, views)``: ``views`` holds numpy views of the ``Data`` members the job overwrites in
        place — ``"J"`` (6, nv), ``"M"`` and ``"dM"`` (nv, nv, with ``mass``), ``"rotation"`` and
        ``"translation"`` (per joint 0..njoints-1: (3, 3) and (3, 1)), and where the pass is the world
        model's RNEA derivatives (``mass``, nq = nv) ``"lever"`` (per joint: (3, 1), the world centre of mass
        :math:`c_j` of the subtree of joint j, from the composite inertias ``oYcrb`` that pass leaves;
        their masses are constant, ``subtree_masses``). They are for
        :class:`fleet.robot.world_kinematics.FleetKinematics` only, which copies them out right after
        the job and checks when it is built that they follow the ``Data``; nothing else may keep them.
        """
        model0w, data0w = self._world_zero_gravity()  # type: ignore[attr-defined]
        nq_eq_nv = model0w.nq == model0w.nv
        zero = np.zeros(model0w.nv)
        rnead, joint_J = pin.computeRNEADerivatives, pin.computeJointJacobians
        if mass and nq_eq_nv:
            def job() -> None:
                rnead(model0w, data0w, q, zero, v)
        elif mass:
            model0, data0 = self._model0, self._data0

            def job() -> None:
                rnead(model0, data0, q, zero, v)
                joint_J(model0w, data0w, q)
        else:
            def job() -> None:
                joint_J(model0w, data0w, q)
        job()  # sizes every member before the views are taken
        views: dict = {
            "J": data0w.J,
            "rotation": [data0w.oMi[j].rotation for j in range(model0w.njoints)],
            "translation": [data0w.oMi[j].translation[:, None] for j in range(model0w.njoints)],
        }
        if mass:
            mdata = data0w if nq_eq_nv else self._data0
            views["M"], views["dM"] = mdata.M, mdata.dtau_dq
            if nq_eq_nv:
                views["lever"] = [data0w.oYcrb[j].lever[:, None] for j in range(model0w.njoints)]
        return job, views

    def world_model(self) -> pin.Model:
        """The zero-gravity model with the base built into its root joints (world placements and Jacobians).
        Do not mutate."""
        return self._world_zero_gravity()[0]  # type: ignore[attr-defined]

    def point_jacobian(self, q: np.ndarray, fid: int) -> tuple[np.ndarray, np.ndarray]:
        """(world position (3,), world-aligned linear Jacobian (3, nv)) of frame id ``fid`` (unchecked q)."""
        J = pin.computeFrameJacobian(self._model, self._data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        p = pin.updateFramePlacement(self._model, self._data, fid).translation
        R, t = self._R, self._p  # type: ignore[attr-defined]
        return R @ p + t, R @ J[:3]

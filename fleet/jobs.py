r"""The simulator's Pinocchio calls, as closures over persistent buffers.

Each builder returns a callable that reads its robot's q, q̇ (and τ) from
arrays the caller owns, at call time, and writes copies of Pinocchio's results
into output arrays the caller owns: nothing returned aliases Pinocchio's Data
(:mod:`fleet.pinviews` is the one place that reads a Data in place). They skip
every check of the public :class:`fleet.robot.Robot` methods, whose results
they equal (``tests/test_fastpath.py``), and are what
:class:`fleet.stacked.StackedLoop` calls in every evaluation.
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin


def pre_job(robot, q, v, *, mass=None, mv=None, frames=None, gravity=None, nle=None, nle_zero_gravity=False):
    """One callable for the calls an evaluation needs before the torques, reading q, v at call time.

    Args:
        q, v: input arrays (nq,), (nv,) owned by the caller.
        mass: ``(K_out, M_out)`` (nv, nv) each: ∂(M(q)v)/∂q and M(q), from one
            RNEA-derivatives call of the zero-gravity model (at zero velocity
            with acceleration v).
        mv: mv_out (nv,) for M(q) v as that call's RNEA computes it (with ``mass``).
        frames: ``(fids, P_out, J_out)``: frame ids, and per frame an array (3,)
            for the *world* position and (6, nv) for the world-aligned (linear
            first, then angular)
            Jacobian. After ``mass`` the placements and joint Jacobians its forward
            kinematics left are reused (both come from the model of
            :meth:`_world_zero_gravity`; for nq ≠ nv the mass terms come from the
            base-frame model and the frames from a kinematics call of their own).
        gravity: g_out (nv,) for g(q).
        nle: nle_out (nv,) for C(q, v) v + g(q) (without g if ``nle_zero_gravity``).

    Outputs are filled with copies; nothing returned aliases Pinocchio's data.
    """
    model, data, zero = robot._model, robot._data, robot._zero_v
    model0, data0 = robot._world_zero_gravity()
    # (cos, sin) pairs of joints with nq ≠ nv may be unnormalised; the dynamics of such
    # non-orthonormal "rotations" depend on the frame they are computed in, so their
    # mass terms come from the base-frame model, as in Robot.mass_matrix_jacobian
    dyn_model, dyn_data = (model0, data0) if robot.nq == robot.nv else (robot._model0, robot._data0)
    reuse = mass is not None and robot.nq == robot.nv  # frames from the mass terms' kinematics
    rnead, lwa = pin.computeRNEADerivatives, pin.LOCAL_WORLD_ALIGNED
    get_J, frame_J, joint_J, place = (
        pin.getFrameJacobian, pin.computeFrameJacobian, pin.computeJointJacobians, pin.updateFramePlacement
    )
    grav, nle_call = pin.computeGeneralizedGravity, pin.nonLinearEffects
    K_out, M_out = mass if mass is not None else (None, None)
    frame_list = list(zip(*frames, strict=True)) if frames is not None else []
    single = len(frame_list) == 1 and not reuse  # the Jacobian along the frame's support only
    f0, p0, J0 = frame_list[0] if single else (None, None, None)
    nle_model, nle_data = (robot._model0, robot._data0) if nle_zero_gravity else (model, data)

    def job():
        if K_out is not None:
            dq, _, M = rnead(dyn_model, dyn_data, q, zero, v)
            K_out[...] = dq
            M_out[...] = M
            if mv is not None:
                mv[...] = dyn_data.tau
        if single:
            J0[...] = frame_J(model0, data0, q, f0, lwa)
            p0[...] = place(model0, data0, f0).translation
        elif frame_list:
            if not reuse:
                joint_J(model0, data0, q)
            for f, p, J in frame_list:
                J[...] = get_J(model0, data0, f, lwa)
                p[...] = place(model0, data0, f).translation
        if gravity is not None:
            gravity[...] = grav(model, data, q)
        if nle is not None:
            nle[...] = nle_call(nle_model, nle_data, q, v)

    return job

def points_job(robot, q, fids, P_out):
    """A callable writing world positions of frames into ``P_out[k]`` (3,)."""
    model, data = robot._world_zero_gravity()
    fk, place = pin.forwardKinematics, pin.updateFramePlacement
    frames = list(zip(fids, P_out, strict=True))

    def job():
        fk(model, data, q)
        for f, p in frames:
            p[...] = place(model, data, f).translation

    return job

def crba_job(robot, q, M_out):
    """A callable writing M(q) (symmetric, as :meth:`mass_matrix`) into M_out."""
    model, data, crba = robot._model, robot._data, pin.crba

    def job():
        M_out[...] = crba(model, data, q)

    return job

def gravity_job(robot, q, g_out):
    """A callable writing g(q) into g_out (nv,)."""
    model, data, grav = robot._model, robot._data, pin.computeGeneralizedGravity

    def job():
        g_out[...] = grav(model, data, q)

    return job

def aba_job(robot, q, v, tau, a_out, *, zero_gravity: bool = False):
    """A callable writing aba(q, v, tau) into a_out (nv,) (of the zero-gravity model if asked)."""
    model, data = (robot._model0, robot._data0) if zero_gravity else (robot._model, robot._data)
    aba = pin.aba

    def job():
        a_out[...] = aba(model, data, q, v, tau)

    return job


#: OpenMP threads of ``AbaBatch``. Two threads halve its cost for 1024 point
#: masses on an idle 2-core machine (0.38 -> 0.20 µs per robot, pin 4.1.0) but
#: multiply it by ten or more as soon as another process keeps the second core
#: busy (each call then waits for a time slice), so one thread is the default.
ABA_THREADS = 1


class AbaBatch:
    r"""Forward dynamics of n robots that share one model, in one ``pin.abaInParallel``.

    ``Q``, ``V``, ``T``, ``A`` are C-contiguous arrays of shape (n, nq)/(n, nv)
    owned by the caller: each call reads Q, V, T and writes
    :math:`A_i = \mathrm{aba}(Q_i, V_i, T_i)` into A. Measured (development
    machine, µs per robot, loop of ``pin.aba`` vs one batched call): point mass
    1.1 vs 0.5 (4 robots), UR5 2.4 vs 1.6 (4 robots).
    """

    def __init__(self, model: pin.Model, Q: np.ndarray, V: np.ndarray, T: np.ndarray, A: np.ndarray):
        self.threads = max(1, min(ABA_THREADS, os.cpu_count() or 1, Q.shape[0]))
        self._pool = pin.ModelPool(model, self.threads)
        self._args = (Q.T, V.T, T.T, A.T)  # (nq, n) Fortran-ordered views: no copies

    def __call__(self) -> None:
        pin.abaInParallel(self.threads, self._pool, *self._args)

    @staticmethod
    def works(model: pin.Model, n: int) -> bool:
        """Whether the batched call writes through views of this layout (checked once)."""
        rng = np.random.default_rng(0)
        Q = np.array([pin.randomConfiguration(model) for _ in range(n)])
        V, T = rng.normal(size=(n, model.nv)), rng.normal(size=(n, model.nv))
        A = np.zeros((n, model.nv))
        AbaBatch(model, Q, V, T, A)()
        data = model.createData()
        want = np.array([pin.aba(model, data, Q[i], V[i], T[i]) for i in range(n)])
        return bool(np.allclose(A, want, rtol=1e-12, atol=1e-12 * (1.0 + np.abs(want).max())))

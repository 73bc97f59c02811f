r"""The plant's forward dynamics, as closures over persistent buffers.

Each builder returns a callable that reads its robot's q, q̇ and τ from arrays
the caller owns, at call time, and writes a copy of Pinocchio's result into an
output array the caller owns: nothing returned aliases Pinocchio's Data. They
skip every check of the public :class:`fleet.robot.robot.Robot` methods, whose
results they equal (``tests/test_fastpath.py``), and are what
:class:`fleet.plant.plant.Plant` calls in every evaluation. (The controller's calls
are in :mod:`fleet.controller.law`.)
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin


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

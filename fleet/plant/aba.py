r"""Batched forward dynamics of robots that share one model: :class:`AbaBatch`.

One agent's forward dynamics is :meth:`fleet.robot.Robot.forward_dynamics_job`;
runs of agents with the same model get one ``pin.abaInParallel`` call instead
(:class:`fleet.plant.Plant` decides which).
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin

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

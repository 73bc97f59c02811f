r"""The agents' layout: how per-agent vectors of different sizes sit in the fleet's stacked arrays.

Computed once per fleet (:meth:`Layout.build`) and read by the controller, the plant and the
closed loop; nothing else recomputes slices, padding or point owners.

- flat vectors: q = [q_1..q_N] (Σ nq_i,), q̇, τ, d̂ = [·_1..·_N] (Σ nv_i,), agent i at
  ``q_slices[i]`` / ``v_slices[i]``;
- rows: (N, n) arrays with n = max_i nv_i, agent i in row i, entries ``nv_i:`` zero-padded;
  ``flat_index`` (Σ nv,) is the position of each flat entry in the raveled rows
  (``rows.reshape(-1)[flat_index]`` is the flat vector);
- avoidance points: (P, m), agent i's points ``point_index[i]:point_index[i+1]``, their owners
  ``point_owner`` (P,); in joint space one point per agent (x_i = q_i), in task space the tracked
  frame followed by the extra frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def _readonly_int(a) -> np.ndarray:
    out = np.array(a, dtype=np.int64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Layout:
    """Sizes, slices and index maps of a fleet's stacked arrays (read-only; see the module docstring).

    Attributes:
        N: number of agents.
        n: row width max_i nv_i.
        nq, nv: per agent nq_i, nv_i (tuples of ints).
        nq_total, nv_total: Σ nq_i, Σ nv_i.
        q_slices, v_slices: agent i's slice of a flat q (Σ nq,) or q̇ (Σ nv,) vector.
        flat_index: (Σ nv,) positions of the flat entries in the raveled (N, n) rows.
        uniform: every agent has nq_i = nv_i = n (rows are the flat vectors, no padding).
        euclidean: every agent has nq_i = nv_i (no (cos, sin) joints).
        point_owner: (P,) agent of each avoidance point.
        point_index: (N + 1,) start of each agent's points; ``point_index[:-1]`` the tracked points.
    """

    N: int
    n: int
    nq: tuple[int, ...]
    nv: tuple[int, ...]
    nq_total: int
    nv_total: int
    q_slices: tuple[slice, ...]
    v_slices: tuple[slice, ...]
    flat_index: np.ndarray
    uniform: bool
    euclidean: bool
    point_owner: np.ndarray
    point_index: np.ndarray

    @classmethod
    def build(cls, nq: Sequence[int], nv: Sequence[int], points: Sequence[int]) -> Layout:
        """The layout of agents with these nq_i, nv_i and numbers of avoidance points."""
        nq, nv, points = tuple(int(k) for k in nq), tuple(int(k) for k in nv), tuple(int(k) for k in points)
        N, n = len(nv), max(nv)
        qo, vo = np.cumsum([0, *nq]), np.cumsum([0, *nv])
        return cls(
            N=N, n=n, nq=nq, nv=nv, nq_total=int(qo[-1]), nv_total=int(vo[-1]),
            q_slices=tuple(slice(int(qo[i]), int(qo[i + 1])) for i in range(N)),
            v_slices=tuple(slice(int(vo[i]), int(vo[i + 1])) for i in range(N)),
            flat_index=_readonly_int(np.concatenate([i * n + np.arange(k) for i, k in enumerate(nv)])),
            uniform=all(k == n for k in nv) and nq == nv,
            euclidean=nq == nv,
            point_owner=_readonly_int([i for i, k in enumerate(points) for _ in range(k)]),
            point_index=_readonly_int(np.cumsum([0, *points])),
        )

    @property
    def P(self) -> int:
        """Number of avoidance points."""
        return len(self.point_owner)

    def rows(self, A: np.ndarray) -> list[np.ndarray]:
        """Per agent its (nv_i,) part of (N, n) rows, copied once (the caller owns the arrays)."""
        B = A.copy()
        return list(B) if self.uniform else [B[i, :k] for i, k in enumerate(self.nv)]

    def flatten(self, A: np.ndarray) -> np.ndarray:
        """The flat (Σ nv,) vector of (N, n) rows (a copy)."""
        return A.reshape(-1).copy() if self.uniform else A.reshape(-1)[self.flat_index]

    def split_v(self, x: np.ndarray) -> list[np.ndarray]:
        """Per-agent views of a flat (Σ nv,) vector."""
        return [x[s] for s in self.v_slices]

    def split_q(self, x: np.ndarray) -> list[np.ndarray]:
        """Per-agent views of a flat (Σ nq,) vector."""
        return [x[s] for s in self.q_slices]

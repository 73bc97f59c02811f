r"""The undirected communication graph of a fleet and its connection matrix.

Agent ``i`` talks to its neighbours :math:`\mathcal N_i`; agent 0 (the paper's
agent 1) is the master. The closed loop (15) of the paper involves the
connection matrix :math:`S` defined by :math:`E = S X`, where
:math:`X = [x_1; \dots; x_N]` stacks the formation coordinates (each of size
``m``) and :math:`E = [x_1;\ x_i - x_j \text{ for every edge } (i, j)]`.
With the incidence matrix :math:`B` (one row :math:`e_i^T - e_j^T` per edge),

.. math::  S = \begin{bmatrix} e_1^T \\ B \end{bmatrix} \otimes I_m, \qquad
           S^T S = (e_1 e_1^T + \mathcal L) \otimes I_m,

with :math:`\mathcal L = B^T B` the graph Laplacian. :math:`S^T S \succ 0`
(:math:`S` has full column rank) exactly when the graph is connected, which is
why a disconnected graph is rejected (:meth:`CommunicationGraph.check_connected`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.sparse import coo_array
from scipy.sparse.csgraph import connected_components

from ..arrays import readonly
from ..errors import GraphError

TOPOLOGIES = ("path", "ring", "star", "complete")


def _topology_edges(n: int, topology: str) -> list[tuple[int, int]]:
    """Index pairs of a named topology on ``n`` agents (master = 0)."""
    if topology == "path":
        return [(i, i + 1) for i in range(n - 1)]
    if topology == "ring":
        return [(i, (i + 1) % n) for i in range(n)] if n > 2 else _topology_edges(n, "path")
    if topology == "star":
        return [(0, j) for j in range(1, n)]
    if topology == "complete":
        return [(i, j) for i in range(n) for j in range(i + 1, n)]
    raise GraphError(
        f"unknown graph topology {topology!r}; valid topologies: {', '.join(TOPOLOGIES)} "
        "(or give the edges explicitly as pairs of agent names)"
    )


@dataclass(frozen=True)
class CommunicationGraph:
    """An undirected graph over named agents; index 0 is the master.

    Build it with :meth:`from_topology` or :meth:`from_edges`. The constructor
    normalises ``edges`` to sorted pairs ``(i, j)`` with ``i < j`` and merges
    duplicates; it does not require connectivity (see :meth:`check_connected`).

    Attributes:
        names: agent names, unique, ``names[0]`` is the master.
        edges: undirected edges as index pairs ``(i, j)``, ``i < j``, sorted.
    """

    names: tuple[str, ...]
    edges: tuple[tuple[int, int], ...] = ()

    def __post_init__(self) -> None:
        names = tuple(self.names)
        if not names:
            raise GraphError("a communication graph needs at least one agent (the master)")
        if not all(isinstance(s, str) and s for s in names):
            raise GraphError(f"agent names must be non-empty strings, got {list(names)!r}")
        if len(set(names)) != len(names):
            dup = sorted({s for s in names if names.count(s) > 1})
            raise GraphError(f"agent names must be unique; repeated: {', '.join(dup)}")
        n, edges = len(names), set()
        for e in self.edges:
            i, j = (int(k) for k in e)
            if not (0 <= i < n and 0 <= j < n):
                raise GraphError(f"edge {tuple(e)!r} refers to an agent index outside 0..{n - 1}")
            if i == j:
                raise GraphError(
                    f"self-loop on agent {names[i]!r}; an edge must join two different agents"
                )
            edges.add((min(i, j), max(i, j)))
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "edges", tuple(sorted(edges)))

    @classmethod
    def from_topology(cls, names: Sequence[str], topology: str) -> CommunicationGraph:
        """A named topology in the order of ``names``.

        Args:
            names: agent names, master first.
            topology: ``"path"`` (0~1~2~...), ``"ring"`` (path plus (N-1)~0),
                ``"star"`` (master at the centre) or ``"complete"``.

        Raises:
            GraphError: unknown topology (the message lists the valid ones).
        """
        names = tuple(names)
        return cls(names, tuple(_topology_edges(len(names), str(topology))))

    @classmethod
    def from_edges(
        cls, names: Sequence[str], edges: Iterable[Sequence[str | int]]
    ) -> CommunicationGraph:
        """A graph from edges given as pairs of agent names or of indices.

        ``(a, b)`` and ``(b, a)`` are the same edge and are merged.

        Raises:
            GraphError: unknown name or index (the message lists the names), a
                self-loop, or a pair that is not two endpoints.
        """
        names = tuple(names)
        index = {s: k for k, s in enumerate(names)}

        def resolve(v: str | int) -> int:
            if isinstance(v, str) and v in index:
                return index[v]
            if isinstance(v, int | np.integer) and not isinstance(v, bool) and 0 <= v < len(names):
                return int(v)
            raise GraphError(
                f"edge endpoint {v!r} is not an agent; known agents: {', '.join(names)} "
                f"(or indices 0..{len(names) - 1})"
            )

        pairs = []
        for e in edges:
            if isinstance(e, str) or len(e) != 2:
                raise GraphError(f"an edge is a pair of agent names, got {e!r}")
            pairs.append((resolve(e[0]), resolve(e[1])))
        return cls(names, tuple(pairs))

    @property
    def size(self) -> int:
        """Number of agents N."""
        return len(self.names)

    @cached_property
    def _neighbors(self) -> tuple[tuple[int, ...], ...]:
        nbrs: list[list[int]] = [[] for _ in self.names]
        for i, j in self.edges:
            nbrs[i].append(j)
            nbrs[j].append(i)
        return tuple(tuple(sorted(v)) for v in nbrs)

    def neighbors(self, i: int) -> tuple[int, ...]:
        """Indices of the neighbours :math:`\\mathcal N_i` of agent ``i``, sorted."""
        return self._neighbors[i]

    @cached_property
    def _adjacency(self) -> np.ndarray:
        a = np.zeros((self.size, self.size))
        if self.edges:
            i, j = np.array(self.edges).T
            a[i, j] = a[j, i] = 1.0
        return readonly(a, copy=False)

    def adjacency(self) -> np.ndarray:
        """Adjacency matrix A, shape (N, N), 0/1, symmetric, zero diagonal (read-only)."""
        return self._adjacency

    @cached_property
    def _laplacian(self) -> np.ndarray:
        a = self._adjacency
        return readonly(np.diag(a.sum(axis=1)) - a, copy=False)

    def laplacian(self) -> np.ndarray:
        """Graph Laplacian :math:`\\mathcal L = D - A`, shape (N, N) (read-only).

        :math:`(\\mathcal L X)_i = \\sum_{j \\in \\mathcal N_i} (x_i - x_j)`, the
        consensus term of the control law (14).
        """
        return self._laplacian

    def incidence_matrix(self) -> np.ndarray:
        """Incidence matrix B, shape (|E|, N): row k is :math:`e_i^T - e_j^T` for edge k = (i, j).

        :math:`B^T B = \\mathcal L`.
        """
        b = np.zeros((len(self.edges), self.size))
        if self.edges:
            i, j = np.array(self.edges).T
            rows = np.arange(len(self.edges))
            b[rows, i], b[rows, j] = 1.0, -1.0
        return b

    def connection_matrix(self, m: int) -> np.ndarray:
        """Connection matrix S of the paper's Section II-E, with :math:`E = S X`.

        Args:
            m: size of each agent's formation coordinate x_i (e.g. 2 or 3 [m]).

        Returns:
            S of shape ((1 + |E|) m, N m): block row 0 selects x_1 (the master),
            block row 1 + k gives :math:`x_i - x_j` for edge k = (i, j), i < j.
        """
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 1:
            raise GraphError(f"coordinate size m must be a positive integer, got {m!r}")
        top = np.zeros((1, self.size))
        top[0, 0] = 1.0
        return np.kron(np.vstack([top, self.incidence_matrix()]), np.eye(int(m)))

    def connection_gram(self) -> np.ndarray:
        """:math:`S^T S = e_1 e_1^T + \\mathcal L` for m = 1, shape (N, N), without building S.

        S itself has shape (1 + |E|, N): for a complete graph of 2000 agents that is
        16 GB, where :math:`S^T S` takes 32 MB. For m > 1, :math:`S^T S` is this ⊗ I_m.
        """
        gram = np.array(self._laplacian)
        gram[0, 0] += 1.0
        return gram

    def pair_mask(self) -> np.ndarray:
        """Boolean (N, N) mask, True for neighbour pairs (the 'neighbors' avoidance option)."""
        return self._adjacency > 0

    @cached_property
    def _components(self) -> tuple[tuple[int, ...], ...]:
        n = self.size
        e = np.array(self.edges, dtype=int).reshape(-1, 2)
        graph = coo_array((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        _, labels = connected_components(graph, directed=False)
        groups: dict[int, list[int]] = {}
        for k, lab in enumerate(labels.tolist()):  # k increasing: master's group first
            groups.setdefault(lab, []).append(k)
        return tuple(tuple(g) for g in groups.values())

    def components(self) -> list[list[str]]:
        """Connected components as lists of names; the master's first, then by first index."""
        return [[self.names[k] for k in comp] for comp in self._components]

    @property
    def is_connected(self) -> bool:
        """True when every agent can be reached from the master."""
        return len(self._components) == 1

    def check_connected(self) -> None:
        """Raise unless the graph is connected (needed for :math:`S^T S \\succ 0`).

        Raises:
            GraphError: naming the components and an edge that would join the
                first two, e.g. ``communication graph is disconnected: components
                {a1, a2} | {a3}; add an edge joining them (e.g. a2~a3)``.
        """
        comps = self._components
        if len(comps) == 1:
            return
        listed = " | ".join("{" + ", ".join(self.names[k] for k in c) + "}" for c in comps)
        a, b = self.names[comps[0][-1]], self.names[comps[1][0]]
        what = "an edge joining them" if len(comps) == 2 else "edges joining them"
        raise GraphError(
            f"communication graph is disconnected: components {listed}; add {what} (e.g. {a}~{b})"
        )

"""Communication graph: topologies, Laplacian, connectivity and the connection matrix S."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.errors import GraphError
from fleet.mathematics.graph import TOPOLOGIES, CommunicationGraph

NAMES = ("a1", "a2", "a3", "a4", "a5")


def random_graph(rng: np.random.Generator, n: int, p: float) -> CommunicationGraph:
    """Erdos-Renyi graph G(n, p) on agents a1..an."""
    names = [f"a{k + 1}" for k in range(n)]
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < p]
    return CommunicationGraph.from_edges(names, pairs)


def test_topologies_have_the_right_edges():
    g = {t: CommunicationGraph.from_topology(NAMES, t) for t in TOPOLOGIES}
    assert g["path"].edges == ((0, 1), (1, 2), (2, 3), (3, 4))
    assert g["ring"].edges == ((0, 1), (0, 4), (1, 2), (2, 3), (3, 4))
    assert g["star"].edges == ((0, 1), (0, 2), (0, 3), (0, 4))
    assert len(g["complete"].edges) == 10
    assert g["star"].neighbors(0) == (1, 2, 3, 4) and g["star"].neighbors(3) == (0,)
    assert g["path"].neighbors(2) == (1, 3)
    assert all(gr.is_connected for gr in g.values())
    # small rings do not duplicate edges
    assert CommunicationGraph.from_topology(NAMES[:2], "ring").edges == ((0, 1),)
    assert CommunicationGraph.from_topology(NAMES[:1], "ring").edges == ()


def test_unknown_topology_lists_the_valid_ones():
    with pytest.raises(GraphError, match="path, ring, star, complete"):
        CommunicationGraph.from_topology(NAMES, "tree")


def test_from_edges_normalises_and_merges():
    g = CommunicationGraph.from_edges(NAMES[:3], [("a3", "a2"), ("a2", "a3"), (0, "a2")])
    assert g.edges == ((0, 1), (1, 2))
    assert g == CommunicationGraph.from_topology(NAMES[:3], "path")


@pytest.mark.parametrize(
    ("edges", "message"),
    [
        ([("a1", "b7")], r"'b7' is not an agent; known agents: a1, a2, a3"),
        ([(0, 9)], r"9 is not an agent"),
        ([("a2", "a2")], r"self-loop on agent 'a2'"),
        ([("a1", "a2", "a3")], r"pair of agent names"),
    ],
)
def test_from_edges_rejects_bad_edges(edges, message):
    with pytest.raises(GraphError, match=message):
        CommunicationGraph.from_edges(NAMES[:3], edges)


def test_names_must_be_unique():
    with pytest.raises(GraphError, match="repeated: a1"):
        CommunicationGraph(("a1", "a2", "a1"))


def test_laplacian_and_adjacency(rng):
    for _ in range(20):
        g = random_graph(rng, int(rng.integers(1, 9)), 0.4)
        a, lap = g.adjacency(), g.laplacian()
        np.testing.assert_array_equal(a, a.T)
        assert set(np.unique(a)) <= {0.0, 1.0} and not a.diagonal().any()
        np.testing.assert_allclose(lap.sum(axis=1), 0.0)
        b = g.incidence_matrix()
        np.testing.assert_allclose(b.T @ b, lap)
        np.testing.assert_array_equal(g.pair_mask(), a > 0)
        for i in range(g.size):
            assert g.neighbors(i) == tuple(np.flatnonzero(a[i]))
        assert not a.flags.writeable


def test_components_master_first_and_error_names_them():
    g = CommunicationGraph.from_edges(NAMES, [("a4", "a5"), ("a1", "a2")])
    assert g.components() == [["a1", "a2"], ["a3"], ["a4", "a5"]]
    assert not g.is_connected
    with pytest.raises(GraphError) as err:
        g.check_connected()
    assert str(err.value) == (
        "communication graph is disconnected: components {a1, a2} | {a3} | {a4, a5}; "
        "add edges joining them (e.g. a2~a3)"
    )
    two = CommunicationGraph.from_edges(NAMES[:3], [("a1", "a2")])
    with pytest.raises(GraphError, match=r"\{a1, a2\} \| \{a3\}; add an edge joining them"):
        two.check_connected()
    CommunicationGraph.from_topology(NAMES, "path").check_connected()


def test_connection_matrix_stacks_master_and_edge_differences(rng):
    g = CommunicationGraph.from_topology(NAMES[:4], "ring")
    m = 3
    x = rng.standard_normal((4, m))
    e = (g.connection_matrix(m) @ x.ravel()).reshape(-1, m)
    np.testing.assert_allclose(e[0], x[0])
    for row, (i, j) in zip(e[1:], g.edges, strict=True):
        np.testing.assert_allclose(row, x[i] - x[j])
    assert g.connection_matrix(m).shape == ((1 + 4) * m, 4 * m)


def test_s_full_rank_exactly_when_connected(rng):
    seen = {True: 0, False: 0}
    for _ in range(60):
        n = int(rng.integers(1, 9))
        g = random_graph(rng, n, float(rng.uniform(0.1, 0.6)))
        for m in (1, 2, 3):
            s = g.connection_matrix(m)
            e1 = np.zeros((n, n))
            e1[0, 0] = 1.0
            sts = np.kron(e1 + g.laplacian(), np.eye(m))
            np.testing.assert_allclose(s.T @ s, sts, atol=1e-12)
            full_rank = np.linalg.matrix_rank(s) == n * m
            assert full_rank == g.is_connected == (len(g.components()) == 1)
            assert (np.linalg.eigvalsh(sts).min() > 1e-9) == g.is_connected
        seen[g.is_connected] += 1
    assert seen[True] > 5 and seen[False] > 5  # both cases were exercised


def test_connection_matrix_rejects_bad_m():
    g = CommunicationGraph.from_topology(NAMES, "path")
    with pytest.raises(GraphError, match="positive integer"):
        g.connection_matrix(0)

"""Communication graph: topologies, the Laplacian (6.11-6.12), connectivity and errors."""
import numpy as np
import pytest

from autopilot.graph import Graph, GraphError, Topology

#: The 4-vehicle Laplacian of sec. 6.3.1.1.
L4 = [[1, -1, 0, 0], [-1, 3, -1, -1], [0, -1, 2, -1], [0, -1, -1, 2]]
#: The 10-vehicle Laplacian of sec. 6.3.2.2 with row 3 read symmetrically.
L10 = [[3, -1, -1, 0, 0, 0, 0, 0, 0, -1], [-1, 1, 0, 0, 0, 0, 0, 0, 0, 0],
       [-1, 0, 2, -1, 0, 0, 0, 0, 0, 0], [0, 0, -1, 2, -1, 0, 0, 0, 0, 0],
       [0, 0, 0, -1, 1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1, -1, 0, 0, 0],
       [0, 0, 0, 0, 0, -1, 3, -1, 0, -1], [0, 0, 0, 0, 0, 0, -1, 1, 0, 0],
       [0, 0, 0, 0, 0, 0, 0, 0, 1, -1], [-1, 0, 0, 0, 0, 0, -1, 0, -1, 3]]


def test_named_topologies_and_their_laplacians():
    ids = [3, 5, 7, 9]
    line = Graph.from_topology(Topology.LINE, ids)
    assert line.edges == ((3, 5), (5, 7), (7, 9))
    assert line.laplacian().tolist() == [[1, -1, 0, 0], [-1, 2, -1, 0], [0, -1, 2, -1],
                                         [0, 0, -1, 1]]
    ring = Graph.from_topology(Topology.RING, ids)
    assert ring.edges == ((3, 5), (3, 9), (5, 7), (7, 9))
    assert all(ring.degree(v) == 2 for v in ids)
    star = Graph.from_topology(Topology.STAR, ids, hub=7)
    assert star.neighbours(7) == (3, 5, 9) and star.neighbours(3) == (7,)
    full = Graph.from_topology(Topology.ALL, ids)
    assert full.is_complete() and len(full.edges) == 6
    # lambda_2: path P4 = 2 - sqrt(2), cycle C4 = 2, star = 1, complete K4 = 4
    assert line.algebraic_connectivity() == pytest.approx(2 - np.sqrt(2))
    assert ring.algebraic_connectivity() == pytest.approx(2.0)
    assert star.algebraic_connectivity() == pytest.approx(1.0)
    assert full.algebraic_connectivity() == pytest.approx(4.0)


def test_laplacian_properties_lemma_1_to_3():
    g = Graph.from_laplacian([1, 2, 3, 4], L4)
    L = g.laplacian()
    assert g.edges == ((1, 2), (2, 3), (2, 4), (3, 4))
    assert np.array_equal(L, np.array(L4, dtype=float))
    assert np.allclose(L @ np.ones(4), 0.0)                       # L 1 = 0
    rng = np.random.default_rng(3)
    for _ in range(20):                                           # (6.12): S^T L S = sum (si - sj)^2
        s = rng.normal(size=4)
        assert s @ L @ s == pytest.approx(sum((s[a - 1] - s[b - 1]) ** 2 for a, b in g.edges))
    ev = np.sort(np.linalg.eigvalsh(L))
    assert ev[0] == pytest.approx(0.0, abs=1e-12) and ev[1] > 0   # one zero eigenvalue
    assert np.linalg.matrix_rank(L) == 3
    assert g.algebraic_connectivity() == pytest.approx(1.0)
    g10 = Graph.from_laplacian(range(1, 11), L10)
    assert len(g10.edges) == 9 and max(g10.degree(v) for v in g10.ids) == 3
    assert g10.algebraic_connectivity() == pytest.approx(0.16140530, rel=1e-6)


@pytest.mark.parametrize("ids,edges,words", [
    ([1, 2, 3], [(1, 2), (2, 4)], "names vehicle 4, which is not in the fleet (ids [1, 2, 3])"),
    ([1, 2, 3], [(1, 1), (1, 2)], "is a self-loop"),
    ([1, 2, 3], [(1, 2), (2, 1), (2, 3)], "repeats the link [1, 2]"),
    ([1, 2, 3, 4], [(1, 2), (3, 4)], "not connected"),
    ([1, 2, 2], [(1, 2)], "repeated vehicle ids [2]"),
    ([], [], "no vehicles"),
    ([1, 2], [(1, "x")], "'x' is not a vehicle id"),
    ([1, 2], [(1, 2, 3)], "is not a pair of vehicle ids"),
])
def test_bad_graphs_are_refused_with_the_culprit_named(ids, edges, words):
    with pytest.raises(GraphError) as e:
        Graph(ids, edges)
    assert words in str(e.value)


def test_disconnected_message_lists_components_and_unknown_vehicle_queries():
    with pytest.raises(GraphError) as e:
        Graph([1, 2, 3, 4, 5], [(1, 2), (3, 4), (4, 5)])
    assert "Components: [[1, 2], [3, 4, 5]]" in str(e.value)
    g = Graph.from_topology(Topology.LINE, [1, 2])
    with pytest.raises(GraphError, match="vehicle 7 is not in the fleet"):
        g.neighbours(7)
    with pytest.raises(GraphError, match="star hub 9 is not in the fleet"):
        Graph.from_topology(Topology.STAR, [1, 2], hub=9)
    # a single vehicle is a (trivially) connected graph
    assert Graph([4], []).neighbours(4) == ()


@pytest.mark.parametrize("L,words", [
    ([[1, -1], [-1, 2]], "row 1 (vehicle 2) does not sum to 0"),
    ([[1, -1], [0, 0]], "not symmetric"),
    ([[2, -2], [-2, 2]], "other than 0 and -1"),
    ([[1, -1, 0], [-1, 1, 0]], "shape"),
])
def test_laplacian_input_is_checked(L, words):
    with pytest.raises(GraphError) as e:
        Graph.from_laplacian([1, 2], L)
    assert words in str(e.value)

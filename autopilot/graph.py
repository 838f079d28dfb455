"""The communication graph of a fleet: who hears whom, and its Laplacian (6.11).

Vertices are vehicle ids (MAVLink system ids); an edge ``(i, j)`` is a reciprocal
(bidirectional) acoustic link, as the thesis assumes (sec. 6.1.3.1: undirected graph, so
``L = D - A`` is symmetric). A graph is given either by its edges or by a named topology
over the fleet's ids in a given order:

- ``LINE``  (a chain): ``v1 - v2 - ... - vn`` (the 3-vehicle graphs of sec. 6.3);
- ``RING``: the line closed by ``vn - v1`` (the benchmark's graph);
- ``STAR``: every vehicle linked to one hub (default: the first; the leader of
  leader-follower coordination);
- ``ALL``: every pair (the global information of Assumption 6.2.2, needed by the
  centralized path-tracking laws 6.33, 6.39).

Checks (each raises :class:`GraphError`, a ``ValueError``, with the offending item named):
an edge naming a vehicle that is not in the fleet, a self-loop, a repeated edge, an empty
fleet, and a graph that is not connected (Lemma 3: the decentralized laws converge only on
a connected graph; the message lists the components so the missing link is obvious).

The Laplacian is returned as a numpy array in the order of :attr:`Graph.ids`;
:meth:`Graph.algebraic_connectivity` is its second-smallest eigenvalue lambda_2, the rate
of the linear consensus (Olfati-Saber 2006, quoted in sec. 6.1.3.1).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

__all__ = ["Topology", "GraphError", "Graph"]


class Topology(enum.Enum):
    """Named graph shapes over the fleet's ids in order."""

    LINE = "line"
    RING = "ring"
    STAR = "star"
    ALL = "all"


class GraphError(ValueError):
    """An invalid communication graph (unknown vehicle, self-loop, disconnected, ...)."""


def _canon(i: int, j: int) -> tuple[int, int]:
    return (i, j) if i < j else (j, i)


@dataclass(frozen=True)
class Graph:
    """An undirected, connected communication graph over vehicle ids.

    Parameters
    ----------
    ids : sequence of int
        The fleet's vehicle ids, in the order used for the Laplacian's rows.
    edges : iterable of (int, int)
        Reciprocal links. Stored canonical (smaller id first) and sorted.

    Raises
    ------
    GraphError
        Empty or repeated ids, an edge with an unknown id or a self-loop, a repeated edge,
        or a disconnected graph.
    """

    ids: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]
    _nbrs: dict = field(init=False, repr=False, compare=False)

    def __init__(self, ids: Sequence[int], edges: Iterable[Sequence[int]]) -> None:
        ids = tuple(ids)
        if not ids:
            raise GraphError("graph: the fleet has no vehicles")
        for v in ids:
            if isinstance(v, bool) or not isinstance(v, int):
                raise GraphError(f"graph: vehicle id {v!r} is not an integer")
        if len(set(ids)) != len(ids):
            dup = sorted({v for v in ids if ids.count(v) > 1})
            raise GraphError(f"graph: repeated vehicle ids {dup}")
        known = set(ids)
        seen: set[tuple[int, int]] = set()
        out = []
        for k, e in enumerate(edges):
            try:
                i, j = e
            except (TypeError, ValueError):
                raise GraphError(f"graph: edge {k} = {e!r} is not a pair of vehicle ids") from None
            for v in (i, j):
                if isinstance(v, bool) or not isinstance(v, int):
                    raise GraphError(f"graph: edge {k} = {list(e)!r}: {v!r} is not a vehicle id")
                if v not in known:
                    raise GraphError(
                        f"graph: edge {k} = {list(e)!r} names vehicle {v}, which is not in the "
                        f"fleet (ids {sorted(known)})")
            if i == j:
                raise GraphError(f"graph: edge {k} = {list(e)!r} is a self-loop")
            c = _canon(i, j)
            if c in seen:
                raise GraphError(f"graph: edge {k} = {list(e)!r} repeats the link {list(c)}")
            seen.add(c)
            out.append(c)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "edges", tuple(sorted(out)))
        nb: dict[int, list[int]] = {v: [] for v in ids}
        for i, j in self.edges:
            nb[i].append(j)
            nb[j].append(i)
        object.__setattr__(self, "_nbrs", {v: tuple(sorted(n)) for v, n in nb.items()})
        comps = self.components()
        if len(comps) > 1:
            raise GraphError(
                "graph: not connected; the decentralized laws need a connected graph "
                f"(Lemma 3). Components: {[list(c) for c in comps]}; add a link between them")

    # ----------------------------------------------------------------------------
    @classmethod
    def from_topology(cls, topology: Topology, ids: Sequence[int],
                      hub: int | None = None) -> "Graph":
        """A named topology over ``ids`` in order (``hub``: the star's centre, default
        ``ids[0]``)."""
        ids = tuple(ids)
        if not isinstance(topology, Topology):
            raise GraphError(f"graph: topology {topology!r} is not a Topology")
        n = len(ids)
        if topology is Topology.LINE:
            edges = [(ids[k], ids[k + 1]) for k in range(n - 1)]
        elif topology is Topology.RING:
            edges = [(ids[k], ids[k + 1]) for k in range(n - 1)]
            if n > 2:
                edges.append((ids[-1], ids[0]))
        elif topology is Topology.STAR:
            h = ids[0] if hub is None else hub
            if h not in ids:
                raise GraphError(f"graph: star hub {h!r} is not in the fleet (ids {sorted(ids)})")
            edges = [(h, v) for v in ids if v != h]
        else:
            edges = [(ids[a], ids[b]) for a in range(n) for b in range(a + 1, n)]
        return cls(ids, edges)

    @classmethod
    def from_laplacian(cls, ids: Sequence[int], laplacian) -> "Graph":
        """The graph of a symmetric Laplacian ``L = D - A`` given as a matrix (rows in
        the order of ``ids``); checks that it is one (symmetric, zero row sums, 0/-1 off
        the diagonal)."""
        L = np.asarray(laplacian, dtype=float)
        ids = tuple(ids)
        n = len(ids)
        if L.shape != (n, n):
            raise GraphError(f"graph: Laplacian of shape {L.shape} for {n} vehicles")
        if not np.allclose(L, L.T):
            raise GraphError("graph: Laplacian is not symmetric (links must be reciprocal)")
        off = L - np.diag(np.diag(L))
        if not np.all(np.isin(off, (0.0, -1.0))):
            raise GraphError("graph: Laplacian has off-diagonal entries other than 0 and -1")
        bad = np.flatnonzero(np.abs(L.sum(axis=1)) > 1e-12)
        if bad.size:
            raise GraphError(f"graph: Laplacian row {int(bad[0])} (vehicle {ids[bad[0]]}) "
                             "does not sum to 0")
        edges = [(ids[a], ids[b]) for a in range(n) for b in range(a + 1, n) if L[a, b] < 0]
        return cls(ids, edges)

    # ----------------------------------------------------------------------------
    def neighbours(self, vid: int) -> tuple[int, ...]:
        """N_i: the ids linked to ``vid`` (GraphError if ``vid`` is not in the fleet)."""
        try:
            return self._nbrs[vid]
        except KeyError:
            raise GraphError(f"graph: vehicle {vid!r} is not in the fleet "
                             f"(ids {sorted(self.ids)})") from None

    def degree(self, vid: int) -> int:
        return len(self.neighbours(vid))

    def adjacency(self) -> np.ndarray:
        """A (n x n, rows in the order of :attr:`ids`): 1 where linked."""
        idx = {v: k for k, v in enumerate(self.ids)}
        A = np.zeros((len(self.ids), len(self.ids)))
        for i, j in self.edges:
            A[idx[i], idx[j]] = A[idx[j], idx[i]] = 1.0
        return A

    def laplacian(self) -> np.ndarray:
        """L = D(A) - A (6.11), rows and columns in the order of :attr:`ids`."""
        A = self.adjacency()
        return np.diag(A.sum(axis=1)) - A

    def algebraic_connectivity(self) -> float:
        """lambda_2(L) > 0 for a connected graph (Lemma 3 ii); 0 for one vehicle."""
        if len(self.ids) < 2:
            return 0.0
        return float(np.sort(np.linalg.eigvalsh(self.laplacian()))[1])

    def is_complete(self) -> bool:
        n = len(self.ids)
        return len(self.edges) == n * (n - 1) // 2

    def components(self) -> list[tuple[int, ...]]:
        """Connected components (each sorted), in order of their smallest id."""
        seen: set[int] = set()
        comps = []
        for v in sorted(self.ids):
            if v in seen:
                continue
            stack, comp = [v], []
            seen.add(v)
            while stack:
                a = stack.pop()
                comp.append(a)
                for b in self._nbrs[a]:
                    if b not in seen:
                        seen.add(b)
                        stack.append(b)
            comps.append(tuple(sorted(comp)))
        return comps

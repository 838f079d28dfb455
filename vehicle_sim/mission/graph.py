"""``[graph]``: the communication graph, as a topology, an edge list or a Laplacian, or
the law's default (a star on the leader, the complete graph), and checked to fit the law."""
from __future__ import annotations

from autopilot.coordination import CoordinationKind
from autopilot.graph import Graph, GraphError, Topology

from .errors import MissionError, _typename
from .schema import MAX_VEHICLE_ID
from .table import _Table

_FORMS = ("topology", "edges", "laplacian")


def _default_graph(root: _Table, law: CoordinationKind, ids: list[int],
                   leader: int | None) -> Graph:
    """The graph of a mission without ``[graph]``, where the law has one."""
    if law is CoordinationKind.LEADER_FOLLOWER_PF:
        return Graph.from_topology(Topology.STAR, ids, hub=leader)
    if law.needs_complete_graph:
        return Graph.from_topology(Topology.ALL, ids)
    raise root.error("graph", "missing required table for decentralized "
                     f"coordination '{law.value}'",
                     expected='[graph] with topology = "line"|"ring"|"star"|"all", '
                              "edges = [[i, j], ...] or laplacian = [[...], ...]")


def _topology_graph(gtab: _Table, ids: list[int]) -> Graph:
    topo = Topology(gtab.string("topology", choices=[t.value for t in Topology]))
    hub = gtab.integer("hub", None, lo=1, hi=MAX_VEHICLE_ID) if gtab.has("hub") else None
    if hub is not None and topo is not Topology.STAR:
        raise gtab.error("hub", "only a star has a hub", value=hub,
                         expected='topology = "star", or no hub')
    if hub is not None and hub not in ids:
        raise gtab.error("hub", "no such vehicle", value=hub,
                         expected="one of the vehicle ids " + ", ".join(map(str, ids)))
    return Graph.from_topology(topo, ids, hub=hub)


def _edges_graph(gtab: _Table, ids: list[int]) -> Graph:
    raw = gtab.raw("edges")
    if not isinstance(raw, list):
        raise gtab.error("edges", f"wrong type ({_typename(raw)})", value=raw,
                         expected="an array of [i, j] vehicle id pairs")
    return Graph(ids, [tuple(e) if isinstance(e, list) else e for e in raw])


def _build_graph(root: _Table, gtab: _Table, given: list[str], law: CoordinationKind,
                 ids: list[int], leader: int | None) -> Graph:
    """The graph from the one form given (or the default); the graph's own errors are
    reported on the key of that form."""
    try:
        if not given:
            return _default_graph(root, law, ids, leader)
        if given[0] == "topology":
            return _topology_graph(gtab, ids)
        if given[0] == "edges":
            return _edges_graph(gtab, ids)
        return Graph.from_laplacian(ids, gtab.raw("laplacian"))
    except MissionError:
        raise
    except GraphError as exc:
        raise gtab.error(given[0] if given else None, str(exc).replace("graph: ", "")) from None
    except (TypeError, ValueError) as exc:
        raise gtab.error(given[0] if given else None, f"not a graph: {exc}") from None


def _read_graph(root: _Table, law: CoordinationKind, ids: list[int],
                leader: int | None) -> Graph:
    """``[graph]``, checked to fit the law: complete for global formation feedback, a link
    from the leader to every follower for leader-follower."""
    gtab = root.table("graph")
    given = [k for k in _FORMS if gtab.has(k)]
    if len(given) > 1:
        raise gtab.error(given[1], f"give one of topology, edges or laplacian, not {given}",
                         value=gtab.data[given[1]])
    gtab.has("hub")
    graph = _build_graph(root, gtab, given, law, ids, leader)
    gtab.finish()
    key = given[0] if given else None
    if law.needs_complete_graph and not graph.is_complete():
        raise gtab.error(key, f"coordination law '{law.value}' needs every vehicle to hear every "
                         "other (global formation feedback, Assumption 6.2.2)",
                         value=[list(e) for e in graph.edges], expected='topology = "all"')
    if leader is not None:
        missing = [v for v in ids if v != leader and v not in graph.neighbours(leader)]
        if missing:
            raise gtab.error(key, f"followers {missing} have no link to the leader {leader}",
                             value=[list(e) for e in graph.edges],
                             expected=f"an edge [{leader}, i] for every follower i")
    return graph

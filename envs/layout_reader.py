"""Reading one signalized intersection's layout from a SUMO network with sumolib (no SUMO start).

:func:`read_layout` returns an :class:`envs.layout.IntersectionLayout` (the module docstring of
:mod:`envs.layout` says what an approach, its stretch and a lane group are).
"""

from __future__ import annotations

from pathlib import Path

from envs.layout import (
    DIRECTION_NAMES,
    GREEN,
    LENGTH_TOLERANCE_M,
    TLS_NODE_TYPES,
    UPSTREAM_WALK_M,
    Approach,
    IntersectionLayout,
    LaneGroup,
    Link,
    ProgramPhase,
    StretchLane,
)
from estimation.checks import InputError


def _is_vehicle_lane(lane) -> bool:
    allows = getattr(lane, "allows", None)
    if allows is None:
        return True
    return bool(allows("passenger"))


def read_layout(net_file: str | Path, tls_id: str | None, jam_spacing_m: float = 7.5,
                approach_length_m: float = 400.0, net=None) -> IntersectionLayout:
    """Read the intersection controlled by ``tls_id`` from a network (sumolib, no SUMO start).

    :param net_file: path of the ``.net.xml``.
    :param tls_id: the traffic light id; ``None`` picks the only one, if there is only one.
    :param jam_spacing_m: space per vehicle at jam density (m), vehicle length plus gap.
    :param approach_length_m: how far upstream of the stop bar an approach reaches at most (m).
    :param net: ``net_file`` already read (``sumolib.net.readNet(net_file, withPrograms=True, withInternal=True)``),
        for the signals of one network read once.
    :raises ValueError: unknown ``tls_id`` (the message lists the valid ids), or a signal
        without controlled vehicle lanes or without a green phase.
    """
    import sumolib

    if net is None:
        net = sumolib.net.readNet(str(net_file), withPrograms=True, withInternal=True)
    ids = sorted(t.getID() for t in net.getTrafficLights())
    if not ids:
        raise InputError(f"net_file {net_file}: the network has no traffic light")
    if tls_id is None:
        if len(ids) != 1:
            raise InputError(f"tls_id: the network has {len(ids)} traffic lights, choose one of: {', '.join(ids)}")
        tls_id = ids[0]
    if tls_id not in ids:
        shown = ", ".join(ids[:20]) + (" ..." if len(ids) > 20 else "")
        raise InputError(f"tls_id {tls_id!r} is not a traffic light of {net_file}; valid choices: {shown}")
    tls = net.getTLS(tls_id)
    connections = sorted(tls.getConnections(), key=lambda c: c[2])
    n_links = max(c[2] for c in connections) + 1 if connections else 0
    # approaches: incoming edges with a controlled vehicle lane, in order of first link index
    order: list[str] = []
    lanes_of: dict[str, list] = {}
    for in_lane, _out_lane, _index in connections:
        edge = in_lane.getEdge()
        if edge.getFunction() in ("internal", "crossing", "walkingarea") or not _is_vehicle_lane(in_lane):
            continue
        eid = edge.getID()
        if eid not in lanes_of:
            order.append(eid)
            lanes_of[eid] = []
        if in_lane not in lanes_of[eid]:
            lanes_of[eid].append(in_lane)
    if not order:
        raise InputError(f"tls_id {tls_id!r}: the signal controls no vehicle lane")
    index_of = {eid: i for i, eid in enumerate(order)}
    links = []
    seen = set()
    out_edges: list[str] = []
    out_lane_length: dict[str, float] = {}
    for in_lane, out_lane, index in connections:
        if index in seen:
            continue
        seen.add(index)
        ai = index_of.get(in_lane.getEdge().getID(), -1)
        movement = "through"
        for conn in in_lane.getOutgoing():
            if conn.getToLane() is out_lane or conn.getToLane().getID() == out_lane.getID():
                movement = DIRECTION_NAMES.get(conn.getDirection(), "through")
                break
        links.append(Link(index=index, in_lane=in_lane.getID(), out_lane=out_lane.getID(), approach=ai, movement=movement))
        if ai >= 0 and out_lane.getID() not in out_lane_length:
            out_lane_length[out_lane.getID()] = float(out_lane.getLength())
        if ai >= 0 and out_lane.getEdge().getID() not in out_edges:
            out_edges.append(out_lane.getEdge().getID())
    # sumolib gives one entry per (in, out) pair; keep one per link index, in index order
    links.sort(key=lambda lk: lk.index)
    programs = tls.getPrograms()
    if not programs:
        raise InputError(f"tls_id {tls_id!r}: the signal has no program in {net_file}")
    program_id = list(programs)[-1]  # SUMO runs the last program loaded for a signal
    phases = programs[program_id].getPhases()
    vehicle_links = [lk.index for lk in links if lk.approach >= 0]

    def is_green(state: str) -> bool:
        return "y" not in state.lower() and any(state[i] in GREEN for i in vehicle_links if i < len(state))

    greens: list[str] = []
    for ph in phases:
        state = ph.state
        if len(state) < n_links:
            raise InputError(f"tls_id {tls_id!r}: program state {state!r} is shorter than its {n_links} links")
        if is_green(state) and state not in greens:
            greens.append(state)
    if not greens:
        raise InputError(f"tls_id {tls_id!r}: program {program_id!r} has no green phase")
    approaches, groups = _approaches(net, order, lanes_of, links, greens, out_edges, float(jam_spacing_m),
                                     float(approach_length_m))
    program = []
    n = len(phases)
    for k, ph in enumerate(phases):
        if is_green(ph.state):
            program.append(ProgramPhase(ph.state, float(ph.duration), greens.index(ph.state), True))
        else:
            nxt = next((greens.index(phases[(k + j) % n].state) for j in range(1, n + 1)
                        if is_green(phases[(k + j) % n].state)), 0)
            program.append(ProgramPhase(ph.state, float(ph.duration), nxt, False))
    return IntersectionLayout(
        tls_id=tls_id,
        approaches=tuple(approaches),
        links=tuple(links),
        green_states=tuple(greens),
        program_id=str(program_id),
        program=tuple(program),
        out_edges=tuple(out_edges),
        upstream_edges=_upstream_edges(net, [ap.edge for ap in approaches], out_edges),
        lane_groups=groups,
        out_lanes=tuple(sorted(out_lane_length.items(), key=lambda kv: min(lk.index for lk in links
                                                                             if lk.out_lane == kv[0]))),
    )


def _approaches(net, order: list[str], lanes_of: dict[str, list], links: list[Link], greens: list[str],
                out_edges: list[str], jam_spacing: float, limit: float) -> tuple[tuple[Approach, ...],
                                                                                  tuple[LaneGroup, ...]]:
    """The approaches' stretches and lane groups (see the module docstring)."""
    approaches: list[Approach] = []
    groups: list[LaneGroup] = []
    stop_bar_edges = set(order)
    for ai, eid in enumerate(order):
        lanes = sorted(lanes_of[eid], key=lambda ln: ln.getIndex())
        # lane groups: the stop-bar lanes with the same greens, in order of their rightmost lane
        signature: dict[str, tuple[bool, ...]] = {}
        for ln in lanes:
            idx = [lk.index for lk in links if lk.in_lane == ln.getID()]
            signature[ln.getID()] = tuple(any(state[i] in GREEN for i in idx) for state in greens)
        first_group = len(groups)
        members: dict[tuple[bool, ...], list[str]] = {}
        for ln in lanes:
            members.setdefault(signature[ln.getID()], []).append(ln.getID())
        group_of: dict[str, tuple[int, int]] = {}  # stop-bar lane -> (group, index in the group)
        for k, (sig, ids) in enumerate(members.items()):
            for j, lane_id in enumerate(ids):
                group_of[lane_id] = (first_group + k, j)
        # the stretch: walk upstream lane by lane, nearest first
        stretch: dict[str, StretchLane] = {}
        entries: list[tuple[str, float]] = []
        frontier = [(0.0, ln.getIndex(), ln, group_of[ln.getID()]) for ln in lanes]
        while frontier:
            frontier.sort(key=lambda f: (f[0], f[1]))
            offset, _, ln, (g, gl) = frontier.pop(0)
            lane_id = ln.getID()
            if lane_id in stretch:
                continue
            length = float(ln.getLength())
            # a stop-bar lane longer than the limit is cut too; a lane whose end is already past the limit (an internal
            # lane before it took the walk there) is in the stretch from its end
            start = min(max(0.0, offset + length - limit), length)
            if start <= LENGTH_TOLERANCE_M:
                start = 0.0
            stretch[lane_id] = StretchLane(lane_id, start, length, offset, g, gl)
            reach = offset + length
            node = ln.getEdge().getFromNode()
            preds = []
            skipped = False  # a way onto the lane the walk does not follow (a U-turn, the intersection's own exit)
            if start == 0.0 and reach < limit - LENGTH_TOLERANCE_M and node.getType() not in TLS_NODE_TYPES:
                conns = sorted(ln.getIncomingConnections(), key=lambda c: (c.getDirection() != "s", c.getFromLane().getID()))
                for c in conns:
                    up = c.getFromLane()
                    up_edge = up.getEdge()
                    if up_edge.getFunction() in ("internal", "crossing", "walkingarea") or not _is_vehicle_lane(up):
                        continue
                    if c.getDirection() in ("t", "T") or up_edge.getID() in stop_bar_edges or up_edge.getID() in out_edges:
                        skipped = True
                        continue
                    via = c.getViaLaneID()
                    via_length = float(net.getLane(via).getLength()) if via else 0.0
                    if via and via not in stretch:  # the junction's internal lane: part of the stretch
                        stretch[via] = StretchLane(via, 0.0, via_length, reach, g, gl)
                    preds.append((up, via_length))
            if preds:
                frontier.extend((reach + via, up.getIndex(), up, (g, gl)) for up, via in preds)
            if not preds or skipped:  # the stretch begins here, for all its traffic or for the skipped ways in
                entries.append((lane_id, start))
        lanes_in = tuple(stretch.values())
        edges = []
        for sl in lanes_in:
            e = sl.lane.rsplit("_", 1)[0]
            if e not in edges and not e.startswith(":"):
                edges.append(e)
        reach_of = {sl.lane: sl.offset + sl.covered for sl in lanes_in}
        approaches.append(Approach(
            edge=eid,
            lanes=tuple(ln.getID() for ln in lanes),
            lane_lengths=tuple(float(ln.getLength()) for ln in lanes),
            length=max(reach_of.values()),
            jam_capacity=sum(sl.covered for sl in lanes_in) / jam_spacing,
            speed_limit=float(net.getEdge(eid).getSpeed()),
            edges=tuple(edges),
            stretch=lanes_in,
            entries=tuple(entries),
            edge_lanes=len(net.getEdge(eid).getLanes()),
        ))
        for k, (sig, ids) in enumerate(members.items()):
            mine = [sl for sl in lanes_in if sl.group == first_group + k]
            groups.append(LaneGroup(
                approach=ai,
                lanes=tuple(ids),
                movements=tuple(sorted({lk.movement for lk in links if lk.in_lane in ids})),
                greens=tuple(p for p, on in enumerate(sig) if on),
                length=max(reach_of[sl.lane] for sl in mine),
                jam_capacity=sum(sl.covered for sl in mine) / jam_spacing,
                speed_limit=float(net.getEdge(eid).getSpeed()),
            ))
    return tuple(approaches), tuple(groups)


def _upstream_edges(net, approach_edges: list[str], out_edges: list[str]) -> tuple[str, ...]:
    """The vehicle edges upstream of the approaches, walked back through junctions without a signal for at
    most :data:`UPSTREAM_WALK_M` of road, along connections that lead onto the walked edge (not U-turns);
    the approaches and the intersection's exit edges are not included."""
    own = set(approach_edges) | set(out_edges)
    best: dict[str, float] = {}  # edge id -> road between the edge's end and the stop bar (m)
    frontier = [(net.getEdge(e), 0.0) for e in approach_edges]
    while frontier:
        edge, behind = frontier.pop()
        node = edge.getFromNode()
        if node.getType() in TLS_NODE_TYPES:
            continue
        reach = behind + float(edge.getLength())
        if reach >= UPSTREAM_WALK_M:
            continue
        for up in node.getIncoming():
            eid = up.getID()
            if eid in own or up.getFunction() in ("internal", "crossing", "walkingarea") \
                    or not any(_is_vehicle_lane(ln) for ln in up.getLanes()):
                continue
            onto = up.getOutgoing().get(edge, [])
            if not any(c.getDirection() not in ("t", "T") for c in onto):  # no way onto it but a U-turn
                continue
            if eid not in best or reach < best[eid]:
                best[eid] = reach
                frontier.append((up, reach))
    return tuple(sorted(best))

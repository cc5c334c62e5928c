"""Static description of one signalized intersection, read from a SUMO network with sumolib.

No SUMO simulation is started here. An *approach* is an incoming edge with at least one
lane controlled by the signal (vehicle lanes only: sidewalks, bike lanes and crossings are
left out), and the stretch of road upstream of its stop bar up to ``approach_length_m``:
across several edges where the network has short ones, through junctions without a signal
(along the lanes that lead onto the approach's lanes, not U-turns), stopping at an upstream
signal or at the network's edge. The upstream observers are where that stretch begins (on a
lane cut by the length, at the cut). Its jam capacity is the sum over the stretch's lanes of
the length they cover / jam spacing.

A *lane group* is the set of an approach's stop-bar lanes that share the same greens (through +
right, left, ...). A lane upstream of the stop-bar edge belongs to the group its connections
lead to (straight ahead first, where they lead to several).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

GREEN = "Gg"
DISCHARGING = "GgyYs"  # the link may cross the stop bar (yellow counts as green)
LENGTH_TOLERANCE_M = 0.5  # an approach edge within this of approach_length_m is not extended
UPSTREAM_WALK_M = 1000.0  # how far upstream of the stop bar a halting vehicle counts as due at the intersection
TLS_NODE_TYPES = ("traffic_light", "traffic_light_unregulated", "traffic_light_right_on_red")
DIRECTION_NAMES = {"s": "through", "l": "left", "L": "left", "r": "right", "R": "right", "t": "uturn"}


@dataclass(frozen=True)
class StretchLane:
    """One lane of an approach's stretch (the stop-bar lanes and the lanes upstream of them).

    :param lane: the SUMO lane id.
    :param start: where on the lane the stretch begins (m from the lane's start; > 0 on a lane cut by
        the approach length).
    :param length: the lane's length (m).
    :param offset: road between the lane's end and the stop bar (m; 0 on the stop-bar edge).
    :param group: index of the lane group (in :attr:`IntersectionLayout.lane_groups`) it belongs to.
    :param group_lane: index of the group's stop-bar lane it leads to (0: the group's rightmost).
    """

    lane: str
    start: float
    length: float
    offset: float
    group: int
    group_lane: int

    @property
    def covered(self) -> float:
        """The part of the lane in the stretch (m)."""
        return self.length - self.start

    def distance(self, position: float) -> float:
        """Distance to the stop bar (m) of a vehicle at ``position`` on the lane."""
        return self.offset + self.length - position


@dataclass(frozen=True)
class Approach:
    """One approach of the intersection: an incoming edge and the stretch upstream of its stop bar.

    :param edge: the SUMO edge id of the stop-bar edge.
    :param lanes: ids of its lanes controlled by the signal, rightmost first.
    :param lane_lengths: their lengths (m).
    :param length: the approach length, from the farthest upstream observer to the stop bar (m).
    :param jam_capacity: vehicles the stretch holds at jam density.
    :param speed_limit: the edge's speed limit (m/s).
    :param edges: the edges of the stretch, the stop-bar edge first.
    :param stretch: every lane of the stretch (with the internal lanes of the junctions inside it).
    :param entries: the upstream observers, ``(lane, position)``: where the stretch begins, and the start of a
        lane of it that a way the walk does not follow leads onto (a U-turn; a vehicle already on the stretch
        that passes one is not entering).
    """

    edge: str
    lanes: tuple[str, ...]
    lane_lengths: tuple[float, ...]
    length: float
    jam_capacity: float
    speed_limit: float
    edges: tuple[str, ...] = ()
    stretch: tuple[StretchLane, ...] = ()
    entries: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class LaneGroup:
    """The stop-bar lanes of one approach that share the same greens, and the lanes upstream of them.

    :param approach: index of the approach.
    :param lanes: its stop-bar lanes, rightmost first.
    :param movements: the movements its links serve (``through``, ``left``, ``right``, ``uturn``).
    :param greens: the green phases in which one of its links is green.
    :param length: from its farthest upstream observer to the stop bar (m).
    :param jam_capacity: vehicles its lanes of the stretch hold at jam density.
    :param speed_limit: the stop-bar edge's speed limit (m/s).
    """

    approach: int
    lanes: tuple[str, ...]
    movements: tuple[str, ...]
    greens: tuple[int, ...]
    length: float
    jam_capacity: float
    speed_limit: float

    @property
    def name(self) -> str:
        """``edge_0+1`` style: the stop-bar edge and the group's lane indices."""
        edge = self.lanes[0].rsplit("_", 1)[0]
        return edge + "_" + "+".join(lane.rsplit("_", 1)[1] for lane in self.lanes)


@dataclass(frozen=True)
class Link:
    """One signal-controlled connection (a movement through the junction).

    :param index: the link index in the signal state string.
    :param in_lane: incoming lane id.
    :param out_lane: outgoing lane id.
    :param approach: index of the approach the incoming lane belongs to (-1: not a vehicle lane).
    :param movement: ``through``, ``left``, ``right`` or ``uturn``.
    """

    index: int
    in_lane: str
    out_lane: str
    approach: int
    movement: str


@dataclass(frozen=True)
class ProgramPhase:
    """One phase of the network's own signal program.

    :param state: the signal state string.
    :param duration: its duration (s).
    :param green: index of the green phase (in :attr:`IntersectionLayout.green_states`) it
        shows, or of the green it leads to when it is a yellow/red transition phase.
    :param is_green: whether the phase is one of the green phases.
    """

    state: str
    duration: float
    green: int
    is_green: bool


@dataclass(frozen=True)
class IntersectionLayout:
    """Everything static a controller or the environment needs about the intersection.

    :param tls_id: the traffic light id.
    :param approaches: the approaches, in order of their first link index.
    :param links: the controlled links, by index.
    :param green_states: the green phases (state strings) the agent chooses between.
    :param program_id: id of the network's own program the green phases were read from.
    :param program: that program's phases.
    :param out_edges: ids of the edges leaving the intersection through controlled links.
    :param upstream_edges: ids of the vehicle edges that lead onto the approaches without passing another
        signal (walked upstream from each approach up to :data:`UPSTREAM_WALK_M` of road or the network's
        edge), where vehicles due at the intersection wait when an approach is full.
    :param lane_groups: the lane groups (see the module docstring).
    :param out_lanes: the outgoing lanes the vehicle links feed, ``(lane id, length in m)``, in order of their
        first link.
    """

    tls_id: str
    approaches: tuple[Approach, ...]
    links: tuple[Link, ...]
    green_states: tuple[str, ...]
    program_id: str
    program: tuple[ProgramPhase, ...]
    out_edges: tuple[str, ...]
    upstream_edges: tuple[str, ...] = ()
    lane_groups: tuple[LaneGroup, ...] = ()
    out_lanes: tuple[tuple[str, float], ...] = ()

    @property
    def n_links(self) -> int:
        return len(self.links)

    @property
    def group_of_lane(self) -> dict[str, int]:
        """Lane group index of every stretch lane."""
        return {sl.lane: sl.group for ap in self.approaches for sl in ap.stretch}

    @property
    def group_links(self) -> tuple[tuple[int, ...], ...]:
        """For each lane group, the indices of its links in the signal state."""
        return tuple(tuple(lk.index for lk in self.links if lk.in_lane in g.lanes) for g in self.lane_groups)

    @property
    def phase_group_share(self) -> tuple[tuple[float, ...], ...]:
        """``share[p][g]``: fraction of lane group ``g``'s links that are green in phase ``p``."""
        out = []
        for state in self.green_states:
            out.append(tuple(sum(state[i] in GREEN for i in links) / len(links) if links else 0.0
                             for links in self.group_links))
        return tuple(out)

    @property
    def phase_approaches(self) -> tuple[tuple[int, ...], ...]:
        """For each green phase, the indices of the approaches with at least one green link."""
        out = []
        for state in self.green_states:
            served = sorted({lk.approach for lk in self.links if lk.approach >= 0 and state[lk.index] in GREEN})
            out.append(tuple(served))
        return tuple(out)

    @property
    def phase_movements(self) -> tuple[tuple[tuple[int, str, str, str], ...], ...]:
        """For each green phase, its green movements as ``(approach, movement, in_lane, out_lane)``."""
        out = []
        for state in self.green_states:
            out.append(tuple((lk.approach, lk.movement, lk.in_lane, lk.out_lane) for lk in self.links
                             if lk.approach >= 0 and state[lk.index] in GREEN))
        return tuple(out)

    @property
    def phase_lane_share(self) -> tuple[tuple[float, ...], ...]:
        """``share[p][a]``: fraction of approach ``a``'s lanes with a green link in phase ``p``."""
        out = []
        for state in self.green_states:
            row = []
            for ai, ap in enumerate(self.approaches):
                green_lanes = {lk.in_lane for lk in self.links if lk.approach == ai and state[lk.index] in GREEN}
                row.append(len(green_lanes) / len(ap.lanes))
            out.append(tuple(row))
        return tuple(out)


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
        raise ValueError(f"net_file {net_file}: the network has no traffic light")
    if tls_id is None:
        if len(ids) != 1:
            raise ValueError(f"tls_id: the network has {len(ids)} traffic lights, choose one of: {', '.join(ids)}")
        tls_id = ids[0]
    if tls_id not in ids:
        shown = ", ".join(ids[:20]) + (" ..." if len(ids) > 20 else "")
        raise ValueError(f"tls_id {tls_id!r} is not a traffic light of {net_file}; valid choices: {shown}")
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
        raise ValueError(f"tls_id {tls_id!r}: the signal controls no vehicle lane")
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
        raise ValueError(f"tls_id {tls_id!r}: the signal has no program in {net_file}")
    program_id = list(programs)[-1]  # SUMO runs the last program loaded for a signal
    phases = programs[program_id].getPhases()
    vehicle_links = [lk.index for lk in links if lk.approach >= 0]

    def is_green(state: str) -> bool:
        return "y" not in state.lower() and any(state[i] in GREEN for i in vehicle_links if i < len(state))

    greens: list[str] = []
    for ph in phases:
        state = ph.state
        if len(state) < n_links:
            raise ValueError(f"tls_id {tls_id!r}: program state {state!r} is shorter than its {n_links} links")
        if is_green(state) and state not in greens:
            greens.append(state)
    if not greens:
        raise ValueError(f"tls_id {tls_id!r}: program {program_id!r} has no green phase")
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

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

The types live here; :func:`envs.layout_reader.read_layout` reads them from a network.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    :param edge_lanes: how many lanes the stop-bar edge has (those the signal does not control, a bus or bike
        lane, included).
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
    edge_lanes: int = 0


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

"""Intersections built from code by their parameters: the estimation suite's traffic (docs/estimation-in-env.md).

Geometry (every leg alike, shown for the north leg)::

    N0 --feeder (200 m)--> N1 --approach N2C (approach_m)--> C --C2N (200 m)--> N2

Each approach has ``lanes`` through lanes; with ``left_lane`` one more, the leftmost, is an exclusive
left-turn lane over the whole approach and the signal has protected lefts (four greens: N-S through +
right, N-S left, E-W through + right, E-W left); without it the lanes are shared (lane 0 right + through,
the leftmost through + left, one lane all three) and the signal gives each approach a green of its own
(split phasing: N, E, S, W; a left turn that shared a lane with through traffic and yielded to the opposing
one would block its lane, which SUMO's drivers do until the approach jams), or without left turns one
green per axis (N-S, E-W). Yellow 3 s and all-red 2 s follow every green.

The signal ``C`` is fixed-time with cycle ``cycle_s``, greens in proportion to the flow ratios of their
critical movements (Webster's split), green 0 starting at time 0. With ``upstream_signal`` the node at the
approach's upstream end (``N1``) is a signal too (``U_N`` ...), fixed-time on the same cycle, green for
``upstream_green`` of the cycle starting ``offset_s`` after the start of its leg's first green at ``C``:
the vehicles that queue on the feeder reach the approach as platoons (the upstream observer is just past
that stop bar). Without it ``N1`` is a priority node and the arrivals at the approach are random.

Demand: one flow per approach and movement with a probability per second (Bernoulli arrivals drawn by
SUMO's seeded RNG), constant over the episode, N and S alike, E and W ``minor`` times theirs, movements
split ``right / through / left`` by ``turns``. Its level is set by ``vc``, the critical volume-to-capacity
ratio the fixed-time plan gives (each green's flow ratio q / (s lanes) with s = 1800 veh/h/lane, summed over
the greens, times cycle / green time): nominal, since SUMO's drivers discharge at about 1750 veh/h/lane and
use the lanes of a group unevenly. Drivers are the default scenario's mix (:data:`envs.scenario.ENV_DRIVERS`).

Nothing runs at import time. :func:`build_testbed` writes the network (netconvert) and the routes once into a
cache folder keyed by a SHA-256 of the parameters and SUMO's version, each file atomically.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

from envs.scenario import (
    SPEED_MS,
    ScenarioConfig,
    ScenarioFiles,
    default_cache_dir,
    netconvert_binary,
    sumo_version,
    vtypes_xml,
)
from estimation.checks import InputError, number
from estimation.files import atomic_path, write_text

TESTBED_VERSION = 2  # 2: durations in 0.01 s that sum to the cycle
LEGS = ("N", "E", "S", "W")
MOVES = ("right", "through", "left")
DIRECTION = {"N": (0.0, 1.0), "E": (1.0, 0.0), "S": (0.0, -1.0), "W": (-1.0, 0.0)}
DESTINATION = {"N": {"right": "W", "through": "S", "left": "E"}, "E": {"right": "N", "through": "W", "left": "S"},
               "S": {"right": "E", "through": "N", "left": "W"}, "W": {"right": "S", "through": "E", "left": "N"}}
FEEDER_M = 200.0  # room for the upstream signal's queue
EXIT_M = 200.0
YELLOW_S, ALL_RED_S = 3.0, 2.0
SATURATION_VEH_H = 1800.0
TLS_ID = "C"


@dataclass(frozen=True)
class Testbed:
    """The parameters of one intersection built from code (see the module docstring).

    :param lanes: through lanes per approach (1 to 3).
    :param left_lane: an exclusive left-turn lane and protected lefts (else shared lanes and split phasing).
    :param vc: the critical volume-to-capacity ratio of the fixed-time plan (nominal), in (0, 1.5].
    :param cycle_s: the cycle of ``C`` (and of the upstream signals) (s).
    :param approach_m: the approach edges' length (m).
    :param upstream_signal: a fixed-time signal at each approach's upstream end (platoons).
    :param offset_s: its green onset after the start of its leg's first green at ``C`` (s), in [0, cycle).
    :param upstream_green: the share of the cycle the upstream signal is green (yellow not included).
    :param minor: E-W demand as a share of N-S demand.
    :param turns: the shares of right, through and left turns of each approach's demand.
    """

    lanes: int = 2
    left_lane: bool = True
    vc: float = 0.8
    cycle_s: float = 90.0
    approach_m: float = 400.0
    upstream_signal: bool = False
    offset_s: float = 0.0
    upstream_green: float = 0.55
    minor: float = 0.7
    turns: tuple[float, float, float] = (0.15, 0.7, 0.15)

    def __post_init__(self) -> None:
        number("lanes", self.lanes, 1, 3, integer=True)
        if not isinstance(self.left_lane, bool) or not isinstance(self.upstream_signal, bool):
            raise InputError("left_lane and upstream_signal must be true or false")
        number("vc", self.vc, 0.0, 1.5, low_open=True)
        number("cycle_s", self.cycle_s, 40.0, 240.0)
        number("approach_m", self.approach_m, 30.0, 2000.0)
        number("offset_s", self.offset_s, 0.0, self.cycle_s, high_open=True)
        number("upstream_green", self.upstream_green, 0.1, 0.8)
        number("minor", self.minor, 0.1, 1.0)
        turns = tuple(float(x) for x in self.turns)
        if len(turns) != 3 or min(turns) < 0 or abs(sum(turns) - 1.0) > 1e-9:
            raise InputError(f"turns must be three shares (right, through, left) summing to 1, got {self.turns!r}")
        object.__setattr__(self, "turns", turns)
        if min(self.greens()) < 5.0:
            raise InputError(f"the plan's shortest green is {min(self.greens()):.1f} s: lengthen cycle_s or change turns")

    # -- the plan and the demand -------------------------------------------------------
    @property
    def phases(self) -> tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]:
        """Each green's (legs, movements)."""
        if self.left_lane:
            return ((("N", "S"), ("right", "through")), (("N", "S"), ("left",)),
                    (("E", "W"), ("right", "through")), (("E", "W"), ("left",)))
        if self.turns[2] == 0:
            return ((("N", "S"), MOVES), (("E", "W"), MOVES))  # no left turns: the two axes
        return tuple(((leg,), MOVES) for leg in LEGS)  # split phasing: each approach its own green

    def flow_ratios(self) -> list[float]:
        """Each green's critical flow ratio at one vehicle per hour of N-S approach demand."""
        r, t, left = self.turns
        out = []
        for legs, moves in self.phases:
            scale = 1.0 if legs[0] in "NS" else self.minor
            if self.left_lane:
                share, lanes = (r + t, self.lanes) if moves != ("left",) else (left, 1)
            else:
                share, lanes = 1.0, self.lanes
            out.append(scale * share / (SATURATION_VEH_H * lanes))
        return out

    @property
    def green_time_s(self) -> float:
        """The cycle's green time: the cycle less yellow and all-red after every green (s)."""
        return self.cycle_s - len(self.phases) * (YELLOW_S + ALL_RED_S)

    def greens(self) -> list[float]:
        """Each green's duration (s): Webster's split of the green time by flow ratio."""
        y = self.flow_ratios()
        return [self.green_time_s * v / sum(y) for v in y]

    def demand_veh_h(self) -> dict[str, dict[str, float]]:
        """``{leg: {movement: veh/h}}``: the N-S approach demand that gives ``vc``, split by ``turns``."""
        total = self.vc * self.green_time_s / self.cycle_s / sum(self.flow_ratios())
        return {leg: {m: total * (1.0 if leg in "NS" else self.minor) * share for m, share in zip(MOVES, self.turns)}
                for leg in LEGS}

    def green_onset_s(self, leg: str) -> float:
        """When the leg's first green starts in the cycle of ``C`` (s)."""
        first = next(i for i, (legs, _) in enumerate(self.phases) if leg in legs)
        greens = self.greens()
        return sum(g + YELLOW_S + ALL_RED_S for g in greens[:first])

    # -- lanes ----------------------------------------------------------------------
    @property
    def approach_lanes(self) -> int:
        """Lanes of an approach (the left-turn lane included)."""
        return self.lanes + int(self.left_lane)

    def move_lanes(self, move: str) -> list[int]:
        """The approach lanes a movement leaves from."""
        if move == "right":
            return [0]
        if move == "left":
            return [self.approach_lanes - 1]
        return list(range(self.lanes))

    def to_lane(self, move: str, from_lane: int) -> int:
        """The outgoing lane a movement's lane feeds."""
        if move == "right":
            return 0
        if move == "left":
            return self.lanes - 1
        return from_lane


def _links(tb: Testbed) -> list[tuple[str, str, int, int]]:
    """Every connection of ``C`` in link-index order: (leg, movement, from lane, to lane)."""
    return [(leg, move, lane, tb.to_lane(move, lane)) for leg in LEGS for move in MOVES for lane in tb.move_lanes(move)]


def _segments(cycle: float, states: list[tuple[float, str]], shift: float) -> list[tuple[float, str]]:
    """The phases ``(duration, state)`` of a plan whose first one starts ``shift`` seconds into the cycle,
    rotated so that the program starts at time 0 of the cycle."""
    shift = shift % cycle
    if shift == 0:
        return states
    out, t = [], 0.0
    bounds = []
    for duration, state in states:
        bounds.append((t, t + duration, state))
        t += duration
    # time 0 of the cycle is at offset (cycle - shift) into the plan
    start = (cycle - shift) % cycle
    for lo, hi, state in bounds + [(lo + cycle, hi + cycle, s) for lo, hi, s in bounds]:
        a, b = max(lo, start), min(hi, start + cycle)
        if b > a + 1e-9:
            out.append((b - a, state))
    return out


def _centis(durations: list[float], total: float) -> list[float]:
    """The durations rounded to 0.01 s (what SUMO keeps), the rounding put on the longest so that they still sum to
    ``total``: the plans of two signals on one cycle then do not drift apart."""
    out = [round(d, 2) for d in durations]
    i = max(range(len(out)), key=lambda k: out[k])
    out[i] = round(out[i] + total - sum(out), 2)
    return out


def _tll(tb: Testbed) -> str:
    links = _links(tb)
    lines = ["<tlLogics>", f'  <tlLogic id="{TLS_ID}" type="static" programID="testbed" offset="0">']
    states = []
    for (legs, moves), green in zip(tb.phases, _centis(tb.greens(), tb.green_time_s)):
        g = "".join("G" if leg in legs and move in moves else "r" for leg, move, _, _ in links)
        states.append((green, g))
    for i, (green, g) in enumerate(states):
        nxt = states[(i + 1) % len(states)][1]
        yellow = "".join("y" if c in "Gg" and n not in "Gg" else c for c, n in zip(g, nxt))
        red = "".join("r" if c in "Gg" and n not in "Gg" else c for c, n in zip(g, nxt))
        lines += [f'    <phase duration="{green:.2f}" state="{g}"/>', f'    <phase duration="{YELLOW_S:g}" state="{yellow}"/>',
                  f'    <phase duration="{ALL_RED_S:g}" state="{red}"/>']
    lines.append("  </tlLogic>")
    if tb.upstream_signal:
        n = tb.approach_lanes
        green = tb.upstream_green * tb.cycle_s
        plan = [(green, "G" * n), (YELLOW_S, "y" * n), (tb.cycle_s - green - YELLOW_S, "r" * n)]
        for leg in LEGS:
            lines.append(f'  <tlLogic id="U_{leg}" type="static" programID="testbed" offset="0">')
            segments = _segments(tb.cycle_s, plan, tb.green_onset_s(leg) + tb.offset_s)
            for duration, (_, state) in zip(_centis([d for d, _ in segments], tb.cycle_s), segments):
                lines.append(f'    <phase duration="{duration:.2f}" state="{state}"/>')
            lines.append("  </tlLogic>")
    for k, (leg, move, lane, to) in enumerate(links):
        lines.append(f'  <connection from="{leg}2C" to="C2{DESTINATION[leg][move]}" fromLane="{lane}" toLane="{to}" '
                     f'tl="{TLS_ID}" linkIndex="{k}"/>')
    if tb.upstream_signal:
        for leg in LEGS:
            for lane in range(tb.approach_lanes):
                lines.append(f'  <connection from="{leg}F" to="{leg}2C" fromLane="{lane}" toLane="{lane}" '
                             f'tl="U_{leg}" linkIndex="{lane}"/>')
    lines.append("</tlLogics>")
    return "\n".join(lines) + "\n"


def _plain(tb: Testbed) -> dict[str, str]:
    r1 = tb.approach_m + 15.0
    r0 = r1 + FEEDER_M
    n = tb.approach_lanes
    nodes = ["<nodes>", f'  <node id="{TLS_ID}" x="0" y="0" type="traffic_light" tl="{TLS_ID}" radius="8"/>']
    edges = ["<edges>"]
    cons = ["<connections>"]
    for leg in LEGS:
        dx, dy = DIRECTION[leg]
        up = f' type="traffic_light" tl="U_{leg}"' if tb.upstream_signal else ' type="priority"'
        nodes += [f'  <node id="{leg}0" x="{dx * r0:g}" y="{dy * r0:g}" type="priority"/>',
                  f'  <node id="{leg}1" x="{dx * r1:g}" y="{dy * r1:g}"{up}/>',
                  f'  <node id="{leg}2" x="{dx * (EXIT_M + 15.0):g}" y="{dy * (EXIT_M + 15.0):g}" type="priority"/>']
        edges += [f'  <edge id="{leg}F" from="{leg}0" to="{leg}1" numLanes="{n}" speed="{SPEED_MS}" length="{FEEDER_M:g}"/>',
                  f'  <edge id="{leg}2C" from="{leg}1" to="{TLS_ID}" numLanes="{n}" speed="{SPEED_MS}" '
                  f'length="{tb.approach_m:g}"/>',
                  f'  <edge id="C2{leg}" from="{TLS_ID}" to="{leg}2" numLanes="{tb.lanes}" speed="{SPEED_MS}" '
                  f'length="{EXIT_M:g}"/>']
        cons += [f'  <connection from="{leg}F" to="{leg}2C" fromLane="{lane}" toLane="{lane}"/>' for lane in range(n)]
    for leg, move, lane, to in _links(tb):
        cons.append(f'  <connection from="{leg}2C" to="C2{DESTINATION[leg][move]}" fromLane="{lane}" toLane="{to}"/>')
    return {"nod.xml": "\n".join(nodes + ["</nodes>"]) + "\n", "edg.xml": "\n".join(edges + ["</edges>"]) + "\n",
            "con.xml": "\n".join(cons + ["</connections>"]) + "\n", "tll.xml": _tll(tb)}


def routes_xml(tb: Testbed) -> str:
    """The routes: the default scenario's driver mix and one flow per approach and movement."""
    lines = ["<routes>", *(f"  {line}" for line in vtypes_xml(ScenarioConfig()))]
    demand = tb.demand_veh_h()
    for leg in LEGS:
        for move in MOVES:
            lines.append(f'  <route id="{leg}_{move}" edges="{leg}F {leg}2C C2{DESTINATION[leg][move]}"/>')
    for leg in LEGS:
        for move in MOVES:
            p = demand[leg][move] / 3600.0
            if p > 0:
                lines.append(f'  <flow id="{leg}_{move}" type="car" route="{leg}_{move}" begin="0" end="86400" '
                             f'probability="{min(p, 1.0):.6f}" departLane="best" departSpeed="max"/>')
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def testbed_key(tb: Testbed) -> str:
    """SHA-256 (16 hex digits) of the parameters, the generator's version and SUMO's."""
    payload = json.dumps([asdict(tb), TESTBED_VERSION, sumo_version()], sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def build_testbed(tb: Testbed, cache_dir: str | Path | None = None) -> ScenarioFiles:
    """The network and routes of ``tb`` (built once, cached; each file written atomically).

    :param tb: the parameters.
    :param cache_dir: parent folder of the cache (default :func:`envs.scenario.default_cache_dir`).
    :raises RuntimeError: netconvert failed.
    """
    parent = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    folder = parent / f"testbed-{testbed_key(tb)}"
    files = ScenarioFiles(folder / "testbed.net.xml", folder / "testbed.rou.xml", folder)
    if files.net_file.is_file() and files.route_file.is_file():
        return files
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".plain-", dir=folder) as tmp:
        paths = []
        for suffix, text in _plain(tb).items():
            path = Path(tmp) / f"plain.{suffix}"
            path.write_text(text)
            paths.append(str(path))
        write_text(files.route_file, routes_xml(tb))
        with atomic_path(files.net_file) as out:
            cmd = [netconvert_binary(), "--node-files", paths[0], "--edge-files", paths[1], "--connection-files",
                   paths[2], "--tllogic-files", paths[3], "--no-turnarounds", "true", "--no-warnings", "true",
                   "--output-file", str(out)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"netconvert failed: {proc.stderr.strip() or proc.stdout.strip()}")
    write_text(folder / "testbed.json", json.dumps(asdict(tb), indent=1))
    return files

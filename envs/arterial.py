"""The default network of the multi-signal environment: an arterial of signalized intersections built from code.

Geometry, for ``signals=4`` (``link_m`` = 400 m)::

                N0          N1          N2          N3
                |           |           |           |
    W1 ======= J0 ======== J1 ======== J2 ======== J3 ======= E1
                |           |           |           |
                S0          S1          S2          S3

Every signal ``Jk`` is the default scenario's intersection: four approaches of two lanes (lane 0
through + right, lane 1 a left-turn lane), the four greens N-S through + right, N-S left, E-W
through + right, E-W left, link index ``3 * approach + movement`` (approaches N, E, S, W;
movements right, through, left), and SUMO's gap-based actuated program on that plan as the
network's own. A single-intersection policy's observation and action spaces therefore fit
every signal of the arterial. The links between signals are ``link_m`` long (an approach of the
downstream signal ends at the upstream one); the arterial's two ends and every side street have
a ``link_m`` approach behind a 50 m feeder, and two-way roads of ``link_m``.

Demand: explicit routes, one flow per origin and movement with a probability per second (SUMO
draws arrivals from its seeded RNG): the arterial's through traffic end to end, the arterial's
turning traffic leaving at each side street, the side streets' through traffic, and their
turning traffic joining the arterial to its end. Two periods of equal length by default: the
eastbound direction heavy first, the westbound second (:data:`EAST_HEAVY`, :data:`WEST_HEAVY`).
Drivers as in the default scenario (:func:`envs.scenario.vtypes_xml`).

Nothing runs at import time; files go to a cache folder keyed by a SHA-256 of the parameters and
the SUMO version, built in a temporary folder and renamed into place.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

from envs.scenario import (
    ENV_DRIVERS,
    FEEDER_M,
    SPEED_MS,
    ScenarioConfig,
    ScenarioFiles,
    default_cache_dir,
    green_states,
    netconvert_binary,
    sumo_version,
    vtypes_xml,
)
from estimation.checks import InputError, number
from estimation.sim.approach import DriverMix

ARTERIAL_VERSION = 1
SIDES = ("N", "E", "S", "W")  # approach order at every signal (the default scenario's)
MOVES = ("right", "through", "left")
# destination side of each (approach side, movement): coming from N (heading south), right is W
TURN = {"N": {"right": "W", "through": "S", "left": "E"}, "E": {"right": "N", "through": "W", "left": "S"},
        "S": {"right": "E", "through": "N", "left": "W"}, "W": {"right": "S", "through": "E", "left": "N"}}
JUNCTION_GAP_M = 15.0  # node centre to edge end (the junction radius and a margin), as in the default scenario


@dataclass(frozen=True)
class ArterialPeriod:
    """Flows (veh/h) of one demand period.

    :param east: eastbound through flow, from the arterial's west end to its east end.
    :param west: westbound through flow, end to end.
    :param side: through flow of each side-street approach (N to S and S to N at every signal).
    :param arterial_turn: from each arterial direction, the flow turning right and the flow turning left (each)
        at every signal, from the arterial's end.
    :param side_turn: from each side-street approach, the flow turning right and the flow turning left (each) onto
        the arterial, to its end.
    """

    east: float
    west: float
    side: float
    arterial_turn: float
    side_turn: float

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            number(f"arterial demand {name} (veh/h)", value, 0.0, 3600.0)


EAST_HEAVY = ArterialPeriod(east=400.0, west=160.0, side=120.0, arterial_turn=30.0, side_turn=30.0)
WEST_HEAVY = ArterialPeriod(east=160.0, west=400.0, side=120.0, arterial_turn=30.0, side_turn=30.0)


@dataclass(frozen=True)
class ArterialConfig:
    """Parameters of the default arterial (everything that changes the generated files).

    :param signals: signalized intersections along the arterial.
    :param link_m: length of every approach: the links between signals, the arterial's ends, the side streets (m).
    :param periods: demand periods, each lasting ``episode_seconds / len(periods)``.
    :param episode_seconds: episode length (s).
    :param begin_time: simulation time the episode starts at (s).
    :param demand_scale: factor applied to every flow.
    :param min_green: minimum green of the actuated programs (s).
    :param max_green: maximum green of the actuated programs (s).
    :param yellow_time: yellow of the programs (s).
    :param all_red_time: all-red of the programs (s).
    :param drivers: the driver mix (as :class:`envs.scenario.ScenarioConfig`'s), or ``None`` for one vType.
    :param driver_types: vTypes in the distribution.
    :param driver_seed: seed of the vTypes' attributes.
    """

    signals: int = 4
    link_m: float = 400.0
    periods: tuple[ArterialPeriod, ...] = field(default=(EAST_HEAVY, WEST_HEAVY))
    episode_seconds: float = 3600.0
    begin_time: float = 0.0
    demand_scale: float = 1.0
    min_green: float = 10.0
    max_green: float = 60.0
    yellow_time: float = 3.0
    all_red_time: float = 2.0
    drivers: DriverMix | None = field(default=ENV_DRIVERS)
    driver_types: int = 100
    driver_seed: int = 0

    def __post_init__(self) -> None:
        number("signals", self.signals, 1, 50, integer=True)
        number("link_m", self.link_m, 50.0, 5000.0)
        if not self.periods or not all(isinstance(p, ArterialPeriod) for p in self.periods):
            raise InputError("periods must be a non-empty tuple of ArterialPeriod")
        object.__setattr__(self, "periods", tuple(self.periods))
        number("demand_scale", self.demand_scale, 0.0, 5.0, low_open=True)
        number("episode_seconds", self.episode_seconds, 0.0, low_open=True)
        number("begin_time", self.begin_time, 0.0)
        # the driver mix, checked where the default scenario checks it
        ScenarioConfig(drivers=self.drivers, driver_types=self.driver_types, driver_seed=self.driver_seed)

    @property
    def tls_ids(self) -> tuple[str, ...]:
        """The signals, west to east."""
        return tuple(f"J{k}" for k in range(self.signals))

    def period_bounds(self) -> list[tuple[float, float]]:
        """Begin and end (simulation seconds) of each demand period."""
        span = float(self.episode_seconds) / len(self.periods)
        b = float(self.begin_time)
        return [(b + i * span, b + (i + 1) * span) for i in range(len(self.periods))]


def _in_edge(k: int, side: str, n: int) -> str:
    """The edge approaching signal ``k`` from ``side``."""
    if side == "W":
        return "W2J0" if k == 0 else f"J{k - 1}2J{k}"
    if side == "E":
        return f"E2J{n - 1}" if k == n - 1 else f"J{k + 1}2J{k}"
    return f"{side}{k}2J{k}"


def _out_edge(k: int, side: str, n: int) -> str:
    """The edge leaving signal ``k`` towards ``side``."""
    if side == "W":
        return "J02W" if k == 0 else f"J{k}2J{k - 1}"
    if side == "E":
        return f"J{n - 1}2E" if k == n - 1 else f"J{k}2J{k + 1}"
    return f"J{k}2{side}{k}"


def _feeder(k: int, side: str) -> str:
    return f"{side}F" if side in ("W", "E") else f"{side}{k}F"


def _route(k: int, side: str, move: str, n: int) -> list[str]:
    """Edges of a trip entering the network at signal ``k``'s ``side`` approach (its feeder) and making ``move``
    there; one that turns onto the arterial (or goes through on it) stays on it to its end."""
    edges = [_feeder(k, side), _in_edge(k, side, n)]
    dest = TURN[side][move]
    edges.append(_out_edge(k, dest, n))
    step = {"E": 1, "W": -1}.get(dest)
    j = k
    while step is not None and 0 <= j + step < n:
        j += step
        edges.append(_out_edge(j, dest, n))
    return edges


def _arterial_trip(direction: str, turn_at: int, move: str, n: int) -> list[str]:
    """Edges of an arterial trip from its end (``direction`` ``"E"``: eastbound, from the west end) that makes
    ``move`` at signal ``turn_at`` and goes through at the others (``"through"``: to the other end)."""
    side = "W" if direction == "E" else "E"  # the side it approaches every signal from
    j, step = (0, 1) if direction == "E" else (n - 1, -1)
    edges = [_feeder(j, side)]
    while True:
        edges.append(_in_edge(j, side, n))
        if j == turn_at and move != "through":
            return edges + [_out_edge(j, TURN[side][move], n)]
        if not 0 <= j + step < n:
            return edges + [_out_edge(j, TURN[side]["through"], n)]
        j += step


def _plain_xml(cfg: ArterialConfig) -> dict[str, str]:
    n, length = cfg.signals, float(cfg.link_m)
    spacing = length + 2 * JUNCTION_GAP_M
    nodes = ["<nodes>"]
    edges = ["<edges>"]
    cons = ["<connections>"]
    common = f'numLanes="2" speed="{SPEED_MS}"'

    def node(nid: str, x: float, y: float, kind: str = "priority") -> None:
        extra = f' tl="{nid}" radius="8"' if kind == "traffic_light" else ""
        nodes.append(f'  <node id="{nid}" x="{x:g}" y="{y:g}" type="{kind}"{extra}/>')

    def edge(eid: str, a: str, b: str, m: float) -> None:
        edges.append(f'  <edge id="{eid}" from="{a}" to="{b}" {common} length="{m:g}"/>')

    for k in range(n):
        node(f"J{k}", k * spacing, 0.0, "traffic_light")
    ends = {"W": (-spacing, 0.0, -1.0, 0.0, "J0"), "E": ((n - 1) * spacing + spacing, 0.0, 1.0, 0.0, f"J{n - 1}")}
    for side, (x, y, dx, dy, j) in ends.items():
        node(f"{side}1", x, y)
        node(f"{side}0", x + dx * FEEDER_M, y + dy * FEEDER_M)
        edge(f"{side}F", f"{side}0", f"{side}1", FEEDER_M)
        edge(f"{side}2{j}", f"{side}1", j, length)
        edge(f"{j}2{side}", j, f"{side}1", length)
    for k in range(n):
        x = k * spacing
        for side, dy in (("N", 1.0), ("S", -1.0)):
            node(f"{side}{k}1", x, dy * spacing)
            node(f"{side}{k}0", x, dy * (spacing + FEEDER_M))
            edge(f"{side}{k}F", f"{side}{k}0", f"{side}{k}1", FEEDER_M)
            edge(f"{side}{k}2J{k}", f"{side}{k}1", f"J{k}", length)
            edge(f"J{k}2{side}{k}", f"J{k}", f"{side}{k}1", length)
        if k + 1 < n:
            edge(f"J{k}2J{k + 1}", f"J{k}", f"J{k + 1}", length)
            edge(f"J{k + 1}2J{k}", f"J{k + 1}", f"J{k}", length)
    feeders = [("W", 0), ("E", n - 1)] + [(s, k) for k in range(n) for s in ("N", "S")]
    for side, k in feeders:
        for lane in (0, 1):
            cons.append(f'  <connection from="{_feeder(k, side)}" to="{_in_edge(k, side, n)}" fromLane="{lane}" '
                        f'toLane="{lane}"/>')
    greens = green_states()
    tll = ["<tlLogics>"]
    limits = [(cfg.min_green, cfg.max_green), (5.0, cfg.max_green / 2)] * 2
    for k in range(n):
        tll.append(f'  <tlLogic id="J{k}" type="actuated" programID="actuated" offset="0">')
        for i, g in enumerate(greens):
            nxt = greens[(i + 1) % len(greens)]
            yellow = "".join("y" if c == "G" and d != "G" else c for c, d in zip(g, nxt))
            red = "".join("r" if c == "G" and d != "G" else c for c, d in zip(g, nxt))
            lo, hi = limits[i]
            tll.append(f'    <phase duration="{lo:g}" minDur="{lo:g}" maxDur="{hi:g}" state="{g}"/>')
            tll.append(f'    <phase duration="{cfg.yellow_time:g}" state="{yellow}"/>')
            if cfg.all_red_time > 0:
                tll.append(f'    <phase duration="{cfg.all_red_time:g}" state="{red}"/>')
        tll.append("  </tlLogic>")
        for ai, side in enumerate(SIDES):
            for mi, move in enumerate(MOVES):
                lane = 1 if move == "left" else 0
                frm, to = _in_edge(k, side, n), _out_edge(k, TURN[side][move], n)
                cons.append(f'  <connection from="{frm}" to="{to}" fromLane="{lane}" toLane="{lane}"/>')
                tll.append(f'  <connection from="{frm}" to="{to}" fromLane="{lane}" toLane="{lane}" tl="J{k}" '
                           f'linkIndex="{3 * ai + mi}"/>')
    tll.append("</tlLogics>")
    for part in (nodes, edges, cons):
        part.append(f"</{part[0][1:-1]}>")
    return {"nod.xml": "\n".join(nodes) + "\n", "edg.xml": "\n".join(edges) + "\n",
            "con.xml": "\n".join(cons) + "\n", "tll.xml": "\n".join(tll) + "\n"}


def trips(cfg: ArterialConfig) -> list[tuple[str, list[str], str]]:
    """Every flow's route: ``(name, edges, kind)``, ``kind`` one of ``east``, ``west``, ``side``,
    ``arterial_turn``, ``side_turn`` (the :class:`ArterialPeriod` field giving its flow).

    :param cfg: the arterial.
    """
    n = cfg.signals
    out = [("east", _arterial_trip("E", n - 1, "through", n), "east"),
           ("west", _arterial_trip("W", 0, "through", n), "west")]
    for k in range(n):
        for side in ("N", "S"):
            out.append((f"{side}{k}_through", _route(k, side, "through", n), "side"))
            for move in ("right", "left"):
                out.append((f"{side}{k}_{move}", _route(k, side, move, n), "side_turn"))
        for direction in ("E", "W"):
            for move in ("right", "left"):
                out.append((f"{direction}b_{k}_{move}", _arterial_trip(direction, k, move, n), "arterial_turn"))
    return out


def signal_demand(cfg: ArterialConfig) -> list[dict[str, dict[str, dict[str, float]]]]:
    """The flows (veh/h) each signal's approaches carry, per demand period: ``[{tls: {approach edge: {movement:
    veh/h}}}]``, summed over the routes through it (what a traffic engineer timing the signal counts).

    :param cfg: the arterial.
    """
    n = cfg.signals
    approach = {_in_edge(k, side, n): (k, side) for k in range(n) for side in SIDES}
    move_to = {(k, _out_edge(k, TURN[side][move], n), side): move for k in range(n) for side in SIDES for move in MOVES}
    routes = trips(cfg)
    out = []
    for period in cfg.periods:
        demand: dict[str, dict[str, dict[str, float]]] = {
            f"J{k}": {_in_edge(k, side, n): dict.fromkeys(MOVES, 0.0) for side in SIDES} for k in range(n)}
        for _name, edges, kind in routes:
            flow = cfg.demand_scale * float(getattr(period, kind))
            for e_in, e_out in zip(edges, edges[1:]):
                if e_in in approach:
                    k, side = approach[e_in]
                    demand[f"J{k}"][e_in][move_to[(k, e_out, side)]] += flow
        out.append(demand)
    return out


def _routes_xml(cfg: ArterialConfig) -> str:
    lines = ["<routes>", *(f"  {line}" for line in vtypes_xml(ScenarioConfig(
        drivers=cfg.drivers, driver_types=cfg.driver_types, driver_seed=cfg.driver_seed)))]
    routes = trips(cfg)
    for name, edges, _kind in routes:
        lines.append(f'  <route id="{name}" edges="{" ".join(edges)}"/>')
    for p, (begin, end) in enumerate(cfg.period_bounds()):
        period = cfg.periods[p]
        for name, _edges, kind in routes:
            prob = cfg.demand_scale * float(getattr(period, kind)) / 3600.0
            if prob <= 0:
                continue
            if prob > 1.0:
                raise InputError(f"demand_scale makes the arterial's {kind} flow exceed one vehicle per second")
            lines.append(f'  <flow id="{name}_p{p}" type="car" route="{name}" begin="{begin:g}" end="{end:g}" '
                         f'probability="{prob:.6f}" departLane="best" departSpeed="max"/>')
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


ArterialFiles = ScenarioFiles  # the generated arterial's paths: the same three as the default scenario's


def cache_key(cfg: ArterialConfig) -> str:
    """SHA-256 (first 16 hex digits) of the arterial's parameters, generator and SUMO version.

    :param cfg: the arterial.
    """
    payload = json.dumps([asdict(cfg), ARTERIAL_VERSION, sumo_version()], sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def build_arterial(cfg: ArterialConfig, cache_dir: str | os.PathLike | None = None) -> ArterialFiles:
    """Generate the network (netconvert) and route file once; return their paths (cached).

    :param cfg: the arterial.
    :param cache_dir: parent folder of the cache (default :func:`envs.scenario.default_cache_dir`).
    """
    parent = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    folder = parent / f"arterial-{cache_key(cfg)}"
    files = ArterialFiles(folder / "arterial.net.xml", folder / "arterial.rou.xml", folder)
    if files.net_file.is_file() and files.route_file.is_file():
        return files
    routes = _routes_xml(cfg)  # a bad demand fails before netconvert runs
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".building-", dir=parent))
    try:
        for suffix, text in _plain_xml(cfg).items():
            (tmp / f"plain.{suffix}").write_text(text)
        cmd = [netconvert_binary(), "--node-files", str(tmp / "plain.nod.xml"), "--edge-files", str(tmp / "plain.edg.xml"),
               "--connection-files", str(tmp / "plain.con.xml"), "--tllogic-files", str(tmp / "plain.tll.xml"),
               "--no-turnarounds", "true", "--no-warnings", "true", "--output-file", str(tmp / "arterial.net.xml")]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"netconvert failed: {proc.stderr.strip() or proc.stdout.strip()}")
        (tmp / "arterial.rou.xml").write_text(routes)
        (tmp / "arterial.json").write_text(json.dumps(asdict(cfg), indent=1, default=str))
        try:
            os.replace(tmp, folder)
        except OSError:  # another process finished first: its files are identical (same key)
            if not (files.net_file.is_file() and files.route_file.is_file()):
                raise
    finally:
        if tmp.exists():
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
    return files

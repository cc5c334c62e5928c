"""The default scenario: one four-leg signalized intersection built from code with netconvert.

Geometry (every leg alike, shown for the north leg)::

    N0 --feeder (50 m)--> N1 --approach N2C (400 m, 2 lanes)--> C --C2N (200 m, 2 lanes)--> N2

The approach's lane 0 (rightmost) carries through and right-turning traffic, lane 1 is a
left-turn lane (over the whole 400 m: each lane is a lane group of its own, and an approach
is one edge). Vehicles start on the feeder and cross the approach's upstream boundary, the
paper's upstream observer, at speed.

Signal plan (4 greens; yellow 3 s and all-red 2 s are inserted between them)::

    0: N-S through + right    1: N-S protected left
    2: E-W through + right    3: E-W protected left

Link index ``3 * approach + movement`` with approaches in the order N, E, S, W and
movements right (0), through (1), left (2). The network's own program, used by
``signal_control="sumo"``, is SUMO's gap-based actuated controller on the same plan.

Demand: one flow per approach and movement, with a probability per second (so arrivals are
Bernoulli and drawn by SUMO's RNG, seeded from the environment's seed); two periods of
equal length: N-S heavy, then E-W heavy.

Drivers: the flows' type ``car`` is a ``vTypeDistribution`` of ``driver_types`` vTypes drawn
around :data:`BASE_VTYPE` from :data:`ENV_DRIVERS` (``estimation.sim.approach.DriverMix``)
with ``numpy.random.default_rng(driver_seed)``; SUMO picks each vehicle's type with its own
seeded RNG. Saturated discharge headways at the stop bars then spread as in the field (SD
about 0.4-0.8 s, `python -m train.headways`) instead of SUMO's
near-constant ones; ``drivers=None`` gives the single vType of generator version 1.

Nothing runs at import time. Generated files go to a cache folder keyed by a SHA-256 of
the parameters and the SUMO version, written atomically (safe with SubprocVecEnv workers
building at once). They are never committed.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from estimation.checks import InputError, number
from estimation.sim.approach import DriverMix, VehicleType

APPROACHES = ("N", "E", "S", "W")
MOVEMENTS = ("right", "through", "left")
# unit vectors pointing from the centre to each leg's far end
_DIRECTION = {"N": (0.0, 1.0), "E": (1.0, 0.0), "S": (0.0, -1.0), "W": (-1.0, 0.0)}
# destination leg of each (approach, movement): coming from N (heading south), right is W
_DESTINATION = {
    "N": {"right": "W", "through": "S", "left": "E"},
    "E": {"right": "N", "through": "W", "left": "S"},
    "S": {"right": "E", "through": "N", "left": "W"},
    "W": {"right": "S", "through": "E", "left": "N"},
}
TLS_ID = "C"
SPEED_MS = 13.89  # 50 km/h
FEEDER_M = 50.0
EXIT_M = 200.0
GENERATOR_VERSION = 2  # 2: heterogeneous drivers (a vTypeDistribution)
# The single vType of generator version 1 (``drivers=None``), as SUMO reads it.
ONE_VTYPE_XML = '<vType id="car" length="5" minGap="2.5" accel="2.6" decel="4.5" sigma="0.5" speedDev="0.1"/>'
# The base of the mix: version 1's driver with sigma 0.1 instead of 0.5 (the spread of tau below
# raises the mean headway, less dawdling brings it back to about 2 s); SUMO's defaults otherwise.
BASE_VTYPE = VehicleType(length=5.0, minGap=2.5, accel=2.6, decel=4.5, sigma=0.1, tau=1.0, speedDev=0.1)
# tau at or above the env's 1 s step (Krauss needs tau >= step length), so its spread is a right
# tail: a coefficient of variation of 0.9 before the floor. `python -m train.headways
# --seed K`, K = 0..5: mean 2.01-2.10 s, SD 0.42-0.54 s (one vType, seed 0: 1.97 and 0.18).
ENV_DRIVERS = DriverMix(tau_cv=0.9, accel_cv=0.3, decel_cv=0.1, min_gap_sd=0.5, startup_delay_s=0.3,
                        startup_delay_sd=0.3, speed_dev=0.1, tau_floor=1.0)
# the saturation flow the default intersection's drivers (ENV_DRIVERS) have on its through-and-right lanes:
# `python -m train.headways` gives 1,724 veh/h/lane (SUMO seed 0) and 1,757 (seed 1)
ENV_SATURATION_FLOW_VEH_H = 1720.0


@dataclass(frozen=True)
class DemandPeriod:
    """Flows (veh/h) of one demand period for the two axes.

    :param ns_through: through flow of each of the N and S approaches (veh/h).
    :param ns_right: right-turn flow of each of the N and S approaches (veh/h).
    :param ns_left: left-turn flow of each of the N and S approaches (veh/h).
    :param ew_through: through flow of each of the E and W approaches (veh/h).
    :param ew_right: right-turn flow of each of the E and W approaches (veh/h).
    :param ew_left: left-turn flow of each of the E and W approaches (veh/h).
    """

    ns_through: float
    ns_right: float
    ns_left: float
    ew_through: float
    ew_right: float
    ew_left: float

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            number(f"demand {name} (veh/h)", value, 0.0, 3600.0)

    def flow(self, approach: str, movement: str) -> float:
        """Flow (veh/h) of ``movement`` on ``approach``.

        :param approach: one of ``N``, ``E``, ``S``, ``W``.
        :param movement: one of ``right``, ``through``, ``left``.
        """
        axis = "ns" if approach in ("N", "S") else "ew"
        return float(getattr(self, f"{axis}_{movement}"))


NS_HEAVY = DemandPeriod(ns_through=520.0, ns_right=90.0, ns_left=110.0, ew_through=220.0, ew_right=50.0, ew_left=50.0)
EW_HEAVY = DemandPeriod(ns_through=220.0, ns_right=50.0, ns_left=50.0, ew_through=520.0, ew_right=90.0, ew_left=110.0)


@dataclass(frozen=True)
class ScenarioConfig:
    """Parameters of the default scenario (everything that changes the generated files).

    :param approach_length_m: length of each approach, upstream boundary to stop bar (m).
    :param periods: demand periods, each lasting ``episode_seconds / len(periods)``.
    :param episode_seconds: episode length (s); the demand periods are spread over it.
    :param begin_time: simulation time at which the episode starts (s).
    :param demand_scale: factor applied to every flow.
    :param min_green: minimum green of the actuated program (s).
    :param max_green: maximum green of the actuated program (s).
    :param yellow_time: yellow of the actuated program (s).
    :param all_red_time: all-red of the actuated program (s).
    :param drivers: the driver mix of the vehicle types (:data:`ENV_DRIVERS`), or ``None`` for
        one vType for every vehicle (generator version 1's).
    :param driver_types: how many vTypes the distribution holds.
    :param driver_seed: seed of the vTypes' attributes (``numpy.random.default_rng``).
    """

    approach_length_m: float = 400.0
    periods: tuple[DemandPeriod, ...] = field(default=(NS_HEAVY, EW_HEAVY))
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
        if self.drivers is not None and not isinstance(self.drivers, DriverMix):
            raise InputError(f"drivers must be a DriverMix or None, got {type(self.drivers).__name__}")
        number("driver_types", self.driver_types, 1, 10000, integer=True)
        number("driver_seed", self.driver_seed, 0, integer=True)
        number("approach_length_m", self.approach_length_m, 20.0, 5000.0)
        if not self.periods or not all(isinstance(p, DemandPeriod) for p in self.periods):
            raise InputError("periods must be a non-empty tuple of DemandPeriod")
        object.__setattr__(self, "periods", tuple(self.periods))
        number("demand_scale", self.demand_scale, 0.0, low_open=True)
        for p in self.periods:
            for a in APPROACHES:
                for m in MOVEMENTS:
                    if p.flow(a, m) * self.demand_scale > 3600.0:
                        raise InputError("demand_scale makes a flow exceed one vehicle per second (3600 veh/h)")

    def period_bounds(self) -> list[tuple[float, float]]:
        """Begin and end (simulation seconds) of each demand period."""
        span = float(self.episode_seconds) / len(self.periods)
        b = float(self.begin_time)
        return [(b + i * span, b + (i + 1) * span) for i in range(len(self.periods))]

    def demand_veh_h(self) -> dict[str, dict[str, float]]:
        """Time-averaged demand over the episode, ``{approach: {movement: veh/h}}``."""
        return {
            a: {m: self.demand_scale * sum(p.flow(a, m) for p in self.periods) / len(self.periods) for m in MOVEMENTS}
            for a in APPROACHES
        }

    def period_demand_veh_h(self) -> list[dict[str, dict[str, float]]]:
        """Demand of each period, ``[{approach: {movement: veh/h}}]``."""
        return [{a: {m: self.demand_scale * p.flow(a, m) for m in MOVEMENTS} for a in APPROACHES} for p in self.periods]


@dataclass(frozen=True)
class ScenarioFiles:
    """Paths of a generated scenario.

    :param net_file: the ``.net.xml``.
    :param route_file: the ``.rou.xml``.
    :param folder: the cache folder holding both.
    """

    net_file: Path
    route_file: Path
    folder: Path


def approach_edge(approach: str) -> str:
    """Edge id of an approach (``"N"`` -> ``"N2C"``).

    :param approach: one of ``N``, ``E``, ``S``, ``W``.
    """
    return f"{approach}2C"


def green_states() -> list[str]:
    """The four green states (12 links, index ``3 * approach + movement``)."""

    def state(approaches: str, movements: tuple[str, ...]) -> str:
        s = []
        for a in APPROACHES:
            for m in MOVEMENTS:
                s.append("G" if a in approaches and m in movements else "r")
        return "".join(s)

    return [
        state("NS", ("right", "through")),
        state("NS", ("left",)),
        state("EW", ("right", "through")),
        state("EW", ("left",)),
    ]


def _plain_xml(cfg: ScenarioConfig) -> dict[str, str]:
    length = float(cfg.approach_length_m)
    # a small junction radius keeps internal lanes short; the explicit edge lengths below
    # make each approach exactly `length` metres whatever geometry netconvert computes
    r1 = length + 15.0
    r0 = r1 + FEEDER_M
    nodes = ['<nodes>', f'  <node id="{TLS_ID}" x="0" y="0" type="traffic_light" tl="{TLS_ID}" radius="8"/>']
    edges = ["<edges>"]
    for a in APPROACHES:
        dx, dy = _DIRECTION[a]
        nodes.append(f'  <node id="{a}0" x="{dx * r0:g}" y="{dy * r0:g}" type="priority"/>')
        nodes.append(f'  <node id="{a}1" x="{dx * r1:g}" y="{dy * r1:g}" type="priority"/>')
        nodes.append(f'  <node id="{a}2" x="{dx * (EXIT_M + 15.0):g}" y="{dy * (EXIT_M + 15.0):g}" type="priority"/>')
        common = f'numLanes="2" speed="{SPEED_MS}"'
        edges.append(f'  <edge id="{a}F" from="{a}0" to="{a}1" {common} length="{FEEDER_M:g}"/>')
        edges.append(f'  <edge id="{a}2C" from="{a}1" to="{TLS_ID}" {common} length="{length:g}"/>')
        edges.append(f'  <edge id="C2{a}" from="{TLS_ID}" to="{a}2" {common} length="{EXIT_M:g}"/>')
    nodes.append("</nodes>")
    edges.append("</edges>")
    cons = ["<connections>"]
    for a in APPROACHES:
        cons.append(f'  <connection from="{a}F" to="{a}2C" fromLane="0" toLane="0"/>')
        cons.append(f'  <connection from="{a}F" to="{a}2C" fromLane="1" toLane="1"/>')
        for m in MOVEMENTS:
            dest = _DESTINATION[a][m]
            lane = 1 if m == "left" else 0
            to_lane = 1 if m == "left" else 0
            cons.append(f'  <connection from="{a}2C" to="C2{dest}" fromLane="{lane}" toLane="{to_lane}"/>')
    cons.append("</connections>")
    greens = green_states()
    tll = ["<tlLogics>", f'  <tlLogic id="{TLS_ID}" type="actuated" programID="actuated" offset="0">']
    limits = [(cfg.min_green, cfg.max_green), (5.0, cfg.max_green / 2), (cfg.min_green, cfg.max_green), (5.0, cfg.max_green / 2)]
    for i, g in enumerate(greens):
        nxt = greens[(i + 1) % len(greens)]
        yellow = "".join("y" if c == "G" and n != "G" else c for c, n in zip(g, nxt))
        red = "".join("r" if c == "G" and n != "G" else c for c, n in zip(g, nxt))
        lo, hi = limits[i]
        tll.append(f'    <phase duration="{lo:g}" minDur="{lo:g}" maxDur="{hi:g}" state="{g}"/>')
        tll.append(f'    <phase duration="{cfg.yellow_time:g}" state="{yellow}"/>')
        if cfg.all_red_time > 0:
            tll.append(f'    <phase duration="{cfg.all_red_time:g}" state="{red}"/>')
    tll.append("  </tlLogic>")
    for ai, a in enumerate(APPROACHES):
        for mi, m in enumerate(MOVEMENTS):
            dest = _DESTINATION[a][m]
            lane = 1 if m == "left" else 0
            tll.append(
                f'  <connection from="{a}2C" to="C2{dest}" fromLane="{lane}" toLane="{lane}" tl="{TLS_ID}" linkIndex="{3 * ai + mi}"/>'
            )
    tll.append("</tlLogics>")
    return {"nod.xml": "\n".join(nodes) + "\n", "edg.xml": "\n".join(edges) + "\n",
            "con.xml": "\n".join(cons) + "\n", "tll.xml": "\n".join(tll) + "\n"}


def vtypes_xml(cfg: ScenarioConfig) -> list[str]:
    """The ``car`` type: one vType, or a ``vTypeDistribution`` drawn from ``cfg.drivers``."""
    if cfg.drivers is None:
        return [ONE_VTYPE_XML]
    drawn = cfg.drivers.draw(BASE_VTYPE, cfg.driver_types, np.random.default_rng(cfg.driver_seed))
    return ['<vTypeDistribution id="car">', *(f"  {t.xml(f'car{i:03d}')}" for i, t in enumerate(drawn)),
            "</vTypeDistribution>"]


def _routes_xml(cfg: ScenarioConfig) -> str:
    lines = ['<routes>', *(f"  {line}" for line in vtypes_xml(cfg))]
    for a in APPROACHES:
        for m in MOVEMENTS:
            dest = _DESTINATION[a][m]
            lines.append(f'  <route id="{a}_{m}" edges="{a}F {a}2C C2{dest}"/>')
    for k, (begin, end) in enumerate(cfg.period_bounds()):
        period = cfg.periods[k]
        for a in APPROACHES:
            for m in MOVEMENTS:
                p = cfg.demand_scale * period.flow(a, m) / 3600.0
                if p <= 0:
                    continue
                lane = "1" if m == "left" else "0"
                lines.append(
                    f'  <flow id="{a}_{m}_p{k}" type="car" route="{a}_{m}" begin="{begin:g}" end="{end:g}" '
                    f'probability="{p:.6f}" departLane="{lane}" departSpeed="max"/>'
                )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def sumo_version() -> str:
    """Version of the installed eclipse-sumo wheel (part of every cache key)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("eclipse-sumo")
    except PackageNotFoundError:
        return "unknown"


def netconvert_binary() -> str:
    """Path of netconvert (the PyPI eclipse-sumo binary, found with sumolib.checkBinary)."""
    from envs.sumo import sumo_binary

    return sumo_binary("netconvert")


def default_cache_dir() -> Path:
    """``results/cache/env`` of the repository this package lives in, else ``~/.cache/probecount/env``."""
    root = Path(__file__).resolve().parent.parent
    if (root / "pyproject.toml").is_file():
        return root / "results" / "cache" / "env"
    return Path.home() / ".cache" / "probecount" / "env"


def cache_key(cfg: ScenarioConfig) -> str:
    """SHA-256 (first 16 hex digits) of the scenario's parameters, generator and SUMO version.

    :param cfg: the scenario parameters.
    """
    payload = json.dumps([asdict(cfg), GENERATOR_VERSION, sumo_version()], sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def build_scenario(cfg: ScenarioConfig, cache_dir: str | os.PathLike | None = None) -> ScenarioFiles:
    """Generate the network (netconvert) and route file once; return their paths (cached).

    :param cfg: the scenario parameters.
    :param cache_dir: parent folder of the cache (default :func:`default_cache_dir`).
    """
    parent = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    folder = parent / f"intersection-{cache_key(cfg)}"
    files = ScenarioFiles(folder / "intersection.net.xml", folder / "intersection.rou.xml", folder)
    if files.net_file.is_file() and files.route_file.is_file():
        return files
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".building-", dir=parent))
    try:
        inputs = _plain_xml(cfg)
        for suffix, text in inputs.items():
            (tmp / f"plain.{suffix}").write_text(text)
        cmd = [
            netconvert_binary(),
            "--node-files", str(tmp / "plain.nod.xml"),
            "--edge-files", str(tmp / "plain.edg.xml"),
            "--connection-files", str(tmp / "plain.con.xml"),
            "--tllogic-files", str(tmp / "plain.tll.xml"),
            "--no-turnarounds", "true",
            "--no-warnings", "true",
            "--output-file", str(tmp / "intersection.net.xml"),
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"netconvert failed: {proc.stderr.strip() or proc.stdout.strip()}")
        (tmp / "intersection.rou.xml").write_text(_routes_xml(cfg))
        (tmp / "scenario.json").write_text(json.dumps(asdict(cfg), indent=1, default=str))
        try:
            os.replace(tmp, folder)
        except OSError:
            # another process finished first: its files are identical (same key)
            if not (files.net_file.is_file() and files.route_file.is_file()):
                raise
    finally:
        if tmp.exists():
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
    return files

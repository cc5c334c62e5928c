"""The paper's test approach as a SUMO network, generated from code.

Geometry (one lane, straight, west to east)::

    src --feeder (300 m)--> [up] --approach (L m)--> [down] --exit (200 m)--> sink

``up`` is the upstream signal that meters arrivals into the approach and ``down`` the
downstream signal whose stop bar ends the approach. The upstream observer is the start of
the approach lane (just past the upstream stop bar), the stop-bar observer its end. The
junction internal lanes that netconvert builds are 0.1 m long, so the approach edge is
exactly ``L`` metres.

Both signals: 120 s cycle, 57 s green, 3 s yellow (the paper's 3 s amber plus all-red),
60 s red, i.e. a 50:50 split. The offset (downstream green onset minus upstream green
onset) is :data:`DEFAULT_OFFSET_S` = 90 s: the upstream green starts 30 s after the
downstream one, so most of the platoon each upstream green releases reaches the stop bar
during the downstream red and waits. The paper does not give the offset; 90 s is the one
that reproduces the mean counts its tables imply (RMSE / RRMSE), measured with seed 11:

=====================  =====  =====  =====  =====  ===================
offset (s)              0      30     60     90     paper (implied)
=====================  =====  =====  =====  =====  ===================
74 m, 650 veh/h        2.4    3.3    5.8    7.4    7.2 (Table V)
400 m, v/c 0.2         2.6    2.0    2.6    3.9    3.3 (Table VIII)
400 m, v/c 0.5         7.2    5.0    6.8    10.4   9.5
400 m, v/c 0.8         14.4   8.4    11.5   17.3   18.3
400 m, v/c 1.1         19.5   13.2   15.3   23.8   33.1
=====================  =====  =====  =====  =====  ===================

(On 74 m the mean travel time is then 40 s against 6.7 s at free flow, as in the field
data.) Offsets of 70-80 s make the platoon fill the 74 m approach (11.8 vehicles at jam
density) and block the upstream junction, so 650 veh/h is no longer served. Even at 90 s
short approaches spill back under oversaturation: at v/c 1.1 the pair of signals serves
660 veh/h on 74 m, 780 on 150 m, 814 on 200 m, 839 on 300 m and 858 on 400 m. Because
the upstream signal meters arrivals at its own capacity, counts at v/c >= 1 stop growing
(about 22-24 vehicles on 400 m) while the paper's keep growing (26.9 at 1.0, 33.1 at 1.1),
as they do here without the upstream signal (``upstream_signal=False``: 32.0 and 42.1).

Nothing here runs at import time; :func:`build_network` calls netconvert (the PyPI
``eclipse-sumo`` binary) when asked.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import tempfile
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from estimation.checks import InputError, number

SPEED_LIMIT_KMH = 40.0
SPEED_LIMIT_MS = SPEED_LIMIT_KMH / 3.6
JAM_DENSITY_VEH_KM = 160.0
JAM_SPACING_M = 1000.0 / JAM_DENSITY_VEH_KM  # 6.25 m = vehicle length + minGap
SATURATION_FLOW_VEH_H = 1800.0
CYCLE_S = 120.0
GREEN_S = 57.0
YELLOW_S = 3.0  # the paper's "3 s amber plus all-red"
RED_S = CYCLE_S - GREEN_S - YELLOW_S  # 60 s
CAPACITY_VEH_H = SATURATION_FLOW_VEH_H * GREEN_S / CYCLE_S  # 855 veh/h, the paper's capacity
PAPER_LENGTHS_M = (74.0, 150.0, 200.0, 300.0, 400.0)
DEFAULT_OFFSET_S = 90.0
FEEDER_M = 300.0
EXIT_M = 200.0

APPROACH_EDGE = "approach"
APPROACH_LANE = "approach_0"
ROUTE_EDGES = ("feeder", APPROACH_EDGE, "exit")
UPSTREAM_TLS = "up"
DOWNSTREAM_TLS = "down"


@dataclass(frozen=True)
class SignalTiming:
    """Fixed-time plan of one signal, in the time frame of the trips it goes with.

    Green is ``[green_start_s + k * cycle_s, green_start_s + k * cycle_s + green_s)`` for
    every integer k, then ``yellow_s`` of yellow and ``red_s`` of red.
    """

    cycle_s: float = CYCLE_S
    green_s: float = GREEN_S
    yellow_s: float = YELLOW_S
    red_s: float = RED_S
    green_start_s: float = 0.0

    def is_green(self, t: float) -> bool:
        """Whether the signal shows green at time ``t``."""
        return (t - self.green_start_s) % self.cycle_s < self.green_s

    def green_starts(self, t0: float, t1: float) -> list[float]:
        """Onsets of green in ``[t0, t1)``."""
        k = -(-(t0 - self.green_start_s) // self.cycle_s)  # ceil
        starts = []
        t = self.green_start_s + k * self.cycle_s
        while t < t1:
            starts.append(float(t))
            t += self.cycle_s
        return starts


def downstream_timing(warmup_s: float = 0.0) -> SignalTiming:
    """Plan of the downstream signal (the approach's stop bar) in the trips' time frame.

    In simulation time the downstream green starts at 0 mod 120 s; the trips subtract the
    warm-up, so in theirs green starts at ``-warmup_s mod 120``: 0 for the default warm-up
    of 960 s (8 cycles). ``Scenario.timing`` gives it for a scenario.
    """
    return SignalTiming(green_start_s=float((-warmup_s) % CYCLE_S))


def upstream_timing(warmup_s: float = 0.0, offset_s: float = DEFAULT_OFFSET_S) -> SignalTiming:
    """Plan of the upstream signal in the trips' time frame: green ``offset_s`` before downstream."""
    return SignalTiming(green_start_s=float((-warmup_s - offset_s) % CYCLE_S))


@dataclass(frozen=True)
class VehicleType:
    """SUMO vType attributes (Krauss car following). See :data:`CALIBRATED_VTYPE`."""

    length: float = 5.0
    minGap: float = 1.25
    accel: float = 2.6
    decel: float = 4.5
    emergencyDecel: float = 9.0
    sigma: float = 0.5
    tau: float = 1.0
    speedFactor: float = 1.0
    speedDev: float = 0.0
    startupDelay: float = 0.0
    maxSpeed: float = 50.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            object.__setattr__(self, name, number(f"vehicle type {name}", value))  # 0 and 0.0 give one cache key
        for name in ("length", "accel", "decel"):
            number(f"vehicle type {name}", getattr(self, name), 0.0, low_open=True)
        number("vehicle type minGap", self.minGap, 0.0)
        number("vehicle type sigma", self.sigma, 0.0, 1.0)

    def xml(self, type_id: str = "car") -> str:
        """The ``<vType>`` element."""
        attrs = " ".join(f'{k}="{v:g}"' for k, v in asdict(self).items())
        return f'<vType id="{type_id}" carFollowModel="Krauss" {attrs}/>'


# Calibrated with `python -m estimation.sim calibrate` (400 m, v/c 1.2, offset 90 s, 1 h
# after a 16 min warm-up, step 0.5 s, SUMO 1.28.0). Only tau moved from SUMO's Krauss
# defaults; length + minGap = 6.25 m is the paper's jam density, speedDev 0 makes 40 km/h
# everybody's desired speed. One vType for every vehicle (``Scenario(drivers=None)``),
# measured at the downstream stop bar (seeds 1 / 2):
#   tau 1.00: saturation flow 2135 veh/h, capacity 1003 veh/h (offset 0 s)
#   tau 1.25: 1847 / 1847 veh/h, capacity 870 / 870 veh/h
#   tau 1.30: 1800 / 1798 veh/h, capacity 862 / 862 veh/h   <- ONE_TYPE_VTYPE (paper: 1800, 855)
#   tau 1.35: 1754 / 1753 veh/h, capacity 840 / 840 veh/h
# With the heterogeneous drivers (HETEROGENEOUS_DRIVERS, the default) tau is the mean of
# the drivers' lognormal tau; `python -m estimation.sim headways` (30 min, seed 1): mean
# tau 1.25 s gives 1800 veh/h, 1.30 s gives 1753 (capacity 846 and 832 veh/h).
CALIBRATED_VTYPE = VehicleType(tau=1.25)
ONE_TYPE_VTYPE = VehicleType(tau=1.3)


def _lognormal(rng, mean: float, cv: float, size: int):
    """Lognormal draws of mean ``mean`` and coefficient of variation ``cv`` (``cv = 0``: all ``mean``)."""
    import numpy as np

    if cv == 0.0:
        return np.full(size, float(mean))
    s = float(np.sqrt(np.log1p(cv * cv)))
    return rng.lognormal(np.log(mean) - s * s / 2.0, s, size)


@dataclass(frozen=True)
class DriverMix:
    """Heterogeneous drivers: each vehicle's vType drawn around a base :class:`VehicleType`.

    SUMO's Krauss drivers of one vType discharge a standing queue at nearly constant headways
    (standard deviation about 0.03 s); field saturation headways spread far more. A mix draws,
    per vehicle, ``tau`` and ``accel`` (lognormal, coefficient of variation ``tau_cv`` and
    ``accel_cv``, mean the base type's), ``decel`` (lognormal, ``decel_cv``), ``minGap``
    (normal, ``min_gap_sd``, at least 0.5 m; ``length`` moves the other way so that
    length + minGap, the jam spacing, keeps the base type's mean), ``startupDelay`` (gamma,
    mean ``startup_delay_s`` and standard deviation ``startup_delay_sd``: the delay before a
    stopped vehicle moves off) and ``speedFactor`` (normal, ``speed_dev``, in [0.8, 1.2]).
    Every value comes from ``numpy.random.default_rng`` seeded by the caller.

    :param tau_floor: smallest tau drawn (s); keep it at or above the step length.
    """

    tau_cv: float = 0.0
    accel_cv: float = 0.0
    decel_cv: float = 0.0
    min_gap_sd: float = 0.0
    startup_delay_s: float = 0.0
    startup_delay_sd: float = 0.0
    speed_dev: float = 0.0
    tau_floor: float = 0.5

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            object.__setattr__(self, name, number(f"driver mix {name}", value, 0.0))
        for name in ("tau_cv", "accel_cv", "decel_cv", "speed_dev"):
            number(f"driver mix {name}", getattr(self, name), 0.0, 1.0)
        if self.startup_delay_sd > 0 and self.startup_delay_s == 0:
            raise InputError("driver mix startup_delay_sd needs startup_delay_s > 0")

    def draw(self, base: VehicleType, size: int, rng) -> list[VehicleType]:
        """``size`` vehicle types drawn around ``base`` with ``rng`` (a numpy Generator)."""
        import numpy as np

        tau = np.maximum(_lognormal(rng, base.tau, self.tau_cv, size), self.tau_floor)
        accel = _lognormal(rng, base.accel, self.accel_cv, size)
        decel = _lognormal(rng, base.decel, self.decel_cv, size)
        spacing = base.length + base.minGap
        gap = np.clip(base.minGap + self.min_gap_sd * rng.standard_normal(size), 0.5, spacing - 3.0)
        if self.startup_delay_s > 0 and self.startup_delay_sd > 0:
            shape = (self.startup_delay_s / self.startup_delay_sd) ** 2
            delay = rng.gamma(shape, self.startup_delay_s / shape, size)
        else:
            delay = np.full(size, self.startup_delay_s + base.startupDelay)
        speed = np.clip(base.speedFactor + self.speed_dev * rng.standard_normal(size), 0.8, 1.2)
        return [
            replace(base, tau=round(float(t), 3), accel=round(float(a), 3), decel=round(float(d), 3),
                    emergencyDecel=max(base.emergencyDecel, round(float(d), 3)), minGap=round(float(g), 3),
                    length=round(spacing - round(float(g), 3), 3), startupDelay=round(float(s), 3),
                    speedFactor=round(float(f), 3), speedDev=0.0)
            for t, a, d, g, s, f in zip(tau, accel, decel, gap, delay, speed)
        ]


# Drivers of the study's simulation (``Scenario.drivers``), chosen with
# `python -m estimation.sim headways` (400 m, v/c 1.2, seed 1): saturated queue discharge
# headways (5th queued vehicle on) of mean about 2 s and standard deviation in 0.4-0.8 s,
# where one vType gives about 0.03 s. See docs/reproduction.md, "Heterogeneous drivers".
HETEROGENEOUS_DRIVERS = DriverMix(tau_cv=0.5, accel_cv=0.2, decel_cv=0.1, min_gap_sd=0.3,
                                  startup_delay_s=0.3, startup_delay_sd=0.3)


def pypi_sumo_home() -> str:
    """SUMO_HOME of the PyPI ``eclipse-sumo`` package (never a system SUMO)."""
    try:
        import sumo  # the eclipse-sumo wheel; importing it only sets SUMO_HOME if unset
    except ImportError:
        raise InputError("the eclipse-sumo package is not installed (pip install eclipse-sumo)") from None
    return str(sumo.SUMO_HOME)


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary of the PyPI package, found with ``sumolib.checkBinary``."""
    import sumolib

    home = pypi_sumo_home()
    binary = sumolib.checkBinary(name, bindir=os.path.join(home, "bin"))
    if not os.path.isfile(binary) or Path(binary).resolve().parent != Path(home, "bin").resolve():
        raise InputError(f"{name}: expected the PyPI eclipse-sumo binary in {home}/bin, found {binary!r}")
    return binary


def sumo_version() -> str:
    """Versions of the installed SUMO wheels, e.g. ``eclipse-sumo 1.28.0, libsumo 1.28.0``."""
    from importlib.metadata import PackageNotFoundError, version

    parts = []
    for package in ("eclipse-sumo", "libsumo"):
        try:
            parts.append(f"{package} {version(package)}")
        except PackageNotFoundError:
            parts.append(f"{package} missing")
    return ", ".join(parts)


def _tl_logic(tls_id: str, offset_s: float) -> str:
    # SUMO's offset delays the program: with offset o the first phase (green) starts at o.
    return (
        f'  <tlLogic id="{tls_id}" type="static" programID="paper" offset="{offset_s:g}">\n'
        f'    <phase duration="{GREEN_S:g}" state="G"/>\n'
        f'    <phase duration="{YELLOW_S:g}" state="y"/>\n'
        f'    <phase duration="{RED_S:g}" state="r"/>\n'
        f"  </tlLogic>\n"
    )


def plain_xml(length_m: float, offset_s: float = DEFAULT_OFFSET_S, upstream_signal: bool = True) -> dict[str, str]:
    """The plain-XML inputs of netconvert: ``{suffix: text}`` for nodes, edges, connections, tll.

    With ``upstream_signal=False`` the upstream node is a plain priority junction (arrivals
    reach the approach unmetered); the offset then has no effect.
    """
    x_up = FEEDER_M
    x_down = FEEDER_M + length_m
    x_end = x_down + EXIT_M
    speed = f"{SPEED_LIMIT_MS:.6f}"
    up_type = f'type="traffic_light" tl="{UPSTREAM_TLS}"' if upstream_signal else 'type="priority"'
    nodes = (
        "<nodes>\n"
        '  <node id="src" x="0" y="0" type="priority"/>\n'
        f'  <node id="{UPSTREAM_TLS}" x="{x_up:g}" y="0" {up_type}/>\n'
        f'  <node id="{DOWNSTREAM_TLS}" x="{x_down:g}" y="0" type="traffic_light" tl="{DOWNSTREAM_TLS}"/>\n'
        f'  <node id="sink" x="{x_end:g}" y="0" type="priority"/>\n'
        "</nodes>\n"
    )
    edges = (
        "<edges>\n"
        f'  <edge id="feeder" from="src" to="{UPSTREAM_TLS}" numLanes="1" speed="{speed}" length="{FEEDER_M:g}"/>\n'
        f'  <edge id="{APPROACH_EDGE}" from="{UPSTREAM_TLS}" to="{DOWNSTREAM_TLS}" numLanes="1" speed="{speed}" length="{length_m:g}"/>\n'
        f'  <edge id="exit" from="{DOWNSTREAM_TLS}" to="sink" numLanes="1" speed="{speed}" length="{EXIT_M:g}"/>\n'
        "</edges>\n"
    )
    connections = (
        "<connections>\n"
        f'  <connection from="feeder" to="{APPROACH_EDGE}" fromLane="0" toLane="0"/>\n'
        f'  <connection from="{APPROACH_EDGE}" to="exit" fromLane="0" toLane="0"/>\n'
        "</connections>\n"
    )
    # Downstream green starts at 0 mod cycle; upstream green offset_s earlier.
    upstream = _tl_logic(UPSTREAM_TLS, (-offset_s) % CYCLE_S) if upstream_signal else ""
    tll = "<tlLogics>\n" + upstream + _tl_logic(DOWNSTREAM_TLS, 0.0) + "</tlLogics>\n"
    return {"nod.xml": nodes, "edg.xml": edges, "con.xml": connections, "tll.xml": tll}


def detectors_xml(length_m: float) -> str:
    """E1 induction loops at the start, middle and stop bar (end) of the approach lane."""
    loops = {"entry": 0.0, "middle": length_m / 2.0, "exit": length_m}
    body = "".join(
        f'  <inductionLoop id="{name}" lane="{APPROACH_LANE}" pos="{pos:g}" period="100000" file="NUL"/>\n'
        for name, pos in loops.items()
    )
    return f"<additional>\n{body}</additional>\n"


def check_length(length_m: float) -> float:
    """Validate an approach length (m)."""
    return number("approach length (m)", length_m, 10.0, 5000.0)


def check_offset(offset_s: float) -> float:
    """Validate a signal offset (s)."""
    return number("signal offset (s)", offset_s, 0.0, CYCLE_S, high_open=True)


def build_network(
    length_m: float, cache_dir: str | os.PathLike, offset_s: float = DEFAULT_OFFSET_S, upstream_signal: bool = True
) -> Path:
    """Write the plain XML and run netconvert once; return the ``.net.xml`` path (cached).

    The file name carries a hash of the inputs and the SUMO version, so a cached network
    is reused only if it came from the same XML and netconvert. Written atomically: two
    processes building the same network at once do not corrupt it.
    """
    length_m = check_length(length_m)
    offset_s = check_offset(offset_s)
    inputs = plain_xml(length_m, offset_s, upstream_signal)
    key = hashlib.sha256(json.dumps([inputs, sumo_version()], sort_keys=True).encode()).hexdigest()[:12]
    folder = Path(cache_dir) / "networks"
    kind = f"offset{offset_s:g}s" if upstream_signal else "unsignalized-entry"
    net = folder / f"approach-{length_m:g}m-{kind}-{key}.net.xml"
    if net.is_file():
        return net
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
        paths = {}
        for suffix, text in inputs.items():
            paths[suffix] = Path(tmp, f"approach.{suffix}")
            paths[suffix].write_text(text)
        out = Path(tmp, "approach.net.xml")
        cmd = [
            sumo_binary("netconvert"),
            "--node-files", str(paths["nod.xml"]),
            "--edge-files", str(paths["edg.xml"]),
            "--connection-files", str(paths["con.xml"]),
            "--tllogic-files", str(paths["tll.xml"]),
            "--no-turnarounds", "true",
            "--precision", "4",
            "--output-file", str(out),
        ]
        env = dict(os.environ, SUMO_HOME=pypi_sumo_home())
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if proc.returncode != 0 or not out.is_file():
            message = (proc.stderr or proc.stdout).strip().splitlines()
            raise RuntimeError(f"netconvert failed for {net.name}: {message[-1] if message else proc.returncode}")
        for suffix, path in paths.items():  # keep the plain XML next to the network, for inspection
            os.replace(path, folder / net.name.replace(".net.xml", f".{suffix}"))
        os.replace(out, net)
    return net

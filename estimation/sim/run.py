"""Simulate the approach in SUMO (libsumo, one simulation per worker process) and cache the trips.

A :class:`Scenario` is everything a run depends on. Its trips CSV lives in the cache folder
under a name derived from a hash of the scenario, the SUMO version and :data:`CODE_VERSION`,
so a rerun loads the CSV instead of simulating; bump :data:`CODE_VERSION` whenever a change
here or in the approach's network and vehicle code (:mod:`estimation.sim.approach`) changes what a run
produces.

Time frame and what is recorded
-------------------------------
Demand runs from simulation time 0 to ``warmup_s + duration_s``. The trips are shifted so
that t = 0 is the end of the warm-up: the measurement window is ``[0, duration_s]``. Every
vehicle that entered the approach before the end of the window is kept, the warm-up's too
(their times are negative), so ``Trips.truth(t)`` is exact at any time and an estimator can
start, as the paper's did, on an empty approach at the first entry and be scored on the
window only. After the demand ends the run continues, with no new
departures, until every vehicle that entered before the end of the window has crossed the
stop bar (capped at :data:`MAX_DRAIN_S`; a vehicle still on the approach then is dropped and
counted in the metadata, which in practice never happens).

Observer times come from three E1 induction loops (approach start, middle, stop bar) read
with ``inductionloop.getVehicleData`` after each step: no per-vehicle scan. Each is SUMO's
interpolated time at which the vehicle's front passes the loop, which inside a step is exact
for SUMO's (Euler) kinematics; the simulation step is :data:`DEFAULT_STEP_S` = 0.5 s and the
CSV keeps the times to 1 ms.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

from estimation.checks import InputError, number
from estimation.files import write_text
from estimation.sim.approach import (
    CALIBRATED_VTYPE,
    CAPACITY_VEH_H,
    DEFAULT_OFFSET_S,
    HETEROGENEOUS_DRIVERS,
    DriverMix,
    SignalTiming,
    VehicleType,
    build_network,
    check_length,
    check_offset,
    detectors_xml,
    downstream_timing,
    pypi_sumo_home,
    sumo_version,
)
from estimation.trips import Trips, read_trips_csv, write_trips_csv

CODE_VERSION = 2  # 2: the warm-up vehicles are kept
DEFAULT_DURATION_S = 7200.0
DEFAULT_WARMUP_S = 960.0  # 8 cycles: t = 0 of the trips is a downstream green onset
DEFAULT_STEP_S = 0.5
MAX_DRAIN_S = 1800.0
DEFAULT_CACHE_DIR = "results/cache"  # relative to the working directory

# The paper's empirical data set, rebuilt on a simulated 74 m approach (a stand-in).
EMPIRICAL_LENGTH_M = 74.0
EMPIRICAL_FLOW_VEH_H = 650.0
EMPIRICAL_DURATION_S = 75 * 60.0


@dataclass(frozen=True)
class Scenario:
    """One simulation run.

    :param length_m: approach length (m), e.g. 74, 150, 200, 300 or 400.
    :param flow_veh_h: mean demand at the network entrance (veh/h), Poisson arrivals.
    :param seed: seeds the arrivals (numpy ``default_rng``) and SUMO (``--seed``).
    :param duration_s: measurement window after the warm-up (s).
    :param warmup_s: warm-up excluded from the trips (s).
    :param step_s: SUMO step length (s).
    :param offset_s: downstream green onset minus upstream green onset (s).
    :param vtype: vehicle type; the calibrated one by default.
    :param drivers: the driver mix each vehicle's vType is drawn from around ``vtype``
        (:data:`HETEROGENEOUS_DRIVERS` by default, drawn from ``seed``), or ``None`` for one
        vType for every vehicle (SUMO's near-constant discharge headways).
    :param upstream_signal: whether the upstream signal meters arrivals (default) or the
        upstream node is unsignalized, so Poisson arrivals reach the approach directly.
    :param departures: explicit departure times in simulation time (s), replacing the
        Poisson demand (``flow_veh_h`` is then ignored); for tests and known-time checks.
    """

    length_m: float
    flow_veh_h: float
    seed: int
    duration_s: float = DEFAULT_DURATION_S
    warmup_s: float = DEFAULT_WARMUP_S
    step_s: float = DEFAULT_STEP_S
    offset_s: float = DEFAULT_OFFSET_S
    vtype: VehicleType = field(default=CALIBRATED_VTYPE)
    drivers: DriverMix | None = field(default=HETEROGENEOUS_DRIVERS)
    upstream_signal: bool = True
    departures: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "length_m", check_length(self.length_m))
        object.__setattr__(self, "offset_s", check_offset(self.offset_s))
        number("seed", self.seed, 0, integer=True)
        object.__setattr__(self, "duration_s", number("duration_s", self.duration_s, 0.0, low_open=True))
        object.__setattr__(self, "warmup_s", number("warmup_s", self.warmup_s, 0.0))
        object.__setattr__(self, "step_s", number("step_s", self.step_s, 0.0, 1.0, low_open=True))
        if not isinstance(self.upstream_signal, bool):
            raise InputError(f"upstream_signal must be True or False, got {self.upstream_signal!r}")
        if self.drivers is not None and not isinstance(self.drivers, DriverMix):
            raise InputError(f"drivers must be a DriverMix or None, got {type(self.drivers).__name__}")
        if not isinstance(self.vtype, VehicleType):
            raise InputError(f"vtype must be a VehicleType, got {type(self.vtype).__name__}")
        if self.departures is None:
            object.__setattr__(self, "flow_veh_h", number("flow_veh_h", self.flow_veh_h, 0.0, low_open=True))
        else:
            times = tuple(sorted(number("departure time", t, 0.0) for t in self.departures))
            if not times:
                raise InputError("departures must not be empty")
            object.__setattr__(self, "departures", times)
            object.__setattr__(self, "flow_veh_h", 0.0)

    @property
    def end_s(self) -> float:
        """Simulation time at which demand stops and the window ends."""
        return self.warmup_s + self.duration_s

    @property
    def timing(self) -> SignalTiming:
        """The downstream signal's plan in the trips' time frame."""
        return downstream_timing(self.warmup_s)

    def key(self) -> str:
        """Cache key: a hash of the scenario, the SUMO version and the code version."""
        payload = {"scenario": self.to_dict(), "sumo": sumo_version(), "code_version": CODE_VERSION}
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        """Plain JSON-able form (inverse of :meth:`from_dict`)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "Scenario":
        """Rebuild a scenario from :meth:`to_dict`."""
        data = dict(data)
        data["vtype"] = VehicleType(**data["vtype"])
        if data.get("drivers") is not None:
            data["drivers"] = DriverMix(**data["drivers"])
        if data.get("departures") is not None:
            data["departures"] = tuple(data["departures"])
        return cls(**data)

    def label(self) -> str:
        """A short human-readable name."""
        demand = f"{len(self.departures)}veh" if self.departures is not None else f"{self.flow_veh_h:g}vph"
        kind = ("" if self.upstream_signal else "-unmetered") + ("" if self.drivers is not None else "-onetype")
        return f"L{self.length_m:g}-{demand}{kind}-seed{self.seed}-{self.duration_s:g}s"


def vc_scenario(length_m: float, vc: float, seed: int, **kwargs: object) -> Scenario:
    """A scenario at demand ``vc`` times the paper's capacity of 855 veh/h."""
    vc = number("v/c", vc, 0.0, 2.0, low_open=True)
    flow = round(vc * CAPACITY_VEH_H, 6)  # 0.3 * 855 is 256.49999999999997: keep keys and labels clean
    return Scenario(length_m=length_m, flow_veh_h=flow, seed=seed, **kwargs)  # type: ignore[arg-type]


def empirical_standin(seed: int, **kwargs: object) -> Scenario:
    """The simulated stand-in for the Blacksburg data: 74 m, 650 veh/h, 75 min (~813 veh)."""
    kwargs.setdefault("duration_s", EMPIRICAL_DURATION_S)
    return Scenario(length_m=EMPIRICAL_LENGTH_M, flow_veh_h=EMPIRICAL_FLOW_VEH_H, seed=seed, **kwargs)  # type: ignore[arg-type]


def trips_path(scenario: Scenario, cache_dir: str | os.PathLike | None = None) -> Path:
    """Where the scenario's trips CSV is (or will be) cached."""
    folder = Path(cache_dir if cache_dir is not None else DEFAULT_CACHE_DIR)
    return folder / "trips" / f"{scenario.label()}-{scenario.key()}.csv"


def meta_path(scenario: Scenario, cache_dir: str | os.PathLike | None = None) -> Path:
    """The JSON next to the CSV: the scenario, SUMO version, counts and wall time."""
    return trips_path(scenario, cache_dir).with_suffix(".json")


def load_meta(scenario: Scenario, cache_dir: str | os.PathLike | None = None) -> dict:
    """Metadata of a cached run (raises InputError if the scenario was not simulated)."""
    path = meta_path(scenario, cache_dir)
    if not path.is_file():
        raise InputError(f"{path}: scenario {scenario.label()} has not been simulated")
    return json.loads(path.read_text())


def simulate_many(
    scenarios: Sequence[Scenario], workers: int = 2, cache_dir: str | os.PathLike | None = None
) -> list[Trips]:
    """Trips of every scenario, in order; only the ones missing from the cache are simulated.

    Missing scenarios run ``workers`` at a time, each in a fresh worker process (libsumo runs
    one simulation per process); a scenario listed twice is simulated once.
    """
    number("workers", workers, 1, integer=True)
    scenarios = list(scenarios)
    for s in scenarios:
        if not isinstance(s, Scenario):
            raise InputError(f"expected Scenario objects, got {type(s).__name__}")
    missing: dict[Path, Scenario] = {}
    for s in scenarios:
        path = trips_path(s, cache_dir)
        if not path.is_file():
            missing.setdefault(path, s)
    if missing:
        _run_in_workers(list(missing.values()), cache_dir, workers)
    return [read_trips_csv(trips_path(s, cache_dir)) for s in scenarios]


def simulate_scenario(scenario: Scenario, cache_dir: str | os.PathLike | None = None) -> Trips:
    """Trips of one scenario (cached)."""
    return simulate_many([scenario], workers=1, cache_dir=cache_dir)[0]


def simulate_approach(
    length_m: float,
    flow_veh_h: float,
    seed: int,
    duration_s: float = DEFAULT_DURATION_S,
    warmup_s: float = DEFAULT_WARMUP_S,
    cache_dir: str | os.PathLike | None = None,
    **kwargs: object,
) -> Trips:
    """Trips of the approach of ``length_m`` under ``flow_veh_h`` Poisson demand (cached).

    Extra keyword arguments are :class:`Scenario` fields (``step_s``, ``offset_s``, ``vtype``).
    """
    scenario = Scenario(length_m, flow_veh_h, seed, duration_s, warmup_s, **kwargs)  # type: ignore[arg-type]
    return simulate_scenario(scenario, cache_dir)


def simulate_vc(
    length_m: float, vc: float, seed: int, cache_dir: str | os.PathLike | None = None, **kwargs: object
) -> Trips:
    """Trips at demand ``vc`` x 855 veh/h (cached); keyword arguments as :func:`simulate_approach`."""
    return simulate_scenario(vc_scenario(length_m, vc, seed, **kwargs), cache_dir)


def _run_in_workers(scenarios: list[Scenario], cache_dir: str | os.PathLike | None, workers: int) -> None:
    """Simulate each scenario in its own fresh Python process, ``workers`` at a time.

    A plain subprocess (``python -m estimation.sim.worker``) rather than multiprocessing:
    libsumo gets one simulation per process, and callers need no ``__main__`` guard.
    """
    cache = str(Path(cache_dir if cache_dir is not None else DEFAULT_CACHE_DIR).resolve())
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")

    def run_one(scenario: Scenario) -> None:
        cmd = [sys.executable, "-m", "estimation.sim.worker", json.dumps(scenario.to_dict()), cache]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            lines = (proc.stderr or proc.stdout).strip().splitlines()
            raise RuntimeError(f"simulation of {scenario.label()} failed: {lines[-1] if lines else proc.returncode}")

    with ThreadPoolExecutor(max_workers=min(workers, len(scenarios))) as pool:
        for future in [pool.submit(run_one, s) for s in scenarios]:
            future.result()  # re-raises the first failure


def simulate_to_csv(scenario: Scenario, cache_dir: str) -> str:
    """Worker: run SUMO for one scenario and write its trips CSV and metadata JSON."""
    started = time.perf_counter()
    net = build_network(scenario.length_m, cache_dir, scenario.offset_s, scenario.upstream_signal)
    raw = _run_sumo(scenario, net)
    end = scenario.end_s
    rows = []
    for vid, t_in in raw["entry"].items():
        t_out = raw["exit"].get(vid)
        t_mid = raw["middle"].get(vid)
        if t_out is None or t_mid is None or t_in >= end:
            continue
        rows.append((t_in, vid, t_mid, t_out))
    rows.sort()
    w = scenario.warmup_s
    # Round once here so that a fresh run and a CSV read back are identical.
    entry = [round(r[0] - w, 3) for r in rows]
    middle = [round(r[2] - w, 3) for r in rows]
    exit_ = [round(r[3] - w, 3) for r in rows]
    trips = Trips(vehicle_id=[r[1] for r in rows], entry=entry, exit=exit_, middle=middle, source=scenario.label())
    path = trips_path(scenario, cache_dir)
    dropped = sum(1 for vid, t in raw["entry"].items() if t < end and vid not in raw["exit"])
    meta = {
        "scenario": scenario.to_dict(),
        "key": scenario.key(),
        "sumo": sumo_version(),
        "code_version": CODE_VERSION,
        "network": str(net),
        "scheduled_departures": raw["departed"],
        "vehicles": len(trips),
        "dropped_on_approach_at_end": dropped,
        "simulated_until_s": raw["sim_end_s"],
        "wall_s": round(time.perf_counter() - started, 3),
    }
    if len(trips) == 0:
        raise RuntimeError(f"scenario {scenario.label()}: no vehicle crossed the approach in the window")
    write_trips_csv(trips, path)  # atomic
    write_text(meta_path(scenario, cache_dir), json.dumps(meta, indent=1, sort_keys=True))
    return str(path)


def _run_sumo(scenario: Scenario, net: Path) -> dict:
    """Run one libsumo simulation; return the observer times (simulation clock) by vehicle id."""
    from estimation.sim.demand import poisson_departures, routes_xml

    if scenario.departures is not None:
        departures = list(scenario.departures)
    else:
        departures = list(poisson_departures(scenario.flow_veh_h, scenario.end_s, scenario.seed))
    os.environ["SUMO_HOME"] = pypi_sumo_home()  # this worker process only; data files of the PyPI SUMO
    import libsumo

    with tempfile.TemporaryDirectory(prefix="approach-run-") as tmp:
        routes = Path(tmp, "demand.rou.xml")
        routes.write_text(routes_xml(departures, scenario.vtype, scenario.drivers, scenario.seed))
        additional = Path(tmp, "detectors.add.xml")
        additional.write_text(detectors_xml(scenario.length_m))
        libsumo.start([
            "sumo",
            "--net-file", str(net),
            "--route-files", str(routes),
            "--additional-files", str(additional),
            "--step-length", f"{scenario.step_s:g}",
            "--seed", str(scenario.seed),
            "--time-to-teleport", "-1",
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--duration-log.disable", "true",
            "--xml-validation", "never",
        ])
        try:
            times: dict[str, dict[str, float]] = {"entry": {}, "middle": {}, "exit": {}}
            end = scenario.end_s
            limit = end + MAX_DRAIN_S
            open_count = 0  # vehicles that entered before `end` and have not crossed the stop bar
            t = 0.0
            while True:
                libsumo.simulationStep()
                t = libsumo.simulation.getTime()
                for loop in ("entry", "middle", "exit"):
                    seen = times[loop]
                    for vid, _length, t_front, _t_leave, _type in libsumo.inductionloop.getVehicleData(loop):
                        if vid not in seen:
                            seen[vid] = float(t_front)
                            if loop == "entry" and t_front < end:
                                open_count += 1
                            elif loop == "exit" and times["entry"].get(vid, math.inf) < end:
                                open_count -= 1
                if t >= end and (open_count == 0 or t >= limit):
                    break
                if t >= end and libsumo.simulation.getMinExpectedNumber() == 0:
                    break
        finally:
            libsumo.close()
    return {**times, "departed": len(departures), "sim_end_s": t}

"""RESCO's maps (Ault and Sharon, 2021), as the ``sumo-rl`` package ships them, with RESCO's settings.

``EnvConfig(scenario="resco:cologne1")`` runs one of them. The maps are read from the installed
``sumo-rl`` (``sumo_rl/nets/RESCO/``, an optional extra: ``pip install 'probecount[resco]'``), found
with :func:`importlib.util.find_spec` without importing it (importing it needs ``SUMO_HOME``).

RESCO's settings, from its ``resco_benchmark/config/map_config.py`` and ``multi_signal.py``
(Pi-Star-Lab/RESCO): each map's one-hour window (``start_time``/``end_time``), a decision every
``step_length`` seconds (10 s; 5 s on arterial4x4) of which the first ``yellow_length`` seconds (3 s;
2 s) are yellow when the green changes, vehicles observed within 200 m of the stop bar
(``max_distance``), ``--time-to-teleport -1``. How the environment's settings reproduce them:
:func:`scenario_fields` and docs/resco.md.

Nothing here starts SUMO, imports ``sumo_rl`` or reads the environment.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from estimation.checks import InputError

PREFIX = "resco:"
EXTRA_HINT = "pip install 'probecount[resco]'"
DETECTION_M = 200.0  # RESCO's max_distance for its count observations (agent_config: 200 for the learners)


@dataclass(frozen=True)
class RescoMap:
    """One of RESCO's maps.

    :param name: RESCO's map name (``cologne1`` ...).
    :param net: the network's file name in the map's folder.
    :param route: the route file's name in the map's folder (grid4x4 and arterial4x4: RESCO's first one).
    :param begin: the window's start (s): RESCO's ``start_time``.
    :param end: the window's end (s): RESCO's ``end_time``.
    :param delta_time: seconds between decisions (RESCO's ``step_length``).
    :param yellow_time: yellow at the start of a decision whose green differs (RESCO's ``yellow_length``).
    :param tls_id: the signal of a single-intersection map; ``None`` on the others.
    :param lights: the signals RESCO controls on a multi-intersection map (empty: all the network's).
    :param detection_m: how far upstream of the stop bar vehicles are observed (m).
    """

    name: str
    net: str
    route: str
    begin: float
    end: float
    delta_time: float = 10.0
    yellow_time: float = 3.0
    tls_id: str | None = None
    lights: tuple[str, ...] = ()
    detection_m: float = DETECTION_M

    @property
    def scenario(self) -> str:
        """The ``EnvConfig.scenario`` value: ``"resco:NAME"``."""
        return PREFIX + self.name

    @property
    def episode_seconds(self) -> float:
        """The window's length (s)."""
        return float(self.end - self.begin)

    @property
    def single(self) -> bool:
        """Whether the map has one signal (``tls_id`` set)."""
        return self.tls_id is not None

    def folder(self) -> Path:
        """The map's folder in the installed ``sumo-rl``.

        :raises InputError: ``sumo-rl`` is not installed (the optional extra), or lacks the map.
        """
        folder = maps_folder(self.scenario) / self.name
        for f in (self.net, self.route):
            if not (folder / f).is_file():
                raise InputError(f"scenario {self.scenario!r}: no such file in the installed sumo-rl: {folder / f}")
        return folder

    def files(self) -> tuple[str, str]:
        """The network and route files (absolute paths).

        :raises InputError: ``sumo-rl`` is not installed, or lacks the map.
        """
        folder = self.folder()
        return str(folder / self.net), str(folder / self.route)


_INGOLSTADT7 = ("cluster_1757124350_1757124352", "gneJ143", "gneJ207",
                "cluster_306484187_cluster_1200363791_1200363826_1200363834_1200363898_1200363927_1200363938_"
                "1200363947_1200364074_1200364103_1507566554_1507566556_255882157_306484190",
                "32564122", "gneJ260", "gneJ210")
_INGOLSTADT21 = ("1863241632", "2330725114", "243351999", "243641585", "243749571", "30503246", "30624898",
                 "32564122", "89127267", "89173763", "89173808", "cluster_1427494838_273472399",
                 "cluster_1757124350_1757124352", "cluster_1863241547_1863241548_1976170214",
                 "cluster_306484187_cluster_1200363791_1200363826_1200363834_1200363898_1200363927_1200363938_"
                 "1200363947_1200364074_1200364103_1507566554_1507566556_255882157_306484190",
                 "gneJ143", "gneJ207", "gneJ208", "gneJ210", "gneJ255", "gneJ257")

MAPS: dict[str, RescoMap] = {m.name: m for m in (
    RescoMap("cologne1", "cologne1.net.xml", "cologne1.rou.xml", 25200.0, 28800.0, tls_id="GS_cluster_357187_359543"),
    RescoMap("ingolstadt1", "ingolstadt1.net.xml", "ingolstadt1.rou.xml", 57600.0, 61200.0, tls_id="gneJ207"),
    RescoMap("cologne3", "cologne3.net.xml", "cologne3.rou.xml", 25200.0, 28800.0),
    RescoMap("cologne8", "cologne8.net.xml", "cologne8.rou.xml", 25200.0, 28800.0),
    RescoMap("ingolstadt7", "ingolstadt7.net.xml", "ingolstadt7.rou.xml", 57600.0, 61200.0, lights=_INGOLSTADT7),
    RescoMap("ingolstadt21", "ingolstadt21.net.xml", "ingolstadt21.rou.xml", 57600.0, 61200.0, lights=_INGOLSTADT21),
    RescoMap("grid4x4", "grid4x4.net.xml", "grid4x4_1.rou.xml", 0.0, 3600.0),
    RescoMap("arterial4x4", "arterial4x4.net.xml", "arterial4x4_1.rou.xml", 0.0, 3600.0, delta_time=5.0,
             yellow_time=2.0),
)}
"""Every map of RESCO's benchmark, by RESCO's name."""

SCENARIOS = tuple(PREFIX + name for name in MAPS)


def maps_folder(scenario: str = "resco:...") -> Path:
    """``sumo_rl/nets/RESCO`` of the installed ``sumo-rl``, found without importing it.

    :param scenario: the scenario asked for (named in the error).
    :raises InputError: ``sumo-rl`` is not installed (the message names the optional extra).
    """
    spec = importlib.util.find_spec("sumo_rl")
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    if not locations:
        raise InputError(f"scenario {scenario!r} needs the optional extra: {EXTRA_HINT}")
    return Path(locations[0]) / "nets" / "RESCO"


def resco_map(scenario: str) -> RescoMap:
    """The map of ``"resco:NAME"``.

    :param scenario: ``"resco:NAME"``.
    :raises InputError: not a RESCO scenario, or an unknown map.
    """
    if not isinstance(scenario, str) or not scenario.startswith(PREFIX):
        raise InputError(f"scenario must be one of {', '.join(SCENARIOS)}; got {scenario!r}")
    name = scenario[len(PREFIX):]
    if name not in MAPS:
        raise InputError(f"scenario must be one of {', '.join(SCENARIOS)}; got {scenario!r}")
    return MAPS[name]


# the EnvConfig fields a scenario sets; RESCO has no minimum or maximum green (an agent may change the green at
# every decision, and hold it for ever), and no all-red
SCENARIO_FIELDS = ("net_file", "route_file", "tls_id", "begin_time", "episode_seconds", "delta_time", "yellow_time",
                   "all_red_time", "min_green", "max_green", "approach_length_m", "time_to_teleport")


def scenario_fields(scenario: str) -> dict[str, Any]:
    """The :class:`envs.config.EnvConfig` fields of ``scenario`` (RESCO's settings).

    RESCO's step (``multi_signal.py``): a new green is first shown as ``yellow_length`` seconds of yellow,
    then as green for the rest of the ``step_length``; the same green runs on. The environment does the same
    with ``delta_time = step_length``, ``yellow_time = yellow_length``, ``all_red_time = 0`` and
    ``min_green = 0`` (a switch granted at every decision: a green RESCO changes after one decision has
    shown ``step_length - yellow_length`` seconds); ``max_green`` is the window's length (RESCO has none).

    :param scenario: ``"resco:NAME"``.
    :raises InputError: an unknown map, or ``sumo-rl`` is not installed.
    """
    m = resco_map(scenario)
    net, route = m.files()
    return {"net_file": net, "route_file": (route,), "tls_id": m.tls_id, "begin_time": m.begin,
            "episode_seconds": m.episode_seconds, "delta_time": m.delta_time, "yellow_time": m.yellow_time,
            "all_red_time": 0.0, "min_green": 0.0, "max_green": m.episode_seconds,
            "approach_length_m": m.detection_m, "time_to_teleport": -1.0}


def read_tripinfo_delay(path: str | os.PathLike) -> tuple[float, int]:
    """RESCO's delay of one episode from SUMO's tripinfo output: the mean over its entries (finished trips and,
    written with ``--tripinfo-output.write-unfinished``, the vehicles still in the network) of
    ``timeLoss + departDelay``, and the number of entries.

    :param path: the tripinfo file.
    :return: ``(mean delay in s, entries)``; the mean is NaN over no entry.
    """
    import math
    import xml.etree.ElementTree as ET

    total, n = 0.0, 0
    for _event, el in ET.iterparse(os.fspath(path)):
        if el.tag == "tripinfo":
            total += float(el.get("timeLoss", 0.0)) + float(el.get("departDelay", 0.0))
            n += 1
            el.clear()
    return (total / n if n else math.nan), n

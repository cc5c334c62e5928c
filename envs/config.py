"""Configuration of ProbeCountIntersection-v0: a frozen dataclass validated on construction.

Every check here runs before SUMO starts; a bad value raises ``ValueError`` naming the
argument and, for a choice, the valid choices. Whether ``tls_id`` exists is checked when
the network is read (still before SUMO starts), in :func:`envs.layout.read_layout`.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Callable

from envs.estimator import Estimator, factory_name, load_factory
from estimation.checks import InputError, choice, number
from estimation.config import FilterConfig
from estimation.models import check_config

OBSERVATIONS = ("estimated", "true", "probe")
GRANULARITIES = ("lane", "approach")
UNIT_QUANTITIES = ("counts", "queue", "arriving")  # what the observation may carry per unit (``observe``)
REWARDS = ("waiting", "queue", "pressure")
BACKENDS = ("auto", "libsumo", "traci")
SIGNAL_CONTROLS = ("agent", "sumo")
SUMO_PROGRAMS = ("network", "static", "actuated")
RENDER_MODES = ("rgb_array", "human")
DISPLAY_FIELDS = ("render_mode", "render_fps", "sumo_gui")  # how a run is shown: they change no number
CURVE_MODELS = ("trajectory", "platoon")  # the models that count from their curves: no initial count


def _files(name: str, value: str | os.PathLike | tuple | list | None) -> tuple[str, ...]:
    if value is None:
        return ()
    items = [value] if isinstance(value, (str, os.PathLike)) else list(value)
    out = []
    for item in items:
        for part in str(os.fspath(item)).split(","):
            part = part.strip()
            if not part:
                continue
            if not os.path.isfile(part):
                raise InputError(f"{name}: no such file: {part}")
            out.append(os.path.abspath(part))
    return tuple(out)


@dataclass(frozen=True)
class EnvConfig:
    """Arguments of :class:`envs.intersection.ProbeCountIntersectionEnv`.

    :param observation: ``"estimated"`` (KF estimate from probes), ``"true"`` or ``"probe"``.
    :param granularity: ``"lane"`` (one count per lane group: the lanes of an approach that share the same
        greens) or ``"approach"`` (one count per approach); the estimators run at that level.
    :param observe: what the observation carries per unit, in this order, each of the observation mode:
        ``"counts"`` (the vehicles on the unit's stretch), ``"queue"`` (those halting), ``"arriving"`` (those
        moving within ``near_m`` of the stop bar: :mod:`envs.stopbar`); with either of the last two, ``info`` has
        them too (``queue``, ``arriving`` and their ``true_``, ``estimated_``, ``probe_`` versions).
    :param near_m: how far upstream of the stop bar a moving vehicle counts as arriving (m).
    :param lmp: level of market penetration: each vehicle is a probe with this probability, in (0, 1].
    :param estimator: the estimator's :class:`estimation.config.FilterConfig` (model, rho, n, interval,
        rho source ...), or a dict of its fields (``rho`` defaults to ``lmp``); ``None``: the paper's filter
        with ``rho = lmp``. A ``cycle_s`` left ``None`` is taken from the network's own program. Or bring your
        own: a factory ``estimator(start_time, approach)`` returning an object with the streaming estimator's
        interface (:class:`envs.estimator.Estimator`), one per approach, or its ``"module:name"``.
    :param reward: ``"waiting"`` (minus waiting time accrued in the step by every vehicle due at the
        intersection), ``"queue"`` or ``"pressure"``.
    :param reward_scale: factor applied to the reward.
    :param delta_time: simulated seconds between decisions.
    :param min_green: shortest green (s) before the agent may switch.
    :param max_green: longest green (s); reached, the signal moves on to the next green.
    :param yellow_time: yellow inserted when a green ends (s).
    :param all_red_time: all-red inserted after the yellow (s).
    :param episode_seconds: episode length in simulated seconds (truncation).
    :param begin_time: simulation time the episode starts at (s).
    :param net_file: bring your own network (``.net.xml``); ``None`` builds the default scenario.
    :param route_file: route file(s) for ``net_file`` (a path, comma-separated paths or a sequence).
    :param sumocfg: a SUMO configuration naming the network and routes (instead of the two above).
    :param tls_id: the signal to control; default the network's only one (``"C"`` in the default scenario).
    :param signal_control: ``"agent"`` (actions set the greens) or ``"sumo"`` (a SUMO program runs, actions are ignored).
    :param sumo_program: with ``signal_control="sumo"``: ``"network"`` (the network's own program as it is),
        ``"static"`` (its phases as a fixed-time program) or ``"actuated"`` (its phases as SUMO's gap-based
        actuated program, greens between ``min_green`` and ``max_green``).
    :param backend: ``"auto"`` (libsumo, or TraCI when another environment of this process already runs the
        process's one libsumo simulation), ``"libsumo"`` (fast; refused while another one runs) or ``"traci"``.
    :param step_length: SUMO's step length (s); ``delta_time`` must be a multiple of it.
    :param time_to_teleport: SUMO's ``--time-to-teleport`` (s); negative disables teleports.
    :param approach_length_m: how far upstream of its stop bar an approach reaches (m): across short edges, up
        to an upstream signal or the network's edge; in the default scenario also its approach edges' length.
    :param demand_scale: default scenario: factor applied to every flow.
    :param jam_spacing_m: space per vehicle at jam density (m), for the jam capacity.
    :param cache_dir: folder for generated files (default ``results/cache/env``).
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"`` (the frames in a window, :mod:`envs.window`).
    :param render_fps: the window's decisions per second of wall time (default 4; ``0``: as fast as SUMO runs).
    :param sumo_gui: run ``sumo-gui`` (the installed one, or the one beside ``sumo_binary``) over TraCI, probes
        coloured as in the frames; it needs a display (``DISPLAY``; Xvfb works) and changes no number.
    :param initial_count: each observed unit's estimate when an episode starts (veh, >= 0): the filter's ``n0``;
        ``None``: the estimator's own (the paper's 5 per unit: 10 per approach of two lane groups on an empty
        road). Not with an estimator factory of your own nor the ``trajectory`` model (it counts from its curves).
    :param sumo_options: extra SUMO command-line options, appended last.
    :param scenario: ``"resco:NAME"``, one of RESCO's maps with RESCO's settings (:mod:`envs.resco`; needs
        the optional extra ``probecount[resco]``). It sets ``net_file``, ``route_file``, ``tls_id`` (the
        single-intersection maps'), ``begin_time``, ``episode_seconds``, ``delta_time``, ``yellow_time``,
        ``all_red_time`` (0), ``min_green`` (0), ``max_green`` (the window), ``approach_length_m`` (200),
        ``time_to_teleport`` (-1) and ``tripinfo`` (on). Rule: a field given a value other than its default
        here keeps that value (the run then departs from RESCO's settings), and so does one named in
        ``scenario_overrides`` (to keep a default value); any other takes the scenario's. ``net_file`` and
        ``route_file`` may only repeat the scenario's files, ``sumocfg`` not be given.
    :param scenario_overrides: fields the scenario sets that keep the value given even when it is the default
        (the command line names the options given).
    :param sumo_binary: path of a ``sumo`` binary to run (another SUMO version, e.g. 1.9.2); forces the TraCI
        backend (libsumo is the installed SUMO's).
    :param tripinfo: write SUMO's tripinfo (``--tripinfo-output``, unfinished vehicles included) to a temporary
        file per episode and report RESCO's delay from it at the episode's end (``resco_delay_s`` of
        :meth:`envs.intersection.ProbeCountIntersectionEnv.episode_summary`); SUMO is then closed at the
        episode's end (the next reset starts it again) so that the file is complete.
    """

    observation: str = "estimated"
    granularity: str = "lane"
    observe: tuple[str, ...] = ("counts",)
    near_m: float = 50.0
    lmp: float = 0.3
    estimator: FilterConfig | None = None
    reward: str = "waiting"
    reward_scale: float = 0.01
    delta_time: float = 5.0
    min_green: float = 10.0
    max_green: float = 60.0
    yellow_time: float = 3.0
    all_red_time: float = 2.0
    episode_seconds: float = 3600.0
    begin_time: float = 0.0
    net_file: str | None = None
    route_file: str | tuple[str, ...] | None = None
    sumocfg: str | None = None
    tls_id: str | None = None
    signal_control: str = "agent"
    sumo_program: str = "network"
    backend: str = "auto"
    step_length: float = 1.0
    time_to_teleport: float = -1.0
    approach_length_m: float = 400.0
    demand_scale: float = 1.0
    jam_spacing_m: float = 7.5
    cache_dir: str | None = None
    render_mode: str | None = None
    sumo_options: tuple[str, ...] = ()
    scenario: str | None = None
    scenario_overrides: tuple[str, ...] = ()
    sumo_binary: str | None = None
    tripinfo: bool = False
    render_fps: float | None = None
    sumo_gui: bool = False
    initial_count: float | None = None

    def __post_init__(self) -> None:
        if self.scenario is not None:
            self._fill_scenario()
        if self.sumo_binary is not None:
            binary = os.path.abspath(os.path.expanduser(str(self.sumo_binary)))
            if not (os.path.isfile(binary) and os.access(binary, os.X_OK)):
                raise InputError(f"sumo_binary: not an executable file: {self.sumo_binary}")
            if self.backend == "libsumo":
                raise InputError("sumo_binary: runs over TraCI; backend 'libsumo' is the installed SUMO's "
                                 "(use backend 'auto' or 'traci')")
            object.__setattr__(self, "sumo_binary", binary)
        if not isinstance(self.tripinfo, bool):
            raise InputError(f"tripinfo must be true or false; got {self.tripinfo!r}")
        choice("observation", self.observation, OBSERVATIONS)
        choice("granularity", self.granularity, GRANULARITIES)
        observe = (self.observe,) if isinstance(self.observe, str) else tuple(self.observe)
        if not observe:
            raise InputError(f"observe: give at least one of {', '.join(UNIT_QUANTITIES)}")
        for name in observe:
            choice("observe", name, UNIT_QUANTITIES)
        if len(set(observe)) != len(observe):
            raise InputError(f"observe: {next(n for n in observe if observe.count(n) > 1)!r} is given twice")
        object.__setattr__(self, "observe", observe)
        number("lmp", self.lmp, 0.0, 1.0, low_open=True)
        if isinstance(self.estimator, dict):
            try:
                object.__setattr__(self, "estimator", FilterConfig(**{"rho": self.lmp, **self.estimator}))
            except TypeError as exc:  # an unknown field
                raise InputError(f"estimator: {exc}") from None
        elif isinstance(self.estimator, str):
            object.__setattr__(self, "estimator", load_factory(self.estimator))
        elif self.estimator is not None and not isinstance(self.estimator, FilterConfig) and not callable(self.estimator):
            raise InputError("estimator must be a FilterConfig, a dict of its fields, an estimator factory "
                             f"(or its 'module:name') or None; got {self.estimator!r}")
        if isinstance(self.estimator, FilterConfig):
            check_config(self.estimator)  # the model's own parameters (the junction checks again with its cycle)
        choice("reward", self.reward, REWARDS)
        number("reward_scale", self.reward_scale, 0.0, low_open=True)
        step = number("step_length", self.step_length, 0.0, 10.0, low_open=True)
        for name in ("delta_time", "min_green", "max_green", "yellow_time", "all_red_time", "episode_seconds"):
            low_open = name in ("delta_time", "yellow_time", "max_green", "episode_seconds")
            value = number(name, getattr(self, name), 0.0, low_open=low_open)
            if abs(round(value / step) * step - value) > 1e-9:
                raise InputError(f"{name} must be a multiple of step_length ({step:g} s); got {value!r}")
        if self.max_green < self.min_green:
            raise InputError(f"max_green ({self.max_green!r}) must be >= min_green ({self.min_green!r})")
        if self.episode_seconds < self.delta_time:
            raise InputError(f"episode_seconds ({self.episode_seconds!r}) must be >= delta_time ({self.delta_time!r})")
        number("begin_time", self.begin_time, 0.0)
        choice("signal_control", self.signal_control, SIGNAL_CONTROLS)
        choice("sumo_program", self.sumo_program, SUMO_PROGRAMS)
        choice("backend", self.backend, BACKENDS)
        number("time_to_teleport", self.time_to_teleport)
        number("approach_length_m", self.approach_length_m, 20.0, 5000.0)
        number("demand_scale", self.demand_scale, 0.0, 5.0, low_open=True)
        number("jam_spacing_m", self.jam_spacing_m, 1.0, 50.0)
        number("near_m", self.near_m, 0.0, self.approach_length_m, low_open=True)
        if self.render_mode is not None:
            choice("render_mode", self.render_mode, RENDER_MODES)
        if self.render_fps is not None:
            number("render_fps", self.render_fps, 0.0, 1e3)
            if self.render_mode != "human":
                raise InputError(f"render_fps: paces the window of render_mode 'human', not {self.render_mode!r}")
        if not isinstance(self.sumo_gui, bool):
            raise InputError(f"sumo_gui must be true or false; got {self.sumo_gui!r}")
        if self.sumo_gui and self.backend == "libsumo":
            raise InputError("sumo_gui: sumo-gui runs over TraCI, not backend 'libsumo' (use 'auto' or 'traci')")
        gui = os.path.join(os.path.dirname(self.sumo_binary or ""), "sumo-gui")
        if self.sumo_gui and self.sumo_binary is not None and not (os.path.isfile(gui) and os.access(gui, os.X_OK)):
            raise InputError(f"sumo_gui: no sumo-gui beside sumo_binary {self.sumo_binary}")
        if self.initial_count is not None:  # the filter's n0
            object.__setattr__(self, "initial_count", float(number("initial_count", self.initial_count, 0.0, 1e6)))
            est, n0 = self.estimator, next(f.default for f in fields(FilterConfig) if f.name == "n0")
            if self.factory is not None or (isinstance(est, FilterConfig) and est.model in CURVE_MODELS):
                raise InputError("initial_count: sets the filter's n0; an estimator factory of your own, or the "
                                 "trajectory and platoon models, start from their own count")
            if isinstance(est, FilterConfig) and est.n0 not in (n0, self.initial_count):
                raise InputError(f"initial_count ({self.initial_count:g}) and the estimator's n0 ({est.n0:g}) "
                                 "disagree; give one of them")
        if isinstance(self.sumo_options, str):
            object.__setattr__(self, "sumo_options", tuple(self.sumo_options.split()))
        object.__setattr__(self, "sumo_options", tuple(str(o) for o in self.sumo_options))
        # bring your own scenario: files must exist; normalised to absolute paths
        if self.sumocfg is not None:
            if self.net_file is not None or self.route_file is not None:
                raise InputError("sumocfg: give either sumocfg or net_file/route_file, not both")
            object.__setattr__(self, "sumocfg", _files("sumocfg", self.sumocfg)[0])
        else:
            if (self.net_file is None) != (self.route_file is None):
                missing = "route_file" if self.route_file is None else "net_file"
                raise InputError(f"{missing}: bring-your-own scenarios need both net_file and route_file (or a sumocfg)")
            if self.net_file is not None:
                nets = _files("net_file", self.net_file)
                if len(nets) != 1:
                    raise InputError(f"net_file must name one file; got {self.net_file!r}")
                object.__setattr__(self, "net_file", nets[0])
                routes = _files("route_file", self.route_file)
                if not routes:
                    raise InputError("route_file: no route file given")
                object.__setattr__(self, "route_file", routes)
        if self.tls_id is not None and not isinstance(self.tls_id, str):
            raise InputError(f"tls_id must be a string; got {self.tls_id!r}")

    def _fill_scenario(self) -> None:
        """Set the fields of ``scenario`` (the rule is in the class docstring)."""
        from envs.resco import SCENARIO_FIELDS, scenario_fields

        overrides = tuple(str(n) for n in ([self.scenario_overrides] if isinstance(self.scenario_overrides, str)
                                           else self.scenario_overrides))
        for name in overrides:
            if name not in SCENARIO_FIELDS or name in ("net_file", "route_file"):
                raise InputError(f"scenario_overrides: {name!r} is not a field the scenario sets "
                                 f"({', '.join(n for n in SCENARIO_FIELDS if n not in ('net_file', 'route_file'))})")
        object.__setattr__(self, "scenario_overrides", overrides)
        if not isinstance(self.scenario, str):
            raise InputError(f"scenario must be a string like 'resco:cologne1'; got {self.scenario!r}")
        values = scenario_fields(self.scenario)
        if self.sumocfg is not None:
            raise InputError(f"sumocfg: scenario {self.scenario!r} brings its own network and routes; give one of them")
        defaults = {f.name: f.default for f in fields(self)}
        for name, value in values.items():
            given = getattr(self, name)
            if name in ("net_file", "route_file"):
                if given is not None and _files(name, given) != _files(name, value):
                    raise InputError(f"{name}: scenario {self.scenario!r} brings its own network and routes; "
                                     f"drop {name} or the scenario")
                object.__setattr__(self, name, value)
            elif given == defaults[name] and name not in overrides:
                object.__setattr__(self, name, value)
        if self.tripinfo is False:
            object.__setattr__(self, "tripinfo", True)

    @property
    def factory(self) -> Callable[[float, Any], Estimator] | None:
        """A bring-your-own estimator factory, if ``estimator`` is one."""
        return self.estimator if callable(self.estimator) and not isinstance(self.estimator, FilterConfig) else None

    @property
    def filter_config(self) -> FilterConfig:
        """The estimator's configuration: ``estimator``, or the paper's filter with ``rho = lmp`` (also what
        the env assumes of a bring-your-own estimator: its rho for ``observation="probe"``, no loop fusion), its
        ``n0`` the ``initial_count`` when one is given."""
        config = self.estimator if isinstance(self.estimator, FilterConfig) else FilterConfig(rho=float(self.lmp))
        if self.initial_count is not None and config.n0 != self.initial_count:
            config = replace(config, n0=self.initial_count)
        return config

    @property
    def stop_bar(self) -> bool:
        """Whether the queue and the arrivals near the stop bar are observed (``observe`` names one of them)."""
        return "queue" in self.observe or "arriving" in self.observe

    @property
    def default_scenario(self) -> bool:
        return self.net_file is None and self.sumocfg is None

    def at_lmp(self, lmp: float) -> EnvConfig:
        """This configuration at another LMP, the filter's rho following it (the historic LMP is known).

        :param lmp: the new LMP.
        """
        estimator = replace(self.estimator, rho=lmp) if isinstance(self.estimator, FilterConfig) else self.estimator
        return replace(self, lmp=lmp, estimator=estimator)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data (the inverse of :meth:`from_dict`); ``estimator`` as a dict of its fields."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        if isinstance(self.estimator, FilterConfig):
            data["estimator"] = asdict(self.estimator)
        elif self.estimator is not None:
            data["estimator"] = factory_name(self.estimator)
        for key in ("route_file", "sumo_options", "scenario_overrides", "observe"):
            if isinstance(data[key], tuple):
                data[key] = list(data[key])
        if self.scenario is not None:  # the scenario's files are found again where it is installed
            data["net_file"] = data["route_file"] = None
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        """The configuration :meth:`to_dict` wrote (one without ``granularity`` was written before lane groups
        existed, when the counts were per approach).

        :raises InputError: an unknown or a bad field.
        """
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise InputError(f"unknown environment argument {unknown[0]!r}")
        data = dict(data)
        data.setdefault("granularity", "approach")  # written before lane groups existed: one count per approach
        est = data.get("estimator")
        if isinstance(est, dict) and "features" in est:
            est = {**est, "features": tuple(est["features"])}
        data["estimator"] = est
        for key in ("sumo_options", "scenario_overrides", "observe"):
            if isinstance(data.get(key), list):
                data[key] = tuple(data[key])
        return cls(**data)

"""Configuration of ProbeCountIntersection-v0: a frozen dataclass validated on construction.

Every check here runs before SUMO starts; a bad value raises ``ValueError`` naming the
argument and, for a choice, the valid choices. Whether ``tls_id`` exists is checked when
the network is read (still before SUMO starts), in :func:`envs.network.read_layout`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

OBSERVATIONS = ("estimated", "true", "probe")
REWARDS = ("waiting", "queue", "pressure")
BACKENDS = ("libsumo", "traci")
SIGNAL_CONTROLS = ("agent", "sumo")
RHO_SOURCES = ("fixed", "entrance", "middle", "exit")
MODELS = ("paper", "improved")
RENDER_MODES = ("rgb_array",)


def _choice(name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(repr(c) for c in choices)}; got {value!r}")


def _number(name: str, value: object, low: float | None = None, high: float | None = None,
            low_open: bool = False, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number; got {value!r}")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{name} must be a finite number; got {value!r}")
    if low is not None and (v < low or (low_open and v <= low)):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low:g}; got {value!r}")
    if high is not None and v > high:
        raise ValueError(f"{name} must be <= {high:g}; got {value!r}")
    return v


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
                raise ValueError(f"{name}: no such file: {part}")
            out.append(os.path.abspath(part))
    return tuple(out)


@dataclass(frozen=True)
class EnvConfig:
    """Arguments of :class:`envs.intersection.ProbeCountIntersectionEnv`.

    :param observation: ``"estimated"`` (KF estimate from probes), ``"true"`` or ``"probe"``.
    :param lmp: level of market penetration: each vehicle is a probe with this probability, in (0, 1].
    :param rho: the historic LMP the filter assumes (default ``lmp``), in (0, 1].
    :param sample_size: n, probes per variable estimation interval.
    :param interval: ``"variable"`` (the paper's) or a fixed estimation interval in seconds.
    :param rho_source: ``"fixed"`` or where a loop detector measures rho (``entrance``, ``middle``, ``exit``).
    :param model: the estimator's model, ``"paper"`` or ``"improved"``.
    :param cycle_s: signal cycle (s) the ``improved`` model may use; default the cycle of the network's own program.
    :param reward: ``"waiting"`` (minus waiting time accrued in the step), ``"queue"`` or ``"pressure"``.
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
    :param signal_control: ``"agent"`` (actions set the greens) or ``"sumo"`` (the network's own program runs, actions are ignored).
    :param backend: ``"libsumo"`` (fast, one simulation per process) or ``"traci"`` (several per process).
    :param step_length: SUMO's step length (s); ``delta_time`` must be a multiple of it.
    :param time_to_teleport: SUMO's ``--time-to-teleport`` (s); negative disables teleports.
    :param approach_length_m: default scenario: approach length (m).
    :param demand_scale: default scenario: factor applied to every flow.
    :param jam_spacing_m: space per vehicle at jam density (m), for the jam capacity.
    :param cache_dir: folder for generated files (default ``results/cache/env``).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param sumo_options: extra SUMO command-line options, appended last.
    """

    observation: str = "estimated"
    lmp: float = 0.3
    rho: float | None = None
    sample_size: int = 5
    interval: str | float = "variable"
    rho_source: str = "fixed"
    model: str = "paper"
    cycle_s: float | None = None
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
    backend: str = "libsumo"
    step_length: float = 1.0
    time_to_teleport: float = -1.0
    approach_length_m: float = 400.0
    demand_scale: float = 1.0
    jam_spacing_m: float = 7.5
    cache_dir: str | None = None
    render_mode: str | None = None
    sumo_options: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _choice("observation", self.observation, OBSERVATIONS)
        lmp = _number("lmp", self.lmp)
        if not 0.0 < lmp <= 1.0:
            raise ValueError(f"lmp must be in (0, 1]; got {self.lmp!r}")
        if self.rho is not None:
            rho = _number("rho", self.rho)
            if not 0.0 < rho <= 1.0:
                raise ValueError(f"rho must be in (0, 1]; got {self.rho!r}")
        if isinstance(self.sample_size, bool) or not isinstance(self.sample_size, int) or self.sample_size < 1:
            raise ValueError(f"sample_size must be an integer >= 1; got {self.sample_size!r}")
        if self.interval != "variable":
            _number("interval", self.interval, low=0.0, low_open=True)
        _choice("rho_source", self.rho_source, RHO_SOURCES)
        _choice("model", self.model, MODELS)
        if self.cycle_s is not None:
            _number("cycle_s", self.cycle_s, low=0.0, low_open=True)
        _choice("reward", self.reward, REWARDS)
        _number("reward_scale", self.reward_scale, low=0.0, low_open=True)
        step = _number("step_length", self.step_length, low=0.0, low_open=True)
        if step > 10.0:
            raise ValueError(f"step_length must be <= 10 s; got {self.step_length!r}")
        for name in ("delta_time", "min_green", "max_green", "yellow_time", "all_red_time", "episode_seconds"):
            low_open = name in ("delta_time", "yellow_time", "max_green", "episode_seconds")
            value = _number(name, getattr(self, name), low=0.0, low_open=low_open)
            if abs(round(value / step) * step - value) > 1e-9:
                raise ValueError(f"{name} must be a multiple of step_length ({step:g} s); got {value!r}")
        if self.max_green < self.min_green:
            raise ValueError(f"max_green ({self.max_green!r}) must be >= min_green ({self.min_green!r})")
        if self.episode_seconds < self.delta_time:
            raise ValueError(f"episode_seconds ({self.episode_seconds!r}) must be >= delta_time ({self.delta_time!r})")
        _number("begin_time", self.begin_time, low=0.0)
        _choice("signal_control", self.signal_control, SIGNAL_CONTROLS)
        _choice("backend", self.backend, BACKENDS)
        _number("time_to_teleport", self.time_to_teleport, allow_inf=False)
        _number("approach_length_m", self.approach_length_m, low=20.0, high=5000.0)
        _number("demand_scale", self.demand_scale, low=0.0, low_open=True, high=5.0)
        _number("jam_spacing_m", self.jam_spacing_m, low=1.0, high=50.0)
        if self.render_mode is not None:
            _choice("render_mode", self.render_mode, RENDER_MODES)
        if isinstance(self.sumo_options, str):
            object.__setattr__(self, "sumo_options", tuple(self.sumo_options.split()))
        object.__setattr__(self, "sumo_options", tuple(str(o) for o in self.sumo_options))
        # bring your own scenario: files must exist; normalised to absolute paths
        if self.sumocfg is not None:
            if self.net_file is not None or self.route_file is not None:
                raise ValueError("sumocfg: give either sumocfg or net_file/route_file, not both")
            object.__setattr__(self, "sumocfg", _files("sumocfg", self.sumocfg)[0])
        else:
            if (self.net_file is None) != (self.route_file is None):
                missing = "route_file" if self.route_file is None else "net_file"
                raise ValueError(f"{missing}: bring-your-own scenarios need both net_file and route_file (or a sumocfg)")
            if self.net_file is not None:
                nets = _files("net_file", self.net_file)
                if len(nets) != 1:
                    raise ValueError(f"net_file must name one file; got {self.net_file!r}")
                object.__setattr__(self, "net_file", nets[0])
                routes = _files("route_file", self.route_file)
                if not routes:
                    raise ValueError("route_file: no route file given")
                object.__setattr__(self, "route_file", routes)
        if self.tls_id is not None and not isinstance(self.tls_id, str):
            raise ValueError(f"tls_id must be a string; got {self.tls_id!r}")
        # the filter's own checks, early (InputError is a ValueError)
        self.filter_config()

    @property
    def filter_rho(self) -> float:
        """The rho the filter assumes: ``rho`` if given, else ``lmp``."""
        return float(self.lmp if self.rho is None else self.rho)

    @property
    def default_scenario(self) -> bool:
        return self.net_file is None and self.sumocfg is None

    def filter_config(self, cycle_s: float | None = None):
        """The estimator's :class:`estimation.config.FilterConfig`.

        :param cycle_s: the signal cycle (s), used by the ``improved`` model.
        """
        from estimation.config import FilterConfig

        return FilterConfig(rho=self.filter_rho, model=self.model, sample_size=self.sample_size,
                            interval=self.interval, rho_source=self.rho_source, cycle_s=cycle_s)

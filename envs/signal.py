"""The traffic signal: green phases, automatic yellow and all-red, min/max green, SUMO program control
and the observation vector.

The environment owns the simulation and the clock; a :class:`TrafficSignal` owns what the
controller sees and does at the intersection (the split of sumo-rl), and every call that
changes the signal in SUMO. In ``agent`` mode it sets the signal state with
``trafficlight.setRedYellowGreenState`` only when it changes; in ``sumo`` mode a SUMO program
runs (the network's own, or its phases as a static or an actuated program: :meth:`TrafficSignal.use_program`)
and the signal only reads which green is shown.

Timing, in ``agent`` mode: the agent asks for a green at each decision. A different green
is granted once the current one has lasted ``min_green`` seconds (otherwise the request is
ignored); the links that lose their green then show yellow for ``yellow_time`` and red for
``all_red_time`` before the new green starts. A green that reaches ``max_green`` ends on its
own and the signal moves on to the next green in plan order. Requests made during a
transition are ignored.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from envs.layout import GREEN, IntersectionLayout

OBS_COUNT_HIGH = 3.0  # counts are normalised by jam capacity and clipped to [0, 3]
STATIC, ACTUATED = 0, 3  # SUMO's tlLogic type codes


def transition_states(current: str, target: str) -> tuple[str, str] | None:
    """Yellow and all-red states between two greens, or ``None`` if no link loses its green.

    :param current: the green state ending.
    :param target: the green state starting.
    """
    yellow, red = [], []
    loses = False
    for a, b in zip(current, target):
        if a in GREEN and b not in GREEN:
            loses = True
            yellow.append("y")
            red.append("r")
        elif a in GREEN and b in GREEN:
            c = "G" if a == "G" and b == "G" else "g"
            yellow.append(c)
            red.append(c)
        else:
            c = a if a == b else "r"
            yellow.append(c)
            red.append(c)
    if not loses:
        return None
    return "".join(yellow), "".join(red)


class TrafficSignal:
    """Phases, transitions, observation and reward of the controlled intersection.

    :param layout: the static intersection description.
    :param control: ``"agent"`` or ``"sumo"``.
    :param min_green: shortest green before a switch is granted (s).
    :param max_green: longest green (s).
    :param yellow_time: yellow after a green (s).
    :param all_red_time: all-red after the yellow (s).
    :param program: ``sumo`` mode: ``"network"`` (the network's program as it is), ``"static"`` or
        ``"actuated"`` (its phases as that kind of program, installed at every reset).
    :param jam_capacities: the normaliser of each observed count (default: the approaches' jam capacities).

    ``on_change``, if set, is called with every state the signal sets in ``agent`` mode (a benchmark
    replays them).
    """

    def __init__(self, layout: IntersectionLayout, control: str, min_green: float, max_green: float,
                 yellow_time: float, all_red_time: float, program: str = "network",
                 jam_capacities: list[float] | None = None) -> None:
        self.layout = layout
        self.tls_id = layout.tls_id
        self.control = control
        self.program = program
        self.on_change: Callable[[str], None] | None = None
        self.greens = tuple(layout.green_states)
        self.n_greens = len(self.greens)
        self.min_green = float(min_green)
        self.max_green = float(max_green)
        self.yellow_time = float(yellow_time)
        self.all_red_time = float(all_red_time)
        if jam_capacities is None:
            jam_capacities = [a.jam_capacity for a in layout.approaches]
        self.jam_capacity = np.array(jam_capacities, dtype=np.float64)
        self._jam = [float(j) for j in jam_capacities]
        self._transitions = {
            (i, j): transition_states(self.greens[i], self.greens[j])
            for i in range(self.n_greens) for j in range(self.n_greens) if i != j
        }
        self.api: Any = None
        self.green = 0  # the green shown, or the one being switched to
        self.elapsed = 0.0  # seconds the current green has been shown
        self.in_transition = False
        self._t_transition = 0.0
        self._stage = ""
        self._state = ""
        self._program_matches = True
        self._legacy = False  # the SUMO has no trafficlight.getSpentDuration (1.9)

    @property
    def n_observations(self) -> int:
        return len(self._jam) + self.n_greens + 1

    def reset(self, api: Any) -> None:
        """Start an episode: the first green shows (agent mode) or the program is read (sumo mode).

        :param api: the libsumo module or a TraCI connection.
        """
        self.api = api
        self.green = 0
        self.elapsed = 0.0
        self.in_transition = False
        self._t_transition = 0.0
        self._stage = ""
        self._state = ""
        if self.control == "agent":
            self._set(self.greens[0])
        else:
            self._program_matches = api.trafficlight.getProgram(self.tls_id) == self.layout.program_id
            if self.program != "network":
                self.use_program(ACTUATED if self.program == "actuated" else STATIC)
            self._read_sumo()

    def _set(self, state: str) -> None:
        if state != self._state:
            if self.on_change is not None:
                self.on_change(state)
            self.api.trafficlight.setRedYellowGreenState(self.tls_id, state)
            self._state = state

    def use_program(self, kind: int) -> None:
        """Run the network program's phases as a ``kind`` (:data:`STATIC` or :data:`ACTUATED`) program.

        Only the type changes: an actuated copy gets ``minDur``/``maxDur`` of ``min_green``/``max_green``
        on its green phases. Nothing changes if the running program already is of that type.

        :param kind: :data:`STATIC` or :data:`ACTUATED`.
        """
        api, tls = self.api, self.tls_id
        current = api.trafficlight.getProgram(tls)
        logic = {lg.programID: lg for lg in api.trafficlight.getAllProgramLogics(tls)}.get(current)
        if logic is None or logic.type == kind:
            return
        module = _traci_module(api)
        greens = set(self.greens)
        phases = []
        for ph in logic.phases:
            if kind == ACTUATED and ph.state in greens:
                lo, hi = self.min_green, self.max_green
                phases.append(module.trafficlight.Phase(max(lo, min(ph.duration, hi)), ph.state, lo, hi))
            else:
                phases.append(module.trafficlight.Phase(ph.duration, ph.state, ph.duration, ph.duration))
        api.trafficlight.setProgramLogic(tls, module.trafficlight.Logic(
            f"{current}-{'actuated' if kind == ACTUATED else 'static'}", kind, 0, phases))

    def request(self, action: int) -> bool:
        """The agent asks for green ``action``; returns whether a switch started.

        :param action: index of the requested green.
        """
        if self.control != "agent" or self.in_transition:
            return False
        if action == self.green or self.elapsed < self.min_green - 1e-9:
            return False
        self._start_transition(int(action))
        return True

    def _start_transition(self, target: int) -> None:
        states = self._transitions[(self.green, target)]
        self.green = target
        if states is None:
            self.elapsed = 0.0
            self._set(self.greens[target])
            return
        self.in_transition = True
        self._t_transition = 0.0
        self._stage = "yellow"
        self._set(states[0])
        self._pending_red = states[1]

    def after_step(self, dt: float) -> None:
        """Advance the signal's clock by one simulation step of ``dt`` seconds (agent mode).

        :param dt: the step length (s).
        """
        if self.control != "agent":
            return
        if self.in_transition:
            self._t_transition += dt
            if self._stage == "yellow" and self._t_transition >= self.yellow_time - 1e-9:
                if self.all_red_time > 0:
                    self._stage = "red"
                    self._set(self._pending_red)
                else:
                    self._end_transition()
            elif self._stage == "red" and self._t_transition >= self.yellow_time + self.all_red_time - 1e-9:
                self._end_transition()
            return
        self.elapsed += dt
        if self.elapsed >= self.max_green - 1e-9 and self.n_greens > 1:
            self._start_transition((self.green + 1) % self.n_greens)

    def _end_transition(self) -> None:
        self.in_transition = False
        self._stage = ""
        self.elapsed = 0.0
        self._set(self.greens[self.green])

    def _read_sumo(self) -> None:
        api = self.api
        if self._program_matches:
            k = api.trafficlight.getPhase(self.tls_id)
            phase = self.layout.program[k] if 0 <= k < len(self.layout.program) else None
        else:
            phase = None
        if phase is None:
            state = api.trafficlight.getRedYellowGreenState(self.tls_id)
            if state in self.greens:
                self.green, self.in_transition = self.greens.index(state), False
            else:
                self.in_transition = True
        else:
            self.green, self.in_transition = phase.green, not phase.is_green
        self.elapsed = 0.0 if self.in_transition else self._spent(api)

    def _spent(self, api: Any) -> float:
        """Seconds the current phase has been shown (SUMO before 1.14 has no getSpentDuration: from the
        phase's duration and its next switch, exact for a static program)."""
        if not self._legacy:
            try:
                return float(api.trafficlight.getSpentDuration(self.tls_id))
            except Exception as exc:  # noqa: BLE001 - TraCI's exception class
                if type(exc).__module__.split(".")[0] != "traci":
                    raise
                self._legacy = True
        now = float(api.simulation.getTime())
        left = float(api.trafficlight.getNextSwitch(self.tls_id)) - now
        return max(0.0, float(api.trafficlight.getPhaseDuration(self.tls_id)) - left)

    def state(self) -> str:
        """The signal state shown now (agent mode: the one last set; sumo mode: read from SUMO)."""
        if self.control == "agent":
            return self._state
        return self.api.trafficlight.getRedYellowGreenState(self.tls_id)

    def sync(self) -> None:
        """Sumo mode: read which green SUMO's program shows (call at each decision)."""
        if self.control == "sumo":
            self._read_sumo()

    def observation(self, counts: np.ndarray) -> np.ndarray:
        """The observation vector (float32, a fresh array).

        :param counts: per observed unit (lane group or approach), the vehicle count of the chosen observation mode.
        """
        values = scaled(counts.tolist(), self._jam)
        values += self.phase_features()
        return np.array(values, dtype=np.float32)

    def phase_features(self) -> list[float]:
        """The observation's signal part: the one-hot of the current green (during a transition: the next), then the
        seconds it has been shown / ``max_green``, clipped to [0, 1] (0 during a transition)."""
        greens = [0.0] * self.n_greens
        greens[self.green] = 1.0
        greens.append(0.0 if self.in_transition else min(1.0, self.elapsed / self.max_green))
        return greens

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of :meth:`observation`."""
        low = np.zeros(self.n_observations, dtype=np.float32)
        high = np.ones(self.n_observations, dtype=np.float32)
        high[: len(self.jam_capacity)] = OBS_COUNT_HIGH
        return low, high


def scaled(values: list[float], norms: list[float]) -> list[float]:
    """``value / norm`` of each, clipped to [0, :data:`OBS_COUNT_HIGH`] (the observation's counts).

    :param values: the vehicles.
    :param norms: what each is divided by (a jam capacity).
    """
    return [0.0 if x < 0.0 else (OBS_COUNT_HIGH if x > OBS_COUNT_HIGH else x)
            for x in map(float.__truediv__, values, norms)]


def _traci_module(api: Any) -> Any:
    """The module whose ``trafficlight.Phase``/``Logic`` classes fit ``api`` (libsumo or traci)."""
    if getattr(api, "__name__", "") == "libsumo":
        return api
    import traci

    return traci

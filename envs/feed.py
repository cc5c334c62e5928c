"""What the estimators receive: probe data only.

:class:`ProbeFeed` is all an estimator sees: the probes' entries, stop-bar crossings (with their entry time) and
moves between lane groups, their position reports every simulated second, the signal as each unit's stop bar
sees it, and in fusion mode the loop counts (a real detector counts every vehicle). A probe is an anonymous
number, never the vehicle id. One estimator per unit (lane group or approach).
"""

from __future__ import annotations

from typing import Any


def _uses(estimator: Any, method: str) -> bool:
    """Whether ``estimator`` has ``method`` and wants it called (``uses_<method>``, default true)."""
    return callable(getattr(estimator, method, None)) and bool(getattr(estimator, f"uses_{method}", True))


class ProbeFeed:
    """What the estimators receive: probe data only, optionally recorded.

    :param estimators: one estimator per unit (lane group or approach).
    :param unit_of_group: the unit of each lane group.
    :param record: keep the event stream in :attr:`events` (for tests and audits).
    """

    def __init__(self, estimators: list, unit_of_group: list[int], record: bool = False) -> None:
        self.estimators = estimators
        self.unit_of_group = list(unit_of_group)
        self.record = record
        self.events: list[tuple] = []
        self.wants_positions = any(_uses(e, "probe_position") for e in estimators)
        self.wants_signal = any(_uses(e, "signal_changed") for e in estimators)
        self._left = [e.probe_left if callable(getattr(e, "probe_left", None)) else None for e in estimators]
        self._position = [e.probe_position if _uses(e, "probe_position") else None for e in estimators]
        self._positions = [getattr(e, "probe_positions", None) if fn is not None else None
                           for e, fn in zip(estimators, self._position)]
        self._signal = [e.signal_changed if _uses(e, "signal_changed") else None for e in estimators]
        self._green: list[bool | None] = [None] * len(estimators)

    def entered(self, group: int, t: float, vehicle: str) -> None:
        """A probe passed the upstream observer (or joined the unit from another).

        :param group: the lane group it is in.
        :param t: time of the event (s).
        :param vehicle: the probe's id (recorded only, never given to the estimator).
        """
        u = self.unit_of_group[group]
        self.estimators[u].probe_entered(t)
        if self.record:
            self.events.append(("entered", u, t, vehicle))

    def exited(self, group: int, t: float, entry_time: float, vehicle: str) -> None:
        """A probe crossed the stop bar.

        :param group: the lane group it crossed from.
        :param t: time of the event (s).
        :param entry_time: when the probe entered the approach (s).
        :param vehicle: the probe's id (recorded only).
        """
        u = self.unit_of_group[group]
        self.estimators[u].probe_exited(t, entry_time)
        if self.record:
            self.events.append(("exited", u, t, vehicle, entry_time))

    def moved(self, old: int, new: int | None, t: float, vehicle: str) -> None:
        """A probe changed lane group (``new``), or left the stretch without crossing the stop bar (``None``).

        :param old: the group it was in.
        :param new: the group it is in now, or ``None``.
        :param t: time of the event (s).
        :param vehicle: the probe's id (recorded only).
        """
        u = self.unit_of_group[old]
        if new is not None and self.unit_of_group[new] == u:
            return
        left = self._left[u]
        if left is not None:
            left(t)
            if self.record:
                self.events.append(("left", u, t, vehicle))
        if new is not None:
            self.entered(new, t, vehicle)

    def positions(self, t: float, reports: dict[int, list[tuple[int, float, float, int]]]) -> None:
        """The probes' reports at ``t``, by unit: ``(probe number, distance to the stop bar (m), speed (m/s),
        lane of the unit)`` each; one ``probe_positions(t, reports)`` call per unit for an estimator that has it,
        else one ``probe_position`` per report.

        :param t: time of the reports (s).
        :param reports: per unit, its probes' reports.
        """
        for u, unit_reports in reports.items():
            batch = self._positions[u]
            if batch is not None:
                batch(t, unit_reports)
            elif self._position[u] is not None:
                fn = self._position[u]
                for probe, distance, speed, lane in unit_reports:
                    fn(t, probe, distance, speed, lane)

    def signal(self, t: float, green: list[bool]) -> None:
        """The signal as each unit sees it: whether its stop bar discharges (a call per unit that changed).

        :param t: time (s).
        :param green: per unit, whether one of its links shows green or yellow.
        """
        for u, (fn, on) in enumerate(zip(self._signal, green)):
            if fn is not None and on != self._green[u]:
                fn(t, on)
                self._green[u] = on
                if self.record:
                    self.events.append(("signal", u, t, on))

    def loop(self, unit: int, t: float, vehicles: int, probes: int) -> None:
        """Fusion: the loop detector's counts (a detector sees every vehicle).

        :param unit: the unit the loop counts for.
        :param t: time of the passages (s).
        :param vehicles: vehicles that passed the loop at ``t``.
        :param probes: how many of them are probes.
        """
        self.estimators[unit].loop_passed(t, vehicles, probes)
        if self.record:
            self.events.append(("loop", unit, t, vehicles, probes))

    def advance(self, t: float) -> None:
        """Every event up to ``t`` has been fed: run the updates due. Called every simulated second when an
        estimator uses positions or the signal (a second's reports are complete then), else at each decision
        (and every second for an observer of every step).

        :param t: the current time (s).
        """
        for est in self.estimators:
            est.advance(t)

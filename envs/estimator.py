"""What the environment asks of an estimator (:class:`Estimator`) and how a config names one of a user's own
(``"module:name"``: :func:`load_factory`, :func:`factory_name`)."""

from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

from estimation.checks import InputError


@runtime_checkable
class Estimator(Protocol):
    """What the environment asks of an approach's estimator (:class:`estimation.streaming.StreamingEstimator`
    is one). It is given probe events only, in time order, and each call's ``t`` is a simulation time (s).
    """

    def probe_entered(self, t: float) -> None:
        """A probe entered the approach."""

    def probe_exited(self, t: float, entry_time: float, middle_time: float | None = None) -> None:
        """A probe that entered at ``entry_time`` crossed the stop bar."""

    def loop_passed(self, t: float, vehicles: int, probes: int) -> None:
        """A loop detector counted vehicles (only with a FilterConfig's ``rho_source``)."""

    def advance(self, now: float) -> Any:
        """Every event up to ``now`` has been given."""

    def estimate(self) -> float:
        """The vehicles on the approach now."""


PROBE_DATA_METHODS = ("probe_left", "probe_position", "signal_changed")
"""Optional methods of an estimator, called when it has them (:class:`estimation.streaming.StreamingEstimator`
has all three): ``probe_left(t)``, a probe left the stretch without crossing its stop bar (it moved to another
lane group); ``probe_position(t, probe, distance_m, speed_mps, lane)``, every probe's report every simulated
second (an anonymous probe number, its distance to the stop bar, its speed, its lane of the stretch, 0 the
rightmost); ``signal_changed(t, green)``, the stretch's stop bar started or stopped discharging. An estimator with
``probe_positions(t, reports)`` gets a second's reports in one call instead, ``(probe, distance_m, speed_mps, lane)``
each. An estimator with ``variance()`` (every model of :mod:`estimation.models` has it) reports the variance of its
estimate (veh^2) in ``info["estimated_count_var"]``; without it that is NaN."""


def load_factory(name: str) -> Callable:
    """The estimator factory named ``"module:name"``.

    :raises InputError: it cannot be imported, or is not callable.
    """
    import importlib

    module, sep, attr = name.partition(":")
    if not sep or not module or not attr:
        raise InputError("estimator must be a FilterConfig, a dict of its fields, an estimator factory or its "
                         f"'module:name', or None; got {name!r}")
    try:
        obj = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError, ValueError) as exc:
        raise InputError(f"estimator {name!r}: cannot import it ({exc})") from None
    if not attr or not callable(obj):
        raise InputError(f"estimator {name!r}: expected 'module:name' of an estimator factory")
    return obj


def factory_name(factory: Callable) -> str:
    """``"module:name"`` of an importable factory (what a config file keeps of it).

    :raises InputError: a lambda or a local function, which no config file can name.
    """
    module, qualname = getattr(factory, "__module__", None), getattr(factory, "__qualname__", "")
    name = f"{module}:{qualname}"
    try:
        same = bool(module) and bool(qualname) and "<" not in qualname and load_factory(name) is factory
    except InputError:
        same = False
    if not same:
        raise InputError(f"estimator {factory!r}: a config file can keep only an importable factory ('module:name')")
    return name

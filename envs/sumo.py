"""Starting, reloading and closing one SUMO simulation through libsumo or TraCI.

libsumo runs one simulation per process, and a second ``libsumo.start`` silently replaces
the first. :class:`SumoSimulation` therefore lets only one *running* libsumo simulation exist
per process. Creating a simulation object reserves nothing; :meth:`SumoSimulation.start`
takes the process's libsumo slot, and closing (or a SUMO error) frees it. With
``backend="auto"`` a start that finds the slot taken by another running simulation uses
TraCI instead (the same trajectories, slower); with ``backend="libsumo"`` it raises a
``RuntimeError`` that points to ``SubprocVecEnv`` or ``backend="traci"``. TraCI simulations
use labelled connections, so several can live in one process. Resets reload the simulation
(``load``) instead of restarting SUMO. SUMO's errors become :class:`SumoError` with SUMO's
own message. With ``gui=True`` the simulation is ``sumo-gui`` over TraCI (:data:`GUI_OPTIONS`: it starts
running at once and quits when the connection closes), which needs an X display. Nothing happens at import
time: libsumo and traci are imported, and ``DISPLAY`` read, when a simulation starts.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import os
import subprocess
import tempfile
import threading
import weakref
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from estimation.checks import InputError

_LOCK = threading.Lock()
_LIBSUMO_OWNER: weakref.ref | None = None
_LABELS = itertools.count()
GUI_OPTIONS = ("--start", "--quit-on-end", "--window-size", "900,900")  # sumo-gui: run at once, quit with TraCI


def fast_getter(api: Any, domain: str, name: str) -> Any:
    """``api.<domain>.<name>``; with libsumo, the SWIG function it wraps if there is one.

    libsumo's domain classes wrap each C++ getter in a Python function that only passes its
    argument on; calling the SWIG function saves that Python frame on every call.

    :param api: the libsumo module or a TraCI connection.
    :param domain: ``vehicle``, ``lane``, ``edge`` ...
    :param name: the getter's name.
    """
    raw = getattr(getattr(api, "_libsumo", None), f"{domain}_{name}", None)
    return raw if callable(raw) else getattr(getattr(api, domain), name)


def read_sumocfg(path: str) -> tuple[str, tuple[str, ...], tuple[str, ...]]:
    """Network, route and additional files named by a SUMO configuration (absolute paths).

    :param path: the ``.sumocfg`` file.
    :raises ValueError: not a SUMO configuration, not one network, or a file it names is missing.
    """
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"sumocfg {path}: not a SUMO configuration ({exc})") from None
    base = os.path.dirname(os.path.abspath(path))

    def values(name: str) -> tuple[str, ...]:
        out = []
        for el in root.iter(name):
            for part in (el.get("value") or "").split(","):
                if part.strip():
                    p = part.strip()
                    out.append(p if os.path.isabs(p) else os.path.join(base, p))
        return tuple(out)

    nets = values("net-file")
    if len(nets) != 1:
        raise InputError(f"sumocfg {path}: expected one net-file, found {len(nets)}")
    for p in nets + values("route-files") + values("additional-files"):
        if not os.path.isfile(p):
            raise InputError(f"sumocfg {path}: no such file: {p}")
    return nets[0], values("route-files"), values("additional-files")


class SumoError(RuntimeError):
    """SUMO failed; the message quotes what SUMO said."""


def is_sumo_error(exc: BaseException) -> bool:
    """Whether ``exc`` comes from libsumo or TraCI (SUMO failed, or its connection did)."""
    return type(exc).__module__.split(".")[0] in ("libsumo", "traci")


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary, preferring the PyPI ``eclipse-sumo`` wheel's over a system SUMO.

    :param name: ``sumo`` or ``netconvert``.
    """
    import importlib.util

    import sumolib

    spec = importlib.util.find_spec("sumo")  # the eclipse-sumo wheel, found without importing it
    bindir = None
    if spec is not None and spec.submodule_search_locations:
        candidate = Path(list(spec.submodule_search_locations)[0]) / "bin"
        if candidate.is_dir():
            bindir = str(candidate)
    return sumolib.checkBinary(name, bindir)


def libsumo_owner() -> Any | None:
    """The owner (e.g. the environment) of the simulation running this process's libsumo, if any."""
    with _LOCK:
        sim = _LIBSUMO_OWNER() if _LIBSUMO_OWNER is not None else None
    return sim._owner_ref() if sim is not None else None


class SumoSimulation:
    """One SUMO simulation, started on first :meth:`start` and reloaded by later ones.

    :param backend: ``"auto"``, ``"libsumo"`` or ``"traci"`` (see the module docstring).
    :param owner: the object the libsumo slot is held for (weakly referenced), e.g. the environment.
    :param binary: a ``sumo`` binary to run instead of the installed one's (TraCI only: ``backend`` must not
        be ``"libsumo"``; ``"auto"`` means TraCI then).
    :param gui: run ``sumo-gui`` (the one beside ``binary``, or the installed SUMO's) over TraCI, with
        :data:`GUI_OPTIONS`.
    """

    def __init__(self, backend: str, owner: object, binary: str | None = None, gui: bool = False) -> None:
        if binary is not None or gui:
            if backend == "libsumo":
                raise ValueError("a sumo binary of its own, or sumo-gui, runs over TraCI, not libsumo")
            backend = "traci"
        if gui and binary is not None:
            binary = os.path.join(os.path.dirname(binary), "sumo-gui")
        self.gui = bool(gui)
        self.binary = binary
        self.requested = backend
        self.backend: str | None = None  # the backend in use once started: "libsumo" or "traci"
        self._label: str | None = None
        self.api: Any = None  # the libsumo module or a traci Connection
        self._running = False
        self._closed = False
        fd, self._error_log = tempfile.mkstemp(prefix="probecount-sumo-", suffix=".err")
        os.close(fd)
        self._owner_ref = weakref.ref(owner)
        self._live: dict[str, Any] = {}  # the running api, for the finalizer of an object dropped while running
        self._finalizer = weakref.finalize(self, SumoSimulation._cleanup, self._error_log, self._live)

    def _take_libsumo(self) -> bool:
        """Take the process's libsumo slot if it is free; whether this simulation holds it."""
        global _LIBSUMO_OWNER
        with _LOCK:
            current = _LIBSUMO_OWNER() if _LIBSUMO_OWNER is not None else None
            if current is not None and current is not self:
                return False
            _LIBSUMO_OWNER = weakref.ref(self)
            return True

    def _free_libsumo(self) -> None:
        global _LIBSUMO_OWNER
        with _LOCK:
            current = _LIBSUMO_OWNER() if _LIBSUMO_OWNER is not None else None
            if current is None or current is self:
                _LIBSUMO_OWNER = None

    @staticmethod
    def _cleanup(error_log: str, live: dict[str, Any]) -> None:
        """Close a simulation still running when its object goes (a TraCI SUMO would run on), and remove the log."""
        api = live.pop("api", None)
        if api is not None:
            _close_api(api)
        try:
            os.unlink(error_log)
        except OSError:
            pass

    @property
    def running(self) -> bool:
        return self._running

    def _sumo_error(self, exc: BaseException, when: str) -> SumoError:
        said = str(exc).strip()
        try:
            logged = Path(self._error_log).read_text().strip()
        except OSError:
            logged = ""
        parts = [p for p in (logged, said) if p]
        # libsumo proxies without a message print as "<... proxy of <Swig Object ...>>"
        parts = [p for p in parts if "Swig Object" not in p] or ["(SUMO gave no message)"]
        message = " | ".join(dict.fromkeys(parts))
        return SumoError(f"SUMO failed {when}: {message}")

    def start(self, args: list[str]) -> None:
        """Start SUMO with ``args`` (options without the binary), or reload it if running.

        :param args: SUMO command-line options.
        :raises RuntimeError: ``backend="libsumo"`` while another simulation of this process runs libsumo.
        """
        if self._closed:
            raise RuntimeError("the simulation was closed")
        Path(self._error_log).write_text("")
        args = list(args) + ["--error-log", self._error_log] + (list(GUI_OPTIONS) if self.gui else [])
        if self.gui and not self._running and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise SumoError("SUMO failed to start: sumo_gui needs a display and DISPLAY is not set (on a machine "
                            "without one, run under Xvfb: xvfb-run -a python ...)")
        if not self._running:
            self.backend = None
            self.backend = self._choose_backend()
        try:
            if self._running:
                self.api.load(args)
                return
            binary = self.binary or sumo_binary("sumo-gui" if self.gui else "sumo")
            if self.backend == "libsumo":
                import libsumo

                libsumo.start([binary] + args)
                self.api = libsumo
                # straight to the C++ step: libsumo's simulationStep (which it also installs as
                # simulation.step) adds a Python step-listener pass; the env adds no listeners
                self._step = getattr(libsumo, "_libsumo_step", libsumo.simulation.step)
            else:
                import traci

                self._label = f"probecount-{os.getpid()}-{next(_LABELS)}"
                with contextlib.redirect_stdout(io.StringIO()):  # traci prints " Retrying in 1 seconds" there
                    traci.start([binary] + args, label=self._label, stdout=subprocess.DEVNULL)
                self.api = traci.getConnection(self._label)
                self._step = self.api.simulationStep
            self._running = True
            self._live["api"] = self.api
        except Exception as exc:  # noqa: BLE001 - libsumo raises its own exception classes
            self._force_close()
            raise self._sumo_error(exc, "to start") from None

    def _choose_backend(self) -> str:
        if self.requested == "traci":
            return "traci"
        if self._take_libsumo():
            return "libsumo"
        if self.requested == "auto":
            return "traci"
        raise RuntimeError(
            "another environment of this process is running a libsumo simulation, and libsumo runs one "
            "simulation per process (a second start would silently replace the first). Close the first "
            "(env.close()), run each environment in its own process (stable_baselines3 SubprocVecEnv), "
            "or pass backend=\"traci\" (or \"auto\", which falls back to TraCI).")

    @property
    def raw_step(self) -> Any:
        """The backend's step function, without error handling: on an exception, raise :meth:`wrap_error`."""
        return self._step

    def wrap_error(self, exc: BaseException, time: float) -> SumoError:
        """Turn an exception raised by a TraCI call into a :class:`SumoError` and close SUMO.

        :param exc: the exception raised.
        :param time: the simulation time.
        """
        self._force_close()  # first: a TraCI SUMO writes its error log while it exits
        return self._sumo_error(exc, f"at t={time:g} s")

    def _force_close(self) -> None:
        if self.api is not None:
            _close_api(self.api)
        self._live.clear()
        self._running = False
        self.api = None
        if self.backend == "libsumo":
            self._free_libsumo()

    def stop(self) -> None:
        """Close the running SUMO (its output files are then complete); the next :meth:`start` starts it again."""
        self._force_close()

    def close(self) -> None:
        """Close SUMO and free the libsumo slot. Idempotent."""
        if self._closed:
            return
        self._force_close()
        self._closed = True
        self._finalizer()


def _close_api(api: Any) -> None:
    """Close a libsumo simulation or a TraCI connection; reap a TraCI SUMO process (its error log is
    complete only once it has exited), killing it if it hangs."""
    try:
        api.close()
    except Exception:  # noqa: BLE001 - already gone
        pass
    process = getattr(api, "_process", None)  # a connection closed by SUMO skips its own wait
    if process is not None:
        try:
            process.wait(timeout=30)
        except Exception:  # noqa: BLE001 - hung: kill it, and reap it
            process.kill()
            process.wait()

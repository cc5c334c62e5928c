"""Running a sweep's cells: one by one in this process, or as Ray tasks (embedded, or on a cluster).

Each cell is one Ray task (:func:`cell_task`): one CPU, or a training cell's ``n_envs`` (its SUMO workers);
``max_calls=1``, so every task gets a fresh worker process and libsumo's one simulation per process is never
shared; a task whose worker dies (its process or its SUMO killed) is run again from the start
(``max_retries``), and since a cell is deterministic the retry gives the numbers an undisturbed run gives. An
exception raised by a cell is not retried: it is the cell's error, reported, and the others go on.

The driver writes each finished cell to the store as it arrives (the worker hands back its figures and
files, so the workers need not see the driver's disk); Ctrl-C cancels the tasks still queued or running
(``ray.cancel(force=True)``) and keeps what is stored.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from estimation.checks import InputError
from train.sweeps.cells import Cell, CellOutput, run_cell
from train.sweeps.store import Store, mark_started

ROOT = Path(__file__).resolve().parents[2]  # the folder holding the project's packages


@dataclass(frozen=True)
class Engine:
    """Where the cells run.

    :param address: ``None``: Ray embedded in this process (``ray.init()``); else a cluster's address
        (``auto``, ``HOST:PORT`` or ``ray://HOST:10001``).
    :param workers: embedded Ray's CPUs (default: all of this machine's).
    :param sequential: run the cells one by one in this process, without Ray.
    :param max_retries: times a cell whose worker died is run again.
    :param fresh_workers: every cell in a fresh worker process (``max_calls=1``); else workers are reused.
    """

    address: str | None = None
    workers: int | None = None
    sequential: bool = False
    max_retries: int = 3
    fresh_workers: bool = True

    def __post_init__(self) -> None:
        if self.workers is not None and self.address is not None:
            raise InputError("--workers: only without --address (a cluster has its own CPUs)")
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(self.workers, int)
                                         or self.workers < 1):
            raise InputError(f"--workers must be an integer >= 1, got {self.workers!r}")
        if self.address is not None and (not isinstance(self.address, str) or not self.address.strip()):
            raise InputError(f"--address must be auto, HOST:PORT or ray://HOST:PORT, got {self.address!r}")


@dataclass
class Outcome:
    """What a run did.

    :param results: every cell's stored result, by key (the finished ones).
    :param failed: the cells that raised, by key: their one-line error.
    :param ran: cells run now.
    :param skipped: cells already in the store.
    :param wall_s: the run's wall time.
    :param ray_init_s: Ray's start-up (or joining) time.
    """

    results: dict[str, dict[str, Any]] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)
    ran: int = 0
    skipped: int = 0
    wall_s: float = 0.0
    ray_init_s: float | None = None


Update = Callable[[int, int, int], None]  # done, running, left


def cell_task(cell: Cell, root: str, source: CellOutput | dict[str, bytes] | None) -> CellOutput:
    """One cell in a worker: note the start in the store (when reachable), run it in a scratch folder.

    :param cell: the cell.
    :param root: the store's folder as the driver sees it.
    :param source: a ``transfer`` cell's policy: its training cell's output (or stored files).
    """
    mark_started(root, cell.key)
    files = source.files if isinstance(source, CellOutput) else source
    with tempfile.TemporaryDirectory(prefix=f"sweep-{cell.key}-") as tmp:
        return run_cell(cell, Path(tmp), files)


def _ordered(cells: list[Cell]) -> list[Cell]:
    """Evaluation cells first, then each training cell followed by the cells that need its policy (so that a
    recipe's cells finish together, and a stopped sweep keeps whole recipes)."""
    after: dict[str, list[Cell]] = {}
    for c in cells:
        if c.kind == "transfer" and c.source is not None:
            after.setdefault(c.source.key, []).append(c)
    out = [c for c in cells if c.kind == "evaluate"]
    for c in cells:
        if c.kind == "train":
            out += [c, *after.pop(c.key, [])]
    return out + [c for waiting in after.values() for c in waiting]  # transfers whose source is stored


def run(cells: list[Cell], store: Store, engine: Engine, update: Update | None = None) -> Outcome:
    """Run every cell of ``cells`` the store does not have; returns the outcome (every cell's result).

    :param cells: the sweep's cells (:func:`train.sweeps.cells.expand`).
    :param store: where results go.
    :param engine: where cells run.
    :param update: called with (done, running, left) whenever that changes.
    :raises KeyboardInterrupt: on Ctrl-C, after cancelling the running cells.
    """
    t0 = time.perf_counter()
    out = Outcome()
    unique = list({c.key: c for c in cells}.values())
    for cell in unique:
        if store.done(cell):
            out.results[cell.key] = store.result(cell)
    out.skipped = len(out.results)
    todo = _ordered([c for c in unique if c.key not in out.results])
    if todo:
        (_sequential if engine.sequential else _ray)(todo, store, engine, out, update)
    out.ran = len(out.results) - out.skipped
    out.wall_s = time.perf_counter() - t0
    return out


def _source(cell: Cell, store: Store) -> dict[str, bytes] | None:
    if cell.kind == "train":
        return store.trained(cell)  # its policy from the library, or None: train it
    if cell.kind != "transfer" or cell.source is None:
        return None
    return store.files(cell.source) if store.done(cell.source) else None


def _sequential(todo: list[Cell], store: Store, engine: Engine, out: Outcome, update: Update | None) -> None:
    store.cells.mkdir(parents=True, exist_ok=True)
    for i, cell in enumerate(todo):
        if update:
            update(len(out.results), 1, len(todo) - i)
        if cell.kind == "transfer" and cell.source is not None and cell.source.key in out.failed:
            out.failed[cell.key] = f"its training cell {cell.source.label} failed"
            continue
        try:
            result = cell_task(cell, str(store.root), _source(cell, store))
        except (InputError, RuntimeError, ValueError, OSError) as exc:
            out.failed[cell.key] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            continue
        out.results[cell.key] = store.save(cell, result, attempts=store.starts(cell) or None)
    if update:
        update(len(out.results), 0, 0)


def runtime_env() -> dict[str, Any]:
    """The workers' environment: this project's folder first on ``PYTHONPATH`` (a worker imports the same code
    as the driver, whether the project is installed or run from its folder)."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return {"env_vars": {"PYTHONPATH": path, "OMP_NUM_THREADS": "1"}}


def reachable(address: str, timeout_s: float = 5.0) -> None:
    """Check that something answers at a ``HOST:PORT`` or ``ray://HOST:PORT`` address (Ray's own client waits
    for an absent head without end); ``auto`` is left to Ray.

    :raises InputError: a malformed address, or nothing listening there.
    """
    import socket

    if address == "auto":
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise InputError(f"--address must be auto, HOST:PORT or ray://HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise InputError(f"--address {address}: no Ray head answers there ({exc.strerror or exc})") from None


def start_ray(engine: Engine) -> tuple[bool, float]:
    """Start (embedded) or join (``address``) Ray; returns whether this call started it, and the time it took."""
    import ray

    t0 = time.perf_counter()
    if ray.is_initialized():
        return False, 0.0
    common = {"log_to_driver": False, "logging_level": "WARNING", "runtime_env": runtime_env(),
              "configure_logging": True}
    if engine.address is None:
        # "local": a new instance of our own, even when RAY_ADDRESS is set or `ray start` ran on this machine
        ray.init(address="local", num_cpus=engine.workers or os.cpu_count() or 1, include_dashboard=False, **common)
    else:
        reachable(engine.address)
        try:
            ray.init(address=engine.address, **common)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise InputError(f"--address {engine.address}: cannot join a Ray cluster there "
                             f"({' '.join(str(exc).split())[:200]})") from None
    return True, time.perf_counter() - t0


def _ray(todo: list[Cell], store: Store, engine: Engine, out: Outcome, update: Update | None) -> None:
    import ray
    from ray.exceptions import RayError

    started, out.ray_init_s = start_ray(engine)
    pending: dict[Any, Cell] = {}
    try:
        cpus = int(ray.cluster_resources().get("CPU", 0))
        need = max(c.cpus for c in todo)
        if need > cpus:
            raise InputError(f"[ppo] n_envs: a training cell asks for {need} CPUs (one per SUMO worker); "
                             f"Ray has {cpus} (--workers)")
        store.cells.mkdir(parents=True, exist_ok=True)  # the workers on this machine note their starts in it
        task = ray.remote(max_calls=1 if engine.fresh_workers else 0)(cell_task)
        refs: dict[str, Any] = {}
        stored: dict[str, Any] = {}
        for cell in todo:
            source: Any = None
            if cell.kind == "train":
                trained = store.trained(cell)
                source = None if trained is None else ray.put(trained)
            elif cell.kind == "transfer" and cell.source is not None:
                key = cell.source.key
                if key in refs:
                    source = refs[key]  # Ray runs this cell after its training cell, and hands it its output
                else:
                    if key not in stored:
                        stored[key] = ray.put(store.files(cell.source))
                    source = stored[key]
            cpus_of = 1 if cell.kind == "train" and source is not None else cell.cpus  # a reused policy: evaluated only
            ref = task.options(num_cpus=cpus_of, max_retries=engine.max_retries,
                               retry_exceptions=False, name=f"cell {cell.label}").remote(cell, str(store.root), source)
            refs[cell.key] = ref
            pending[ref] = cell
        running_cap = max(1, cpus)
        if update:
            update(len(out.results), 0, len(todo))

        def report() -> None:
            if update:
                ready = [c for c in pending.values() if c.source is None or c.source.key not in
                         {p.key for p in pending.values()}]
                running, used = 0, 0
                for c in ready:
                    if used + c.cpus <= running_cap:
                        running, used = running + 1, used + c.cpus
                update(len(out.results), running, len(pending) - running)

        report()
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                cell = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayError as exc:
                    cause = getattr(exc, "cause", None) or exc
                    out.failed[cell.key] = f"{type(cause).__name__}: {' '.join(str(cause).split())[:300]}"
                    continue
                out.results[cell.key] = store.save(cell, result, attempts=store.starts(cell) or None)
            if ready:
                report()
    except KeyboardInterrupt:
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - a task that just finished cannot be cancelled
                pass
        raise
    finally:
        if started:
            ray.shutdown()

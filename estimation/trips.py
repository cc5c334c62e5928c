"""Per-vehicle observer times on one approach, and the trips CSV that carries them.

A trip is one vehicle's passage over the approach: the time it passes the upstream
observer (``entry``), the time it crosses the stop bar (``exit``), optionally the time
it passes the middle of the approach (``middle``) and whether it is a probe.

CSV columns: ``vehicle_id,entry_time,exit_time`` plus optional ``is_probe`` (0/1) and
``middle_time``. Every error names the file, the line and the column.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimation.checks import InputError
from estimation.files import csv_records, write_csv

REQUIRED_COLUMNS = ("vehicle_id", "entry_time", "exit_time")
OPTIONAL_COLUMNS = ("is_probe", "middle_time")


@dataclass(frozen=True)
class Trips:
    """Observer times of every vehicle on one approach (arrays of equal length).

    :param vehicle_id: vehicle identifiers (unique).
    :param entry: time each vehicle passes the upstream observer (s).
    :param exit: time each vehicle crosses the stop bar (s), ``exit >= entry``.
    :param is_probe: optional boolean probe flags.
    :param middle: optional time each vehicle passes the middle of the approach (s).
    """

    vehicle_id: np.ndarray
    entry: np.ndarray
    exit: np.ndarray
    is_probe: np.ndarray | None = None
    middle: np.ndarray | None = None
    source: str = field(default="<trips>", compare=False)

    def __post_init__(self) -> None:
        entry = np.asarray(self.entry, dtype=float)
        exit_ = np.asarray(self.exit, dtype=float)
        object.__setattr__(self, "entry", entry)
        object.__setattr__(self, "exit", exit_)
        object.__setattr__(self, "vehicle_id", np.asarray(self.vehicle_id).astype(str))
        if entry.ndim != 1 or exit_.shape != entry.shape or self.vehicle_id.shape != entry.shape:
            raise InputError(f"{self.source}: vehicle_id, entry and exit must be 1-D arrays of one length")
        n = entry.shape[0]
        if n == 0:
            raise InputError(f"{self.source}: no vehicles")
        if len(np.unique(self.vehicle_id)) != n:
            raise InputError(f"{self.source}: vehicle ids must be unique")
        if not (np.all(np.isfinite(entry)) and np.all(np.isfinite(exit_))):
            raise InputError(f"{self.source}: entry and exit times must be finite")
        if np.any(exit_ < entry):
            i = int(np.flatnonzero(exit_ < entry)[0])
            raise InputError(f"{self.source}: vehicle {self.vehicle_id[i]!r} exits before it enters")
        if self.is_probe is not None:
            probe = np.asarray(self.is_probe, dtype=bool)
            if probe.shape != (n,):
                raise InputError(f"{self.source}: is_probe must have one flag per vehicle")
            object.__setattr__(self, "is_probe", probe)
        if self.middle is not None:
            middle = np.asarray(self.middle, dtype=float)
            if middle.shape != (n,):
                raise InputError(f"{self.source}: middle must have one time per vehicle")
            if not np.all(np.isfinite(middle)) or np.any(middle < entry) or np.any(middle > exit_):
                raise InputError(f"{self.source}: middle times must be finite and between entry and exit")
            object.__setattr__(self, "middle", middle)

    def __len__(self) -> int:
        return int(self.entry.shape[0])

    @property
    def travel_time(self) -> np.ndarray:
        return self.exit - self.entry

    def truth(self, times: np.ndarray) -> np.ndarray:
        """Number of vehicles on the approach at each time: ``entry <= t < exit``."""
        times = np.asarray(times, dtype=float)
        entered = np.searchsorted(np.sort(self.entry), times, side="right")
        exited = np.searchsorted(np.sort(self.exit), times, side="right")
        return (entered - exited).astype(float)


def _parse_float(text: str, path: str, line: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{path}:{line}: column {column!r}: not a number: {text!r}") from None
    if not math.isfinite(value):
        raise InputError(f"{path}:{line}: column {column!r}: not a finite number: {text!r}")
    return value


def read_trips_csv(path: str | os.PathLike) -> Trips:
    """Read and validate a trips CSV. Raises :class:`InputError` with file, line and column."""
    path = str(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file")
    ids: list[str] = []
    entry: list[float] = []
    exit_: list[float] = []
    probe: list[bool] = []
    middle: list[float] = []
    seen: dict[str, int] = {}
    has_probe = has_middle = False
    for line, row, index in csv_records(path, REQUIRED_COLUMNS):
        has_probe = "is_probe" in index
        has_middle = "middle_time" in index
        vid = row[index["vehicle_id"]].strip()
        if vid in seen:
            raise InputError(f"{path}:{line}: column 'vehicle_id': duplicate vehicle id {vid!r} (first on line {seen[vid]})")
        seen[vid] = line
        t_in = _parse_float(row[index["entry_time"]], path, line, "entry_time")
        t_out = _parse_float(row[index["exit_time"]], path, line, "exit_time")
        if t_out < t_in:
            raise InputError(f"{path}:{line}: column 'exit_time': exit {t_out:g} is before entry {t_in:g}")
        if has_probe:
            flag = row[index["is_probe"]].strip()
            if flag not in ("0", "1"):
                raise InputError(f"{path}:{line}: column 'is_probe': expected 0 or 1, found {flag!r}")
            probe.append(flag == "1")
        if has_middle:
            t_mid = _parse_float(row[index["middle_time"]], path, line, "middle_time")
            if not t_in <= t_mid <= t_out:
                raise InputError(f"{path}:{line}: column 'middle_time': {t_mid:g} is not between entry and exit")
            middle.append(t_mid)
        ids.append(vid)
        entry.append(t_in)
        exit_.append(t_out)
    if not ids:
        raise InputError(f"{path}:2: no trips in the file")
    return Trips(
        vehicle_id=np.array(ids),
        entry=np.array(entry),
        exit=np.array(exit_),
        is_probe=np.array(probe) if has_probe else None,
        middle=np.array(middle) if has_middle else None,
        source=path,
    )


def write_trips_csv(trips: Trips, path: str | os.PathLike, precision: int = 3) -> None:
    """Write trips atomically (no partial output), times rounded to ``precision`` decimals."""
    path = Path(path)
    header = list(REQUIRED_COLUMNS)
    if trips.is_probe is not None:
        header.append("is_probe")
    if trips.middle is not None:
        header.append("middle_time")
    fmt = f"{{:.{precision}f}}"
    rows = []
    for i in range(len(trips)):
        row = [trips.vehicle_id[i], fmt.format(trips.entry[i]), fmt.format(trips.exit[i])]
        if trips.is_probe is not None:
            row.append("1" if trips.is_probe[i] else "0")
        if trips.middle is not None:
            row.append(fmt.format(trips.middle[i]))
        rows.append(row)
    write_csv(path, header, rows)

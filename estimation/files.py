"""Writing files atomically, the one way the project writes its outputs.

A file is written to a temporary name in its own folder and renamed onto its path when
complete, so a reader never sees a partial file and a failed or interrupted write leaves
the previous file (or none) in place. :func:`atomic_path` is the primitive, for writers that
want a path (``model.save``); the others write text, JSON and CSV through it.
"""

from __future__ import annotations

import csv
import json
import math
import os
import secrets
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix); renamed onto ``path`` if the block succeeds.

    :param path: the file to write; its folder is created if needed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # a fresh name, not created here: the writer creates it with the usual permissions
    tmp = path.parent / f".{path.stem}.{os.getpid()}.{secrets.token_hex(4)}{path.suffix}"
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def json_safe(value: Any) -> Any:
    """``value`` with NaN and infinities as ``None`` (strict JSON), numpy scalars as numbers and
    tuples as lists.

    :param value: nested dicts, lists and numbers.
    """
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist") and hasattr(value, "dtype"):  # numpy arrays and scalars
        return json_safe(value.tolist())
    if isinstance(value, bool) or value is None or isinstance(value, (str, int)):
        return value
    try:
        f = float(value)
    except (TypeError, ValueError):
        return str(value)
    return f if math.isfinite(f) else None


def write_json(path: str | os.PathLike, data: Any, indent: int | None = 1) -> Path:
    """Write ``data`` as strict JSON (see :func:`json_safe`) to ``path`` atomically."""
    return write_text(path, json.dumps(json_safe(data), indent=indent))


def write_csv(path: str | os.PathLike, header: list[str], rows: Iterable[list]) -> Path:
    """Write a CSV with ``header`` and ``rows`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with tmp.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(header)
            writer.writerows(rows)
    return Path(path)

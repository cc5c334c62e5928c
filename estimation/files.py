"""Writing files atomically, the one way the project writes its outputs, and reading CSV input.

A file is written to a temporary name in its own folder and renamed onto its path when
complete, so a reader never sees a partial file and a failed or interrupted write leaves
the previous file (or none) in place. :func:`atomic_path` is the primitive, for writers that
want a path (``model.save``); the others write text, JSON and CSV through it. :func:`csv_records`
reads a CSV file's rows with the checks every input CSV shares.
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

from estimation.checks import InputError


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


def check_output_file(path: str | os.PathLike, option: str) -> None:
    """Refuse, before any work, a file path no writer can write: a folder, or a path below a file.

    :param path: the file a command will write.
    :param option: the option that names it, for the message (``"--out"``).
    :raises InputError: ``"--out: results is a folder; give the file to write"``.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option}: {path} is a folder; give the file to write")
    parent = next((p for p in path.parents if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise InputError(f"{option}: {parent} is a file, so {path} cannot be written below it")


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


def csv_records(path: str, required: Iterable[str], kind: str = "a CSV file",
                header_hint: str = "") -> Iterator[tuple[int, list[str], dict[str, int]]]:
    """The rows of a CSV file with a header, as ``(line number, cells, column index by name)``.

    A BOM is allowed and blank rows are skipped. One-line :class:`InputError` naming the file and the line:
    an empty file, a missing required column, a row with another number of cells than the header, text that
    is not UTF-8 or not CSV.

    :param path: the file.
    :param required: the columns it must have.
    :param kind: what the file should be, for the not-UTF-8 message (``"a CSV file"``).
    :param header_hint: how the expected header is named in the empty-file message (default the required columns).
    """
    required = tuple(required)
    reader = None
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                raise InputError(f"{path}:1: empty file, expected a header with {header_hint or ', '.join(required)}") from None
            for column in required:
                if column not in header:
                    raise InputError(f"{path}:1: missing column {column!r} (header: {','.join(header)})")
            index = {name: header.index(name) for name in header}
            for line, row in enumerate(reader, start=2):
                if not row or all(not cell.strip() for cell in row):
                    continue
                if len(row) != len(header):
                    raise InputError(f"{path}:{line}: expected {len(header)} columns, found {len(row)}")
                yield line, row, index
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text; expected {kind}") from None
    except csv.Error as exc:
        raise InputError(f"{path}:{reader.line_num if reader else 1}: not a CSV file ({exc})") from None


"""The docs check: the numbers the docs quote, tied to the committed results they come from (``docs/numbers.toml``),
checked without running anything (``python -m train.report --check``).

Two kinds of entry. A ``[[number]]`` ties numbers in a snippet of a doc's text to values of a results JSON::

    [[number]]
    doc = "docs/resco.md"
    text = "| cologne1 | fixed | - | **57.01** [56.70, 57.31] | 56.61 | 42.75 [41.6, 43.9] | 42.35 |"
    json = "results/resco/cologne1.json"
    at = ["groups", {controller = "fixed"}, "figures", "resco_delay_s"]    # optional: where the keys start
    values = [["42.75", "mean", ".2f"], ["41.6", "ci_low", ".1f"], ["43.9", "ci_high", ".1f"]]

Each value is ``[number as the snippet writes it, key, format]`` or a table ``{value, key, format, base}``
(with ``base``, the number is the change of ``key``'s value over ``base``'s in %; with ``over`` instead, their
ratio; ``scale`` multiplies the value first, e.g. ``1e-6`` for millions). A key is a dotted string (a part of digits
is an index) or a list of steps: a name (a JSON object's key), an integer (a list's index) or a table (the one element of a list whose
fields equal the table's). The format is a Python format spec (``.1f``, ``+.1f``, ``,.0f``). The check fails when the
snippet is not in the doc, the number is not in the snippet, or the value formatted is not the number (white space compared as one space, so a snippet may span a line
break of the doc). An entry with
``pending = "why"`` is checked against its JSON only (a doc being rewritten; the check says so).

Beside its entries, the check reads every doc (README.md and docs/*.md, outside code fences) for a measured result
written with its interval, ``41.7 s [40.5, 42.9]`` or ``44.8 [41.7, 47.9]`` (or the two in adjacent table cells):
each must lie inside a snippet or a block of the manifest (:func:`unbacked`), so that no new result reaches the
docs without its committed file.

A ``[[block]]`` is a text the doc holds verbatim: ``source`` rendered by ``render`` (a renderer the caller
passes, e.g. the comparison's table from its JSON; ``file``: the source's text as it is)::

    [[block]]
    doc = "docs/comparison.md"
    source = "results/comparison.md"
    render = "file"
"""

from __future__ import annotations

import json
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from estimation.checks import InputError

MANIFEST = Path("docs") / "numbers.toml"
DOCS = ("README.md", "docs/*.md")  # the docs whose intervals must be tied to results
# a measured value with its 95 % interval: "41.7 s [40.5, 42.9]", "**44.8** [41.7, 47.9]", "2.3 % [-3.0, 7.6]", or
# in a table's adjacent cells, "| 56.6 | [55.9, 57.3] |"
_NUM = r"-?\d[\d,]*(?:\.\d+)?"
INTERVAL = re.compile(rf"(?<![\w.]){_NUM}(?:\*\*)?(?: ?(?:s|%))?(?: \|)? ?\[{_NUM}, ?{_NUM}\]")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
DECIMAL = re.compile(r"(?<![\w.])\d+\.\d+")  # a table row with one (outside `code`) holds a measured figure
Renderer = Callable[[Path], list[str]]


@dataclass(frozen=True)
class Number:
    """One number of a snippet: as the doc writes it, the key of its value, the format, and the key of the value
    it is a change over (in %) or a ratio to (``ratio``), if any."""

    value: str
    key: tuple
    format: str
    base: tuple | None = None
    ratio: bool = False
    scale: float = 1.0


@dataclass(frozen=True)
class Entry:
    """A ``[[number]]`` of the manifest (see the module's doc)."""

    doc: str
    text: str
    json: str
    numbers: tuple[Number, ...]
    pending: str = ""


@dataclass(frozen=True)
class Exempt:
    """An ``[[exempt]]`` of the manifest: table rows of ``doc`` holding ``text`` write settings or definitions, not
    results, for the reason ``why``."""

    doc: str
    text: str
    why: str


@dataclass(frozen=True)
class Block:
    """A ``[[block]]`` of the manifest: ``source`` rendered by ``render`` is in ``doc`` verbatim."""

    doc: str
    source: str
    render: str = "file"


def _steps(key: Any, where: str) -> tuple:
    if isinstance(key, str):
        return tuple(int(s) if s.isdigit() else s for s in key.split(".")) if key else ()
    if isinstance(key, list) and all(isinstance(s, (str, int, dict)) for s in key):
        return tuple(key)
    raise InputError(f"{where}: a key is a dotted string or a list of names, indices and tables, got {key!r}")


def _number(raw: Any, at: tuple, where: str) -> Number:
    if isinstance(raw, list) and len(raw) == 3:
        raw = dict(zip(("value", "key", "format"), raw))
    if not isinstance(raw, dict) or not {"value", "key", "format"} <= set(raw) \
            or set(raw) - {"value", "key", "format", "base", "over", "scale"} or {"base", "over"} <= set(raw):
        raise InputError(f"{where}: a value is [number, key, format] or {{value, key, format, base or over}}, "
                         f"got {raw!r}")
    other = raw.get("base", raw.get("over"))
    base = None if other is None else at + _steps(other, where)
    return Number(str(raw["value"]), at + _steps(raw["key"], where), raw["format"], base, "over" in raw,
                  float(raw.get("scale", 1.0)))


def load(root: Path, manifest: Path = MANIFEST) -> tuple[list[Entry], list[Block]]:
    """The manifest's entries and blocks; a malformed one raises :class:`InputError`.

    :param root: the checkout.
    :param manifest: the manifest, relative to ``root``.
    """
    try:
        data = tomllib.loads((root / manifest).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{manifest}: {exc}") from None
    entries, blocks = [], []
    for i, raw in enumerate(data.get("number", [])):
        where = f"{manifest}, number {i + 1}"
        if not {"doc", "text", "json", "values"} <= set(raw) or set(raw) - {"doc", "text", "json", "values", "at",
                                                                             "pending"}:
            raise InputError(f"{where}: needs doc, text, json and values (at and pending are optional)")
        at = _steps(raw.get("at", ""), where)
        entries.append(Entry(raw["doc"], raw["text"], raw["json"],
                             tuple(_number(v, at, f"{where} ({raw['text'][:40]!r})") for v in raw["values"]),
                             raw.get("pending", "")))
    for i, raw in enumerate(data.get("block", [])):
        if not {"doc", "source"} <= set(raw) or set(raw) - {"doc", "source", "render"}:
            raise InputError(f"{manifest}, block {i + 1}: needs doc and source (render is optional)")
        blocks.append(Block(raw["doc"], raw["source"], raw.get("render", "file")))
    return entries, blocks


def exemptions(root: Path, manifest: Path = MANIFEST) -> list[Exempt]:
    """The manifest's ``[[exempt]]`` entries; a malformed one raises :class:`InputError`."""
    try:
        data = tomllib.loads((root / manifest).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{manifest}: {exc}") from None
    out = []
    for i, raw in enumerate(data.get("exempt", [])):
        if set(raw) != {"doc", "text", "why"} or not all(isinstance(v, str) and v.strip() for v in raw.values()):
            raise InputError(f"{manifest}, exempt {i + 1}: needs doc, text and why, each a non-empty string")
        out.append(Exempt(raw["doc"], raw["text"], raw["why"]))
    return out


def untied_rows(doc: str, covered: list[str]) -> list[str]:
    """The table rows of ``doc`` (outside code fences, below a table's header) with a decimal number outside
    ```code``` that no ``covered`` text holds or is held by (a snippet may be a cell or a whole row), in the doc's
    order.

    :param doc: a doc's text.
    :param covered: the texts tied to results (snippets, rendered blocks) or exempt, for that doc.
    """
    pieces = [flat(c) for c in covered if c.strip()]
    rows = []
    lines = [flat(line) for line in FENCE.sub("", doc).splitlines()]
    for row, after in zip(lines, lines[1:] + [""]):
        if not row.startswith("|") or set(row) <= set("|:- ") or set(after) <= set("|:- ") and after.startswith("|"):
            continue  # not a table row, a separator, or a header (the row above a separator)
        if not DECIMAL.search(re.sub(r"`[^`]*`", "", row)):
            continue
        if not any(row in piece or piece in row for piece in pieces):
            rows.append(row)
    return rows


def lookup(data: Any, key: tuple) -> Any:
    """The value at ``key`` (see the module's doc); a key that leads nowhere raises ``KeyError`` saying where."""
    here = data
    for i, step in enumerate(key):
        path = ".".join(map(str, key[: i + 1]))
        if isinstance(step, dict):
            found = [x for x in here if isinstance(x, dict) and all(k in x and x[k] == v for k, v in step.items())] \
                if isinstance(here, list) else []
            if len(found) != 1:
                raise KeyError(f"{path}: {len(found)} elements match (one must)")
            here = found[0]
        elif isinstance(step, int) and isinstance(here, list) and -len(here) <= step < len(here):
            here = here[step]
        elif isinstance(step, str) and isinstance(here, dict) and step in here:
            here = here[step]
        else:
            raise KeyError(f"{path}: not there")
    return here


def formatted(data: Any, number: Number) -> str:
    """A number's value in the results, formatted as the doc should write it."""
    value = lookup(data, number.key)
    if number.base is not None:
        value = value / lookup(data, number.base) if number.ratio else 100.0 * (value / lookup(data, number.base) - 1.0)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise KeyError(f"{'.'.join(map(str, number.key))}: {value!r} is not a number")
    return format(value * number.scale, number.format)


def flat(text: str) -> str:
    """``text`` with every run of white space (line breaks too) as one space: a snippet survives the doc's
    rewrapping."""
    return " ".join(text.split())


def contains_number(text: str, value: str) -> bool:
    """Whether ``text`` writes the number ``value`` (not as part of a longer number)."""
    return re.search(r"(?<![\d.])" + re.escape(value) + r"(?!\.?\d)", text) is not None


def unbacked(doc: str, covered: list[str]) -> list[str]:
    """The intervals of ``doc`` (:data:`INTERVAL`, outside code fences) that lie in none of the ``covered`` texts
    (the manifest's snippets and rendered blocks for that doc), in the doc's order.

    :param doc: a doc's text.
    :param covered: the texts tied to results that the doc holds.
    """
    text = flat(FENCE.sub("", doc))
    spans = []
    for piece in covered:
        piece, start = flat(piece), 0
        while piece and (start := text.find(piece, start)) >= 0:
            spans.append((start, start + len(piece)))
            start += 1
    return [m.group() for m in INTERVAL.finditer(text)
            if not any(a <= m.start() and m.end() <= b for a, b in spans)]


def _read(root: Path, name: str, cache: dict[str, Any], as_json: bool) -> Any:
    if (name, as_json) not in cache:
        text = (root / name).read_text()
        cache[(name, as_json)] = json.loads(text) if as_json else text
    return cache[(name, as_json)]


def check(root: Path, renderers: dict[str, Renderer] | None = None, manifest: Path = MANIFEST,
          registered: set[str] | None = None) -> tuple[list[str], list[str], int]:
    """Check every entry and block of the manifest.

    :param root: the checkout (the docs and results are read under it).
    :param renderers: the block renderers by name, each from the source's path to the texts the doc must hold
        (``file`` is built in).
    :param manifest: the manifest, relative to ``root``.
    :param registered: the files of the results registry (:mod:`train.results`): a JSON or source outside it is
        a problem; ``None`` skips that.
    :return: the problems (one line each), notes on pending entries, and how many numbers were checked.
    """
    entries, blocks = load(root, manifest)
    renderers = {"file": lambda path: [path.read_text()], **(renderers or {})}
    cache: dict[str, Any] = {}
    problems, notes, checked = [], [], 0
    for e in entries:
        short = e.text if len(e.text) <= 60 else e.text[:57] + "..."
        if registered is not None and e.json not in registered:
            problems.append(f"{e.doc}: {e.json} is not a registered result (results/index.toml)")
        try:
            data = _read(root, e.json, cache, True)
            doc = _read(root, e.doc, cache, False)
        except (OSError, ValueError) as exc:
            problems.append(f"{e.doc}: {exc}")
            continue
        if e.pending:
            now = " (its text is in the doc now: drop pending)" if flat(e.text) in flat(doc) else ""
            notes.append(f"{e.doc}: pending{now}: {short!r}: {e.pending}")
        elif flat(e.text) not in flat(doc):
            problems.append(f"{e.doc}: the text {short!r} is not in the doc (a number in it changed?)")
        for n in e.numbers:
            checked += 1
            if not contains_number(e.text, n.value):
                problems.append(f"{MANIFEST}: {n.value} is not in the text {short!r}")
            try:
                got = formatted(data, n)
            except (KeyError, TypeError, ValueError, ZeroDivisionError) as exc:
                problems.append(f"{e.doc}: {e.json}: {exc.args[0] if exc.args else exc}")
                continue
            if got != n.value:
                problems.append(f"{e.doc}: writes {n.value} in {short!r}; {e.json} gives {got}")
    covered: dict[str, list[str]] = {}
    for e in entries:
        covered.setdefault(e.doc, []).append(e.text)
    for b in blocks:
        if registered is not None and b.source not in registered:
            problems.append(f"{b.doc}: {b.source} is not a registered result (results/index.toml)")
        if b.render not in renderers:
            problems.append(f"{MANIFEST}: no renderer {b.render!r} (known: {', '.join(sorted(renderers))})")
            continue
        try:
            doc = _read(root, b.doc, cache, False)
            texts = renderers[b.render](root / b.source)
        except (OSError, ValueError, KeyError) as exc:
            problems.append(f"{b.doc}: {exc}")
            continue
        covered.setdefault(b.doc, []).extend(texts)
        for text in texts:
            checked += 1
            if text not in doc:
                first = next((line for line in text.splitlines() if line.strip()), "")
                missing = next((line for line in text.splitlines() if line not in doc), first)
                problems.append(f"{b.doc}: does not hold {b.source} rendered by {b.render!r} (first line "
                                f"not there: {missing[:300]!r})")
    exempt: dict[str, list[str]] = {}
    for x in exemptions(root, manifest):
        exempt.setdefault(x.doc, []).append(x.text)
    failing = {line.split(":", 1)[0] for line in problems}  # a doc whose snippets or blocks fail says so already
    for path in sorted({p for pattern in DOCS for p in root.glob(pattern)}):
        name = path.relative_to(root).as_posix()
        if name in failing:
            continue
        text = path.read_text()
        for interval in unbacked(text, covered.get(name, [])):
            problems.append(f"{name}: {interval!r} is a result no snippet of {MANIFEST} ties to its committed file")
        for row in untied_rows(text, covered.get(name, []) + exempt.get(name, [])):
            short = row if len(row) <= 80 else row[:77] + "..."
            problems.append(f"{name}: the table row {short!r} has numbers no snippet of {MANIFEST} ties to a committed "
                            f"file (an [[exempt]] there says why a row needs none)")
    return problems, notes, checked

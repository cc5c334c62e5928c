"""The rule-based controllers' study (docs/comparison.md, "Controllers on the stop bar"): one JSON of the sweeps
that measured them, with each figure's command, the % against actuated and the goals of issue 21.

```
python -m train.sweep train/specs/controllers-heldout.toml --sequential --out runs/sweeps/controllers-heldout
python -m train.controllers_study runs/sweeps/controllers-heldout --out results/controllers/heldout.json
```

Each ``SWEEP`` folder is a finished ``train.sweep`` run (its ``summary.json``); the output keeps, per cell group,
the mean delay per vehicle with its 95% interval over the episodes and the per-episode values, RESCO's delay
where measured, the command that reproduces the sweep, and, where the sweep has ``actuated``:

- ``vs_actuated_pct``: the mean delay against actuated's, in %;
- ``loss_vs_true_pct``: an estimated cell's mean delay against the same controller's on the true state, in %;
- ``goals``: the best rule-based controller on the true state within 5% of actuated; the best on the probes'
  estimates at LMP 0.3 within 5% of actuated; each recipe's (controller and estimator model) loss against its
  own true-state figure at most 10% at LMP 0.3 and 25% at LMP 0.1.

Prints a markdown table of the groups (``--json``: the output's content).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from estimation.checks import InputError
from estimation.cli import Parser, run_command
from estimation.files import json_safe, write_json

REFERENCE = "actuated"
NO_COUNTS = ("fixed", "fixed-oracle", "fixed-detector", "actuated")  # read no counts: no true/estimated cells
GOAL_VS_ACTUATED = 0.05
GOAL_LOSS = {0.3: 0.10, 0.1: 0.25}


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="python -m train.controllers_study", description=__doc__.split("\n\n")[0])
    parser.add_argument("sweeps", nargs="+", metavar="SWEEP", help="a finished train.sweep folder (its summary.json)")
    parser.add_argument("--out", help="the study's JSON (default: print only)")
    parser.add_argument("--json", action="store_true", help="print the JSON, not the table")
    return parser


def read_summary(folder: str) -> dict[str, Any]:
    """A sweep's ``summary.json``.

    :raises InputError: no such file, or not a sweep's summary.
    """
    path = Path(folder) / "summary.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{folder}: no sweep summary there ({path}: {exc.__class__.__name__})") from None
    if not isinstance(data, dict) or not isinstance(data.get("groups"), list):
        raise InputError(f"{path}: not a sweep's summary (no groups)")
    return data


def _pct(x: float, ref: float) -> float | None:
    return None if ref is None or not (math.isfinite(x) and math.isfinite(ref)) else 100.0 * (x / ref - 1.0)


def rows_of(folder: str, summary: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per cell group of a sweep: its figures, and the command that reproduces the sweep."""
    spec = summary.get("spec", "")
    command = f"python -m train.sweep {spec} --sequential --out {folder}"
    out = []
    for g in summary["groups"]:
        f = g["figures"]
        delay, resco = f["mean_delay_s"], f.get("resco_delay_s", {})
        out.append({"controller": g["controller"], "observation": g["observation"], "lmp": g["lmp"],
                    "model": g["model"], "mean_delay_s": delay["mean"], "ci_low": delay["ci_low"],
                    "ci_high": delay["ci_high"], "per_episode": delay["values"],
                    "resco_delay_s": resco.get("mean"), "standstill_episodes": g.get("standstill_episodes"),
                    "command": command})
    reference = next((r["mean_delay_s"] for r in out if r["controller"] == REFERENCE), None)
    true = {r["controller"]: r["mean_delay_s"] for r in out if r["observation"] == "true"}
    for r in out:
        r["vs_actuated_pct"] = _pct(r["mean_delay_s"], reference)
        r["loss_vs_true_pct"] = _pct(r["mean_delay_s"], true.get(r["controller"])) \
            if r["observation"] == "estimated" else None
    return out


def goals(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Issue 21's goals over one sweep's rows (``None`` without actuated)."""
    ref = next((r["mean_delay_s"] for r in rows if r["controller"] == REFERENCE), None)
    if ref is None:
        return None

    def best(selected: list[dict[str, Any]]) -> dict[str, Any]:
        if not selected:
            return {"met": None}
        b = min(selected, key=lambda r: r["mean_delay_s"])
        return {"controller": b["controller"], "model": b["model"], "mean_delay_s": b["mean_delay_s"],
                "vs_actuated_pct": b["vs_actuated_pct"], "met": b["mean_delay_s"] <= (1 + GOAL_VS_ACTUATED) * ref}

    counted = [r for r in rows if r["controller"] not in NO_COUNTS]
    out: dict[str, Any] = {
        "actuated_s": ref,
        "best_true_within_5pct": best([r for r in counted if r["observation"] == "true"]),
        "best_lmp0.3_within_5pct": best([r for r in counted if r["observation"] == "estimated" and r["lmp"] == 0.3]),
    }
    for lmp, bound in GOAL_LOSS.items():
        recipes = {f"{r['controller']} / {r['model']}": {"loss_pct": r["loss_vs_true_pct"],
                                                         "met": r["loss_vs_true_pct"] <= 100 * bound}
                   for r in counted if r["observation"] == "estimated" and r["lmp"] == lmp
                   and r["loss_vs_true_pct"] is not None}
        out[f"loss_lmp{lmp:g}_at_most_{100 * bound:.0f}pct"] = {"recipes": recipes,
                                                                  "all_met": all(v["met"] for v in recipes.values())}
    return out


def table(rows: list[dict[str, Any]]) -> list[str]:
    """The markdown table of the rows."""
    lines = ["| controller | observation | LMP | model | mean delay (s) [95% CI] | vs actuated | loss vs true |"
             " RESCO's delay (s) |", "|---|---|---|---|---|---|---|---|"]

    def pct(x: float | None) -> str:
        return "" if x is None else f"{x:+.1f} %"

    for r in rows:
        ci = "" if r["ci_low"] is None or not math.isfinite(r["ci_low"]) else f" [{r['ci_low']:.1f}, {r['ci_high']:.1f}]"
        resco = "" if r["resco_delay_s"] is None or not math.isfinite(r["resco_delay_s"]) else f"{r['resco_delay_s']:.2f}"
        lmp = "" if r["lmp"] is None else f"{r['lmp']:g}"
        lines.append(f"| {r['controller']} | {r['observation']} | {lmp} | {r['model']} | {r['mean_delay_s']:.1f}{ci} "
                     f"| {pct(r['vs_actuated_pct'])} | {pct(r['loss_vs_true_pct'])} | {resco} |")
    return lines


LABELS = {"actuated": "actuated (SUMO, loops on every lane)",
          "fixed-oracle": "fixed-oracle (practical plan, the scenario's demand)",
          "fixed-detector": "fixed-detector (re-timed from loop flows)", "max-pressure": "max-pressure (counts)"}
COLUMNS = (("true", None, "-"), ("estimated", 0.3, "trajectory"), ("estimated", 0.3, "paper"),
           ("estimated", 0.1, "trajectory"), ("estimated", 0.1, "paper"))  # the pivot's columns, in order


def pivot(rows: list[dict[str, Any]]) -> list[str]:
    """The study as docs/comparison.md shows it: a row per controller, a column per state (the true one, then each
    LMP and estimator model); each cell the mean delay [95% interval over the episodes] (against actuated; the
    loss against the same controller's true state), the best of each column in bold.

    :param rows: a study's rows (:func:`rows_of`).
    """
    def key(r: dict[str, Any]) -> tuple:
        return ("true", None, "-") if r["observation"] in ("-", "true") else (r["observation"], r["lmp"], r["model"])

    cells = {(r["controller"], key(r)): r for r in rows}
    best = {c: min((r["mean_delay_s"] for (_, k), r in cells.items() if k == c), default=None) for c in COLUMNS}

    def cell(r: dict[str, Any] | None, column: tuple) -> str:
        if r is None:
            return ""
        mean = f"{r['mean_delay_s']:.1f}"
        text = f"**{mean}**" if r["mean_delay_s"] == best[column] else mean
        if r["ci_low"] is not None and math.isfinite(r["ci_low"]):
            text += f" [{r['ci_low']:.1f}, {r['ci_high']:.1f}]"
        vs = None if r["controller"] == REFERENCE else r["vs_actuated_pct"]
        pcts = [f"{x:+.1f} %" for x in (vs, r["loss_vs_true_pct"]) if x is not None]
        return f"{text} ({'; loss '.join(pcts)})" if pcts else text

    head = ["true state", *(f"LMP {lmp:g}, {model}" for _, lmp, model in COLUMNS[1:])]
    lines = ["| controller | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    order = sorted(dict.fromkeys(r["controller"] for r in rows), key=lambda c: c != REFERENCE)  # actuated first
    for controller in order:
        lines.append(f"| {LABELS.get(controller, controller)} | "
                     + " | ".join(cell(cells.get((controller, c)), c) for c in COLUMNS) + " |")
    return lines


def by_map(studies: list[dict[str, Any]]) -> list[str]:
    """Studies of one episode per map (the RESCO study: a sweep per map, each controller in several forms) as
    docs/comparison.md shows them: a row per controller form in the specs' order (``name`` alone is its default, a
    JSON its other forms), a column per map (the sweep's folder less ``controllers-resco-``); each cell the mean
    delay, the best of each column in bold, ``(standstill)`` where an episode stood still.

    :param studies: the studies (:func:`rows_of` each), every one on the true state.
    """
    maps = [Path(s["sweep"]).name.removeprefix("controllers-resco-") for s in studies]
    cells = [{r["controller"]: r for r in s["rows"]} for s in studies]
    best = [min(r["mean_delay_s"] for r in c.values()) for c in cells]
    lines = ["| controller | " + " | ".join(maps) + " |", "|---" * (len(maps) + 1) + "|"]
    for controller in dict.fromkeys(c for s in studies for c in (r["controller"] for r in s["rows"])):
        name, _, form = controller.partition(":")
        row = []
        for column, low in zip(cells, best):
            r = column.get(controller)
            if r is None:
                row.append("")
                continue
            text = f"{r['mean_delay_s']:.1f}"
            text = f"**{text}**" if r["mean_delay_s"] == low else text
            stood = r.get("standstill_episodes") or [0]
            row.append(text + (" (standstill)" if stood[0] else ""))
        lines.append(f"| {name}{f' `{form}`' if form else ' (default)'} | " + " | ".join(row) + " |")
    return lines


def map_blocks(path: Path) -> list[str]:
    """What docs/comparison.md holds of a study of one episode per map at ``path`` (the docs check's
    ``controllers-by-map`` renderer): :func:`by_map` of its studies."""
    return ["\n".join(by_map(json.loads(Path(path).read_text())["studies"]))]


def doc_blocks(path: Path) -> list[str]:
    """What docs/comparison.md holds of the study's JSON at ``path`` (the docs check's ``controllers`` renderer):
    each study's :func:`pivot`."""
    data = json.loads(Path(path).read_text())
    return ["\n".join(pivot(study["rows"])) for study in data["studies"]]


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    studies = []
    for folder in args.sweeps:
        summary = read_summary(folder)
        rows = rows_of(folder, summary)
        studies.append({"sweep": folder, "spec": summary.get("spec"), "rows": rows, "goals": goals(rows)})
    command = "python -m train.controllers_study " + " ".join([*args.sweeps, *(["--out", args.out] if args.out else [])])
    data = json_safe({"command": command, "studies": studies})
    if args.out:
        write_json(args.out, data)
    if args.json:
        print(json.dumps(data))
        return 0
    for study in studies:
        print(f"{study['sweep']} ({study['spec']})")
        print("\n".join(table(study["rows"])))
        if study["goals"]:
            print(json.dumps(study["goals"], indent=1))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.controllers_study``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())

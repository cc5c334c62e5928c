"""Reproduce the paper's tables: ``python -m estimation.reproduce TABLE [--samples S] [--seed K] [--json] [--out DIR]
[--arrivals metered|unmetered] [--drivers mixed|one]``.

Table I is the state equation alone (Eq. 9 and Eq. 15, no measurement update) chained
from N+(0) = 5 on the paper's printed probe counts with rho = 0.1. Tables II to X and the
improved model's ablation run on SUMO (estimation/study.py); ``all`` runs every one.
``--arrivals unmetered`` runs the v/c scenarios (Tables VIII to X) without the upstream
signal; ``--drivers one`` gives every vehicle one vType (the traffic before the driver mix).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from estimation.checks import InputError
from estimation.cli import Parser, number_arg, positive_int, run_command
from estimation.config import FilterConfig
from estimation.files import write_text
from estimation.kalman import propagate
from estimation.tables import paper_tables


def table1() -> dict:
    """Table I: the open-loop state equation with and without rho_min, on the paper's counts."""
    paper = paper_tables()["I"]
    cols = paper["columns"]
    rows = np.array(paper["rows"], dtype=float)
    arrivals = rows[:, cols.index("probe_arrivals")]
    departures = rows[:, cols.index("probe_departures")]
    out = {}
    for name, rho_min in (("n_prior_eq9", 0.0), ("n_prior_eq15", 0.5)):
        cfg = FilterConfig(rho=0.1, rho_min=rho_min)
        n = cfg.n0
        chain = []
        for a, d in zip(arrivals, departures):
            n = float(propagate(cfg, n, a, d))
            chain.append(n)
        out[name] = chain
    # the truth chained from N(0) = 0 with the total counts
    actual = np.cumsum(rows[:, cols.index("total_arrivals")] - rows[:, cols.index("total_departures")])
    result_rows = []
    for i, row in enumerate(paper["rows"]):
        ours = list(row)
        ours[cols.index("actual")] = int(actual[i])
        ours[cols.index("n_prior_eq9")] = round(out["n_prior_eq9"][i], 9)
        ours[cols.index("n_prior_eq15")] = round(out["n_prior_eq15"][i], 9)
        result_rows.append(ours)
    return {"table": "I", "caption": paper["caption"], "columns": cols, "rows": result_rows, "paper_rows": paper["rows"]}


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _key_width(result: dict) -> int:
    """How many leading columns identify a row (the rest are values)."""
    return 2 if result["columns"][:2] == ["lmp", "v/c"] or result["table"] == "ablation" else 1


def side_by_side(result: dict) -> tuple[list[str], list[list[str]]]:
    """Header and rows with each value column as 'paper / ours / improved'."""
    cols = result["columns"]
    if result["table"] == "I":
        compared = ("n_prior_eq9", "n_prior_eq15", "actual")
        header = cols + [f"paper_{c}" for c in compared]
        rows = [[_fmt(v) for v in ours] + [_fmt(paper[cols.index(c)]) for c in compared]
                for ours, paper in zip(result["rows"], result["paper_rows"])]
        return header, rows
    if result.get("paper_rows") is None:
        return cols, [[_fmt(v) for v in row] for row in result["rows"]]
    kw = _key_width(result)
    paper_cols = result["paper_columns"]
    paper = {tuple(float(v) if isinstance(v, (int, float)) else v for v in row[:kw]): row for row in result["paper_rows"]}
    values = [c for c in cols[kw:] if not c.startswith("improved_")]

    def head(c: str) -> str:  # grid columns have no paper value: the paper scored its instants only
        who = (["paper"] if c in paper_cols else []) + ["ours"] + (["improved"] if f"improved_{c}" in cols else [])
        return f"{c} ({' / '.join(who)})"

    header = cols[:kw] + [head(c) for c in values]
    rows = []
    for row in result["rows"]:
        prow = paper.get(tuple(float(v) if isinstance(v, (int, float)) else v for v in row[:kw]))
        cells = [_fmt(v) for v in row[:kw]]
        for c in values:
            cell = _fmt(row[cols.index(c)])
            if c in paper_cols:
                p = prow[paper_cols.index(c)] if prow is not None else None
                cell = f"{'NaN' if p is None else _fmt(p)} / {cell}"
            if f"improved_{c}" in cols:
                cell += f" / {_fmt(row[cols.index('improved_' + c)])}"
            cells.append(cell)
        rows.append(cells)
    return header, rows


def print_table(result: dict) -> None:
    print(f"Table {result['table']}: {result.get('caption', '')}")
    header, rows = side_by_side(result)
    print(" | ".join(header))
    for row in rows:
        print(" | ".join(row))
    if result["table"] == "I":
        cols = result["columns"]
        same = all(ours[cols.index(c)] == paper[cols.index(c)] for ours, paper in zip(result["rows"], result["paper_rows"])
                   for c in ("n_prior_eq9", "n_prior_eq15", "actual"))
        print("matches the paper exactly" if same else "DIFFERS from the paper")


def markdown_table(result: dict) -> str:
    header, rows = side_by_side(result)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


DISCUSSION_MARKER = "<!-- discussion: kept when the report is regenerated -->"
STUDY_TABLES = ["table2", "table3", "table4", "table5", "table6", "table7", "table8", "table9", "table10", "ablation"]


def write_report(results: list[dict], figures: list[str], out: Path, command: str, timings: dict,
                 traffic: str = "") -> Path:
    """DIR/reproduction.md with every table and figure; the text below the marker is kept."""
    path = out / "reproduction.md"
    kept = "\n"
    if path.is_file() and DISCUSSION_MARKER in path.read_text():
        kept = path.read_text().split(DISCUSSION_MARKER, 1)[1]
    parts = ["# The paper's study reproduced on SUMO", "",
             f"Generated by `{command}`. Each cell is *paper / ours / improved*: the paper's value, "
             "this project's `paper` model on SUMO, and the `improved` model on the same simulated trips and the same "
             "probe samples. Tables II to VI were empirical in the paper (Blacksburg, 74 m); here they run on a "
             "**simulated stand-in** of that approach (74 m, 650 veh/h, 75 min). RRMSE and RMSE are means over the "
             "probe samples, scored after the simulation's warm-up. Columns named `grid_...` score the same "
             "estimates every second of the measurement window, between the filter's instants as well as at "
             "them (the last posterior carried forward by the state equation over the probe events since: what "
             "a controller reads at its decisions); the paper scored its instants only, so they have no paper "
             "value.", ""]
    if traffic:
        parts += [f"Traffic of every table below: {traffic}.", ""]
    if "simulation" in timings:
        parts += [f"Simulation: {timings['simulation']:.1f} s (0 when every scenario is cached).", ""]
    for r in results:
        parts += [f"## Table {r['table']}", "", r.get("caption", ""), "", markdown_table(r), "",
                  f"({timings.get(r['table'], 0):.1f} s)", ""]
    if figures:
        parts += ["## Figures", ""] + [f"![{f}](figures/{f})" for f in figures] + [""]
    parts += [DISCUSSION_MARKER]
    write_text(path, "\n".join(parts) + kept)
    return path


def build_parser() -> argparse.ArgumentParser:
    """The command's parser (its options, for ``--help`` and the tests)."""
    parser = Parser(prog="python -m estimation.reproduce", description=__doc__.splitlines()[0])
    parser.add_argument("table", choices=["table1", *STUDY_TABLES, "all"], help="which table to reproduce")
    parser.add_argument("--samples", type=positive_int("--samples"), default=100,
                        help="probe samples per LMP (default 100, as the paper)")
    parser.add_argument("--seed", type=number_arg("--seed", 0, integer=True), default=0,
                        help="seed of the simulations and of the probe draws")
    parser.add_argument("--json", action="store_true", help="print each table as JSON (one object per line)")
    parser.add_argument("--out", help="write DIR/reproduction.md and DIR/figures/*.png")
    parser.add_argument("--cache-dir", default=None, help="simulation cache (default results/cache)")
    parser.add_argument("--workers", type=positive_int("--workers"), default=2, help="parallel SUMO simulations (default 2)")
    parser.add_argument("--arrivals", choices=["metered", "unmetered"], default="metered",
                        help="v/c scenarios (Tables VIII-X): arrivals through the upstream signal (default) or unmetered")
    parser.add_argument("--drivers", choices=["mixed", "one"], default="mixed",
                        help="heterogeneous drivers (default) or one vehicle type for all")
    return parser


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        raise InputError(f"--out: {args.out} exists and is not a folder")
    names = ["table1", *STUDY_TABLES] if args.table == "all" else [args.table]
    results, timings = [], {}
    ctx = None
    if any(n != "table1" for n in names) or args.out:
        from estimation.study import Context

        ctx = Context(samples=args.samples, seed=args.seed, cache_dir=args.cache_dir, workers=args.workers,
                      arrivals=args.arrivals, drivers=args.drivers)
        t = time.perf_counter()
        ctx.prepare([n for n in names if n != "table1"] + (["figures"] if args.out else []))
        timings["simulation"] = time.perf_counter() - t
        if not args.json:
            print(f"simulations ready in {timings['simulation']:.1f} s (cached ones are only read)\n")
    for name in names:
        t = time.perf_counter()
        if name == "table1":
            result = table1()
        else:
            from estimation.study import TABLES

            result = TABLES[name](ctx)
        timings[result["table"]] = time.perf_counter() - t
        results.append(result)
        if args.json:
            print(json.dumps({k: result[k] for k in ("table", "columns", "rows")}))
        else:
            print_table(result)
            print(f"(table {result['table']}: {timings[result['table']]:.1f} s)\n")
    if args.out:
        from estimation.study import figures

        out = Path(args.out)
        t = time.perf_counter()
        written = figures(ctx, out / "figures")
        timings["figures"] = time.perf_counter() - t
        command = "python -m estimation.reproduce " + " ".join(sys.argv[1:] if argv is None else argv)
        path = write_report(results, written, out, command, timings, ctx.describe())
        if not args.json:
            print(f"wrote {path} and {len(written)} figures ({timings['figures']:.1f} s)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m estimation.reproduce``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())

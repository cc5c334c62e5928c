"""Reproduce the paper's tables: ``python -m estimation.reproduce TABLE [--json]``.

Table I is the state equation alone (Eq. 9 and Eq. 15, no measurement update) chained
from N+(0) = 5 on the paper's printed probe counts with rho = 0.1.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from estimation.config import FilterConfig
from estimation.kalman import propagate
from estimation.paper import paper_tables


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


TABLES = {"table1": table1}


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def print_table(result: dict) -> None:
    cols = result["columns"]
    print(f"Table {result['table']}: {result.get('caption', '')}")
    header = []
    for c in cols:
        header.append(c)
    paper_rows = result.get("paper_rows")
    compare = [c for c in cols if paper_rows is not None and (c.startswith("n_prior") or c == "actual")]
    for c in compare:
        header.append(f"paper_{c}")
    print(" | ".join(header))
    for i, row in enumerate(result["rows"]):
        cells = [_fmt(v) for v in row]
        for c in compare:
            cells.append(_fmt(paper_rows[i][cols.index(c)]))
        print(" | ".join(cells))
    if compare:
        same = all(
            abs(float(result["rows"][i][cols.index(c)]) - float(paper_rows[i][cols.index(c)])) < 1e-9
            for i in range(len(paper_rows)) for c in compare
        )
        print("matches the paper exactly" if same else "DIFFERS from the paper")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m estimation.reproduce", description=__doc__.splitlines()[0])
    parser.add_argument("table", choices=sorted(TABLES), help="which table to reproduce")
    parser.add_argument("--json", action="store_true", help="print the table as JSON")
    args = parser.parse_args(argv)
    result = TABLES[args.table]()
    if args.json:
        print(json.dumps({k: result[k] for k in ("table", "columns", "rows")}))
    else:
        print_table(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())

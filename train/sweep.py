"""Run a sweep: the cells of a spec (controllers x observations x LMPs x estimator models x training seeds)
as Ray tasks, stored per cell, summarised per cell group (docs/sweeps.md).

```
python -m train.sweep SPEC.toml [--address ADDR] [--workers N] [--out DIR] [--json] [--sequential] [--list]
```

(also the ``probecount-sweep`` entry point). Without ``--address`` Ray starts embedded on this machine with
``--workers`` CPUs (default: all); ``--address auto|HOST:PORT|ray://HOST:10001`` runs the same spec on a
running cluster. ``--sequential`` runs the cells one by one in this process, without Ray. A rerun skips the
cells already in ``--out``; Ctrl-C stops the tasks, keeps the finished cells and exits 130.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from estimation.checks import InputError
from estimation.cli import Parser, positive_int, run_command
from estimation.files import json_safe


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m train.sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("spec", help="the sweep's TOML spec (docs/sweeps.md)")
    p.add_argument("--address", help="a Ray cluster: auto, HOST:PORT or ray://HOST:10001 (default: Ray embedded here)")
    p.add_argument("--workers", type=positive_int("--workers"), help="embedded Ray's CPUs (default: all)")
    p.add_argument("--out", default=None, help="the sweep's folder (default runs/sweeps/<spec name>)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--sequential", action="store_true", help="run the cells one by one in this process, without Ray")
    p.add_argument("--policies", metavar="DIR",
                   help="a library of trained policies (e.g. results/models): a training cell whose run is there "
                        "is evaluated, not trained again")
    p.add_argument("--list", action="store_true", help="list the spec's cells (key, kind, label, stored or not) and stop")
    p.add_argument("--max-retries", type=positive_int("--max-retries"), default=3,
                   help="times a cell whose worker died is run again (default 3)")
    return p


class Bar:
    """A progress bar on stderr: cells done, running and left, and the time left."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled, self.progress, self.task = total, enabled, None, None

    def __enter__(self) -> Bar:
        return self

    def start(self) -> None:
        """Show the bar (on the first update: an error before any cell runs stays one line)."""
        if self.enabled and self.progress is None:
            from rich import progress as rp
            from rich.console import Console

            self.progress = rp.Progress(rp.TextColumn("cells"), rp.BarColumn(), rp.MofNCompleteColumn(),
                                        rp.TextColumn("{task.description}"), rp.TimeElapsedColumn(),
                                        rp.TextColumn("left"), rp.TimeRemainingColumn(),
                                        console=Console(stderr=True), transient=False)
            self.progress.start()
            self.task = self.progress.add_task("", total=self.total)

    def update(self, done: int, running: int, left: int) -> None:
        self.start()
        if self.progress is not None:
            self.progress.update(self.task, completed=done,
                                 description=f"done {done} · running {running} · queued {left}")

    def __exit__(self, *exc: Any) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    from train.sweeps import spec as specs
    from train.sweeps.cells import expand
    from train.sweeps.runner import Engine, run
    from train.sweeps.store import Store
    from train.sweeps.summary import groups, write

    spec = specs.load(args.spec)
    if args.sequential and (args.address or args.workers):
        raise InputError("--sequential: runs here without Ray; leave out --address and --workers")
    engine = Engine(address=args.address, workers=args.workers, sequential=args.sequential,
                    max_retries=args.max_retries)
    cells = expand(spec)
    out = Path(args.out) if args.out else Path("runs") / "sweeps" / Path(args.spec).stem
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: not a folder")
    store = Store(out, library=args.policies)
    if args.list:
        unique = list({c.key: c for c in cells}.values())
        for c in unique:
            print(f"{c.key}  {c.kind:8s}  {c.label}{'  (stored)' if store.done(c) else ''}")
        kinds = {k: sum(c.kind == k for c in unique) for k in ("evaluate", "train", "transfer")}
        print(f"{len(unique)} cells: {kinds['train']} training, {kinds['transfer']} transfer, "
              f"{kinds['evaluate']} evaluation; {sum(store.done(c) for c in unique)} stored in {store.cells}")
        return 0
    # Ray's own messages (a worker died ...) go to stderr with the bar: stdout holds the summary only
    with Bar(len({c.key for c in cells}), enabled=sys.stderr.isatty() or not args.json) as bar, \
            contextlib.redirect_stdout(sys.stderr):
        try:
            outcome = run(cells, store, engine, bar.update)
        except KeyboardInterrupt:
            bar.__exit__()
            done = sum(store.done(c) for c in cells)
            print(f"interrupted: {done} finished cells kept in {store.cells}", file=sys.stderr)
            return 130
    found = groups(cells, outcome.results)
    s = spec.eval_seed
    meta = {"spec": str(args.spec), "cells": len({c.key for c in cells}), "ran": outcome.ran,
            "skipped": outcome.skipped, "failed": len(outcome.failed), "failures": outcome.failed,
            "wall_s": outcome.wall_s, "ray_init_s": outcome.ray_init_s,
            "eval_seeds": f"{s}..{s + spec.eval_episodes - 1}",
            "engine": "sequential" if engine.sequential else (args.address or f"embedded, {args.workers or 'all'} CPUs")}
    data = write(store.root, found, meta)
    if args.json:
        print(json.dumps(json_safe(data)))
    else:
        print(f"{meta['cells']} cells: {outcome.ran} run, {outcome.skipped} stored before, {len(outcome.failed)} failed "
              f"({outcome.wall_s:.0f} s); summary in {store.root / 'summary.md'}")
    for key, error in outcome.failed.items():
        print(f"cell {key} failed: {error}", file=sys.stderr)
    return 1 if outcome.failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.sweep``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())

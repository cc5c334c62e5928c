"""The comparison, the project's main job: control on KF-estimated counts against control on true counts,
run as sweeps (:mod:`train.sweeps`) and reported.

```
python -m train.compare [--spec FILE ...] [--quick] [--out DIR] [--sweeps runs/sweeps]
       [--policies results/models] [--export-policies] [--workers N] [--address ADDR] [--sequential]
       [--timesteps N] [--episodes K] [--seed S] [--lmps 0.1,0.3] [--episode-seconds T] [--no-trace]
       [--stored-only]
```

(also the ``probecount-compare`` entry point).

1. Runs each spec (default ``train/specs/demo.toml``, what ``make demo`` runs; ``--quick``:
   ``train/specs/quick.toml``; the report of docs/comparison.md is ``--spec train/specs/compare.toml --spec
   train/specs/compare-models.toml --spec train/specs/compare-stopbar.toml``) through the sweep runner: every
   cell a Ray task, stored under ``SWEEPS/<spec name>/`` and skipped when it is there. A training cell whose run
   is in the policy library (``--policies``, default ``results/models``: the comparison's trained policies,
   committed) is evaluated, not trained again; ``--export-policies`` copies the policies trained here into the
   library, named ``ppo-true-seed<K>``, ``ppo-estimated-lmp<P>-seed<K>``.
2. Records one episode of estimated (every model) against true counts at three LMPs under the actuated
   program (the same traffic in every episode).
3. Writes ``OUT/comparison.md`` (the table: learned controllers as the mean over training seeds with its
   95% interval over seeds and each seed's value, rule-based ones over the held-out episodes; the goals
   measured, :mod:`train.goals`), ``OUT/comparison.csv``, ``OUT/comparison.json``,
   ``OUT/figures/comparison_delay_vs_lmp.png``, ``OUT/figures/comparison_loss_vs_lmp.png`` (delay lost
   against the LMP per recipe, beside the published band) and ``OUT/figures/comparison_counts.png``
   (:mod:`train.report`), and prints the table's mean delays and the goals.

``OUT`` (``--out``) defaults to ``results``, the committed report, only for the full study's specs
(:data:`REPORT_SPECS`, in that order); any other run (the demo, ``--quick``, a spec of your own) writes to
``runs/<spec name>`` (``runs/demo`` for ``make demo``; several specs: their names joined by ``+``), which git
ignores, so that only the full command changes the committed report.

``--timesteps``, ``--episodes``, ``--seed``, ``--lmps`` and ``--episode-seconds`` override every spec's
(``--quick``'s numbers are a first look, not the study's).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, positive_float, positive_int, run_command
from estimation.files import json_safe, write_json
from train.config import SEED_SPACE

ROOT = Path(__file__).resolve().parent.parent
SPECS = Path(__file__).resolve().parent / "specs"
DEFAULT_SPEC = SPECS / "demo.toml"
QUICK_SPEC = SPECS / "quick.toml"
TRACE_LMPS = (0.1, 0.3, 0.9)
# the full study: its report is committed
REPORT_SPECS = (SPECS / "compare.toml", SPECS / "compare-models.toml", SPECS / "compare-stopbar.toml")
REPORT_OUT = Path("results")
RUNS = Path("runs")


@dataclasses.dataclass(frozen=True)
class Sweep:
    """One spec of the comparison, run: its spec, cells, store and summary groups.

    :param path: the spec file.
    :param spec: the spec (with the command line's overrides).
    :param cells: its cells.
    :param groups: the summary's groups (:func:`train.sweeps.summary.groups`).
    :param outcome: what the run did (:class:`train.sweeps.runner.Outcome`).
    :param store: where its cells are.
    :param missing: the labels of its cells without a result (``--stored-only``).
    """

    path: Path
    spec: Any
    cells: list
    groups: list
    outcome: Any
    store: Any
    missing: tuple[str, ...] = ()


def override(spec: Any, args: argparse.Namespace) -> Any:
    """``spec`` with the command line's ``--timesteps``, ``--episodes``, ``--seed``, ``--lmps``, ``--episode-seconds``.

    :raises InputError: the spec refuses them.
    """
    changes: dict[str, Any] = {}
    if args.timesteps is not None:
        changes["timesteps"] = args.timesteps
    if args.episodes is not None:
        changes["eval_episodes"] = args.episodes
    if args.seed is not None:
        changes["eval_seed"] = args.seed
    if args.lmps is not None:
        changes["lmps"] = args.lmps
        changes["lmp_train_seeds"] = {k: v for k, v in spec.lmp_train_seeds.items() if k in args.lmps}
    if args.episode_seconds is not None:
        try:
            changes["scenario"] = dataclasses.replace(spec.scenario, episode_seconds=args.episode_seconds)
        except InputError as exc:
            raise InputError(f"--episode-seconds: {exc}") from None
    return dataclasses.replace(spec, **changes) if changes else spec


def run_sweeps(paths: list[Path], args: argparse.Namespace, log: Any = print) -> list[Sweep]:
    """Run every spec through the sweep runner (each spec's store under ``--sweeps``); returns them run.

    :raises InputError: a bad spec (before anything runs), or cells that failed.
    """
    from train.sweeps import spec as specs
    from train.sweeps.cells import expand
    from train.sweeps.runner import Engine, run
    from train.sweeps.store import Store
    from train.sweeps.summary import groups, write

    loaded = [(p, override(specs.load(p), args)) for p in paths]  # every spec checked before any runs
    engine = Engine(address=args.address, workers=args.workers, sequential=args.sequential)
    out = []
    for path, spec in loaded:
        cells = expand(spec)
        store = Store(Path(args.sweeps) / path.stem, library=None if args.no_policies else args.policies)
        n = len({c.key for c in cells})
        log(f"{path.name}: {n} cells -> {store.root}")
        if args.stored_only:  # the report of what the store has; the missing cells are named in it
            from train.sweeps.runner import Outcome

            outcome = Outcome(results={c.key: store.result(c) for c in cells if store.done(c)})
            outcome.skipped = len(outcome.results)
        else:
            outcome = run(cells, store, engine)
        if outcome.failed:
            first = next(iter(outcome.failed.values()))
            raise InputError(f"{path.name}: {len(outcome.failed)} cell(s) failed, the first: {first}")
        found = groups(cells, outcome.results)
        s = spec.eval_seed
        write(store.root, found, {"spec": str(path), "cells": n, "ran": outcome.ran, "skipped": outcome.skipped,
                                  "wall_s": outcome.wall_s, "eval_seeds": f"{s}..{s + spec.eval_episodes - 1}"})
        log(f"{path.name}: {outcome.ran} cells run, {outcome.skipped} stored before ({outcome.wall_s:.0f} s)")
        missing = tuple(sorted({c.label for c in cells if c.key not in outcome.results}))
        out.append(Sweep(path, spec, cells, found, outcome, store, missing))
    return out


def export_policies(sweeps: list[Sweep], library: Path, log: Any = print) -> list[Path]:
    """Copy every trained policy of the sweeps into the policy library (:meth:`train.sweeps.store.Library.export`)."""
    from train.sweeps.store import Library

    lib = Library(library)
    out = []
    for sweep in sweeps:
        for cell in sweep.cells:
            if cell.kind == "train" and sweep.store.done(cell):
                out.append(lib.export(cell, sweep.store))
    log(f"{len(out)} trained policies in {library}")
    return out


def trace_counts(scenario: Any, seed: int, models: tuple[str, ...]) -> dict[str, Any]:
    """One episode per LMP of :data:`TRACE_LMPS` and estimator model under the actuated program
    (the same traffic in every episode): estimated and true counts per approach at every decision.

    :param scenario: the environment (its observation, LMP and estimator are set here).
    :param seed: the reset seed.
    :param models: the estimator models.
    :return: ``{"seed", "approaches", "lmps": {lmp: {"time", "true_counts", "estimated": {model: counts}}}}``.
    """
    from agents import ActuatedController
    from envs.config import CURVE_MODELS
    from train.rollouts import make_signals, run_episode

    out: dict[str, Any] = {"seed": seed, "lmps": {}}
    for lmp in TRACE_LMPS:
        episodes = {}
        for model in models:
            controller = ActuatedController()
            estimator = dataclasses.replace(scenario.filter_config, rho=lmp, model=model)
            initial = None if model in CURVE_MODELS else scenario.initial_count  # they have no initial count
            env = make_signals(controller, dataclasses.replace(scenario, observation="estimated", lmp=lmp,
                                                               estimator=estimator, initial_count=initial))
            try:
                episodes[model] = run_episode(env, dict.fromkeys(env.possible_agents, controller), seed,
                                              trace=True).as_dict()
                out["approaches"] = list(env.unwrapped.approach_ids)
            finally:
                env.close()
        first = episodes[models[0]]
        out["lmps"][lmp] = {"time": first["time"], "true_counts": first["true_counts"],
                            "estimated": {m: e["estimated_counts"] for m, e in episodes.items()}}
    return out


def spec_paths(args: argparse.Namespace) -> list[Path]:
    """The specs a command line runs: ``--spec`` (in order), ``--quick``'s or the demo's."""
    return [Path(p) for p in (args.spec or [QUICK_SPEC if args.quick else DEFAULT_SPEC])]


def default_out(paths: list[Path]) -> Path:
    """Where the report goes without ``--out``: ``results`` (the committed report) for the full study's specs
    (:data:`REPORT_SPECS`), else ``runs/<spec names joined by +>``.

    :param paths: the specs, in the order given.
    """
    if [p.resolve() for p in paths] == [p.resolve() for p in REPORT_SPECS]:
        return REPORT_OUT
    return RUNS / "+".join(p.stem for p in paths)


def _missing(x: float | None) -> bool:
    return x is None or math.isnan(x)


def table_lines(data: dict[str, Any]) -> list[str]:
    """The comparison's table as aligned text (what the command prints): each group's mean delay per vehicle with its
    95% interval and what it is over.

    :param data: what ``comparison.json`` holds (:func:`run`).
    """
    rows = [("controller", "observation", "estimator", "LMP", "n", "mean delay (s) [95% interval]")]
    for g in data["groups"]:
        f = g["figures"]["mean_delay_s"]
        n = f"{len(g['seeds'])} seeds" if g["seeds"] else f"{len(f['values'])} ep."
        ci = "" if _missing(f["ci_low"]) or _missing(f["ci_high"]) else f" [{f['ci_low']:.1f}, {f['ci_high']:.1f}]"
        mean = "n/a" if _missing(f["mean"]) else f"{f['mean']:.1f}{ci}"
        rows.append((g["controller"], g["observation"], g["model"], "-" if g["lmp"] is None else f"{g['lmp']:g}", n,
                     mean))
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]


def run(args: argparse.Namespace, command: str, log: Any = print) -> dict[str, Any]:
    """The whole comparison; returns what ``comparison.json`` holds.

    :param args: the parsed command line.
    :param command: the command line, for the report.
    :param log: where progress lines go.
    """
    from estimation.models import MODELS
    from train.goals import goals
    from train.report import Table, plot, trace_rmses, write_comparison_csv, write_report

    paths = spec_paths(args)
    t0 = time.perf_counter()
    sweeps = run_sweeps(paths, args, log)
    t1 = time.perf_counter()
    if args.export_policies:
        export_policies(sweeps, Path(args.policies), log)
    first = sweeps[0].spec
    trace = None if args.no_trace else trace_counts(first.scenario, first.eval_seed, tuple(MODELS))
    t2 = time.perf_counter()
    table = Table.of(sweeps)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_comparison_csv(out / "comparison.csv", table)
    timings = {"sweeps": t1 - t0, "trace": t2 - t1, "cells_run": sum(s.outcome.ran for s in sweeps),
               "cells_stored": sum(s.outcome.skipped for s in sweeps)}
    plot(out, table, trace)
    timings["total"] = time.perf_counter() - t0
    measured = goals(table)
    write_report(out / "comparison.md", table, trace, timings, command, measured)
    data = {"command": command, "specs": [str(s.path) for s in sweeps], "timings": timings,
            "groups": [g.to_json() for g in table.groups],
            "goals": [dataclasses.asdict(g) for g in measured]}
    if trace is not None:  # the counts figure's RMSEs, which its caption quotes (the docs check reads them here)
        data["trace_rmse"] = {m: {f"{lmp:g}": v for lmp, v in r.items()} for m, r in trace_rmses(trace).items()}
    write_json(out / "comparison.json", json_safe(data))
    return data


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m train.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("--spec", action="append", help="a sweep spec (repeatable; default train/specs/demo.toml)")
    p.add_argument("--quick", action="store_true", help="a first look in a few minutes (train/specs/quick.toml)")
    p.add_argument("--out", help="report folder (default: results for the full study's two specs, the committed "
                                 "report; else runs/<spec name>, e.g. runs/demo)")
    p.add_argument("--sweeps", default=str(Path("runs") / "sweeps"),
                   help="where each spec's cells are stored (default runs/sweeps/<spec name>)")
    p.add_argument("--policies", default=str(Path("results") / "models"),
                   help="the library of trained policies reused by the training cells (default results/models)")
    p.add_argument("--no-policies", action="store_true", help="train every policy (use no library)")
    p.add_argument("--export-policies", action="store_true", help="copy the trained policies into --policies")
    p.add_argument("--workers", type=positive_int("--workers"), help="embedded Ray's CPUs (default: all)")
    p.add_argument("--address", help="a Ray cluster: auto, HOST:PORT or ray://HOST:10001")
    p.add_argument("--sequential", action="store_true", help="run the cells one by one in this process, without Ray")
    p.add_argument("--timesteps", type=positive_int("--timesteps"), help="training steps per policy (every spec)")
    p.add_argument("--episodes", type=positive_int("--episodes"), help="K held-out episodes (every spec)")
    p.add_argument("--seed", type=number_arg("--seed", 0, SEED_SPACE - 1, integer=True),
                   help="S, first held-out seed (every spec)")
    p.add_argument("--lmps", help="LMPs, comma-separated (every spec)")
    p.add_argument("--episode-seconds", type=positive_float("--episode-seconds"), help="episode length (every spec)")
    p.add_argument("--no-trace", action="store_true", help="leave out the estimated-vs-true count traces")
    p.add_argument("--stored-only", action="store_true",
                   help="run no cell: report what the sweeps' stores hold (the report names the missing cells)")
    return p


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.lmps is not None:
        try:
            args.lmps = tuple(lmp_arg("--lmps")(x) for x in args.lmps.split(","))
        except argparse.ArgumentTypeError as exc:
            raise InputError(f"--lmps: {exc}") from None
    if args.sequential and (args.address or args.workers):
        raise InputError("--sequential: runs here without Ray; leave out --address and --workers")
    if args.quick and args.spec:
        raise InputError("--quick: runs train/specs/quick.toml; leave out --spec")
    for path in args.spec or []:
        if not Path(path).is_file():
            raise InputError(f"--spec {path}: no such file")
    if args.out is None:
        args.out = str(default_out(spec_paths(args)))
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise InputError(f"--out: {args.out} exists and is not a folder")
    from train.options import set_single_thread

    set_single_thread()
    command = "python -m train.compare" + ("" if not argv else " " + shlex.join(argv))
    data = run(args, command)
    print(f"report in {Path(args.out) / 'comparison.md'} ({data['timings']['total']:.0f} s)")
    for line in table_lines(data):
        print("  " + line)
    for g in data["goals"]:
        met = "-" if g["met"] is None else ("met" if g["met"] else "NOT met")
        print(f"  [{met}] {g['goal']}: {g['measured']}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.compare``; returns the exit status."""
    return run_command(_main, argv if argv is not None else sys.argv[1:])


if __name__ == "__main__":
    sys.exit(main())

"""The comparison, the project's main job: control on KF-estimated counts against control on true counts.

```
python -m train.compare [--quick] [--out results] [--runs runs/compare] [--timesteps N]
       [--episodes K] [--seed S] [--lmps 0.1,0.3,0.6,0.9] [--workers W] [--no-improved]
```

(also the ``probecount-compare`` entry point).

1. Trains PPO (:class:`train.config.PPOConfig`'s defaults, ``--timesteps`` each) on the true
   counts and on the estimated counts at each LMP, one after the other, each with two SUMO
   workers. A trained model whose configuration is already in ``--runs`` is reused.
2. Evaluates on the same K held-out traffic seeds (``S .. S+K-1``, never used in training):
   fixed time (Webster), SUMO's actuated program, max pressure on the true counts and on the
   estimated counts at each LMP (the ``paper`` estimator, and the registry's other models, ``improved``
   and ``trajectory``, unless ``--no-improved``), PPO on true counts, PPO on estimated counts at each LMP, and the PPO
   policy trained on true counts run on the estimated counts at each LMP (the estimates'
   effect without the training's). The cells are :mod:`train.cells`.
3. Records one episode of estimated (both models) against true counts at three LMPs (under the
   actuated program, so the traffic is the same).
4. Writes ``OUT/comparison.md`` (the table with 95% confidence intervals, the goals measured:
   :mod:`train.goals`), ``OUT/comparison.csv``, ``OUT/comparison.json`` and
   ``OUT/figures/comparison_delay_vs_lmp.png``, ``OUT/figures/comparison_counts.png``
   (:mod:`train.report`).

``--quick`` is a first look in about two minutes: short training, 3 episodes of 20 minutes each;
its PPO policies are barely trained and its numbers are not the study's.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, positive_float, positive_int, run_command
from estimation.files import write_json
from train.cells import CompareConfig, Policy, Result, Results, policies, ppo_config, rows
from train.config import SEED_SPACE, TRAINING_VERSION

QUICK = CompareConfig(timesteps=8_000, episodes=3, episode_seconds=1200.0, checkpoint_every=8_000)
TRACE_LMPS = (0.1, 0.3, 0.9)
ROOT = Path(__file__).resolve().parent.parent


def train_policies(cfg: CompareConfig, runs_dir: Path, log: Any = print) -> dict[Policy, dict[str, Any]]:
    """Train (or reuse) every PPO policy; returns ``{policy: {"path", "train_wall_s", "reused"}}``.

    :param cfg: the comparison's settings.
    :param runs_dir: where the training runs live (one folder per configuration, by its hash).
    :param log: where progress lines go.
    """
    from train.training import train, write_config

    out = {}
    for policy in policies(cfg):
        ppo = ppo_config(cfg, policy)
        key = hashlib.sha256(json.dumps({"ppo": ppo.to_json(), "training_version": TRAINING_VERSION},
                                        sort_keys=True).encode()).hexdigest()[:10]
        folder = runs_dir / f"{policy.label}-{key}"
        model = folder / "model.zip"
        if model.is_file():
            log(f"{policy.label}: reusing {model}")
            summary = folder / "summary.json"
            wall = json.loads(summary.read_text()).get("train_wall_s") if summary.is_file() else None
            out[policy] = {"path": str(model), "train_wall_s": wall, "reused": True}
            continue
        if folder.exists():  # an interrupted earlier attempt: start it again cleanly
            shutil.rmtree(folder)
        write_config(folder, ppo)
        log(f"{policy.label}: training {cfg.timesteps} steps -> {folder}")
        summary = train(ppo, folder, progress_bar=False, log=log)
        write_json(folder / "summary.json", summary)
        log(f"{policy.label}: {summary['train_wall_s']:.0f} s ({summary['steps_per_s']:.0f} steps/s)")
        out[policy] = {"path": str(model), "train_wall_s": summary["train_wall_s"], "reused": False}
    return out


def trace_counts(cfg: CompareConfig, seed: int) -> dict[str, Any]:
    """One episode per LMP of :data:`TRACE_LMPS` and estimator model under the actuated program
    (the same traffic in every episode): estimated and true counts.

    :return: ``{"seed", "approaches", "lmps": {lmp: {"time", "true_counts", "estimated": {model: counts}}}}``.
    """
    from agents import ActuatedController
    from estimation.models import MODELS
    from train.rollouts import make_env, run_episode

    out: dict[str, Any] = {"seed": seed, "lmps": {}}
    for lmp in TRACE_LMPS:
        episodes = {}
        for model in (MODELS if cfg.improved else ("paper",)):
            controller = ActuatedController()
            env = make_env(controller, cfg.env("estimated", lmp, model))
            try:
                episodes[model] = run_episode(env, controller, seed, trace=True)
                out["approaches"] = list(env.unwrapped.approach_ids)
            finally:
                env.close()
        ep = episodes["paper"]
        out["lmps"][lmp] = {"time": ep["time"], "true_counts": ep["true_counts"],
                            "estimated": {m: e["estimated_counts"] for m, e in episodes.items()}}
    return out


def run(cfg: CompareConfig, out: Path, runs_dir: Path, command: str, quick: bool, log: Any = print) -> dict[str, Any]:
    """The whole comparison; returns the results and timings.

    :param cfg: the settings.
    :param out: output folder.
    :param runs_dir: PPO training runs folder.
    :param command: the command line, for the report.
    :param quick: ``--quick``.
    :param log: where progress lines go.
    """
    from train.goals import goals
    from train.report import plot, write_comparison_csv, write_report
    from train.rollouts import evaluate_many

    t0 = time.perf_counter()
    trained = train_policies(cfg, runs_dir, log=log)
    t1 = time.perf_counter()
    table = rows(cfg, {p: info["path"] for p, info in trained.items()})
    log(f"evaluating {len(table)} controllers x {cfg.episodes} episodes on {cfg.workers} worker(s)")
    by_job = {row.job: row for row in table}
    figures = evaluate_many([row.job for row in table], workers=cfg.workers,
                            progress=lambda job, r: log(f"  {by_job[job].label}: mean delay {r['mean_delay_s']:.1f} s "
                                                        f"({r['wall_s']:.0f} s)"))
    results = Results(Result(row, f) for row, f in zip(table, figures))
    t2 = time.perf_counter()
    trace = trace_counts(cfg, cfg.seed)
    t3 = time.perf_counter()
    reused = [info for info in trained.values() if info["reused"]]
    timings = {"train": t1 - t0, "evaluate": t2 - t1, "trace": t3 - t2, "reused_policies": len(reused),
               "reused_train_s": sum(info["train_wall_s"] or 0.0 for info in reused)}
    out.mkdir(parents=True, exist_ok=True)
    write_comparison_csv(out / "comparison.csv", results)
    plot(out, cfg, results, trace)
    timings["total"] = time.perf_counter() - t0
    write_report(out / "comparison.md", cfg, results, trace, timings, command, quick)
    measured = goals(cfg, results)
    data = {"config": dataclasses.asdict(cfg), "timings": timings,
            "policies": {p.label: info for p, info in trained.items()},
            "results": [{"label": r.row.label, "controller": r.row.kind, "observation": r.row.observation,
                         "estimator": r.row.estimator, "lmp": r.row.lmp, **r.figures} for r in results],
            "goals": [dataclasses.asdict(g) for g in measured]}
    write_json(out / "comparison.json", data)
    return {**data, "goals": measured}


def build_parser() -> argparse.ArgumentParser:
    d = CompareConfig()
    p = Parser(prog="python -m train.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="a first look in about 2 minutes (barely trained PPO)")
    p.add_argument("--out", default="results", help="output folder (default results)")
    p.add_argument("--runs", default=None, help="PPO training runs folder (default runs/compare)")
    p.add_argument("--timesteps", type=positive_int("--timesteps"), help=f"PPO steps per policy (default {d.timesteps})")
    p.add_argument("--episodes", type=positive_int("--episodes"), help=f"K held-out episodes (default {d.episodes})")
    p.add_argument("--seed", type=number_arg("--seed", 0, SEED_SPACE - 1, integer=True),
                   help=f"S, first held-out seed (default {d.seed})")
    p.add_argument("--lmps", help="LMPs, comma-separated (default 0.1,0.3,0.6,0.9)")
    p.add_argument("--episode-seconds", type=positive_float("--episode-seconds"),
                   help="episode length (s, default 3600; --quick 1200)")
    p.add_argument("--workers", type=positive_int("--workers"), help=f"evaluation processes (default {d.workers})")
    p.add_argument("--no-improved", action="store_true", help="leave out max pressure on the estimators other than the paper's")
    return p


def config_from_args(args: argparse.Namespace) -> CompareConfig:
    """The comparison's settings from the command line.

    :raises InputError: bad values.
    """
    cfg = QUICK if args.quick else CompareConfig()
    changes: dict[str, Any] = {}
    if args.lmps is not None:
        try:
            changes["lmps"] = tuple(lmp_arg("--lmps")(x) for x in args.lmps.split(","))
        except argparse.ArgumentTypeError as exc:
            raise InputError(f"--lmps: {exc}") from None
    for name in ("timesteps", "episodes", "seed", "workers", "episode_seconds"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    if args.no_improved:
        changes["improved"] = False
    return dataclasses.replace(cfg, **changes)


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    cfg = config_from_args(args)
    from train.options import set_single_thread

    set_single_thread()
    out = Path(args.out)
    runs_dir = Path(args.runs) if args.runs else ROOT / "runs" / "compare"
    command = "python -m train.compare" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv))
    try:
        data = run(cfg, out, runs_dir, command, args.quick, log=lambda *a: print(*a, flush=True))
    except KeyboardInterrupt:
        print("interrupted; trained policies are kept in " + str(runs_dir), file=sys.stderr)
        return 130
    print(f"wrote {out / 'comparison.md'}, {out / 'comparison.csv'} and {out / 'figures'} "
          f"in {data['timings']['total']:.0f} s")
    for g in data["goals"]:
        status = "for reference" if g.met is None else ("met" if g.met else "NOT met")
        print(f"  {status}: {g.goal}: {g.measured}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.compare``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())

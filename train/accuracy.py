"""How good the environment's estimates are where a controller reads them: every simulated second.

```
python -m train.accuracy [--controller actuated] [--lmp 0.1 0.3 0.6 0.9] [--model paper improved trajectory] [--bound]
       [--episodes K] [--seed S] [--warmup 300] [--figure PATH] [--json] [scenario options]
```

(also the ``probecount-accuracy`` entry point). For each estimator model and LMP, K episodes
(reset seeds ``S .. S+K-1``, the same traffic for every model and LMP when the controller
ignores the counts, as SUMO's actuated program does) run with the controller; after every
simulated second past the warm-up the env's estimated count of each approach (what the
observation carries, clamped at 0) is compared with the true count. Reported per model, LMP
and level: RMSE, RRMSE (100 RMSE / mean true count), bias (mean estimate minus truth) and the
mean true count over every approach-second (and lane-group-second, when the env counts lane
groups, its default), with the RRMSE of each episode and a 95% interval over episodes. The
approach level sums an approach's lane groups' estimates; ``--granularity approach`` runs one
estimator per approach instead (the paper's level). ``--bound`` adds the ``trajectory`` model
given the true arrival rate (the default scenario's demand of each lane group in each period):
a bound on what the vehicles behind the last probe cost. ``--figure`` draws one episode's
estimates against the truth on one approach.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, positive_int, run_command
from estimation.config import FilterConfig
from estimation.models import MODELS
from train.config import EVAL_SEED, SEED_SPACE, check_eval_seeds
from train.options import add_scenario_options
from train.stats import mean_ci

LEVELS = ("approach", "lane")
BOUND = "trajectory+true-rate"  # the trajectory model given the demand's true arrival rate (``--bound``)


class TrueRateFactory:
    """Estimators of the ``trajectory`` model given the true arrival rate of each lane group: the scenario's
    demand in the period of the read (what the vehicles behind the last probe cost, as a bound).

    :param config: the environment's configuration (the default scenario: its demand is known).
    :raises InputError: a scenario of your own (its demand is not known).
    """

    def __init__(self, config: Any) -> None:
        from envs.intersection import ProbeCountIntersectionEnv

        env = ProbeCountIntersectionEnv(config)  # reads the scenario; starts no SUMO
        try:
            self.periods = env.period_demand_veh_h
            self.layout = env.layout
            self.stretch_of = env.stretch_of
        finally:
            env.close()
        if self.periods is None:
            raise InputError("--bound: needs the default scenario, whose demand (the true arrival rate) is known")
        self.filter = FilterConfig(rho=float(config.lmp), model="trajectory")

    def rate(self, unit: Any) -> Any:
        """``rate(t, lane)``: the unit's demand per lane (veh/s) in the period holding ``t``."""
        from envs.layout import LaneGroup

        groups = [unit] if isinstance(unit, LaneGroup) else [g for g in self.layout.lane_groups
                                                             if self.layout.approaches[g.approach].edge == unit.edge]
        edge = self.layout.approaches[groups[0].approach].edge
        movements = {m for g in groups for m in g.movements}
        lanes = sum(len(g.lanes) for g in groups)
        periods = [(p["begin"], p["end"], sum(p["demand"][edge].get(m, 0.0) for m in movements) / 3600.0 / lanes)
                   for p in self.periods]

        def rate(t: float, lane: int) -> float:
            return next((r for b, e, r in periods if b <= t < e), periods[-1][2])

        return rate

    def __call__(self, start_time: float, unit: Any) -> Any:
        from estimation.trajectory import TrajectoryEstimator

        return TrajectoryEstimator(self.filter, start_time, self.stretch_of(unit), arrival_rate=self.rate(unit))


@dataclass
class Errors:
    """Accumulated errors over approach-seconds."""

    sq: float = 0.0
    err: float = 0.0
    truth: float = 0.0
    n: int = 0
    episodes: list[float] = field(default_factory=list)  # RRMSE % of each episode

    def add(self, est: np.ndarray, true: np.ndarray) -> None:
        e = est - true
        self.sq += float(e @ e)
        self.err += float(e.sum())
        self.truth += float(true.sum())
        self.n += len(e)

    def merge(self, episode: Errors) -> None:
        """Add one episode's errors (and its RRMSE to the per-episode list)."""
        self.sq += episode.sq
        self.err += episode.err
        self.truth += episode.truth
        self.n += episode.n
        self.episodes.append(episode.figures()["rrmse_pct"])

    def figures(self) -> dict[str, float]:
        rmse = math.sqrt(self.sq / self.n) if self.n else math.nan
        mean_true = self.truth / self.n if self.n else math.nan
        m, lo, hi = mean_ci(self.episodes)
        return {"rmse_veh": rmse, "rrmse_pct": 100.0 * rmse / mean_true if mean_true > 0 else math.nan,
                "bias_veh": self.err / self.n if self.n else math.nan, "mean_true_veh": mean_true,
                "seconds": self.n, "episode_rrmse_pct": list(self.episodes), "episode_rrmse_pct_mean": m,
                "episode_rrmse_pct_ci_low": lo, "episode_rrmse_pct_ci_high": hi}


def measure(controller: Any, config: Any, episodes: int, seed: int, warmup_s: float,
            trace_approach: int | None = None) -> dict[str, Any]:
    """The errors of one environment configuration (one model, one LMP) over ``episodes`` episodes, per approach
    (``"approach"``) and, when the env's counts are per lane group, per lane group (``"lane"``).

    :param controller: a controller, or its command-line name.
    :param config: the environment's :class:`envs.config.EnvConfig`.
    :param episodes: K.
    :param seed: S.
    :param warmup_s: seconds after ``begin_time`` that are not scored.
    :param trace_approach: also return the first episode's per-second estimate and truth of this approach.
    """
    from agents import make_controller
    from train.rollouts import make_signals, run_episode

    if isinstance(controller, str):
        controller = make_controller(controller)
    env = make_signals(controller, config)
    controllers = dict.fromkeys(env.possible_agents, controller)  # the intersection's one signal
    lane = config.granularity == "lane"
    total, total_lane = Errors(), Errors()
    trace: dict[str, list[float]] = {"time": [], "estimate": [], "truth": []}
    start = float(config.begin_time) + float(warmup_s)
    try:
        for i in range(episodes):
            episode, episode_lane = Errors(), Errors()

            def record(u: Any, t: float) -> None:
                if t <= start:
                    return
                est, true = u.estimated_counts(), u.junction.counts.counts
                episode.add(est, true)
                if lane:
                    episode_lane.add(u.unit_estimates(), u.junction.counts.lane_counts)
                if trace_approach is not None and i == 0:
                    trace["time"].append(t)
                    trace["estimate"].append(float(est[trace_approach]))
                    trace["truth"].append(float(true[trace_approach]))

            env.unwrapped.every_step = record
            run_episode(env, controllers, seed + i)
            if episode.n == 0:
                raise InputError(f"--warmup: {warmup_s:g} s leaves no second of the episode to score")
            total.merge(episode)
            if lane:
                total_lane.merge(episode_lane)
        approaches = list(env.unwrapped.approach_ids)
    finally:
        env.close()
    out = {"approach": total.figures(), "approaches": approaches}
    if lane:
        out["lane"] = total_lane.figures()
    if trace_approach is not None:
        out["trace"] = trace
    return out


def accuracy(controller: Any, base: Any, lmps: Sequence[float], models: Sequence[str], episodes: int, seed: int,
             warmup_s: float, trace: bool = False, log: Any = None) -> list[dict[str, Any]]:
    """Every model x LMP; rows of ``{"model", "lmp", "level", <figures>}`` (and a trace per row with ``trace``).

    :param controller: a controller (reset at every episode), or its command-line name.
    :param models: estimator models, and :data:`BOUND` for the trajectory model given the true arrival rate.
    """
    if isinstance(controller, str):
        from agents import make_controller

        controller = make_controller(controller)
    rows = []
    for model in models:
        for lmp in lmps:
            at = base.at_lmp(lmp)
            if model == BOUND:
                config = replace(at, estimator=TrueRateFactory(at))
            else:
                config = replace(at, estimator=replace(at.filter_config, model=model))
            result = measure(controller, config, episodes, seed, warmup_s, trace_approach=0 if trace else None)
            for level in (lv for lv in LEVELS if lv in result):
                row = {"model": model, "lmp": lmp, "level": level, **result[level]}
                if trace:
                    row["trace"] = result["trace"]
                    row["approach_id"] = result["approaches"][0]
                rows.append(row)
            if log:
                for r in (r for r in rows if r["model"] == model and r["lmp"] == lmp):
                    log(f"  {model:10s} LMP {lmp:g} {r['level']:8s}: RRMSE {r['rrmse_pct']:.1f} %, RMSE "
                        f"{r['rmse_veh']:.2f} veh, bias {r['bias_veh']:+.2f} veh, mean true {r['mean_true_veh']:.1f} veh")
    return rows


def plot(path: str, rows: list[dict[str, Any]], lmps: Sequence[float], warmup_s: float) -> None:
    """One episode's estimates against the truth on approach 0, one panel per LMP."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from estimation.files import atomic_path

    fig, axes = plt.subplots(len(lmps), 1, figsize=(8, 2.3 * len(lmps)), sharex=True, squeeze=False)
    colours = {"paper": "tab:red", "improved": "tab:cyan", "trajectory": "tab:green", BOUND: "tab:gray"}
    for ax, lmp in zip(axes[:, 0], lmps):
        drawn_truth = False
        for r in (r for r in rows if r["lmp"] == lmp and r["level"] == "approach"):
            tr = r["trace"]
            t = np.asarray(tr["time"]) / 60.0
            if not drawn_truth:
                ax.plot(t, tr["truth"], color="black", linewidth=1.0, label="true")
                drawn_truth = True
            ax.plot(t, tr["estimate"], color=colours.get(r["model"], None), linewidth=0.9,
                    label=f"{r['model']} (RRMSE {r['rrmse_pct']:.0f} % over all)")
        ax.set_ylabel(f"LMP {lmp:g}\nvehicles")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[0, 0].set_title(f"approach {rows[0].get('approach_id', 0)}: estimated and true count every second "
                         f"(first episode, after {warmup_s:g} s)", fontsize=9)
    axes[-1, 0].set_xlabel("minutes")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m train.accuracy", description=__doc__.split("\n\n")[0])
    p.add_argument("--controller", default="actuated", help="the controller the traffic runs under (default actuated)")
    p.add_argument("--lmp", type=lmp_arg(), nargs="+", default=[0.1, 0.3, 0.6, 0.9], help="LMPs (default 0.1 0.3 0.6 0.9)")
    p.add_argument("--model", choices=MODELS, nargs="+", default=list(MODELS), help="estimator models (default all)")
    p.add_argument("--episodes", type=positive_int("--episodes"), default=2, help="K (default 2)")
    p.add_argument("--seed", type=number_arg("--seed", 0, SEED_SPACE - 1, integer=True), default=EVAL_SEED,
                   help=f"S: episode i resets with seed S+i (default {EVAL_SEED})")
    p.add_argument("--warmup", type=number_arg("--warmup", 0.0), default=300.0,
                   help="seconds not scored at the start of each episode (default 300)")
    p.add_argument("--bound", action="store_true",
                   help="also the trajectory model given the true arrival rate (the default scenario's demand): "
                        f"rows {BOUND!r}")
    p.add_argument("--figure", help="also draw the first episode's estimates on approach 0 (a .png path)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    add_scenario_options(p, without=("model",))  # --model above is a list
    return p


def _main(argv: Sequence[str] | None) -> int:
    import json

    from estimation.files import json_safe

    args = build_parser().parse_args(argv)
    check_eval_seeds("--seed", args.seed, args.episodes)
    models = list(dict.fromkeys(args.model)) + ([BOUND] if args.bound else [])
    lmps = list(dict.fromkeys(args.lmp))
    if args.figure and not args.figure.lower().endswith(".png"):
        raise InputError(f"--figure: expected a .png path, got {args.figure!r}")
    from train.evaluate import controller_and_env

    args.observation, args.lmp = "estimated", lmps[0]
    controller, base = controller_and_env(args)
    if args.warmup >= base.episode_seconds:
        raise InputError(f"--warmup: {args.warmup:g} s leaves no second of a {base.episode_seconds:g} s episode to score")
    from train.options import set_single_thread

    set_single_thread()
    log = None if args.json else (lambda line: print(line, flush=True))
    if log:
        log(f"{args.controller}: {args.episodes} episode(s) from seed {args.seed}, estimates scored every second "
            f"after {args.warmup:g} s, per approach" + (" and per lane group" if base.granularity == "lane" else ""))
    rows = accuracy(controller, base, lmps, models, args.episodes, args.seed, args.warmup,
                    trace=bool(args.figure), log=log)
    if args.figure:
        plot(args.figure, rows, lmps, args.warmup)
    if args.json:
        print(json.dumps(json_safe([{k: v for k, v in r.items() if k != "trace"} for r in rows])))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.accuracy``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())

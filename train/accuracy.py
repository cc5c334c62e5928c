"""How good the environment's estimates are where a controller reads them: every simulated second.

```
python -m train.accuracy [--controller actuated] [--lmp 0.1 0.3 0.6 0.9] [--model paper improved trajectory] [--bound]
       [--episodes K] [--seed S] [--warmup 300] [--quantity counts|queue|arriving] [--figure PATH] [--json]
       [scenario options]
python -m train.accuracy --suite [--role report|tune|all] [--only NAME ...] [--quick] [--out PATH.json] [...]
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

Every row also gives ``calibration_pct``, the share of the scored seconds whose truth lies in the
estimate's 95 % band (estimate +- 1.96 sd, from the estimator's ``variance()``; an approach's variance
is the sum of its lane groups'), and ``mean_sd_veh``. ``--quantity queue`` or ``arriving`` scores the
stop bar's quantities instead of the counts (the env's ``estimated_queue`` against ``true_queue``,
:mod:`envs.stopbar`; they have no variance).

``--suite`` runs the scenario suite of :mod:`train.suite` instead of one scenario: intersections built
from code (:mod:`envs.testbed`), the default one and RESCO's single-signal maps, each under its own
controller on its own seeds (tuning scenarios from seed 500, report scenarios from 10000), and prints a
table per level and the issue's goals for ``--candidate`` against the paper's filter; ``--out`` keeps the
rows, the goals and the command as JSON, ``--figure`` draws every scenario's RRMSE, ``--quick`` runs one
short episode per scenario.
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
QUANTITIES = ("counts", "queue", "arriving")  # what is scored: the counts, or the stop bar's (envs.stopbar)
Z95 = 1.959964  # the 95 % band: estimate +- Z95 sd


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


class Tee:
    """Several models' estimators of one unit fed the same probe data: the suite runs every model in one simulation
    (the controllers it uses ignore the estimates, so each model meets the traffic it would meet alone). The env
    reads the first; :func:`measure` reads each of :attr:`parts`."""

    def __init__(self, parts: list[Any]) -> None:
        self.parts = parts
        self._positions = [p for p in parts if callable(getattr(p, "probe_position", None))
                           and getattr(p, "uses_probe_position", True)]
        self._signal = [p for p in parts if callable(getattr(p, "signal_changed", None))
                        and getattr(p, "uses_signal_changed", True)]
        self.uses_probe_position = bool(self._positions)
        self.uses_signal_changed = bool(self._signal)

    def probe_entered(self, t: float) -> None:
        for p in self.parts:
            p.probe_entered(t)

    def probe_exited(self, t: float, entry_time: float, middle_time: float | None = None) -> None:
        for p in self.parts:
            p.probe_exited(t, entry_time, middle_time)

    def probe_left(self, t: float) -> None:
        for p in self.parts:
            p.probe_left(t)

    def loop_passed(self, t: float, vehicles: int, probes: int) -> None:
        for p in self.parts:
            p.loop_passed(t, vehicles, probes)

    def probe_position(self, t: float, probe: int, distance_m: float, speed_mps: float, lane: int = 0) -> None:
        for p in self._positions:
            p.probe_position(t, probe, distance_m, speed_mps, lane)

    def probe_positions(self, t: float, reports: list[tuple[int, float, float, int]]) -> None:
        for p in self._positions:
            many = getattr(p, "probe_positions", None)
            if many is not None:
                many(t, reports)
            else:
                for report in reports:
                    p.probe_position(t, *report)

    def signal_changed(self, t: float, green: bool) -> None:
        for p in self._signal:
            p.signal_changed(t, green)

    def advance(self, now: float) -> None:
        for p in self.parts:
            p.advance(now)

    def estimate(self, now: float | None = None) -> float:
        return self.parts[0].estimate()

    def variance(self, now: float | None = None) -> float:
        return self.parts[0].variance()


class TeeFactory:
    """A :class:`Tee` of the models ``filters`` per unit, each built as the env builds its own estimator (the
    unit's stretch; the cycle of the network's program when the configuration gives none).

    :param config: the environment's configuration (read; starts no SUMO).
    :param filters: the models' filter configurations, in order.
    """

    def __init__(self, config: Any, filters: Sequence[FilterConfig]) -> None:
        from envs.intersection import ProbeCountIntersectionEnv
        from estimation.models import check_config

        env = ProbeCountIntersectionEnv(config)
        try:
            self.stretch_of = env.stretch_of
            cycle = sum(p.duration for p in env.layout.program)
        finally:
            env.close()
        self.filters = [replace(f, cycle_s=cycle) if f.cycle_s is None and cycle > 0 else f for f in filters]
        for f in self.filters:
            check_config(f)

    def __call__(self, start_time: float, unit: Any) -> Tee:
        from estimation.streaming import make_estimator

        return Tee([make_estimator(f, start_time, self.stretch_of(unit)) for f in self.filters])


@dataclass
class Errors:
    """Accumulated errors over approach-seconds."""

    sq: float = 0.0
    err: float = 0.0
    truth: float = 0.0
    n: int = 0
    episodes: list[float] = field(default_factory=list)  # RRMSE % of each episode
    covered: int = 0  # unit-seconds whose truth lies in the estimate's 95 % band
    n_var: int = 0  # unit-seconds with a variance
    var: float = 0.0  # summed variances

    def add(self, est: np.ndarray, true: np.ndarray, var: np.ndarray | None = None) -> None:
        e = est - true
        self.sq += float(e @ e)
        self.err += float(e.sum())
        self.truth += float(true.sum())
        self.n += len(e)
        if var is not None:
            known = np.isfinite(var)
            if known.any():
                sd = np.sqrt(np.maximum(var[known], 0.0))
                self.covered += int((np.abs(e[known]) <= Z95 * sd + 1e-9).sum())
                self.n_var += int(known.sum())
                self.var += float(var[known].sum())

    def merge(self, episode: Errors) -> None:
        """Add one episode's errors (and its RRMSE to the per-episode list)."""
        self.sq += episode.sq
        self.err += episode.err
        self.truth += episode.truth
        self.n += episode.n
        self.covered += episode.covered
        self.n_var += episode.n_var
        self.var += episode.var
        self.episodes.append(episode.figures()["rrmse_pct"])

    def figures(self) -> dict[str, float]:
        rmse = math.sqrt(self.sq / self.n) if self.n else math.nan
        mean_true = self.truth / self.n if self.n else math.nan
        m, lo, hi = mean_ci(self.episodes)
        return {"rmse_veh": rmse, "rrmse_pct": 100.0 * rmse / mean_true if mean_true > 0 else math.nan,
                "bias_veh": self.err / self.n if self.n else math.nan, "mean_true_veh": mean_true,
                "seconds": self.n, "episode_rrmse_pct": list(self.episodes), "episode_rrmse_pct_mean": m,
                "episode_rrmse_pct_ci_low": lo, "episode_rrmse_pct_ci_high": hi,
                "calibration_pct": 100.0 * self.covered / self.n_var if self.n_var else math.nan,
                "mean_sd_veh": math.sqrt(self.var / self.n_var) if self.n_var else math.nan}


def unit_values(junction: Any, quantity: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(estimate, truth, variance)`` of each observed unit now: the counts (estimates clamped at 0, the
    estimators' variances), or the stop bar's ``queue`` or ``arriving`` (no variance)."""
    if quantity == "counts":
        lane = junction.config.granularity == "lane"
        truth = junction.counts.lane_counts if lane else junction.counts.counts
        return junction.unit_estimates(), np.asarray(truth, dtype=float), junction.unit_variances()
    stop = junction.stop_bar_now()
    return np.asarray(stop[f"estimated_{quantity}"], dtype=float), np.asarray(stop[f"true_{quantity}"], dtype=float), None


def measure(controller: Any, config: Any, episodes: int, seed: int, warmup_s: float,
            trace_approach: int | None = None, quantity: str = "counts") -> dict[str, Any]:
    """The errors of one environment configuration (one model, one LMP) over ``episodes`` episodes, per approach
    (``"approach"``) and, when the env's counts are per lane group, per lane group (``"lane"``).

    :param controller: a controller, or its command-line name.
    :param config: the environment's :class:`envs.config.EnvConfig`.
    :param episodes: K.
    :param seed: S.
    :param warmup_s: seconds after ``begin_time`` that are not scored.
    :param trace_approach: also return the first episode's per-second estimate and truth of this approach.
    :param quantity: what is scored: ``"counts"``, or the stop bar's ``"queue"`` or ``"arriving"`` (``config`` must
        observe it, :attr:`envs.config.EnvConfig.observe`).
    """
    from agents import make_controller
    from train.rollouts import make_signals, run_episode

    tee = isinstance(config.estimator, TeeFactory)
    n_models = len(config.estimator.filters) if tee else 1
    if isinstance(controller, str):
        controller = make_controller(controller, config.scenario)  # the scenario's defaults (RESCO's guard-free)
    env = make_signals(controller, config)
    controllers = dict.fromkeys(env.possible_agents, controller)  # the intersection's one signal
    lane = config.granularity == "lane"
    totals = [(Errors(), Errors()) for _ in range(n_models)]
    trace: dict[str, list[float]] = {"time": [], "estimate": [], "truth": []}
    start = float(config.begin_time) + float(warmup_s)
    try:
        for i in range(episodes):
            episodes_k = [(Errors(), Errors()) for _ in range(n_models)]

            def record(u: Any, t: float) -> None:
                if t <= start:
                    return
                junction = u.junction
                if tee:
                    truth = junction.counts.lane_counts if lane else junction.counts.counts
                    values = [(np.array([max(e.parts[k].estimate(), 0.0) for e in junction.feed.estimators]),
                               np.asarray(truth, dtype=float),
                               np.array([float(e.parts[k].variance()) for e in junction.feed.estimators]))
                              for k in range(n_models)]
                else:
                    values = [unit_values(junction, quantity)]
                for (episode, episode_lane), (unit_est, unit_true, unit_var) in zip(episodes_k, values):
                    if lane:
                        sums = junction.counts.approach_sums
                        est, true = sums(unit_est), sums(unit_true)
                        var = sums(unit_var) if unit_var is not None else None  # the groups' are independent
                        episode_lane.add(unit_est, unit_true, unit_var)
                    else:
                        est, true, var = unit_est, unit_true, unit_var
                    episode.add(est, true, var)
                if trace_approach is not None and i == 0:
                    est, true = values[0][0], values[0][1]
                    if lane:
                        est, true = junction.counts.approach_sums(est), junction.counts.approach_sums(true)
                    trace["time"].append(t)
                    trace["estimate"].append(float(est[trace_approach]))
                    trace["truth"].append(float(true[trace_approach]))

            env.unwrapped.every_step = record
            run_episode(env, controllers, seed + i)
            if episodes_k[0][0].n == 0:
                raise InputError(f"--warmup: {warmup_s:g} s leaves no second of the episode to score")
            for (total, total_lane), (episode, episode_lane) in zip(totals, episodes_k):
                total.merge(episode)
                if lane:
                    total_lane.merge(episode_lane)
        approaches = list(env.unwrapped.approach_ids)
    finally:
        env.close()
    outs = []
    for total, total_lane in totals:
        out = {"approach": total.figures(), "approaches": approaches}
        if lane:
            out["lane"] = total_lane.figures()
        if trace_approach is not None:
            out["trace"] = trace
        outs.append(out)
    return outs if tee else outs[0]


def accuracy(controller: Any, base: Any, lmps: Sequence[float], models: Sequence[str], episodes: int, seed: int,
             warmup_s: float, trace: bool = False, log: Any = None, quantity: str = "counts",
             together_ok: bool = False) -> list[dict[str, Any]]:
    """Every model x LMP; rows of ``{"model", "lmp", "level", <figures>}`` (and a trace per row with ``trace``).

    :param controller: a controller (reset at every episode), or its command-line name.
    :param models: estimator models, and :data:`BOUND` for the trajectory model given the true arrival rate.
    :param quantity: what is scored (:func:`measure`); the stop bar's quantities are then observed.
    :param together_ok: run the models (not the bound) in one simulation per LMP (:class:`Tee`): the same traffic
        when the controller ignores the estimates (SUMO's programs), in a fraction of the time.
    """
    if quantity != "counts" and quantity not in base.observe:
        base = replace(base, observe=(*base.observe, quantity))
    if isinstance(controller, str):
        from agents import make_controller

        controller = make_controller(controller, base.scenario)
    rows = []
    together = [m for m in models if m != BOUND] if quantity == "counts" and not trace and together_ok else []
    results: dict[tuple[str, float], dict[str, Any]] = {}
    for lmp in lmps if len(together) > 1 else ():  # every model in one simulation per LMP
        at = base.at_lmp(lmp)
        factory = TeeFactory(at, [replace(at.filter_config, model=m) for m in together])
        for m, result in zip(together, measure(controller, replace(at, estimator=factory), episodes, seed, warmup_s)):
            results[(m, lmp)] = result
    for model in models:
        for lmp in lmps:
            at = base.at_lmp(lmp)
            if (model, lmp) in results:
                result = results[(model, lmp)]
            else:
                if model == BOUND:
                    config = replace(at, estimator=TrueRateFactory(at))
                else:
                    config = replace(at, estimator=replace(at.filter_config, model=model))
                result = measure(controller, config, episodes, seed, warmup_s, trace_approach=0 if trace else None,
                                 quantity=quantity)
            for level in (lv for lv in LEVELS if lv in result):
                row = {"model": model, "lmp": lmp, "level": level, "quantity": quantity, **result[level]}
                if trace:
                    row["trace"] = result["trace"]
                    row["approach_id"] = result["approaches"][0]
                rows.append(row)
            if log:
                for r in (r for r in rows if r["model"] == model and r["lmp"] == lmp):
                    cal = "" if math.isnan(r["calibration_pct"]) else f", in the 95 % band {r['calibration_pct']:.1f} %"
                    log(f"  {model:10s} LMP {lmp:g} {r['level']:8s}: RRMSE {r['rrmse_pct']:.1f} %, RMSE "
                        f"{r['rmse_veh']:.2f} veh, bias {r['bias_veh']:+.2f} veh, mean true {r['mean_true_veh']:.1f} veh"
                        + cal)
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


QUICK_SECONDS = 1200.0  # --quick: the episode length (s), one episode per scenario


def run_suite(models: Sequence[str], lmps: Sequence[float], episodes: int, warmup_s: float, *, role: str | None = None,
              names: Sequence[str] | None = None, quantity: str = "counts", quick: bool = False,
              cache_dir: str | None = None, log: Any = None) -> list[dict[str, Any]]:
    """Every scenario of the suite (:mod:`train.suite`) x model x LMP, on the scenario's own seeds (a tuning
    scenario's from :data:`train.suite.TUNE_SEED`, a report scenario's from :data:`train.suite.REPORT_SEED`).

    :param role: ``"tune"``, ``"report"`` or ``None`` (both).
    :param names: only these scenarios.
    :param quick: :data:`QUICK_SECONDS`-second episodes.
    :return: :func:`accuracy`'s rows, each with ``scenario``, ``role`` and ``seeds``.
    :raises InputError: a name that is no scenario of ``role``.
    """
    from train.suite import scenarios

    chosen = scenarios(role)
    if names:
        known = {sc.name for sc in chosen}
        unknown = [n for n in names if n not in known]
        if unknown:
            raise InputError(f"--only: {unknown[0]!r} is not a scenario of the suite"
                             f"{'' if role is None else f' ({role})'}: {', '.join(sorted(known))}")
        chosen = [sc for sc in chosen if sc.name in names]
    rows = []
    for sc in chosen:
        overrides: dict[str, Any] = {"lmp": lmps[0], "observation": "estimated"}
        if quick:
            overrides["episode_seconds"] = QUICK_SECONDS
            if sc.resco is not None:
                overrides["scenario_overrides"] = ("episode_seconds",)
        base = sc.env_config(cache_dir, **overrides)
        if log:
            log(f"{sc.name} ({sc.role}, {sc.controller}, seeds {sc.seed} to {sc.seed + episodes - 1}): {sc.what}")
        for row in accuracy(sc.make_controller(), base, lmps, models, episodes, sc.seed, warmup_s, log=log,
                            quantity=quantity, together_ok=True):
            rows.append({"scenario": sc.name, "role": sc.role, "seeds": [sc.seed, sc.seed + episodes - 1], **row})
    return rows


def suite_table(rows: list[dict[str, Any]], level: str = "approach") -> str:
    """The suite's rows as a markdown table: a line per scenario and LMP, per model RRMSE %, RMSE, bias and the
    share of seconds in the 95 % band."""
    models = list(dict.fromkeys(r["model"] for r in rows))
    head = "| scenario | role | LMP | mean true | " + " | ".join(models) + " |"
    lines = [head, "|" + "---|" * (4 + len(models))]
    keys = list(dict.fromkeys((r["scenario"], r["role"], r["lmp"]) for r in rows if r["level"] == level))
    by = {(r["scenario"], r["role"], r["lmp"], r["model"]): r for r in rows if r["level"] == level}
    for name, role, lmp in keys:
        cells = []
        for m in models:
            r = by.get((name, role, lmp, m))
            if r is None:
                cells.append("-")
                continue
            cal = "" if math.isnan(r["calibration_pct"]) else f", {r['calibration_pct']:.0f} % in band"
            cells.append(f"{r['rrmse_pct']:.1f} %, {r['rmse_veh']:.2f}, {r['bias_veh']:+.2f}{cal}")
        mean_true = next(by[(name, role, lmp, m)]["mean_true_veh"] for m in models if (name, role, lmp, m) in by)
        lines.append(f"| {name} | {role} | {lmp:g} | {mean_true:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def suite_goals(rows: list[dict[str, Any]], candidate: str, reference: str = "paper", role: str = "report",
                level: str = "approach") -> dict[str, Any]:
    """The issue's goals for ``candidate`` against ``reference`` on the scenarios of ``role``: on every scenario and
    LMP RRMSE at most the reference's + 1 point; the RMSE averaged over the scenarios at most 0.75x the
    reference's at LMP 0.1 and 0.3 and 0.5x at 0.9; every scenario's calibration in 90 to 97 %."""
    by = {(r["scenario"], r["lmp"], r["model"]): r for r in rows if r["level"] == level and r["role"] == role}
    pairs = [(k[0], k[1]) for k in by if k[2] == candidate and (k[0], k[1], reference) in by]
    losses = [{"scenario": n, "lmp": lmp, "rrmse_pct": by[(n, lmp, candidate)]["rrmse_pct"],
               "reference_rrmse_pct": by[(n, lmp, reference)]["rrmse_pct"]}
              for n, lmp in pairs if by[(n, lmp, candidate)]["rrmse_pct"] > by[(n, lmp, reference)]["rrmse_pct"] + 1.0]
    ratios = {}
    for lmp in sorted({lmp for _, lmp in pairs}):
        names = [n for n, x in pairs if x == lmp]
        ratios[f"{lmp:g}"] = float(np.mean([by[(n, lmp, candidate)]["rmse_veh"] for n in names])
                                   / np.mean([by[(n, lmp, reference)]["rmse_veh"] for n in names]))
    limits = {"0.1": 0.75, "0.3": 0.75, "0.9": 0.5}
    cal = [(n, lmp, by[(n, lmp, candidate)]["calibration_pct"]) for n, lmp in pairs]
    off = [{"scenario": n, "lmp": lmp, "calibration_pct": c} for n, lmp, c in cal if not 90.0 <= c <= 97.0]
    return {"candidate": candidate, "reference": reference, "role": role, "level": level,
            "never_loses": not losses, "losses": losses, "mean_rmse_ratio": ratios,
            "rmse_ratio_met": {k: ratios[k] <= v for k, v in limits.items() if k in ratios},
            "calibration_met": not off, "calibration_off": off}


TRAJECTORY_TODAY = {0.1: 42.2, 0.3: 28.8, 0.6: 19.1, 0.9: 8.9}  # issue 22's floor on the default intersection (%)


def suite_doc_table(rows: list[dict[str, Any]], role: str, level: str = "approach") -> str:
    """The doc's table of one role's scenarios: per scenario and LMP the mean true count and each model's RRMSE in %
    with the share of the seconds in its 95 % band in parentheses, the lowest RRMSE in bold."""
    rows = [r for r in rows if r["level"] == level and r["role"] == role]
    models = list(dict.fromkeys(r["model"] for r in rows))
    by = {(r["scenario"], r["lmp"], r["model"]): r for r in rows}
    lines = ["| scenario | LMP | mean true | " + " | ".join(models) + " |", "|" + "---|" * (3 + len(models))]
    for name, lmp in dict.fromkeys((r["scenario"], r["lmp"]) for r in rows):
        found = [by[(name, lmp, m)] for m in models if (name, lmp, m) in by]
        best = min(round(r["rrmse_pct"], 1) for r in found)
        best_model = next(r["model"] for r in found if round(r["rrmse_pct"], 1) == best)  # the first of a tie
        cells = []
        for m in models:
            r = by.get((name, lmp, m))
            if r is None:
                cells.append("-")
                continue
            value = f"**{r['rrmse_pct']:.1f}**" if m == best_model else f"{r['rrmse_pct']:.1f}"
            cells.append(value if math.isnan(r["calibration_pct"]) else f"{value} ({r['calibration_pct']:.0f})")
        lines.append(f"| {name} | {lmp:g} | {found[0]['mean_true_veh']:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def suite_goal_lines(data: dict[str, Any], role: str = "report") -> str:
    """The doc's table of the issue's goals for the suite JSON's candidate on ``role``, from its rows and goals."""
    g = data["goals"][role]
    cand = g["candidate"]
    rows = [r for r in data["rows"] if r["level"] == g["level"] and r["role"] == role]
    cells = sum(1 for r in rows if r["model"] == cand)
    yes = lambda ok: "yes" if ok else "no"  # noqa: E731
    losses = "; ".join(f"{x['scenario']} at LMP {x['lmp']:g}: {x['rrmse_pct']:.1f} % against "
                       f"{x['reference_rrmse_pct']:.1f} %" for x in g["losses"])
    ratio = g["mean_rmse_ratio"]
    met = g["rmse_ratio_met"]
    default = {r["lmp"]: r for r in rows if r["scenario"] == "default" and r["model"] == cand}
    ok_default = [lmp for lmp, floor in TRAJECTORY_TODAY.items() if lmp in default
                  and round(default[lmp]["rrmse_pct"], 1) <= floor]
    seeds = default[min(default)]["seeds"] if default else None
    cal = [r["calibration_pct"] for r in rows if r["model"] == cand]
    inside = sum(90.0 <= c <= 97.0 for c in cal)
    lines = ["| goal | measured | met |", "|---|---|---|",
             f"| RRMSE at most the paper's + 1 point on every scenario and LMP | {cells - len(g['losses'])} of {cells}"
             + (f"; {losses}" if losses else "") + f" | {yes(g['never_loses'])} |"]
    low = [k for k in ("0.1", "0.3") if k in ratio]
    if low:
        lines.append(f"| mean RMSE at most 0.75x the paper's at LMP {' and '.join(low)} | "
                     f"{' and '.join(f'{ratio[k]:.2f}' for k in low)} | {yes(all(met[k] for k in low))} |")
    if "0.9" in ratio:
        lines.append(f"| mean RMSE at most 0.5x the paper's at LMP 0.9 | {ratio['0.9']:.2f} | {yes(met['0.9'])} |")
    if default:
        got = " / ".join(f"{default[lmp]['rrmse_pct']:.1f}" for lmp in TRAJECTORY_TODAY if lmp in default)
        today = " / ".join(f"{v:.1f}" for v in TRAJECTORY_TODAY.values())
        lines.append(f"| on the default intersection at least today's `trajectory` figures ({today} %) | {got} % "
                     f"(seeds {seeds[0]} to {seeds[1]}) | {yes(len(ok_default) == len(default))} |")
    lines.append(f"| 95 % band holds the truth 90 to 97 % of the seconds on every scenario | {inside} of {len(cal)} "
                 f"scenario-LMPs (min {min(cal):.1f} %, median {float(np.median(cal)):.1f} %, max {max(cal):.1f} %; "
                 f"{sum(c < 90.0 for c in cal)} below 90, {sum(c > 97.0 for c in cal)} above 97) | "
                 f"{yes(g['calibration_met'])} |")
    return "\n".join(lines)


def suite_blocks(path: Any) -> list[str]:
    """The texts docs/estimation-in-env.md holds of a suite JSON (``--out``): its table of the JSON's role and, with a
    candidate, the goals' table (the docs check's ``suite`` renderer, :mod:`train.docs_check`)."""
    import json
    from pathlib import Path

    data = json.loads(Path(path).read_text())
    roles = list(dict.fromkeys(r["role"] for r in data["rows"]))
    out = [suite_doc_table(data["rows"], role) for role in roles]
    out += [suite_goal_lines(data, role) for role in roles if role in data.get("goals", {}) and role == "report"]
    return out


def plot_suite(path: str, rows: list[dict[str, Any]], level: str = "approach") -> None:
    """RRMSE per scenario and model, one panel per LMP (bars; the report scenarios' names in bold)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from estimation.files import atomic_path

    rows = [r for r in rows if r["level"] == level]
    lmps = sorted({r["lmp"] for r in rows})
    models = list(dict.fromkeys(r["model"] for r in rows))
    keys = list(dict.fromkeys((r["scenario"], r["role"]) for r in rows))
    by = {(r["scenario"], r["role"], r["lmp"], r["model"]): r["rrmse_pct"] for r in rows}
    colours = {"paper": "tab:red", "improved": "tab:cyan", "trajectory": "tab:green", BOUND: "tab:gray"}
    fig, axes = plt.subplots(len(lmps), 1, figsize=(max(8.0, 0.6 * len(keys) * len(models) / 2), 2.4 * len(lmps)),
                             sharex=True, squeeze=False)
    width = 0.8 / len(models)
    x = np.arange(len(keys))
    for ax, lmp in zip(axes[:, 0], lmps):
        for i, m in enumerate(models):
            ax.bar(x + (i - (len(models) - 1) / 2) * width, [by.get((n, ro, lmp, m), np.nan) for n, ro in keys],
                   width, label=m, color=colours.get(m))
        ax.set_ylabel(f"LMP {lmp:g}\nRRMSE %")
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=len(models), loc="upper right")
    axes[0, 0].set_title(f"estimated counts every second, {level} level (tune: tuning seeds; report: held out)",
                         fontsize=9)
    axes[-1, 0].set_xticks(x, [f"{n}\n({ro})" for n, ro in keys], rotation=60, ha="right", fontsize=7)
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
    p.add_argument("--figure", help="also draw the first episode's estimates on approach 0 (with --suite: the "
                                    "RRMSE of every scenario and model; a .png path)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--quantity", choices=QUANTITIES, default="counts",
                   help="what is scored every second: the counts (default), or the stop bar's queue or arriving "
                        "vehicles (envs/stopbar.py; info's true_/estimated_ keys)")
    suite = p.add_argument_group("the scenario suite (train/suite.py)", "--suite runs every scenario of the suite "
                                 "(intersections built from code, the default one, RESCO's single-signal maps) on "
                                 "its own seeds instead of the scenario options")
    suite.add_argument("--suite", action="store_true", help="run the suite")
    suite.add_argument("--role", choices=("tune", "report", "all"), default="report",
                       help="the suite's tuning or report scenarios, or all (default report)")
    suite.add_argument("--only", nargs="+", metavar="NAME", help="only these scenarios of the suite")
    suite.add_argument("--quick", action="store_true",
                       help=f"one {QUICK_SECONDS:g} s episode per scenario (unless --episodes), for a smoke run")
    suite.add_argument("--out", help="write the rows, the goals and the command as JSON to this path")
    suite.add_argument("--candidate", default="platoon", choices=MODELS,
                       help="the model the goals are checked for against the paper's (default platoon)")
    add_scenario_options(p, without=("model",))  # --model above is a list
    return p


def _main(argv: Sequence[str] | None) -> int:
    import json

    from estimation.files import json_safe

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.suite:
        return _suite(args, argv)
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
        log(f"{args.controller}: {args.episodes} episode(s) from seed {args.seed}, estimated {args.quantity} scored every second "
            f"after {args.warmup:g} s, per approach" + (" and per lane group" if base.granularity == "lane" else ""))
    rows = accuracy(controller, base, lmps, models, args.episodes, args.seed, args.warmup,
                    trace=bool(args.figure), log=log, quantity=args.quantity)
    if args.figure:
        plot(args.figure, rows, lmps, args.warmup)
    if args.json:
        print(json.dumps(json_safe([{k: v for k, v in r.items() if k != "trace"} for r in rows])))
    return 0


def _suite(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    import json
    import shlex

    from estimation.files import json_safe, write_text

    models = list(dict.fromkeys(args.model))
    if args.bound:
        raise InputError("--bound: the true arrival rate is known on the default scenario only; not with --suite")
    lmps = list(dict.fromkeys(args.lmp))
    for name, path in (("--figure", args.figure), ("--out", args.out)):
        suffix = ".png" if name == "--figure" else ".json"
        if path and not path.lower().endswith(suffix):
            raise InputError(f"{name}: expected a {suffix} path, got {path!r}")
    given = set(argv if argv is not None else sys.argv[1:])
    episodes = 1 if args.quick and "--episodes" not in given else args.episodes
    from train.options import set_single_thread

    set_single_thread()
    log = None if args.json else (lambda line: print(line, flush=True))
    rows = run_suite(models, lmps, episodes, args.warmup, role=None if args.role == "all" else args.role,
                     names=args.only, quantity=args.quantity, quick=args.quick, log=log)
    roles = sorted({r["role"] for r in rows})
    goals = {role: suite_goals(rows, args.candidate, role=role) for role in roles
             if args.candidate in models and "paper" in models and args.quantity == "counts"}
    if log:
        for level in ("approach", "lane"):
            if any(r["level"] == level for r in rows):
                log(f"\n{level} level: RRMSE, RMSE (veh), bias (veh)[, share of seconds in the 95 % band]\n")
                log(suite_table(rows, level))
        for role, g in goals.items():
            log(f"\ngoals for {g['candidate']} on the {role} scenarios: never loses by more than 1 point: "
                f"{g['never_loses']} ({len(g['losses'])} losses); mean RMSE / paper's: "
                + ", ".join(f"LMP {k} {v:.2f}" for k, v in g["mean_rmse_ratio"].items())
                + f"; calibration in 90-97 % everywhere: {g['calibration_met']}")
    if args.figure:
        plot_suite(args.figure, rows)
    command = "python -m train.accuracy " + shlex.join(list(argv if argv is not None else sys.argv[1:]))
    if args.out:
        write_text(args.out, json.dumps(json_safe({"command": command, "quick": bool(args.quick), "episodes": episodes,
                                                   "warmup_s": args.warmup, "goals": goals, "rows": rows}),
                                        indent=1) + "\n")
    if args.json:
        print(json.dumps(json_safe(rows)))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.accuracy``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())

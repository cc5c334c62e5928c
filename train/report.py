"""The comparison's outputs: its CSV, its figures and its markdown report."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from estimation.files import atomic_path, write_csv, write_text
from train.cells import CompareConfig, Results
from train.goals import goals

CSV_COLUMNS = ["controller", "observation", "estimator", "lmp", "episodes", "mean_delay_s", "mean_delay_s_ci_low",
               "mean_delay_s_ci_high", "mean_travel_time_s", "mean_travel_time_s_ci_low", "mean_travel_time_s_ci_high",
               "mean_queue_veh", "mean_queue_veh_ci_low", "mean_queue_veh_ci_high", "throughput_veh",
               "throughput_veh_ci_low", "throughput_veh_ci_high", "unfinished_veh", "unfinished_veh_ci_low",
               "unfinished_veh_ci_high"]

def csv_rows(results: Results) -> list[list]:
    """``comparison.csv``'s rows: one per controller x observation x LMP."""
    out = []
    for result in results:
        row = result.row
        values = {**result.figures, "controller": row.kind, "observation": row.observation,
                  "estimator": row.estimator, "lmp": row.lmp}
        out.append(["" if values.get(c) is None else (f"{values[c]:.4f}" if isinstance(values.get(c), float)
                                                       else values[c]) for c in CSV_COLUMNS])
    return out


def write_comparison_csv(path: Path, results: Results) -> None:
    """Write ``comparison.csv``."""
    write_csv(path, CSV_COLUMNS, csv_rows(results))


def _fmt(row: dict[str, Any], key: str, digits: int = 1) -> str:
    m, lo, hi = row.get(key), row.get(f"{key}_ci_low"), row.get(f"{key}_ci_high")
    if m is None or (isinstance(m, float) and math.isnan(m)):
        return "n/a"
    if lo is None or hi is None or any(isinstance(v, float) and math.isnan(v) for v in (lo, hi)):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def plot(out: Path, cfg: CompareConfig, results: Results, trace: dict[str, Any]) -> list[Path]:
    """The two figures; returns their paths.

    :param out: the output folder (figures go to ``out/figures``).
    :param cfg: the comparison's settings.
    :param results: evaluation results.
    :param trace: from :func:`trace_counts`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = out / "figures"
    lmps = sorted(cfg.lmps)
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    series = [("max-pressure", "paper", "max pressure, estimated (paper KF)", "tab:blue", "max-pressure"),
              ("max-pressure", "improved", "max pressure, estimated (improved KF)", "tab:cyan", None),
              ("max-pressure", "trajectory", "max pressure, estimated (trajectory model)", "tab:purple", None),
              ("ppo", "paper", "PPO, estimated (paper KF)", "tab:red", "ppo"),
              ("ppo-trained-true", "paper", "PPO trained on true counts, run on estimated (paper KF)", "tab:orange",
               None)]
    for kind, estimator, name, color, true_kind in series:
        rows = results.series(kind, estimator, tuple(lmps))
        if not rows:
            continue
        x = [lmp for lmp, _ in rows]
        y = [r["mean_delay_s"] for _, r in rows]
        lo = [0.0 if math.isnan(r["mean_delay_s_ci_low"]) else r["mean_delay_s"] - r["mean_delay_s_ci_low"] for _, r in rows]
        hi = [0.0 if math.isnan(r["mean_delay_s_ci_high"]) else r["mean_delay_s_ci_high"] - r["mean_delay_s"] for _, r in rows]
        ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, color=color, label=name)
        t = results.get(true_kind, "true") if true_kind else None
        if t:
            ax.axhline(t["mean_delay_s"], color=color, linestyle="--", linewidth=1.2,
                       label=f"{name.split(',')[0]}, true counts")
    for kind, name, color in (("fixed", "fixed time (Webster)", "tab:gray"), ("actuated", "SUMO actuated", "tab:green")):
        r = results.get(kind)
        if r:
            ax.axhline(r["mean_delay_s"], color=color, linestyle=":", linewidth=1.5, label=name)
    ax.set_xlabel("LMP (share of probe vehicles)")
    ax.set_ylabel("mean delay per vehicle (s)")
    ax.set_title(f"Delay against LMP, {cfg.episodes} held-out episodes, 95% CI")
    ax.set_xticks(lmps)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    p1 = figs / "comparison_delay_vs_lmp.png"
    with atomic_path(p1) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)

    lm = trace["lmps"]
    fig, axes = plt.subplots(len(lm), 1, figsize=(8, 2.4 * len(lm)), sharex=True)
    axes = list(axes) if len(lm) > 1 else [axes]
    approach = 0
    for ax, (lmp, tr) in zip(axes, lm.items()):
        t = [x / 60 for x in tr["time"]]
        true = [c[approach] for c in tr["true_counts"]]
        ax.plot(t, true, color="black", linewidth=1.2, label="true")
        rmses = []
        for model, counts in tr["estimated"].items():
            est = [c[approach] for c in counts]
            rmses.append(f"{model} {math.sqrt(sum((a - b) ** 2 for a, b in zip(true, est)) / len(true)):.1f}")
            ax.plot(t, est, color=TRACE_COLOURS.get(model), linewidth=1, label=f"estimate ({model})")
        ax.set_ylabel("vehicles")
        ax.set_title(f"approach {trace['approaches'][approach]}, LMP {lmp:g}: RMSE (veh) " + ", ".join(rmses),
                     fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("minutes (SUMO actuated control, reset seed %d)" % trace["seed"])
    fig.tight_layout()
    p2 = figs / "comparison_counts.png"
    with atomic_path(p2) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return [p1, p2]


TRACE_COLOURS = {"paper": "tab:red", "improved": "tab:cyan", "trajectory": "tab:purple"}


def trace_rmse(trace: dict[str, Any], model: str = "paper") -> dict[float, float]:
    """RMSE (veh) of a model's estimate over all approaches and decisions, per LMP of the trace.

    :param trace: from :func:`train.compare.trace_counts`.
    :param model: the estimator model.
    """
    out = {}
    for lmp, tr in trace["lmps"].items():
        sq = [(a - b) ** 2 for ts, es in zip(tr["true_counts"], tr["estimated"][model]) for a, b in zip(ts, es)]
        out[lmp] = math.sqrt(sum(sq) / len(sq))
    return out


def write_report(path: Path, cfg: CompareConfig, results: Results, trace: dict[str, Any],
                 timings: dict[str, float], command: str, quick: bool) -> None:
    """``comparison.md``.

    :param path: the file.
    :param cfg: the comparison's settings.
    :param results: evaluation results.
    :param trace: from :func:`trace_counts`.
    :param timings: wall times (s) of the steps.
    :param command: the command that made it.
    :param quick: whether this is a ``--quick`` run.
    """
    lines = [f"# Control on estimated counts vs true counts{' (--quick: a first look, not the study)' if quick else ''}", ""]
    reuse = ""
    if timings.get("reused_policies"):
        reuse = (f"; {timings['reused_policies']} trained policies reused from earlier runs, whose training took "
                 f"{timings['reused_train_s']:.0f} s")
    lines += [f"Generated by `{command}` in {timings['total']:.0f} s on {os.cpu_count()} cores "
              f"(PPO training {timings['train']:.0f} s, evaluation {timings['evaluate']:.0f} s, "
              f"count traces {timings['trace']:.0f} s{reuse}).", ""]
    lines += [f"Scenario: the default ProbeCountIntersection-v0 intersection (four 400 m approaches, "
              f"N-S heavy then E-W heavy), episodes of {cfg.episode_seconds:g} s, decisions every 5 s. "
              f"Every controller is evaluated on the same {cfg.episodes} held-out traffic seeds "
              f"({cfg.seed}..{cfg.seed + cfg.episodes - 1}; training never uses them). PPO: `python -m train.ppo`'s "
              f"defaults (keep/advance actions in the plan's green order, the seconds since each green was "
              f"shown as extra inputs, reward = minus the waiting time of every vehicle due at the intersection), "
              f"{cfg.timesteps} steps per policy, "
              f"seed {cfg.train_seed}, deterministic actions. Estimated counts come from the `paper` estimator (the default) unless the row says "
              f"`improved`; fixed time is Webster's plan for each demand period; `actuated` is SUMO's "
              f"gap-based program. Cells: mean over episodes [95% CI, t distribution]. The mean delay counts "
              f"every vehicle due in the episode (a completed trip: SUMO's time loss plus its departure delay; "
              f"a vehicle still in the network or not yet inserted at the end: its delay so far); the next "
              f"two columns are over completed trips only, which hides the vehicles a controller leaves "
              f"waiting.", ""]
    lines += ["| controller | observation | estimator | LMP | mean delay, all vehicles (s) | delay, completed trips (s) | "
              "travel time, completed trips (s) | queue (veh) | throughput (veh) | still waiting at the end (veh) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for result in results:
        row, r = result.row, result.figures
        name = {"ppo-trained-true": "ppo trained on true counts"}.get(row.kind, row.kind)
        lmp = "-" if row.lmp is None else f"{row.lmp:g}"
        lines.append(f"| {name} | {row.observation} | {row.estimator} | {lmp} | {_fmt(r, 'mean_delay_s')} | "
                     f"{_fmt(r, 'mean_delay_completed_s')} | {_fmt(r, 'mean_travel_time_s')} | "
                     f"{_fmt(r, 'mean_queue_veh')} | {_fmt(r, 'throughput_veh', 0)} | {_fmt(r, 'unfinished_veh', 0)} |")
    lines += ["", "## Goals, measured", "", "| goal | measured | met |", "|---|---|---|"]
    for g in goals(cfg, results):
        met = "-" if g.met is None else ("yes" if g.met else "no")
        lines.append(f"| {g.goal} | {g.measured} | {met} |")
    models = list(next(iter(trace["lmps"].values()))["estimated"])
    rmse = {m: trace_rmse(trace, m) for m in models}
    lines += ["", "## Figures", "",
              "![delay against LMP](figures/comparison_delay_vs_lmp.png)", "",
              "Mean delay per vehicle against the LMP for the estimated-count controllers; dashed lines: the "
              "same controller on true counts; dotted: fixed time and SUMO's actuated program.", "",
              "![estimated vs true counts](figures/comparison_counts.png)", "",
              f"Estimated and true counts on one approach over one episode (seed {trace['seed']}, SUMO actuated "
              f"control, the same traffic at every LMP). RMSE over all four approaches and every decision, "
              f"{' / '.join(models)} model: "
              + ", ".join(f"LMP {lmp:g}: " + " / ".join(f"{rmse[m][lmp]:.2f}" for m in models) + " veh"
                          for lmp in rmse["paper"]) + ".", ""]
    write_text(path, "\n".join(lines))

"""The comparison's outputs, from its sweeps' summary groups: its CSV, its figures and its markdown report.

A row of the table is a :class:`train.sweeps.summary.Group`: a learned controller's figures are the mean over
its training seeds with the 95% t-interval over seeds (each seed's value is its mean over the held-out
episodes); a rule-based controller's are the mean over the episodes with their interval.

It is also the command that makes every committed result again and checks the docs' numbers against them::

    python -m train.report --list            # every registered result (results/index.toml) and its command
    python -m train.report NAME ... | all    # run them again (all: every study result, hours; make report)
    python -m train.report --check           # the docs check (docs/numbers.toml, train.docs_check): fast, no SUMO
    python -m train.report --readme          # results/README.md from the registry (train.results)

``--check`` exits 1 when a documented number differs from its result; a bad name is one line and exit 2.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from estimation.checks import InputError
from estimation.cli import Parser, run_command
from estimation.files import atomic_path, write_csv, write_text
from train.figures import METRICS

# Ducrocq and Farhi (2023): a DQN on connected-vehicle detections only loses 20-40 % of its full-information
# performance at 10-40 % penetration, 50-80 % below 10 % (LMP range, loss range, as fractions)
PUBLISHED_BAND = (((0.1, 0.4), (0.20, 0.40)), ((0.0, 0.1), (0.50, 0.80)))
NAMES = {"fixed": "fixed time (Webster, scenario demand: oracle)",
         "fixed-oracle": "fixed time (Webster, scenario demand: oracle)",
         "fixed-detector": "fixed time (Webster, detector flows of the last period)",
         "fixed-probe": "fixed time (Webster, probe flows of the last period)",
         "actuated": "SUMO actuated (loop detectors on every lane)", "max-pressure": "max pressure",
         "longest-queue": "greedy (longest queue)", "stop-bar-greedy": "stop-bar greedy (queue and arrivals)",
         "max-pressure-queue": "max pressure on queues (Varaiya)",
         "efficient-pressure": "efficient pressure (Advanced-MP)",
         "probe-actuated": "probe-actuated (gap-out on the arrivals)", "ppo": "PPO", "dqn": "DQN"}
# the controllers of agents/stopbar.py: their own tempo, on the stop-bar state (estimated by the trajectory model)
STOPBAR = ("stop-bar-greedy", "max-pressure-queue", "efficient-pressure", "probe-actuated")
STOPBAR_MODEL = "trajectory"
DELAY_AXIS_TOP = 2.5  # the delay figure's axis ends at this many times actuated's delay
LOSS_AXIS = (-25.0, 150.0)  # the loss figure's axis (%)
ORDER = ("fixed-oracle", "fixed", "fixed-detector", "fixed-probe", "actuated", "max-pressure", "longest-queue",
         *STOPBAR, "ppo", "dqn")


@dataclass(frozen=True)
class Table:
    """The comparison's groups, in report order, found by what they are.

    :param groups: the groups (:class:`train.sweeps.summary.Group`).
    :param scenario: the sweeps' environment (``[scenario]`` of the first spec).
    :param specs: the spec files.
    :param eval_seed: the first held-out seed.
    :param eval_episodes: held-out episodes per cell.
    :param timesteps: training steps per learned cell.
    :param ppo: the training runs' settings (``[ppo]`` of the first spec).
    :param missing: the labels of the cells without a result (a report of stored cells only).
    """

    groups: tuple
    scenario: Any
    specs: tuple[str, ...]
    eval_seed: int
    eval_episodes: int
    timesteps: int
    ppo: Any
    missing: tuple[str, ...] = ()

    @classmethod
    def of(cls, sweeps: list) -> Table:
        """The table of :func:`train.compare.run_sweeps`'s sweeps (a group in two specs: the first's)."""
        seen, found = set(), []
        for sweep in sweeps:
            for g in sweep.groups:
                what = (g.controller, g.observation, g.lmp, g.model)
                if what not in seen:
                    seen.add(what)
                    found.append(g)
        rank = {c: i for i, c in enumerate(ORDER)}
        obs = {"-": 0, "true": 1, "estimated": 2, "true-on-estimated": 3}
        found.sort(key=lambda g: (rank.get(g.controller, len(ORDER)), obs.get(g.observation, 9), g.model,
                                  -1.0 if g.lmp is None else g.lmp))
        first = sweeps[0].spec
        missing = tuple(label for s in sweeps for label in s.missing)
        return cls(tuple(found), first.scenario, tuple(str(s.path) for s in sweeps), first.eval_seed,
                   first.eval_episodes, first.timesteps, first.ppo, missing)

    def get(self, controller: str, observation: str = "-", lmp: float | None = None, model: str = "-") -> Any:
        """The group of that controller, observation, LMP and model, or ``None``."""
        for g in self.groups:
            if (g.controller, g.observation, g.lmp, g.model) == (controller, observation, lmp, model):
                return g
        return None

    def series(self, controller: str, observation: str, model: str = "paper") -> list[tuple[float, Any]]:
        """Groups of ``controller`` on ``observation`` by ``model``, by LMP."""
        return sorted(((g.lmp, g) for g in self.groups if (g.controller, g.observation, g.model) ==
                       (controller, observation, model) and g.lmp is not None), key=lambda x: x[0])

    @property
    def lmps(self) -> tuple[float, ...]:
        return tuple(sorted({g.lmp for g in self.groups if g.lmp is not None}))

    @property
    def has_resco_delay(self) -> bool:
        return any(not math.isnan(g.figures["resco_delay_s"].mean) for g in self.groups if "resco_delay_s" in g.figures)


def delay(g: Any) -> float:
    """A group's mean delay (s)."""
    return g.figures["mean_delay_s"].mean


CSV_COLUMNS = ["controller", "observation", "estimator", "lmp", "interval_over", "n", "train_seeds"]
for _m in METRICS:
    CSV_COLUMNS += [_m, f"{_m}_ci_low", f"{_m}_ci_high"]
CSV_COLUMNS += ["mean_delay_s_values"]


def _num(x: float, fmt: str = "{:.4f}") -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)


def write_comparison_csv(path: Path, table: Table) -> None:
    """``comparison.csv``: one row per group."""
    rows = []
    for g in table.groups:
        n = len(g.seeds) if g.seeds else len(g.figures["mean_delay_s"].values)
        row = [g.controller, g.observation, g.model, _num(g.lmp, "{:g}"), g.over, n, ";".join(map(str, g.seeds))]
        for m in METRICS:
            f = g.figures[m]
            row += [_num(f.mean), _num(f.ci_low), _num(f.ci_high)]
        row.append(";".join(f"{v:.4f}" for v in g.figures["mean_delay_s"].values))
        rows.append(row)
    write_csv(path, CSV_COLUMNS, rows)


def _cell(g: Any, key: str, digits: int = 1) -> str:
    f = g.figures[key]
    if math.isnan(f.mean):
        return "n/a"
    if math.isnan(f.ci_low) or math.isnan(f.ci_high):
        return f"{f.mean:.{digits}f}"
    return f"{f.mean:.{digits}f} [{f.ci_low:.{digits}f}, {f.ci_high:.{digits}f}]"


def losses(table: Table) -> dict[str, list[tuple[float, float, float, float]]]:
    """Delay lost against the LMP, per recipe: ``(lmp, loss, low, high)`` as fractions of the same controller's
    delay on true counts (low/high: the estimated-count cell's 95% interval over the true-count mean)."""
    recipes = {"PPO trained on the estimates": ("ppo", "estimated", "paper"),
               "PPO trained on true counts, deployed on the estimates": ("ppo", "true-on-estimated", "paper"),
               "DQN trained on the estimates": ("dqn", "estimated", "paper"),
               "DQN trained on true counts, deployed on the estimates": ("dqn", "true-on-estimated", "paper"),
               "max pressure": ("max-pressure", "estimated", "paper"),
               "greedy (longest queue)": ("longest-queue", "estimated", "paper"),
               **{f"{NAMES[c]}, {STOPBAR_MODEL} model": (c, "estimated", STOPBAR_MODEL) for c in STOPBAR}}
    out = {}
    for name, (controller, observation, model) in recipes.items():
        true = table.get(controller, "true")
        rows = table.series(controller, observation, model)
        if true is None or not rows:
            continue
        base = delay(true)
        out[name] = [(lmp, delay(g) / base - 1.0, g.figures["mean_delay_s"].ci_low / base - 1.0,
                      g.figures["mean_delay_s"].ci_high / base - 1.0) for lmp, g in rows]
    return out


def _save(fig: Any, path: Path) -> Path:
    """Write a figure atomically and close it; returns its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def mark_off_axis(ax: Any, x: list[float], y: list[float], top: float, fmt: str, colour: Any) -> None:
    """Write, at the top of the axes, the value of each point above ``top`` (where the axis ends)."""
    for xi, yi in zip(x, y):
        if yi > top:
            ax.annotate(fmt.format(yi), (xi, top), xytext=(0, -12), textcoords="offset points", ha="center",
                        fontsize=7, color=colour)


def plot(out: Path, table: Table, trace: dict[str, Any] | None) -> list[Path]:
    """The figures; returns their paths.

    :param out: the output folder (figures go to ``out/figures``).
    :param table: the groups.
    :param trace: from :func:`train.compare.trace_counts`, or ``None``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = out / "figures"
    paths = []
    lmps = table.lmps
    colours = {"ppo": "tab:red", "dqn": "tab:brown", "max-pressure": "tab:blue", "longest-queue": "tab:olive",
               "stop-bar-greedy": "tab:purple", "max-pressure-queue": "tab:cyan", "efficient-pressure": "tab:pink",
               "probe-actuated": "tab:orange"}
    fig, ax = plt.subplots(figsize=(11, 5.5))
    actuated = table.get("actuated")
    top = DELAY_AXIS_TOP * delay(actuated) if actuated is not None else math.inf
    series = [(c, o, m, st, n) for c, o, m, st, n in (
        ("max-pressure", "estimated", "paper", "-", "max pressure, estimated"),
        ("longest-queue", "estimated", "paper", "-", "greedy, estimated"),
        ("ppo", "estimated", "paper", "-", "PPO trained on estimates"),
        ("ppo", "true-on-estimated", "paper", "--", "PPO trained on true counts, run on estimates"),
        ("dqn", "estimated", "paper", "-", "DQN trained on estimates"),
        *((c, "estimated", STOPBAR_MODEL, "-.", f"{NAMES[c]}, estimated ({STOPBAR_MODEL})") for c in STOPBAR))
        if table.series(c, o, m)]
    for i, (controller, observation, model, style, name) in enumerate(series):
        rows = table.series(controller, observation, model)
        shift = 0.006 * (i - (len(series) - 1) / 2)  # side by side, so that the error bars do not hide one another
        x = [lmp + shift for lmp, _ in rows]
        y = [delay(g) for _, g in rows]
        lo = [0.0 if math.isnan(g.figures["mean_delay_s"].ci_low) else delay(g) - g.figures["mean_delay_s"].ci_low
              for _, g in rows]
        hi = [0.0 if math.isnan(g.figures["mean_delay_s"].ci_high) else g.figures["mean_delay_s"].ci_high - delay(g)
              for _, g in rows]
        ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, linestyle=style, color=colours[controller],
                    label=name)
        mark_off_axis(ax, x, y, top, "{:.0f} s", colours[controller])
    for controller, colour in colours.items():
        t = table.get(controller, "true")
        if t is not None:
            ax.axhline(delay(t), color=colour, linestyle=":", linewidth=1.2, label=f"{NAMES[controller]}, true counts")
    for controller, colour, width in (("actuated", "tab:green", 2.5), ("fixed-oracle", "tab:gray", 1.2),
                                      ("fixed-detector", "black", 1.2)):
        t = table.get(controller)
        if t is not None:
            ax.axhline(delay(t), color=colour, linestyle="-.", linewidth=width, label=NAMES[controller])
    if math.isfinite(top):
        ax.set_ylim(0.0, top)
    ax.set_xlabel("LMP (share of probe vehicles)")
    ax.set_ylabel("mean delay per vehicle (s)")
    ax.set_title("Delay against LMP (learned: mean over training seeds, 95% CI over seeds)", fontsize=10)
    if lmps:
        ax.set_xticks(lmps)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    paths.append(_save(fig, figs / "comparison_delay_vs_lmp.png"))

    fig, ax = plt.subplots(figsize=(11, 5.5))
    for (x0, x1), (y0, y1) in PUBLISHED_BAND:
        ax.fill_between([x0, x1], [100 * y0] * 2, [100 * y1] * 2, color="tab:gray", alpha=0.25, linewidth=0)
    ax.fill_between([], [], [], color="tab:gray", alpha=0.25, label="published band (Ducrocq and Farhi 2023, DQN)")
    recipes = losses(table)
    low, high = LOSS_AXIS
    for i, (name, rows) in enumerate(recipes.items()):
        shift = 0.006 * (i - (len(recipes) - 1) / 2)
        x = [r[0] + shift for r in rows]
        y = [100 * r[1] for r in rows]
        err = [[0.0 if math.isnan(r[2]) else 100 * (r[1] - r[2]) for r in rows],
               [0.0 if math.isnan(r[3]) else 100 * (r[3] - r[1]) for r in rows]]
        line = ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=name)
        mark_off_axis(ax, x, y, high, "{:+.0f} %", line.lines[0].get_color())
    ax.set_ylim(low, high)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xlabel("LMP (share of probe vehicles)")
    ax.set_ylabel("delay lost against the same controller on true counts (%)")
    ax.set_title("Delay lost on the estimates, per recipe", fontsize=10)
    ax.set_xlim(0.0, 1.0)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    paths.append(_save(fig, figs / "comparison_loss_vs_lmp.png"))

    if trace is not None:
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
        paths.append(_save(fig, figs / "comparison_counts.png"))
    return paths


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


def trace_rmses(trace: dict[str, Any]) -> dict[str, dict[float, float]]:
    """:func:`trace_rmse` of every model of the trace, by model then LMP (``comparison.json``'s ``trace_rmse``)."""
    models = list(next(iter(trace["lmps"].values()))["estimated"])
    return {m: trace_rmse(trace, m) for m in models}


def rmse_text(rmse: dict[str, dict[float, float]]) -> str:
    """The counts figure's caption sentence of the RMSEs (:func:`trace_rmses`; LMPs as numbers or as JSON's text)."""
    models = list(rmse)
    return (f"RMSE over every approach and decision, {' / '.join(models)} model: "
            + ", ".join(f"LMP {float(lmp):g}: " + " / ".join(f"{rmse[m][lmp]:.2f}" for m in models) + " veh"
                        for lmp in rmse[models[0]]) + ".")


def _scenario_text(table: Table) -> str:
    s = table.scenario
    if getattr(s, "scenario", None):
        where = f"RESCO's `{s.scenario}` (its window from {s.begin_time:g} s, {s.episode_seconds:g} s)"
    elif s.default_scenario:
        where = ("the default ProbeCountIntersection-v0 intersection (four 400 m approaches, N-S heavy then E-W "
                 f"heavy), episodes of {s.episode_seconds:g} s")
    else:
        where = f"the network {s.net_file or s.sumocfg}"
    return f"{where}, decisions every {s.delta_time:g} s, counts per {s.granularity} {'group' if s.granularity == 'lane' else ''}".rstrip()


def markdown_table(groups: Any) -> list[str]:
    """The report's table of the groups (:class:`train.sweeps.summary.Group`), a line a row, header first; a
    RESCO delay column when a group has that figure."""
    resco = any(not math.isnan(g.figures["resco_delay_s"].mean) for g in groups if "resco_delay_s" in g.figures)
    head = ("| controller | observation | estimator | LMP | n | mean delay, all vehicles (s) | per training seed (s) | "
            + ("RESCO delay (s) | " if resco else "")
            + "delay, completed trips (s) | queue (veh) | throughput (veh) | still waiting at the end (veh) |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for g in groups:
        n = f"{len(g.seeds)} seeds" if g.seeds else f"{len(g.figures['mean_delay_s'].values)} ep."
        per = ", ".join(f"{v:.1f}" for v in g.figures["mean_delay_s"].values) if g.seeds else "-"
        lmp = "-" if g.lmp is None else f"{g.lmp:g}"
        lines.append(f"| {NAMES.get(g.controller, g.controller)} | {g.observation} | {g.model} | {lmp} | {n} | "
                     f"{_cell(g, 'mean_delay_s')} | {per} | " + (f"{_cell(g, 'resco_delay_s')} | " if resco else "")
                     + f"{_cell(g, 'mean_delay_completed_s')} | {_cell(g, 'mean_queue_veh')} | "
                     f"{_cell(g, 'throughput_veh', 0)} | {_cell(g, 'unfinished_veh', 0)} |")
    return lines


def goals_table(goals: list[tuple[str, str, bool | None]]) -> list[str]:
    """The report's table of the goals measured, from ``(goal, measured, met)``."""
    lines = ["| goal | measured | met |", "|---|---|---|"]
    for goal, measured, met in goals:
        lines.append(f"| {goal} | {measured} | {'-' if met is None else ('yes' if met else '**no**')} |")
    return lines


def groups_of(data: dict[str, Any]) -> list[Any]:
    """The groups of a ``comparison.json`` (or a sweep's ``summary.json``) as :class:`train.sweeps.summary.Group`."""
    from train.sweeps.summary import Figure, Group

    def number(x: Any) -> float:
        return math.nan if x is None else float(x)

    out = []
    for g in data["groups"]:
        figures = {m: Figure(number(f["mean"]), number(f["ci_low"]), number(f["ci_high"]),
                             tuple(number(v) for v in f["values"])) for m, f in g["figures"].items()}
        standstill = g.get("standstill_episodes")
        out.append(Group(g["controller"], g["observation"], g["lmp"], g["model"], tuple(g["seeds"]),
                         g["interval_over"], figures, tuple(g["cells"]), None if standstill is None else tuple(standstill)))
    return out


def comparison_blocks(path: Path) -> list[str]:
    """The texts ``comparison.md`` holds that come from a ``comparison.json`` alone: its table, its goals and, when
    the JSON has them, the counts figure's RMSEs (the docs check's ``comparison`` renderer, :mod:`train.docs_check`)."""
    data = json.loads(Path(path).read_text())
    goals = [(g["goal"], g["measured"], g["met"]) for g in data["goals"]]
    out = ["\n".join(markdown_table(groups_of(data))), "\n".join(goals_table(goals))]
    if data.get("trace_rmse"):  # from train.compare since the docs check; the committed report may predate it
        out.append(rmse_text(data["trace_rmse"]))
    return out


def write_report(path: Path, table: Table, trace: dict[str, Any] | None, timings: dict[str, float], command: str,
                 measured: list) -> None:
    """``comparison.md``.

    :param path: the file.
    :param table: the groups.
    :param trace: from :func:`train.compare.trace_counts`, or ``None``.
    :param timings: wall times (s).
    :param command: the command that made it.
    :param measured: the goals (:func:`train.goals.goals`).
    """
    k, s = table.eval_episodes, table.eval_seed
    ppo = table.ppo
    lines = ["# Control on estimated counts vs true counts", "",
             f"Generated by `{command}` in {timings['total']:.0f} s on {os.cpu_count()} cores ({timings['cells_run']} "
             f"cells run, {timings['cells_stored']} stored before; specs: {', '.join(f'`{p}`' for p in table.specs)}).",
             "",
             f"Scenario: {_scenario_text(table)}. Every cell is evaluated on the same {k} held-out traffic seeds "
             f"({s}..{s + k - 1}; training never uses them). Learned controllers: {table.timesteps} training steps "
             f"each (`[ppo]`: actions `{ppo.actions}`, features `{ppo.features}`, network "
             f"{'x'.join(map(str, ppo.net_arch))}, learning rate {ppo.learning_rate:g}, gamma {ppo.gamma:g}), "
             "deterministic actions; their cells are the **mean over training seeds [95% t-interval over seeds]**, "
             "with each seed's value (its mean over the episodes). Rule-based controllers: mean over the episodes "
             "[95% interval over episodes]. The mean delay counts every vehicle due in the episode (a completed "
             "trip: SUMO's time loss plus its departure delay; a vehicle still in the network or not yet inserted "
             "at the end: its delay so far). `true-on-estimated`: the policy trained on true counts, run on the "
             "estimated counts. Estimated counts come from the estimator model in the `estimator` column.", ""]
    if any(g.controller in STOPBAR for g in table.groups):
        lines[-1:-1] = [
            "The stop-bar controllers (`agents/stopbar.py`: " + ", ".join(f"`{c}`" for c in STOPBAR) + ") read the "
            "queue and the vehicles arriving near the stop bar besides the counts, each at its own tempo (greedy and "
            "probe-actuated every second, the two pressure controllers every 10 s slot); on the estimates these come "
            "from the probes alone, by the estimator model in the `estimator` column (the queue and arrivals of the "
            "`paper` model are the probes' divided by the LMP)."]
    if table.missing:
        lines += [f"**Not every cell of the specs has run**: this report leaves out {len(table.missing)} cells "
                  f"({', '.join(table.missing)}); a group's seeds are the ones that ran.", ""]
    lines += markdown_table(table.groups)
    lines += ["", "## Goals, measured", ""] + goals_table([(g.goal, g.measured, g.met) for g in measured])
    lines += ["", "## Figures", "",
              "![delay against LMP](figures/comparison_delay_vs_lmp.png)", "",
              "Mean delay per vehicle against the LMP for the estimated-count controllers; dotted: the same "
              "controller on true counts; dash-dotted: SUMO's actuated program (the thick line) and fixed time. The "
              f"axis ends at {DELAY_AXIS_TOP:g} times actuated's delay: a mean above it is marked at the top with "
              "its value.", "",
              "![delay lost against LMP](figures/comparison_loss_vs_lmp.png)", "",
              "Delay lost on the estimates, per recipe, as a share of the same controller's delay on true counts "
              "(error bars: the estimated-count cell's 95% interval), beside the band Ducrocq and Farhi (2023) "
              "report for a DQN on connected-vehicle detections only (20-40 % at 10-40 % penetration, 50-80 % "
              f"below 10 %). The axis ends at {LOSS_AXIS[1]:+g} %: a loss above it is marked at the top with its "
              "value.", ""]
    if trace is not None:
        lines += ["![estimated vs true counts](figures/comparison_counts.png)", "",
                  f"Estimated and true counts on one approach over one episode (seed {trace['seed']}, SUMO actuated "
                  f"control, the same traffic at every LMP). " + rmse_text(trace_rmses(trace)), ""]
    write_text(path, "\n".join(lines))


def reproduction_blocks(path: Path) -> list[str]:
    """The tables of ``reproduction.md`` (:mod:`estimation.reproduce`) from the JSON of ``python -m
    estimation.reproduce all --json`` (a list of its tables), the paper's rows beside them as the report puts them
    (the docs check's ``reproduction`` renderer)."""
    from estimation.reproduce import markdown_table
    from estimation.tables import paper_tables

    data = json.loads(Path(path).read_text())
    paper = paper_tables()
    out = []
    for table in data if isinstance(data, list) else [data]:
        known = table["table"] in paper
        out.append(markdown_table({**table, "paper_rows": paper[table["table"]]["rows"] if known else None,
                                   "paper_columns": paper[table["table"]]["columns"] if known else None}))
    return out


def suite_blocks(path: Path) -> list[str]:
    """The estimation suite's tables from its JSON (:func:`train.accuracy.suite_blocks`; the ``suite`` renderer)."""
    from train.accuracy import suite_blocks as blocks

    return blocks(path)


def controllers_blocks(path: Path) -> list[str]:
    """The rule-based controllers' study tables (:func:`train.controllers_study.doc_blocks`; ``controllers``)."""
    from train.controllers_study import doc_blocks

    return doc_blocks(path)


def controllers_map_blocks(path: Path) -> list[str]:
    """The one-episode-per-map study table (:func:`train.controllers_study.map_blocks`; ``controllers-by-map``)."""
    from train.controllers_study import map_blocks

    return map_blocks(path)


RENDERERS = {"comparison": comparison_blocks, "reproduction": reproduction_blocks, "suite": suite_blocks,
             "controllers": controllers_blocks, "controllers-by-map": controllers_map_blocks}  # the docs check's renderers (docs/numbers.toml's [[block]] render)


def build_parser() -> Parser:
    p = Parser(prog="python -m train.report",
               description="Make the committed results again (results/index.toml) and check the docs' numbers "
                           "against them (docs/numbers.toml).")
    p.add_argument("names", nargs="*", metavar="NAME",
                   help="results to make again: registered names, or all (every study result; long)")
    p.add_argument("--list", action="store_true", help="print every registered result and its command, and stop")
    p.add_argument("--check", action="store_true",
                   help="check the docs' numbers and results/ against the registry (fast, runs nothing); after "
                        "NAMEs, once they are made")
    p.add_argument("--readme", action="store_true", help="write results/README.md from the registry")
    return p


def check_docs(root: Path, log: Any = print) -> int:
    """``--check``: the registry against ``results/`` and the docs' numbers against the results; 0 when all hold,
    else 1 (every problem a line)."""
    from train import docs_check, results

    registry = results.load(root)
    problems = results.problems(registry, root)
    found, notes, checked = docs_check.check(root, RENDERERS, registered={f for r in registry for f in r.files})
    for line in notes:
        log(f"note: {line}")
    for line in problems + found:
        log(f"FAIL {line}")
    if problems or found:
        log(f"docs check: {len(problems) + len(found)} problems")
        return 1
    log(f"docs check: {checked} numbers and texts of {docs_check.MANIFEST} match their results; {len(registry)} "
        f"results registered in {results.INDEX}")
    return 0


def _main(argv: Sequence[str] | None) -> int:
    from train import results

    args = build_parser().parse_args(argv)
    root = results.ROOT
    registry = results.load(root)
    if not (args.names or args.list or args.check or args.readme):
        raise InputError("name a result (or all), or give --list, --check or --readme")
    chosen = results.select(registry, args.names)
    if args.list:
        print("\n".join(results.listing(registry)))
        return 0
    for r in chosen:
        results.run(r, root)
    if args.readme:
        path = write_text(root / results.README, results.readme_text(registry))
        print(f"wrote {path.relative_to(root)}")
    return check_docs(root) if args.check else 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.report``; returns the exit status."""
    return run_command(_main, argv if argv is not None else sys.argv[1:])


if __name__ == "__main__":
    sys.exit(main())

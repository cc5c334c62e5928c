"""The comparison, the project's main job: control on KF-estimated counts against control on true counts.

```
python -m train.compare [--quick] [--out results] [--runs runs/compare] [--timesteps N]
       [--episodes K] [--seed S] [--lmps 0.1,0.3,0.6,0.9] [--workers W] [--no-improved]
```

1. Trains PPO (``train/ppo.py``'s defaults, ``--timesteps`` each) on the true counts and on
   the estimated counts at each LMP, one after the other, each with two SUMO workers.
   A trained model whose configuration is already in ``--runs`` is reused.
2. Evaluates on the same K held-out traffic seeds (``S .. S+K-1``, never used in
   training): fixed time (Webster), SUMO's actuated program, max pressure on the true
   counts and on the estimated counts at each LMP (the ``paper`` estimator, and the
   ``improved`` one unless ``--no-improved``), PPO on true counts, PPO on estimated
   counts at each LMP, and the PPO policy trained on true counts run on the estimated
   counts at each LMP (the estimates' effect without the training's).
3. Records one episode of estimated (both models) against true counts at three LMPs
   (under the actuated program, so the traffic is the same).
4. Writes ``OUT/comparison.md`` (the table with 95% confidence intervals, the goals
   measured), ``OUT/comparison.csv`` and ``OUT/figures/comparison_delay_vs_lmp.png``,
   ``OUT/figures/comparison_counts.png``.

``--quick`` is a first look in about three minutes: short training, 3 episodes of 20
minutes each; its PPO policies are barely trained and its numbers are not the study's.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as `python train/compare.py`
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from train.common import OneLineParser, UsageError, fail, lmp_value, positive_int

DEFAULT_LMPS = (0.1, 0.3, 0.6, 0.9)
TRACE_LMPS = (0.1, 0.3, 0.9)
CSV_COLUMNS = ["controller", "observation", "estimator", "lmp", "episodes", "mean_delay_s", "mean_delay_s_ci_low",
               "mean_delay_s_ci_high", "mean_travel_time_s", "mean_travel_time_s_ci_low", "mean_travel_time_s_ci_high",
               "mean_queue_veh", "mean_queue_veh_ci_low", "mean_queue_veh_ci_high", "throughput_veh",
               "throughput_veh_ci_low", "throughput_veh_ci_high", "unfinished_veh", "unfinished_veh_ci_low",
               "unfinished_veh_ci_high"]


@dataclass(frozen=True)
class CompareConfig:
    """Settings of one comparison run.

    :param lmps: LMPs of the estimated-count controllers.
    :param timesteps: PPO training steps per policy.
    :param episodes: K, held-out evaluation episodes per controller.
    :param seed: S, the first held-out reset seed.
    :param train_seed: seed of every PPO run.
    :param episode_seconds: episode length (training and evaluation), s.
    :param workers: evaluation processes.
    :param improved: also evaluate max pressure on the ``improved`` estimator.
    :param n_envs: SUMO workers per PPO run.
    :param checkpoint_every: PPO checkpoint interval (steps).
    :param ppo_overrides: PPO hyperparameters other than train/ppo.py's defaults.
    """

    lmps: tuple[float, ...] = DEFAULT_LMPS
    timesteps: int = 80_000
    episodes: int = 10
    seed: int = 10_000
    train_seed: int = 0
    episode_seconds: float = 3600.0
    workers: int = 2
    improved: bool = True
    n_envs: int = 2
    checkpoint_every: int = 20_000
    ppo_overrides: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "lmps", tuple(float(x) for x in self.lmps))
        if not self.lmps or any(not 0.0 < x <= 1.0 for x in self.lmps):
            raise ValueError(f"lmps must be values in (0, 1]; got {self.lmps!r}")
        if len(set(self.lmps)) != len(self.lmps):
            raise ValueError(f"lmps must be distinct; got {self.lmps!r}")
        for name in ("timesteps", "episodes", "workers", "n_envs", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1; got {value!r}")
        if not (isinstance(self.episode_seconds, (int, float)) and self.episode_seconds > 0):
            raise ValueError(f"episode_seconds must be > 0; got {self.episode_seconds!r}")


QUICK = CompareConfig(timesteps=8_000, episodes=3, episode_seconds=1200.0, checkpoint_every=8_000)


# -- the steps ------------------------------------------------------------------------------------
def _env(cfg: CompareConfig, **kwargs: Any) -> dict[str, Any]:
    return {"episode_seconds": cfg.episode_seconds, **kwargs}


def ppo_runs(cfg: CompareConfig) -> list[dict[str, Any]]:
    """The PPO policies to train: ``{"label", "observation", "lmp", "env_kwargs"}``.

    :param cfg: the comparison's settings.
    """
    runs = [{"label": "ppo-true", "observation": "true", "lmp": None,
             "env_kwargs": _env(cfg, observation="true", lmp=0.3)}]
    for lmp in cfg.lmps:
        runs.append({"label": f"ppo-estimated-lmp{lmp:g}", "observation": "estimated", "lmp": lmp,
                     "env_kwargs": _env(cfg, observation="estimated", lmp=lmp)})
    return runs


def train_policies(cfg: CompareConfig, runs_dir: Path, log: Any = print) -> dict[str, dict[str, Any]]:
    """Train (or reuse) every PPO policy; returns ``{label: {"path", "train_wall_s", "reused"}}``.

    :param cfg: the comparison's settings.
    :param runs_dir: where the training runs live.
    :param log: where progress lines go.
    """
    from train.ppo import PPOConfig, evaluate_run, train, write_config  # noqa: F401

    out = {}
    for run in ppo_runs(cfg):
        ppo_cfg = PPOConfig(env_kwargs=run["env_kwargs"], timesteps=cfg.timesteps, seed=cfg.train_seed,
                            n_envs=cfg.n_envs, checkpoint_every=cfg.checkpoint_every, eval_episodes=0,
                            **cfg.ppo_overrides)
        key = hashlib.sha256(json.dumps(ppo_cfg.to_json(), sort_keys=True).encode()).hexdigest()[:10]
        folder = runs_dir / f"{run['label']}-{key}"
        model = folder / "model.zip"
        if model.is_file():
            log(f"{run['label']}: reusing {model}")
            out[run["label"]] = {"path": str(model), "train_wall_s": None, "reused": True}
            continue
        if folder.exists():  # an interrupted earlier attempt: start it again cleanly
            import shutil

            shutil.rmtree(folder)
        write_config(folder, ppo_cfg)
        log(f"{run['label']}: training {cfg.timesteps} steps -> {folder}")
        summary = train(ppo_cfg, folder, progress_bar=False, log=log)
        log(f"{run['label']}: {summary['train_wall_s']:.0f} s ({summary['steps_per_s']:.0f} steps/s)")
        out[run["label"]] = {"path": str(model), "train_wall_s": summary["train_wall_s"], "reused": False}
    return out


def evaluation_jobs(cfg: CompareConfig, policies: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Every controller x observation x LMP to evaluate, on the same seeds.

    :param cfg: the comparison's settings.
    :param policies: the trained PPO policies (from :func:`train_policies`).
    """
    base = {"episodes": cfg.episodes, "seed": cfg.seed}
    jobs = [
        {"label": "fixed", "name": "fixed", "controller": "fixed", "observation": "-", "estimator": "-", "lmp": None,
         "env_kwargs": _env(cfg, observation="true")},
        {"label": "actuated", "name": "actuated", "controller": "actuated", "observation": "-", "estimator": "-",
         "lmp": None, "env_kwargs": _env(cfg, observation="true")},
        {"label": "max-pressure-true", "name": "max-pressure", "controller": "max-pressure", "observation": "true",
         "estimator": "-", "lmp": None, "env_kwargs": _env(cfg, observation="true")},
    ]
    models = ("paper", "improved") if cfg.improved else ("paper",)
    for model in models:
        for lmp in cfg.lmps:
            jobs.append({"label": f"max-pressure-{model}-lmp{lmp:g}", "name": "max-pressure",
                         "controller": "max-pressure", "observation": "estimated", "estimator": model, "lmp": lmp,
                         "env_kwargs": _env(cfg, observation="estimated", lmp=lmp, model=model)})
    for run in ppo_runs(cfg):
        jobs.append({"label": run["label"], "name": "ppo", "controller": f"ppo:{policies[run['label']]['path']}",
                     "observation": run["observation"], "estimator": "paper" if run["lmp"] else "-",
                     "lmp": run["lmp"], "env_kwargs": run["env_kwargs"]})
    # the policy trained on true counts, run on estimated counts: the estimates' effect alone
    for lmp in cfg.lmps:
        jobs.append({"label": f"ppo-trained-true-lmp{lmp:g}", "name": "ppo-trained-true",
                     "controller": f"ppo:{policies['ppo-true']['path']}", "observation": "estimated",
                     "estimator": "paper", "lmp": lmp, "env_kwargs": _env(cfg, observation="estimated", lmp=lmp)})
    return [{**base, **j} for j in jobs]


def trace_counts(cfg: CompareConfig, seed: int) -> dict[str, Any]:
    """One episode per LMP of :data:`TRACE_LMPS` and estimator model under the actuated
    program (the same traffic in every episode): estimated and true counts.

    :param cfg: the comparison's settings.
    :param seed: the episode's reset seed.
    :return: ``{"seed", "approaches", "lmps": {lmp: {"time", "true_counts", "estimated_counts",
        "improved_counts"}}}``.
    """
    from agents import ActuatedController
    from train.evaluate import make_env, run_episode

    out: dict[str, Any] = {"seed": seed, "lmps": {}}
    for lmp in TRACE_LMPS:
        episodes = {}
        for model in ("paper", "improved"):
            controller = ActuatedController()
            env = make_env(controller, _env(cfg, observation="estimated", lmp=lmp, model=model))
            try:
                episodes[model] = run_episode(env, controller, seed, trace=True)
                out["approaches"] = list(env.unwrapped.approach_ids)
            finally:
                env.close()
        ep = episodes["paper"]
        out["lmps"][lmp] = {"time": ep["time"], "true_counts": ep["true_counts"],
                            "estimated_counts": ep["estimated_counts"],
                            "improved_counts": episodes["improved"]["estimated_counts"]}
    return out


# -- the report -----------------------------------------------------------------------------------
def _fmt(row: dict[str, Any], key: str, digits: int = 1) -> str:
    m, lo, hi = row.get(key), row.get(f"{key}_ci_low"), row.get(f"{key}_ci_high")
    if m is None or (isinstance(m, float) and math.isnan(m)):
        return "n/a"
    if lo is None or hi is None or any(isinstance(v, float) and math.isnan(v) for v in (lo, hi)):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _row(results: list[dict[str, Any]], label: str) -> dict[str, Any] | None:
    return next((r for r in results if r["label"] == label), None)


def goals(cfg: CompareConfig, results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The issue's goals, measured: ``{"goal", "measured", "met"}`` each.

    :param cfg: the comparison's settings.
    :param results: evaluation results.
    """
    out = []
    fixed, ppo_true = _row(results, "fixed"), _row(results, "ppo-true")
    if fixed and ppo_true:
        gain = 1.0 - ppo_true["mean_delay_s"] / fixed["mean_delay_s"]
        out.append({"goal": "PPO on true counts beats fixed time by >= 15% mean delay",
                    "measured": f"{100 * gain:.1f}% lower delay ({ppo_true['mean_delay_s']:.1f} s vs "
                                f"{fixed['mean_delay_s']:.1f} s)", "met": gain >= 0.15})
    est03 = _row(results, "ppo-estimated-lmp0.3")
    if ppo_true and est03:
        gap = est03["mean_delay_s"] / ppo_true["mean_delay_s"] - 1.0
        out.append({"goal": "PPO on estimated counts at LMP 0.3 within 10% of PPO on true counts",
                    "measured": f"{100 * gap:+.1f}% ({est03['mean_delay_s']:.1f} s vs {ppo_true['mean_delay_s']:.1f} s)",
                    "met": gap <= 0.10})
    deployed03 = _row(results, "ppo-trained-true-lmp0.3")
    if ppo_true and deployed03:  # the other recipe: train on true counts in simulation, deploy on the estimates
        gap = deployed03["mean_delay_s"] / ppo_true["mean_delay_s"] - 1.0
        out.append({"goal": "the same, for PPO trained on true counts and fed the estimated counts at LMP 0.3",
                    "measured": f"{100 * gap:+.1f}% ({deployed03['mean_delay_s']:.1f} s vs "
                                f"{ppo_true['mean_delay_s']:.1f} s)", "met": gap <= 0.10})
    mp_true = _row(results, "max-pressure-true")
    mp = [(lmp, _row(results, f"max-pressure-paper-lmp{lmp:g}")) for lmp in sorted(cfg.lmps, reverse=True)]
    mp = [(lmp, r) for lmp, r in mp if r]
    if mp_true and mp:
        gaps = [(lmp, r["mean_delay_s"] / mp_true["mean_delay_s"] - 1.0) for lmp, r in mp]
        text = ", ".join(f"LMP {lmp:g}: {100 * g:+.1f}%" for lmp, g in gaps)
        # graceful: no LMP worse than 50% above the true-count level, and no step down in
        # LMP more than doubles the loss beyond the confidence intervals' reach
        worst = max(g for _, g in gaps)
        out.append({"goal": "max pressure on estimated counts degrades gracefully as LMP falls "
                            "(criterion used here: within 50% of its true-count delay at every LMP)",
                    "measured": f"delay vs true counts: {text}", "met": worst <= 0.5})
    ppo = [(lmp, _row(results, f"ppo-estimated-lmp{lmp:g}")) for lmp in sorted(cfg.lmps, reverse=True)]
    ppo = [(lmp, r) for lmp, r in ppo if r]
    if ppo_true and ppo:
        text = ", ".join(f"LMP {lmp:g}: {100 * (r['mean_delay_s'] / ppo_true['mean_delay_s'] - 1):+.1f}%" for lmp, r in ppo)
        out.append({"goal": "published anchor (Ducrocq and Farhi 2023, a DQN on connected-vehicle detections "
                            "only): 20-40% delay lost at 10-40% penetration, 50-80% below 10%",
                    "measured": f"PPO on estimated counts, delay vs PPO on true counts: {text}", "met": None})
    return out


def write_csv(path: Path, results: list[dict[str, Any]]) -> None:
    """``comparison.csv``: one row per controller x observation x LMP.

    :param path: the file.
    :param results: evaluation results.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for r in results:
            row = {**r, "controller": r["name"]}
            w.writerow(["" if row.get(c) is None else (f"{row[c]:.4f}" if isinstance(row.get(c), float) else row[c])
                        for c in CSV_COLUMNS])
    os.replace(tmp, path)


def plot(out: Path, cfg: CompareConfig, results: list[dict[str, Any]], trace: dict[str, Any]) -> list[Path]:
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
    figs.mkdir(parents=True, exist_ok=True)
    lmps = sorted(cfg.lmps)
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    series = [("max-pressure-paper", "max pressure, estimated (paper KF)", "tab:blue", "max-pressure-true"),
              ("max-pressure-improved", "max pressure, estimated (improved KF)", "tab:cyan", None),
              ("ppo-estimated", "PPO, estimated (paper KF)", "tab:red", "ppo-true"),
              ("ppo-trained-true", "PPO trained on true counts, run on estimated (paper KF)", "tab:orange", None)]
    for prefix, name, color, true_label in series:
        rows = [(lmp, _row(results, f"{prefix}-lmp{lmp:g}")) for lmp in lmps]
        rows = [(lmp, r) for lmp, r in rows if r]
        if not rows:
            continue
        x = [lmp for lmp, _ in rows]
        y = [r["mean_delay_s"] for _, r in rows]
        lo = [r["mean_delay_s"] - r["mean_delay_s_ci_low"] if r["mean_delay_s_ci_low"] is not None else 0 for _, r in rows]
        hi = [r["mean_delay_s_ci_high"] - r["mean_delay_s"] if r["mean_delay_s_ci_high"] is not None else 0 for _, r in rows]
        ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, color=color, label=name)
        t = _row(results, true_label) if true_label else None
        if t:
            ax.axhline(t["mean_delay_s"], color=color, linestyle="--", linewidth=1.2,
                       label=f"{name.split(',')[0]}, true counts")
    for label, name, color in (("fixed", "fixed time (Webster)", "tab:gray"), ("actuated", "SUMO actuated", "tab:green")):
        r = _row(results, label)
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
    fig.savefig(p1, dpi=110)
    plt.close(fig)

    lm = trace["lmps"]
    fig, axes = plt.subplots(len(lm), 1, figsize=(8, 2.4 * len(lm)), sharex=True)
    axes = list(axes) if len(lm) > 1 else [axes]
    approach = 0
    for ax, (lmp, tr) in zip(axes, lm.items()):
        t = [x / 60 for x in tr["time"]]
        true = [c[approach] for c in tr["true_counts"]]
        est = [c[approach] for c in tr["estimated_counts"]]
        imp = [c[approach] for c in tr["improved_counts"]]
        rmse = math.sqrt(sum((a - b) ** 2 for a, b in zip(true, est)) / len(true))
        rmse_i = math.sqrt(sum((a - b) ** 2 for a, b in zip(true, imp)) / len(true))
        ax.plot(t, true, color="black", linewidth=1.2, label="true")
        ax.plot(t, est, color="tab:red", linewidth=1, label="KF estimate (paper)")
        ax.plot(t, imp, color="tab:cyan", linewidth=1, label="KF estimate (improved)")
        ax.set_ylabel("vehicles")
        ax.set_title(f"approach {trace['approaches'][approach]}, LMP {lmp:g}: RMSE paper {rmse:.1f} veh, "
                     f"improved {rmse_i:.1f} veh", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("minutes (SUMO actuated control, reset seed %d)" % trace["seed"])
    fig.tight_layout()
    p2 = figs / "comparison_counts.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]


def trace_rmse(trace: dict[str, Any], key: str = "estimated_counts") -> dict[float, float]:
    """RMSE (veh) of an estimate over all approaches and decisions, per LMP of the trace.

    :param trace: from :func:`trace_counts`.
    :param key: ``"estimated_counts"`` (paper model) or ``"improved_counts"``.
    """
    out = {}
    for lmp, tr in trace["lmps"].items():
        sq = [(a - b) ** 2 for ts, es in zip(tr["true_counts"], tr[key]) for a, b in zip(ts, es)]
        out[lmp] = math.sqrt(sum(sq) / len(sq))
    return out


def write_report(path: Path, cfg: CompareConfig, results: list[dict[str, Any]], trace: dict[str, Any],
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
    lines += [f"Generated by `{command}` in {timings['total']:.0f} s on {os.cpu_count()} cores "
              f"(PPO training {timings['train']:.0f} s, evaluation {timings['evaluate']:.0f} s, "
              f"count traces {timings['trace']:.0f} s).", ""]
    lines += [f"Scenario: the default ProbeCountIntersection-v0 intersection (four 400 m approaches, "
              f"N-S heavy then E-W heavy), episodes of {cfg.episode_seconds:g} s, decisions every 5 s. "
              f"Every controller is evaluated on the same {cfg.episodes} held-out traffic seeds "
              f"({cfg.seed}..{cfg.seed + cfg.episodes - 1}; training never uses them). PPO: train/ppo.py's "
              f"defaults (keep/advance actions in the plan's green order, the seconds since each green was "
              f"shown as extra inputs, reward = minus the waiting time), {cfg.timesteps} steps per policy, "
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
    for r in results:
        name = {"ppo-trained-true": "ppo trained on true counts"}.get(r["name"], r["name"])
        lmp = "-" if r["lmp"] is None else f"{r['lmp']:g}"
        lines.append(f"| {name} | {r['observation']} | {r['estimator']} | {lmp} | {_fmt(r, 'mean_delay_s')} | "
                     f"{_fmt(r, 'mean_delay_completed_s')} | {_fmt(r, 'mean_travel_time_s')} | {_fmt(r, 'mean_queue_veh')} | {_fmt(r, 'throughput_veh', 0)} | "
                     f"{_fmt(r, 'unfinished_veh', 0)} |")
    lines += ["", "## Goals, measured", "", "| goal | measured | met |", "|---|---|---|"]
    for g in goals(cfg, results):
        met = "-" if g["met"] is None else ("yes" if g["met"] else "no")
        lines.append(f"| {g['goal']} | {g['measured']} | {met} |")
    rmse, rmse_i = trace_rmse(trace), trace_rmse(trace, "improved_counts")
    lines += ["", "## Figures", "",
              "![delay against LMP](figures/comparison_delay_vs_lmp.png)", "",
              "Mean delay per vehicle against the LMP for the estimated-count controllers; dashed lines: the "
              "same controller on true counts; dotted: fixed time and SUMO's actuated program.", "",
              "![estimated vs true counts](figures/comparison_counts.png)", "",
              f"Estimated and true counts on one approach over one episode (seed {trace['seed']}, SUMO actuated "
              f"control, the same traffic at every LMP). RMSE over all four approaches and every decision, "
              f"paper / improved model: "
              + ", ".join(f"LMP {lmp:g}: {rmse[lmp]:.2f} / {rmse_i[lmp]:.2f} veh" for lmp in rmse) + ".", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)


# -- command line ---------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    d = CompareConfig()
    p = OneLineParser(prog="python -m train.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="a first look in about 3 minutes (barely trained PPO)")
    p.add_argument("--out", default="results", help="output folder (default results)")
    p.add_argument("--runs", default=None, help="PPO training runs folder (default runs/compare)")
    p.add_argument("--timesteps", type=positive_int("--timesteps"), help=f"PPO steps per policy (default {d.timesteps})")
    p.add_argument("--episodes", type=positive_int("--episodes"), help=f"K held-out episodes (default {d.episodes})")
    p.add_argument("--seed", type=int, help=f"S, first held-out seed (default {d.seed})")
    p.add_argument("--lmps", help="LMPs, comma-separated (default 0.1,0.3,0.6,0.9)")
    p.add_argument("--episode-seconds", type=float, help="episode length (s, default 3600; --quick 1200)")
    p.add_argument("--workers", type=positive_int("--workers"), help=f"evaluation processes (default {d.workers})")
    p.add_argument("--no-improved", action="store_true", help="leave out max pressure on the improved estimator")
    return p


def config_from_args(args: argparse.Namespace) -> CompareConfig:
    """The comparison's settings from the command line.

    :param args: parsed arguments.
    :raises UsageError: bad values.
    """
    cfg = QUICK if args.quick else CompareConfig()
    changes: dict[str, Any] = {}
    if args.lmps is not None:
        try:
            changes["lmps"] = tuple(lmp_value(x) for x in args.lmps.split(","))
        except argparse.ArgumentTypeError as exc:
            raise UsageError(f"--lmps: {str(exc).replace('--lmp: ', '')}") from None
    for name in ("timesteps", "episodes", "seed", "workers", "episode_seconds"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    if args.no_improved:
        changes["improved"] = False
    try:
        cfg = replace(cfg, **changes)
        from envs.config import EnvConfig

        EnvConfig(episode_seconds=cfg.episode_seconds)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return cfg


def run(cfg: CompareConfig, out: Path, runs_dir: Path, command: str, quick: bool, log: Any = print) -> dict[str, Any]:
    """The whole comparison; returns the results and timings.

    :param cfg: the settings.
    :param out: output folder.
    :param runs_dir: PPO training runs folder.
    :param command: the command line, for the report.
    :param quick: ``--quick``.
    :param log: where progress lines go.
    """
    from train.evaluate import evaluate_many, json_safe

    t0 = time.perf_counter()
    policies = train_policies(cfg, runs_dir, log=log)
    t1 = time.perf_counter()
    jobs = evaluation_jobs(cfg, policies)
    log(f"evaluating {len(jobs)} controllers x {cfg.episodes} episodes on {cfg.workers} worker(s)")
    results = evaluate_many(jobs, workers=cfg.workers,
                            progress=lambda r: log(f"  {r['label']}: mean delay {r['mean_delay_s']:.1f} s "
                                                   f"({r['wall_s']:.0f} s)"))
    t2 = time.perf_counter()
    trace = trace_counts(cfg, cfg.seed)
    t3 = time.perf_counter()
    timings = {"train": t1 - t0, "evaluate": t2 - t1, "trace": t3 - t2}
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "comparison.csv", results)
    plot(out, cfg, results, trace)
    timings["total"] = time.perf_counter() - t0
    write_report(out / "comparison.md", cfg, results, trace, timings, command, quick)
    data = {"config": {**cfg.__dict__, "lmps": list(cfg.lmps)}, "timings": timings, "policies": policies,
            "results": results, "goals": goals(cfg, results)}
    (out / "comparison.json").write_text(json.dumps(json_safe(data), indent=1))
    return data


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        cfg = config_from_args(args)
    except UsageError as exc:
        return fail(str(exc))
    from train.common import ROOT, set_single_thread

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
        status = "for reference" if g["met"] is None else ("met" if g["met"] else "NOT met")
        print(f"  {status}: {g['goal']}: {g['measured']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

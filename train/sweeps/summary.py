"""A sweep's summary: per cell group (everything but the training seed) the mean over training seeds with
its 95% t-interval over seeds, and the per-seed values; a rule-based cell (no training seed) keeps its
interval over the traffic episodes.

``summary.csv`` (one row per group), ``summary.json`` (the same with every metric's per-seed values) and
``summary.md`` (a table) under the sweep's folder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from estimation.files import write_csv, write_json, write_text
from train.figures import METRICS, STANDSTILL_S
from train.stats import mean_ci
from train.sweeps.cells import Cell


@dataclass(frozen=True)
class Figure:
    """One metric of a group: the mean, its 95% interval and the values it is over.

    :param mean: the mean over seeds (or, for one rule-based cell, over episodes).
    :param ci_low: the interval's lower end (NaN with one seed).
    :param ci_high: its upper end.
    :param values: the per-seed values (each a seed's mean over episodes), or the per-episode ones.
    """

    mean: float
    ci_low: float
    ci_high: float
    values: tuple[float, ...]


@dataclass(frozen=True)
class Group:
    """Cells that differ only by their training seed.

    :param controller: ``ppo``, ``dqn`` or a rule-based controller.
    :param observation: ``-``, ``true``, ``estimated`` or ``true-on-estimated``.
    :param lmp: the estimated counts' LMP, or ``None``.
    :param model: the estimator model, or ``-``.
    :param seeds: the training seeds (empty for a rule-based cell).
    :param over: ``"training seeds"`` or ``"episodes"``: what the interval is over.
    :param figures: each metric of :data:`train.figures.METRICS`.
    :param keys: the cells' store keys.
    :param standstill: the episodes, over all the cells, that stood still over :data:`train.figures.STANDSTILL_S`
        (a deadlocked junction or a starved approach), and the episodes counted; ``None`` when a result predates
        the measure.
    """

    controller: str
    observation: str
    lmp: float | None
    model: str
    seeds: tuple[int, ...]
    over: str
    figures: dict[str, Figure]
    keys: tuple[str, ...]
    standstill: tuple[int, int] | None = None

    def to_json(self) -> dict[str, Any]:
        return {"controller": self.controller, "observation": self.observation, "lmp": self.lmp, "model": self.model,
                "seeds": list(self.seeds), "interval_over": self.over, "cells": list(self.keys),
                "figures": {m: {"mean": f.mean, "ci_low": f.ci_low, "ci_high": f.ci_high, "values": list(f.values)}
                            for m, f in self.figures.items()},
                "standstill_episodes": None if self.standstill is None else list(self.standstill)}


def _number(value: Any) -> float:
    """A stored figure as a float: a result file keeps NaN (a metric the run has not, RESCO's delay off its
    maps) as null."""
    return math.nan if value is None else float(value)


def groups(cells: list[Cell], results: dict[str, dict[str, Any]]) -> list[Group]:
    """The summary's groups, in the cells' order, over the cells that have a result.

    :param cells: the sweep's cells.
    :param results: stored results by cell key.
    """
    by: dict[tuple, list[Cell]] = {}
    for cell in cells:
        if cell.key in results:
            by.setdefault(cell.group, []).append(cell)
    out = []
    for (controller, observation, lmp, model), members in by.items():
        members = sorted({c.key: c for c in members}.values(), key=lambda c: (c.train_seed is None, c.train_seed))
        seeds = tuple(c.train_seed for c in members if c.train_seed is not None)
        figures = {}
        if seeds:
            for m in METRICS:
                values = tuple(_number(results[c.key]["figures"][m]) for c in members)
                figures[m] = Figure(*mean_ci(values), values)
            over = "training seeds"
        else:
            f = results[members[0].key]["figures"]
            for m in METRICS:
                figures[m] = Figure(*(_number(f[k]) for k in (m, f"{m}_ci_low", f"{m}_ci_high")),
                                    tuple(_number(v) for v in f["per_episode"][m]))
            over = "episodes"
        out.append(Group(controller, observation, lmp, model, seeds, over, figures, tuple(c.key for c in members),
                         standstill_count([results[c.key]["figures"] for c in members])))
    return out


def standstill_count(figures: list[dict[str, Any]]) -> tuple[int, int] | None:
    """Episodes that stood still over :data:`STANDSTILL_S`, and episodes, over the cells' figures (``None``: a
    result without the measure)."""
    longest = [f["per_episode"].get("longest_standstill_s") for f in figures]
    if any(v is None for v in longest):
        return None
    values = [_number(x) for v in longest for x in v]
    return sum(1 for x in values if x > STANDSTILL_S), len(values)


def _fmt(x: float, digits: int = 1) -> str:
    return "-" if x is None or math.isnan(x) else f"{x:.{digits}f}"


def write(root: Path, found: list[Group], meta: dict[str, Any]) -> dict[str, Any]:
    """``summary.csv``, ``summary.json`` and ``summary.md`` under ``root``; returns the JSON's data.

    :param root: the sweep's folder.
    :param found: the groups.
    :param meta: the run's facts (spec file, cells, timings), kept in the JSON and the markdown.
    """
    root = Path(root)
    header = ["controller", "observation", "lmp", "model", "interval_over", "n", "seeds"]
    for m in METRICS:
        header += [m, f"{m}_ci_low", f"{m}_ci_high"]
    header += ["mean_delay_s_values", "standstill_episodes"]
    rows = []
    for g in found:
        row = [g.controller, g.observation, "" if g.lmp is None else f"{g.lmp:g}", g.model, g.over,
               len(g.seeds) if g.seeds else len(g.figures["mean_delay_s"].values), ";".join(map(str, g.seeds))]
        for m in METRICS:
            f = g.figures[m]
            row += [f"{f.mean:.6g}", "" if math.isnan(f.ci_low) else f"{f.ci_low:.6g}",
                    "" if math.isnan(f.ci_high) else f"{f.ci_high:.6g}"]
        row.append(";".join(f"{v:.6g}" for v in g.figures["mean_delay_s"].values))
        row.append("" if g.standstill is None else f"{g.standstill[0]}/{g.standstill[1]}")
        rows.append(row)
    write_csv(root / "summary.csv", header, rows)
    data = {**meta, "groups": [g.to_json() for g in found]}
    write_json(root / "summary.json", data)
    lines = [f"# Sweep summary: {meta.get('spec', '')}", "",
             f"{meta.get('cells', 0)} cells ({meta.get('ran', 0)} run now, {meta.get('skipped', 0)} stored before"
             f"{', ' + str(meta['failed']) + ' failed' if meta.get('failed') else ''}); evaluation on held-out seeds "
             f"{meta.get('eval_seeds', '')}. Learned controllers: mean over training seeds, 95% t-interval over "
             "seeds (each seed's value is its mean over the episodes); rule-based: 95% interval over episodes. "
             f"Episodes standing still: those in which vehicles halted and none crossed a stop bar for over "
             f"{STANDSTILL_S:.0f} s (a deadlocked junction or a starved approach; '-': results from before the "
             "measure).", "",
             "| controller | observation | LMP | model | n | mean delay (s) | 95% CI | per seed / episode | "
             "mean queue (veh) | throughput (veh) | episodes standing still |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in found:
        d, q, t = g.figures["mean_delay_s"], g.figures["mean_queue_veh"], g.figures["throughput_veh"]
        per = ", ".join(_fmt(v) for v in d.values) if g.seeds else f"{len(d.values)} episodes"
        n = f"{len(g.seeds)} seeds" if g.seeds else f"{len(d.values)} ep."
        lines.append(f"| {g.controller} | {g.observation} | {'-' if g.lmp is None else f'{g.lmp:g}'} | {g.model} | {n} "
                     f"| {_fmt(d.mean)} | [{_fmt(d.ci_low)}, {_fmt(d.ci_high)}] | {per} | {_fmt(q.mean, 2)} "
                     f"| {_fmt(t.mean, 0)} | {'-' if g.standstill is None else f'{g.standstill[0]} of {g.standstill[1]}'} |")
    write_text(root / "summary.md", "\n".join(lines) + "\n")
    return data

"""The comparison's goals, measured on its table: issue #10's (PPO and max pressure on counts) and issue #21's (the
best controller against actuated, on the true state and on the probes alone, and every recipe's loss against itself
on the true state), on the scenario the comparison ran."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from train.controllers_study import GOAL_LOSS, GOAL_VS_ACTUATED
from train.report import Table, delay, losses
from train.sweeps.spec import LEARNED


@dataclass(frozen=True)
class Goal:
    """One goal: what it asks, what was measured, and whether it is met (``None``: a reference, not a goal)."""

    goal: str
    measured: str
    met: bool | None


def _ci(g: Any) -> str:
    f = g.figures["mean_delay_s"]
    if math.isnan(f.ci_low):
        return f"{f.mean:.1f} s"
    return f"{f.mean:.1f} s [{f.ci_low:.1f}, {f.ci_high:.1f}]"


def _at_most(gap: float, limit: float) -> bool:
    """``gap <= limit``, a gap on the limit itself counted as met (36 s against 40 s is -10%, whatever the last bit of
    36 / 40 - 1)."""
    return gap <= limit + 1e-9


def _n(g: Any) -> str:
    return f", {len(g.seeds)} seeds" if g.seeds else ""


def goals(table: Table) -> list[Goal]:
    """The goals, measured on ``table``.

    :param table: the comparison's groups.
    """
    out = []
    actuated, ppo_true, mp_true = table.get("actuated"), table.get("ppo", "true"), table.get("max-pressure", "true")
    if actuated and ppo_true:
        gap = delay(ppo_true) / delay(actuated) - 1.0
        out.append(Goal("true counts: PPO at least 10% below SUMO actuated's mean delay (seed mean)",
                        f"{100 * gap:+.1f}% (PPO {_ci(ppo_true)}{_n(ppo_true)}; actuated {_ci(actuated)})",
                        _at_most(gap, -0.10)))
    if actuated and mp_true:
        gap = delay(mp_true) / delay(actuated) - 1.0
        out.append(Goal("true counts: max pressure within 5% of SUMO actuated",
                        f"{100 * gap:+.1f}% (max pressure {_ci(mp_true)}; actuated {_ci(actuated)})", _at_most(gap, 0.05)))
    if ppo_true:
        recipes = [(name, table.get("ppo", obs, 0.3, "paper")) for name, obs in
                   (("trained on the estimates", "estimated"),
                    ("trained on true counts, deployed on the estimates", "true-on-estimated"))]
        recipes = [(name, g) for name, g in recipes if g is not None]
        if recipes:
            name, best = min(recipes, key=lambda r: delay(r[1]))
            gap = delay(best) / delay(ppo_true) - 1.0
            others = "; ".join(f"{n}: {100 * (delay(g) / delay(ppo_true) - 1):+.1f}% ({_ci(g)}{_n(g)})"
                               for n, g in recipes)
            out.append(Goal("LMP 0.3: the better estimated-count PPO recipe within 10% of PPO on true counts "
                            "(seed means)", f"best: {name}, {100 * gap:+.1f}%. {others}; PPO true {_ci(ppo_true)}",
                            _at_most(gap, 0.10)))
    mp03 = table.get("max-pressure", "estimated", 0.3, "paper")
    if mp_true and mp03:
        gap = delay(mp03) / delay(mp_true) - 1.0
        out.append(Goal("LMP 0.3: max pressure on the estimates within 10% of max pressure on true counts",
                        f"{100 * gap:+.1f}% ({_ci(mp03)} vs {_ci(mp_true)})", _at_most(gap, 0.10)))
    out += against_actuated(table)
    fixed, ppo_fixed = table.get("fixed-oracle"), ppo_true
    if fixed and ppo_fixed:
        gain = 1.0 - delay(ppo_fixed) / delay(fixed)
        out.append(Goal("reference: PPO on true counts against fixed time timed on the scenario's demand (oracle)",
                        f"{100 * gain:.1f}% lower delay ({_ci(ppo_fixed)} vs {_ci(fixed)})", None))
    for name, rows in losses(table).items():
        text = ", ".join(f"LMP {lmp:g}: {100 * loss:+.1f}%" for lmp, loss, _lo, _hi in rows)
        out.append(Goal(f"published anchor (Ducrocq and Farhi 2023, a DQN on connected-vehicle detections only: "
                        f"20-40% lost at 10-40% penetration, 50-80% below 10%): {name}", f"delay lost: {text}",
                        None))
    return out


def _label(g: Any) -> str:
    model = f", {g.model}" if g.model != "-" else ""
    return f"{g.controller} ({g.observation}{model})"


def against_actuated(table: Table) -> list[Goal]:
    """Issue 21's goals: the best rule-based controller on the true state and the best controller on the probes
    alone at LMP 0.3 each within 5% of actuated; every recipe at LMP 0.3 and 0.1 losing at most 10% and 25% against
    the same controller on the true state (a policy run on the estimates: against itself on true counts).

    :param table: the comparison's groups.
    """
    out = []
    actuated = table.get("actuated")
    if actuated:
        rule = [g for g in table.groups if g.observation == "true" and g.controller not in LEARNED]
        probe = [g for g in table.groups if g.observation in ("estimated", "true-on-estimated") and g.lmp == 0.3]
        for what, found in (("true state: the best rule-based controller", rule),
                            ("LMP 0.3, probe data only: the best controller", probe)):
            if found:
                best = min(found, key=delay)
                gap = delay(best) / delay(actuated) - 1.0
                out.append(Goal(f"{what} within 5% of SUMO actuated",
                                f"{100 * gap:+.1f}%: {_label(best)} {_ci(best)}{_n(best)}; actuated {_ci(actuated)}",
                                _at_most(gap, GOAL_VS_ACTUATED)))
    for lmp, limit in GOAL_LOSS.items():
        losses_at = []
        for g in table.groups:
            true = table.get(g.controller, "true")
            if g.lmp == lmp and g.observation in ("estimated", "true-on-estimated") and true is not None:
                losses_at.append((delay(g) / delay(true) - 1.0, g))
        if losses_at:
            met = [g for loss, g in losses_at if _at_most(loss, limit)]
            best_loss, best = min(losses_at, key=lambda r: r[0])
            worst_loss, worst = max(losses_at, key=lambda r: r[0])
            out.append(Goal(f"LMP {lmp:g}: every recipe loses at most {100 * limit:.0f}% against the same controller "
                            "on the true state",
                            f"{len(met)} of {len(losses_at)} recipes; least: {_label(best)} {100 * best_loss:+.1f}%, "
                            f"most: {_label(worst)} {100 * worst_loss:+.1f}%", len(met) == len(losses_at)))
    return out

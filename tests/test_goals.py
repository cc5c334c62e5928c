"""train.goals: every goal the comparison measures, met and not met, on tables built here (no run)."""

from __future__ import annotations

import math

import pytest

from train.figures import METRICS
from train.goals import Goal, goals
from train.report import Table
from train.sweeps.summary import Figure, Group

NAN = math.nan


def group(controller: str, delay: float, observation: str = "-", lmp: float | None = None, model: str = "-",
          seeds: tuple[int, ...] = (), ci: tuple[float, float] = (NAN, NAN)) -> Group:
    """A group whose mean delay is ``delay`` (its interval ``ci``), every other metric 1."""
    figures = {m: Figure(1.0, NAN, NAN, (1.0,)) for m in METRICS}
    figures["mean_delay_s"] = Figure(delay, ci[0], ci[1], (delay,) * max(1, len(seeds)))
    return Group(controller, observation, lmp, model, seeds, "training seeds" if seeds else "episodes", figures,
                 ("k",))


def table(*groups: Group) -> Table:
    return Table(tuple(groups), None, ("spec.toml",), 10000, 10, 100000, None)


def only(found: list[Goal], start: str) -> Goal:
    hits = [g for g in found if g.goal.startswith(start)]
    assert len(hits) == 1, [g.goal for g in found]
    return hits[0]


ACTUATED = group("actuated", 40.0, ci=(38.0, 42.0))


@pytest.mark.parametrize("ppo,met", [(35.9, True), (36.0, True), (36.5, False), (44.0, False)])
def test_ppo_on_true_counts_at_least_10_percent_below_actuated(ppo, met):
    g = only(goals(table(ACTUATED, group("ppo", ppo, "true", seeds=(0, 1, 2), ci=(ppo - 1, ppo + 1)))),
             "true counts: PPO")
    assert g.met is met
    assert g.measured == (f"{100 * (ppo / 40 - 1):+.1f}% (PPO {ppo:.1f} s [{ppo - 1:.1f}, {ppo + 1:.1f}], 3 seeds; "
                          "actuated 40.0 s [38.0, 42.0])")


@pytest.mark.parametrize("mp,met", [(39.0, True), (42.0, True), (42.2, False)])
def test_max_pressure_on_true_counts_within_5_percent_of_actuated(mp, met):
    g = only(goals(table(ACTUATED, group("max-pressure", mp, "true"))), "true counts: max pressure")
    assert g.met is met and g.measured.startswith(f"{100 * (mp / 40 - 1):+.1f}% (max pressure {mp:.1f} s; ")


def test_the_better_estimated_count_recipe_is_judged_against_ppo_on_true_counts():
    true = group("ppo", 30.0, "true", seeds=(0, 1))
    trained = group("ppo", 34.0, "estimated", 0.3, "paper", seeds=(0, 1))
    transfer = group("ppo", 32.0, "true-on-estimated", 0.3, "paper", seeds=(0, 1))
    g = only(goals(table(true, trained, transfer)), "LMP 0.3: the better")
    assert g.met is True  # the transfer, +6.7%, is the better one
    assert g.measured.startswith("best: trained on true counts, deployed on the estimates, +6.7%.")
    assert "trained on the estimates: +13.3% (34.0 s, 2 seeds)" in g.measured
    worse = group("ppo", 33.1, "true-on-estimated", 0.3, "paper", seeds=(0, 1))
    assert only(goals(table(true, group("ppo", 40.0, "estimated", 0.3, "paper"), worse)), "LMP 0.3: the better").met \
        is False  # the better is +10.3%
    alone = only(goals(table(true, trained)), "LMP 0.3: the better")  # one recipe: it is the better
    assert alone.met is False and alone.measured.startswith("best: trained on the estimates, +13.3%.")
    other_lmp = group("ppo", 30.0, "estimated", 0.1, "paper", seeds=(0,))
    assert not [x for x in goals(table(true, other_lmp)) if x.goal.startswith("LMP 0.3: the better")]


@pytest.mark.parametrize("est,met", [(32.0, True), (33.0, True), (33.5, False)])
def test_max_pressure_on_the_estimates_within_10_percent_of_max_pressure_on_true_counts(est, met):
    found = goals(table(group("max-pressure", 30.0, "true"), group("max-pressure", est, "estimated", 0.3, "paper")))
    g = only(found, "LMP 0.3: max pressure")
    assert g.met is met and g.measured == f"{100 * (est / 30 - 1):+.1f}% ({est:.1f} s vs 30.0 s)"


def test_references_are_measured_and_never_met_or_not():
    fixed = group("fixed-oracle", 50.0, ci=(48.0, 52.0))
    ppo = group("ppo", 40.0, "true", seeds=(0,))
    rows = [group("ppo", d, "estimated", lmp, "paper", seeds=(0,), ci=(d - 2, d + 2))
            for lmp, d in ((0.1, 60.0), (0.3, 48.0))]
    mp = [group("max-pressure", 45.0, "true"), group("max-pressure", 54.0, "estimated", 0.3, "paper")]
    found = goals(table(fixed, ppo, *rows, *mp))
    ref = only(found, "reference: PPO on true counts against fixed time")
    assert ref.met is None and ref.measured == "20.0% lower delay (40.0 s vs 50.0 s [48.0, 52.0])"
    anchors = [g for g in found if g.goal.startswith("published anchor")]
    assert all(g.met is None for g in anchors)
    assert [g.goal.rsplit(": ", 1)[1] for g in anchors] == ["PPO trained on the estimates", "max pressure"]
    assert anchors[0].measured == "delay lost: LMP 0.1: +50.0%, LMP 0.3: +20.0%"
    assert anchors[1].measured == "delay lost: LMP 0.3: +20.0%"


def test_a_goal_whose_groups_did_not_run_is_left_out():
    assert goals(table()) == []
    assert goals(table(ACTUATED)) == []
    assert [g.goal.split(":")[0] for g in goals(table(group("ppo", 30.0, "true")))] == []
    mp_only = goals(table(group("max-pressure", 45.0, "true"), ACTUATED))
    assert [g.goal for g in mp_only] == ["true counts: max pressure within 5% of SUMO actuated",
                                         "true state: the best rule-based controller within 5% of SUMO actuated"]


@pytest.mark.parametrize("best,met", [(42.0, True), (42.1, False)])
def test_the_best_rule_based_controller_on_the_true_state_is_judged_against_actuated(best, met):
    learned = group("ppo", 30.0, "true", seeds=(0, 1))  # not rule-based: left out however good
    estimated = group("stop-bar-greedy", 20.0, "estimated", 0.3, "trajectory")  # not the true state
    found = goals(table(ACTUATED, learned, estimated, group("max-pressure", 45.0, "true"),
                        group("stop-bar-greedy", best, "true")))
    g = only(found, "true state: the best rule-based controller")
    assert g.met is met and g.measured.startswith(f"{100 * (best / 40 - 1):+.1f}%: stop-bar-greedy (true) {best:.1f} s")


def test_the_best_probe_only_controller_at_lmp_0_3_may_be_any_recipe_on_the_estimates():
    rows = [group("stop-bar-greedy", 43.0, "estimated", 0.3, "trajectory"),
            group("ppo", 41.0, "true-on-estimated", 0.3, "paper", seeds=(0, 1), ci=(40.0, 42.0)),
            group("max-pressure", 30.0, "estimated", 0.1, "paper"),  # another LMP
            group("max-pressure", 20.0, "true")]  # not the probes
    g = only(goals(table(ACTUATED, *rows)), "LMP 0.3, probe data only")
    assert g.met is True
    assert g.measured == ("+2.5%: ppo (true-on-estimated, paper) 41.0 s [40.0, 42.0], 2 seeds; "
                          "actuated 40.0 s [38.0, 42.0]")
    worse = [group("stop-bar-greedy", 42.5, "estimated", 0.3, "trajectory")]
    assert only(goals(table(ACTUATED, *worse)), "LMP 0.3, probe data only").met is False


def test_every_recipe_is_judged_against_itself_on_the_true_state():
    rows = [group("max-pressure", 30.0, "true"), group("max-pressure", 33.0, "estimated", 0.3, "paper"),
            group("ppo", 40.0, "true", seeds=(0,)), group("ppo", 43.0, "true-on-estimated", 0.3, "paper", seeds=(0,)),
            group("fixed-probe", 90.0, "estimated", 0.3, "paper"),  # no true-state counterpart: not a recipe here
            group("max-pressure", 37.5, "estimated", 0.1, "paper")]
    found = goals(table(*rows))
    at03 = only(found, "LMP 0.3: every recipe")
    assert at03.met is True  # +10.0 % counts as within 10 %
    assert at03.measured == ("2 of 2 recipes; least: ppo (true-on-estimated, paper) +7.5%, "
                             "most: max-pressure (estimated, paper) +10.0%")
    at01 = only(found, "LMP 0.1: every recipe")
    assert at01.met is True and at01.measured.startswith("1 of 1 recipes")
    rows.append(group("ppo", 60.0, "estimated", 0.1, "paper", seeds=(0,)))
    at01 = only(goals(table(*rows)), "LMP 0.1: every recipe")
    assert at01.met is False and at01.measured.endswith("most: ppo (estimated, paper) +50.0%")

"""train.report with the stop-bar controllers in the comparison: their rows, their series in the figures (the
trajectory model's estimates) and their losses against themselves on the true state, on a table built here."""

from __future__ import annotations

import dataclasses

from train.report import STOPBAR, Table, losses, markdown_table, plot, write_report
from train.sweeps.spec import load

from test_goals import ACTUATED, group


def stopbar_table() -> Table:
    rows = [ACTUATED, group("max-pressure", 42.0, "true"), group("max-pressure", 50.0, "estimated", 0.3, "paper")]
    for i, c in enumerate(STOPBAR):
        rows += [group(c, 35.0 + i, "true")]
        for lmp in (0.1, 0.3):
            d = (35.0 + i) * (1 + 0.1 / lmp)
            rows.append(group(c, d, "estimated", lmp, "trajectory", ci=(d - 2.0, d + 2.0)))
    spec = load("train/specs/compare-stopbar.toml")
    return Table(tuple(rows), spec.scenario, ("train/specs/compare-stopbar.toml",), 10000, 10, 100000,
                 spec.ppo, ())


def test_each_stop_bar_controller_is_a_recipe_of_its_own_on_the_trajectory_model():
    found = losses(stopbar_table())
    name = "stop-bar greedy (queue and arrivals), trajectory model"
    assert [round(loss, 6) for _lmp, loss, _lo, _hi in found[name]] == [1.0, round(0.1 / 0.3, 6)]
    assert list(found) == ["max pressure"] + [k for k in found if k.endswith("trajectory model")]
    assert len(found) == 1 + len(STOPBAR)


def test_the_report_names_the_stop_bar_controllers_and_draws_them(tmp_path):
    table = stopbar_table()
    lines = markdown_table(table.groups)
    assert any(line.startswith("| probe-actuated (gap-out on the arrivals) | estimated | trajectory | 0.3 |")
               for line in lines)
    paths = plot(tmp_path, table, None)
    assert {p.name for p in paths} >= {"comparison_delay_vs_lmp.png", "comparison_loss_vs_lmp.png"}
    assert all(p.stat().st_size > 10_000 for p in paths)
    write_report(tmp_path / "comparison.md", table, None, {"total": 1.0, "cells_run": 1, "cells_stored": 0},
                 "python -m train.compare", [])
    text = (tmp_path / "comparison.md").read_text()
    assert "The stop-bar controllers (`agents/stopbar.py`" in text
    plain = dataclasses.replace(table, groups=tuple(g for g in table.groups if g.controller not in STOPBAR))
    write_report(tmp_path / "plain.md", plain, None, {"total": 1.0, "cells_run": 1, "cells_stored": 0},
                 "python -m train.compare", [])
    assert "stop-bar controllers" not in (tmp_path / "plain.md").read_text()

"""The controllers' study (train/controllers_study.py): % against actuated, the loss against the true state and the
goals, from a sweep's summary; a folder without one is a one-line error."""

from __future__ import annotations

import json

import pytest

from train.controllers_study import main


def group(controller, observation, lmp, model, delay):
    fig = {"mean": delay, "ci_low": delay - 1, "ci_high": delay + 1, "values": [delay - 1, delay + 1]}
    return {"controller": controller, "observation": observation, "lmp": lmp, "model": model,
            "figures": {"mean_delay_s": fig, "resco_delay_s": {"mean": float("nan")}}, "standstill_episodes": [0, 2]}


def test_the_study_compares_with_actuated_and_the_true_state_and_checks_the_goals(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    groups = [group("actuated", "-", None, "-", 40.0), group("fixed-oracle", "-", None, "-", 30.0),
              group("stop-bar-greedy", "true", None, "-", 41.0),
              group("stop-bar-greedy", "estimated", 0.3, "trajectory", 44.0),
              group("stop-bar-greedy", "estimated", 0.1, "trajectory", 52.0),
              group("max-pressure", "true", None, "-", 45.0), group("max-pressure", "estimated", 0.3, "paper", 50.0)]
    (sweep / "summary.json").write_text(json.dumps({"spec": "s.toml", "groups": groups}))
    out = tmp_path / "study.json"
    assert main([str(sweep), "--out", str(out)]) == 0
    assert "| stop-bar-greedy | estimated | 0.3 | trajectory | 44.0 [43.0, 45.0] | +10.0 % | +7.3 % |" in \
        capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["command"] == f"python -m train.controllers_study {sweep} --out {out}"
    (study,) = data["studies"]
    rows = {(r["controller"], r["observation"], r["lmp"], r["model"]): r for r in study["rows"]}
    assert rows[("max-pressure", "true", None, "-")]["vs_actuated_pct"] == pytest.approx(12.5)
    assert rows[("stop-bar-greedy", "estimated", 0.1, "trajectory")]["loss_vs_true_pct"] == pytest.approx(100 * 11 / 41)
    assert rows[("actuated", "-", None, "-")]["command"] == f"python -m train.sweep s.toml --sequential --out {sweep}"
    goals = study["goals"]
    # fixed-oracle (30 s) reads no counts: the best rule-based controller on the true state is greedy, 2.5 % behind
    assert goals["best_true_within_5pct"] == {"controller": "stop-bar-greedy", "model": "-", "mean_delay_s": 41.0,
                                              "vs_actuated_pct": pytest.approx(2.5), "met": True}
    assert goals["best_lmp0.3_within_5pct"]["met"] is False  # 44 s is 10 % behind
    loss3 = goals["loss_lmp0.3_at_most_10pct"]
    assert loss3["recipes"]["stop-bar-greedy / trajectory"]["met"]  # 7.3 %
    assert not loss3["recipes"]["max-pressure / paper"]["met"] and not loss3["all_met"]  # 11.1 %
    assert not goals["loss_lmp0.1_at_most_25pct"]["all_met"]  # greedy: 26.8 % at LMP 0.1


def test_a_folder_without_a_summary_is_one_line_and_exit_2(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "no sweep summary there" in err[0]


def test_the_by_map_table_has_a_row_per_form_and_a_column_per_map():
    from train.controllers_study import by_map

    def row(controller, delay, stood=0):
        return {"controller": controller, "mean_delay_s": delay, "standstill_episodes": [stood, 1]}

    studies = [{"sweep": "runs/sweeps/controllers-resco-cologne1",
                "rows": [row("max-pressure", 20.24), row('max-pressure:{"max_red_s": 120}', 44.3),
                         row("efficient-pressure", 570.9, stood=1)]},
               {"sweep": "runs/sweeps/controllers-resco-ingolstadt1",
                "rows": [row("max-pressure", 15.3), row("efficient-pressure", 13.3)]}]
    assert by_map(studies) == ["| controller | cologne1 | ingolstadt1 |", "|---|---|---|",
                               "| max-pressure (default) | **20.2** | 15.3 |",
                               '| max-pressure `{"max_red_s": 120}` | 44.3 |  |',
                               "| efficient-pressure (default) | 570.9 (standstill) | **13.3** |"]

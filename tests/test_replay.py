"""train.replay: a recorded probe feed replayed into a model scores as the model did live in the simulation, and the
command's bad inputs are one line and exit 2 before SUMO starts."""

from __future__ import annotations

import pickle

import pytest

from train.replay import main, record, score


@pytest.mark.slow
def test_a_replayed_feed_scores_as_the_live_run(tmp_path):
    from train.accuracy import run_suite

    feeds = tmp_path / "feeds"
    record("tune", 1, feeds, [0.3], ["random-1L-0.5"], 300.0, quick=True)
    (path,) = feeds.glob("*.pkl")
    with open(path, "rb") as f:
        rec = pickle.load(f)
    assert rec["scenario"] == "random-1L-0.5" and rec["lmp"] == 0.3 and len(rec["episodes"]) == 1
    assert rec["episodes"][0]["seed"] < 10000  # a tuning seed
    replayed = {r["model"]: r for r in score(feeds, ["paper", "platoon"], None, None)}
    live = {r["model"]: r for r in run_suite(["paper", "platoon"], [0.3], 1, 300.0, role="tune",
                                             names=["random-1L-0.5"], quick=True)
            if r["level"] == "approach"}
    for model in ("paper", "platoon"):
        for key in ("rrmse_pct", "bias_veh", "calibration_pct"):
            assert replayed[model][key] == pytest.approx(live[model][key], rel=1e-9, abs=1e-9), (model, key)


@pytest.mark.parametrize("argv, message", [
    (["record", "--dir", "D", "--seed", "10000"], "--seed 10000: the held-out seeds (10000 to 19999) are not for tuning"),
    (["record", "--dir", "D", "--role", "report"], "--role report: its scenarios' own seeds are the held-out ones"),
    (["record", "--dir", "D", "--only", "nosuch"], "--only: 'nosuch' is not a tune scenario of the suite"),
    (["record", "--dir", "D", "--lmp", "1.5"], "argument --lmp: must be"),
    (["score", "--dir", "EMPTY"], "no recorded feeds there"),
    (["score", "--dir", "EMPTY", "--set", "estimation.trajectory.streaming.VAR_SCALE"], "must be MODULE.NAME=VALUE"),
    (["score", "--dir", "EMPTY", "--set", "estimation.trajectory.streaming.NO_SUCH=1"], "has no 'NO_SUCH'"),
    (["score", "--dir", "EMPTY", "--set", "estimation.trajectory.streaming.VAR_SCALE=os.system"], "not a Python literal"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    argv = [str(tmp_path / a) if a in ("D", "EMPTY") else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not (tmp_path / "D").exists()  # nothing written

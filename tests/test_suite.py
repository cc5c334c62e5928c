"""The estimation suite: intersections built from code (envs/testbed.py), the suite's scenarios (train/suite.py)
and its runner in train.accuracy, on real SUMO runs of a few simulated minutes."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from envs import testbed as bed
from estimation.checks import InputError
from train.accuracy import main as accuracy_main
from train.accuracy import measure, run_suite, suite_doc_table, suite_goal_lines, suite_goals
from train.suite import REPORT_SEED, SUITE, TUNE_SEED, NetworkProgram, SuiteScenario, scenarios


def test_the_testbed_checks_its_parameters_and_its_demand_gives_the_vc_asked():
    with pytest.raises(InputError, match="lanes"):
        bed.Testbed(lanes=4)
    with pytest.raises(InputError, match="turns"):
        bed.Testbed(turns=(0.5, 0.6, 0.1))
    with pytest.raises(InputError, match="offset_s"):
        bed.Testbed(upstream_signal=True, offset_s=95.0, cycle_s=90.0)
    tb = bed.Testbed(lanes=2, left_lane=True, vc=0.9, cycle_s=90.0)
    assert len(tb.greens()) == 4 and sum(tb.greens()) == pytest.approx(90.0 - 4 * 5.0)
    demand = tb.demand_veh_h()
    # v/c of the plan: each green's critical flow ratio over its share of the cycle, summed
    r, t, left = tb.turns
    y = [demand["N"]["through"] / t * (r + t) / (1800.0 * 2), demand["N"]["left"] / 1800.0,
         demand["E"]["through"] / t * (r + t) / (1800.0 * 2), demand["E"]["left"] / 1800.0]
    assert sum(y) * tb.cycle_s / tb.green_time_s == pytest.approx(0.9)
    assert demand["E"]["through"] == pytest.approx(0.7 * demand["N"]["through"])


def test_the_suite_has_tuning_and_report_scenarios_on_separate_seeds_and_every_kind_of_traffic_the_issue_names():
    tune, report = scenarios("tune"), scenarios("report")
    assert tune and report and len(tune) + len(report) == len(SUITE)
    assert all(s.seed == TUNE_SEED for s in tune) and all(s.seed == REPORT_SEED for s in report)
    beds = [s.testbed for s in SUITE if s.testbed is not None]
    assert {tb.lanes for tb in beds} == {1, 2, 3}
    assert {tb.left_lane for tb in beds} == {True, False}
    assert min(tb.vc for tb in beds) <= 0.5 and max(tb.vc for tb in beds) >= 1.1
    assert len({tb.offset_s for tb in beds if tb.upstream_signal}) >= 3
    assert any(s.observed_m is not None and s.observed_m < s.testbed.approach_m for s in SUITE if s.testbed)
    assert {s.resco for s in report if s.resco} == {"cologne1", "ingolstadt1"}
    with pytest.raises(InputError, match="role"):
        scenarios("train")
    with pytest.raises(InputError, match="not both"):
        SuiteScenario("x", "tune", "x", testbed=bed.Testbed(), resco="cologne1")
    assert NetworkProgram().env_overrides(None) == {"signal_control": "sumo", "sumo_program": "network"}


@pytest.mark.slow
def test_a_testbed_is_built_once_with_its_lanes_turn_lanes_and_coordinated_upstream_signal(tmp_path):
    tb = bed.Testbed(lanes=2, left_lane=True, vc=0.7, cycle_s=90.0, approach_m=150.0, upstream_signal=True, offset_s=20.0)
    files = bed.build_testbed(tb, tmp_path)
    mtime = files.net_file.stat().st_mtime_ns
    assert bed.build_testbed(tb, tmp_path).net_file.stat().st_mtime_ns == mtime  # cached
    net = ET.parse(files.net_file).getroot()
    lanes = {e.get("id"): len(e.findall("lane")) for e in net.findall("edge") if not e.get("id").startswith(":")}
    assert lanes["N2C"] == 3 and lanes["C2S"] == 2
    tls = {t.get("id"): t for t in net.findall("tlLogic")}
    assert set(tls) == {"C", "U_N", "U_E", "U_S", "U_W"}
    for t in tls.values():
        assert sum(float(p.get("duration")) for p in t.findall("phase")) == pytest.approx(90.0, abs=0.01)
    # the left turn leaves from the leftmost lane only
    lefts = {c.get("fromLane") for c in net.findall("connection") if c.get("from") == "N2C" and c.get("to") == "C2E"}
    assert lefts == {"2"}


@pytest.mark.slow
def test_a_tiny_testbed_runs_under_its_own_program_and_every_model_reports_a_variance(tmp_path):
    sc = SuiteScenario("tiny", "tune", "1 lane + left lane, 120 m, platoons", controller="fixed",
                       testbed=bed.Testbed(lanes=1, left_lane=True, vc=0.8, cycle_s=90.0, approach_m=120.0,
                                       upstream_signal=True, offset_s=10.0, turns=(0.2, 0.6, 0.2)))
    for model in ("paper", "improved", "trajectory", "platoon"):
        config = sc.env_config(str(tmp_path), lmp=0.5, estimator={"rho": 0.5, "model": model}, episode_seconds=420.0)
        out = measure(sc.make_controller(), config, 1, TUNE_SEED, 120.0)
        fig = out["approach"]
        assert fig["seconds"] == 4 * 300  # four approaches, every second after the warm-up
        assert fig["mean_true_veh"] > 1.0  # traffic came
        assert 0.0 <= fig["calibration_pct"] <= 100.0 and fig["mean_sd_veh"] > 0.0
        assert math.isfinite(fig["rrmse_pct"])
    queue = measure(sc.make_controller(), sc.env_config(str(tmp_path), lmp=0.5, episode_seconds=420.0,
                                                        observe=("counts", "queue"),
                                                        estimator={"rho": 0.5, "model": "trajectory"}),
                    1, TUNE_SEED, 120.0, quantity="queue")["approach"]
    assert queue["mean_true_veh"] > 0.0 and math.isnan(queue["calibration_pct"])  # the queue has no variance


@pytest.mark.slow
def test_the_suite_runs_by_one_command_and_writes_its_rows_goals_and_command(tmp_path, monkeypatch):
    import train.accuracy as acc

    monkeypatch.setattr(acc, "QUICK_SECONDS", 480.0)
    out = tmp_path / "suite.json"
    assert accuracy_main(["--suite", "--quick", "--role", "tune", "--only", "platoon-1-0", "--lmp", "0.3",
                          "--model", "paper", "trajectory", "--candidate", "trajectory", "--warmup", "200",
                          "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["command"].startswith("python -m train.accuracy --suite --quick")
    rows = [r for r in data["rows"] if r["level"] == "approach"]
    assert {r["model"] for r in rows} == {"paper", "trajectory"}
    assert all(r["scenario"] == "platoon-1-0" and r["role"] == "tune" and r["seeds"] == [500, 500] for r in rows)
    assert all(r["seconds"] == 4 * 280 for r in rows)
    assert data["goals"]["tune"]["candidate"] == "trajectory" and "0.3" in data["goals"]["tune"]["mean_rmse_ratio"]
    assert accuracy_main(["--suite", "--only", "nowhere"]) == 2


def test_the_goals_compare_the_candidate_with_the_paper_scenario_by_scenario():
    def row(name, model, lmp, rrmse, rmse, cal):
        return {"scenario": name, "role": "report", "lmp": lmp, "level": "approach", "model": model,
                "rrmse_pct": rrmse, "rmse_veh": rmse, "calibration_pct": cal}

    rows = [row("a", "paper", 0.1, 40.0, 4.0, 50.0), row("a", "x", 0.1, 30.0, 2.0, 95.0),
            row("b", "paper", 0.1, 20.0, 2.0, 50.0), row("b", "x", 0.1, 21.5, 2.2, 88.0)]
    g = suite_goals(rows, "x")
    assert not g["never_loses"] and g["losses"] == [{"scenario": "b", "lmp": 0.1, "rrmse_pct": 21.5,
                                                     "reference_rrmse_pct": 20.0}]
    assert g["mean_rmse_ratio"]["0.1"] == pytest.approx(4.2 / 6.0) and g["rmse_ratio_met"] == {"0.1": True}
    assert not g["calibration_met"] and g["calibration_off"][0]["scenario"] == "b"
    assert run_suite  # the runner is importable without starting SUMO
    # the doc's tables from the same rows: the lowest RRMSE in bold, the band's share in parentheses, the goals
    for r in rows:
        r.update(mean_true_veh=10.0, seeds=[REPORT_SEED, REPORT_SEED + 4])
    table = suite_doc_table(rows, "report").splitlines()
    assert table[0] == "| scenario | LMP | mean true | paper | x |"
    assert table[2] == "| a | 0.1 | 10.0 | 40.0 (50) | **30.0** (95) |"
    assert table[3] == "| b | 0.1 | 10.0 | **20.0** (50) | 21.5 (88) |"
    goals = suite_goal_lines({"goals": {"report": g}, "rows": rows}).splitlines()
    assert goals[2] == "| RRMSE at most the paper's + 1 point on every scenario and LMP | 1 of 2; b at LMP 0.1: 21.5 % " \
                       "against 20.0 % | no |"
    assert goals[3] == "| mean RMSE at most 0.75x the paper's at LMP 0.1 | 0.70 | yes |"
    assert goals[4].startswith("| 95 % band holds the truth 90 to 97 % of the seconds on every scenario | 1 of 2 ")


@pytest.mark.slow
def test_the_env_info_carries_each_estimate_s_variance(tmp_path):
    from envs.intersection import ProbeCountIntersectionEnv

    sc = SuiteScenario("tiny", "tune", "1 lane + left lane, 120 m", testbed=bed.Testbed(
        lanes=1, left_lane=True, vc=0.8, cycle_s=90.0, approach_m=120.0, turns=(0.2, 0.6, 0.2)))
    for model in ("paper", "trajectory"):
        env = ProbeCountIntersectionEnv(sc.env_config(str(tmp_path), lmp=0.3, episode_seconds=300.0,
                                                      estimator={"rho": 0.3, "model": model}))
        try:
            _, info = env.reset(seed=TUNE_SEED)
            for _ in range(20):
                _, _, _, _, info = env.step(0)
            var, lane_var = info["estimated_count_var"], info["estimated_lane_count_var"]
            assert var.shape == info["estimated_counts"].shape and lane_var.shape == info["estimated_lane_counts"].shape
            assert np.all(np.isfinite(var)) and np.all(var > 0.0)
            assert var.sum() == pytest.approx(lane_var.sum())  # an approach's: the sum of its groups'
            assert lane_var.tolist() == env.unwrapped.junction.unit_variances().tolist()
        finally:
            env.close()


@pytest.mark.slow
def test_every_model_in_one_simulation_scores_as_each_alone(tmp_path):
    from train.accuracy import accuracy

    sc = SuiteScenario("tiny", "tune", "1 lane + left lane, 120 m, platoons", controller="fixed",
                       testbed=bed.Testbed(lanes=1, left_lane=True, vc=0.8, cycle_s=90.0, approach_m=120.0,
                                           upstream_signal=True, offset_s=10.0, turns=(0.2, 0.6, 0.2)))
    base = sc.env_config(str(tmp_path), lmp=0.3, episode_seconds=360.0)
    models = ["paper", "improved", "trajectory", "platoon"]
    together = accuracy(sc.make_controller(), base, [0.3], models, 1, TUNE_SEED, 60.0, together_ok=True)
    alone = accuracy(sc.make_controller(), base, [0.3], models, 1, TUNE_SEED, 60.0)
    assert len(together) == len(alone) == 2 * len(models)  # approach and lane group, per model
    for a, b in zip(together, alone):
        assert (a["model"], a["level"]) == (b["model"], b["level"])
        for key in ("rmse_veh", "bias_veh", "mean_true_veh", "calibration_pct", "mean_sd_veh"):
            assert a[key] == pytest.approx(b[key], rel=1e-12, abs=1e-12), (a["model"], key)
    assert len({round(r["rmse_veh"], 9) for r in together}) > 2  # the models differ

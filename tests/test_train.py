"""Training, evaluation and the comparison: deterministic evaluation on shared seeds, confidence
intervals, a short PPO run that trains, saves, loads and evaluates, resume and Ctrl-C, the
comparison end to end, and bad arguments (one line on stderr, exit 2, nothing written)."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from envs.config import EnvConfig
from estimation.checks import InputError
from train.config import SEED_SPACE, PPOConfig, training_seed
from train.rollouts import evaluate
from train.stats import mean_ci, t_quantile

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
SHORT = {"episode_seconds": 300.0}
TINY_PPO = ["--timesteps", "128", "--n-steps", "64", "--batch-size", "64", "--n-epochs", "2",
            "--episode-seconds", "300", "--no-progress"]


def finish(proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
    """Wait for a process started in its own session; if it hangs, fail with its group's stacks (:func:`hung`)."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        hung(proc, f"hung for {timeout} s")


def hung(proc: subprocess.Popen, what: str) -> None:
    """Make every Python process of ``proc``'s group print its stack (started with PYTHONFAULTHANDLER=1, they
    dump it on SIGABRT), kill the group and fail with those stacks."""
    os.killpg(proc.pid, signal.SIGCONT)  # in case it was stopped
    os.killpg(proc.pid, signal.SIGABRT)
    time.sleep(2)
    os.killpg(proc.pid, signal.SIGKILL)
    _out, err = proc.communicate()
    pytest.fail(f"{' '.join(map(str, proc.args[:3]))} {what}; its stacks:\n{err[-6000:]}")


FAULTHANDLER_ENV = {**os.environ, "PYTHONFAULTHANDLER": "1"}


def run_cli(*args: str, timeout: float = 300, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([PY, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout, **kwargs)


# -- statistics --------------------------------------------------------------------------------------
def test_t_quantiles_match_the_table_and_the_interval_is_mean_plus_minus_t_s_over_root_n():
    # two-sided 95% critical values from any t table
    for df, value in ((1, 12.706), (4, 2.776), (9, 2.262), (30, 2.042)):
        assert t_quantile(0.975, df) == pytest.approx(value, abs=1e-3)
    xs = [3.0, 5.0, 4.0, 8.0, 6.0]
    m, lo, hi = mean_ci(xs)
    half = t_quantile(0.975, 4) * statistics.stdev(xs) / math.sqrt(5)
    assert m == pytest.approx(5.2) and lo == pytest.approx(m - half) and hi == pytest.approx(m + half)
    assert math.isnan(mean_ci([1.0])[1])  # one episode: no interval


# -- evaluation ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_evaluation_is_deterministic_and_every_controller_meets_the_same_traffic(tmp_path):
    kwargs = EnvConfig(**SHORT, cache_dir=str(tmp_path))
    a = evaluate("max-pressure", kwargs, episodes=2, seed=40)
    b = evaluate("max-pressure", kwargs, episodes=2, seed=40)
    assert a == b
    other = evaluate("max-pressure", kwargs, episodes=2, seed=41)
    assert other["per_episode"]["mean_delay_s"] != a["per_episode"]["mean_delay_s"]
    fixed = evaluate("fixed", kwargs, episodes=2, seed=40)
    due = [c + u for c, u in zip(a["per_episode"]["completed_trips"], a["per_episode"]["unfinished_veh"])]
    assert due == [c + u for c, u in zip(fixed["per_episode"]["completed_trips"], fixed["per_episode"]["unfinished_veh"])]
    assert fixed["per_episode"]["mean_delay_s"] != a["per_episode"]["mean_delay_s"]
    for r in (a, fixed):
        assert r["mean_delay_s_ci_low"] <= r["mean_delay_s"] <= r["mean_delay_s_ci_high"]
        assert r["mean_delay_s"] > 0 and r["episodes"] == 2 and r["seeds"] == [40, 41]


@pytest.mark.slow
def test_evaluate_cli_json_has_the_documented_keys_and_matches_the_library(tmp_path):
    proc = run_cli("-m", "train.evaluate", "--controller", "actuated", "--episodes", "2", "--seed", "3",
                   "--episode-seconds", "300", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for key in ("mean_delay_s", "mean_travel_time_s", "mean_queue_veh", "throughput_veh", "unfinished_veh"):
        assert isinstance(out[key], float) and out[f"{key}_ci_low"] <= out[key] <= out[f"{key}_ci_high"]
    assert out["episodes"] == 2
    again = evaluate("actuated", EnvConfig(observation="estimated", lmp=0.3, **SHORT), episodes=2, seed=3)
    assert EnvConfig.from_dict(out["env"]) == EnvConfig(observation="estimated", lmp=0.3, **SHORT)
    assert out["per_episode"]["mean_delay_s"] == again["per_episode"]["mean_delay_s"]


# -- PPO ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_short_ppo_run_trains_saves_loads_evaluates_and_resumes_the_step_count(tmp_path):
    out = tmp_path / "run"
    proc = run_cli("train/ppo.py", "--observation", "true", "--n-envs", "2", "--out", str(out), "--seed", "3",
                   "--eval-episodes", "2", "--checkpoint-every", "64", *TINY_PPO)
    assert proc.returncode == 0, proc.stderr
    for name in ("model.zip", "config.json", "eval.json", "checkpoints/latest.json"):
        assert (out / name).is_file(), name
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    config = json.loads((out / "config.json").read_text())
    assert config["ppo"]["timesteps"] == 128 and config["ppo"]["env"]["observation"] == "true"
    saved = PPOConfig.from_json(config["ppo"])
    assert saved.env.observation == "true" and saved.env.episode_seconds == 300.0
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())
    assert latest["steps"] == 128
    # the saved model loads and evaluates to exactly what the run reported
    report = json.loads((out / "eval.json").read_text())
    again = evaluate(f"ppo:{out}", saved.env, episodes=2, seed=saved.eval_seed)
    assert again["per_episode"]["mean_delay_s"] == report["ppo"]["per_episode"]["mean_delay_s"]
    assert report["fixed"]["episodes"] == 2
    # the training environments reset with seeds no evaluation ever uses
    first_seeds = json.loads((out / "summary.json").read_text())["reset_seeds"]
    assert len(first_seeds) == 2 and min(first_seeds) >= SEED_SPACE
    # resume continues the step count
    proc = run_cli("-m", "train.ppo", "--resume", str(out), "--timesteps", "256")
    assert proc.returncode == 0, proc.stderr
    assert "resuming from" in proc.stdout and "at step 128" in proc.stdout
    from stable_baselines3 import PPO

    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == 256
    assert json.loads((out / "checkpoints" / "latest.json").read_text())["steps"] == 256
    assert json.loads((out / "config.json").read_text())["ppo"]["timesteps"] == 256
    resumed_seeds = json.loads((out / "summary.json").read_text())["reset_seeds"]
    assert min(resumed_seeds) >= SEED_SPACE and not set(resumed_seeds) & set(first_seeds)  # new traffic


def test_training_seeds_are_disjoint_from_evaluation_seeds_by_construction():
    seen = set()
    for seed in (0, 3, 9_999, 10_000, SEED_SPACE - 1):
        for steps in (0, 128, 10_000, 10_000 + 1, 80_000):  # fresh and resumed runs
            first = training_seed(seed, steps)
            assert SEED_SPACE <= first < 2**64 - 64  # and worker i's first + i too
            seen.add(first)
    assert len(seen) == 25
    from estimation.checks import InputError

    for bad in (SEED_SPACE, SEED_SPACE - 2, -1):  # an evaluation seed range reaching 2^32 (5 episodes), or < 0
        with pytest.raises(InputError, match="eval_seed"):
            PPOConfig(eval_seed=bad)


@pytest.mark.slow
def test_ctrl_c_saves_a_checkpoint_and_the_run_resumes_from_it(tmp_path):
    out = tmp_path / "run"
    args = [PY, "train/ppo.py", "--observation", "estimated", "--n-envs", "2", "--out", str(out),
            "--timesteps", "100000", "--n-steps", "64", "--batch-size", "64", "--n-epochs", "1",
            "--checkpoint-every", "100000", "--episode-seconds", "300", "--no-progress", "--eval-episodes", "0"]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=FAULTHANDLER_ENV)
    # a few updates in: the TensorBoard file grows with each logged update (a fixed sleep raced on a loaded
    # machine); the state only moves on from there, so a Ctrl-C sent late still meets it
    tb = out / "tb"
    wait_for(lambda: sum(f.stat().st_size for f in tb.rglob("events.out.tfevents.*")) >= 2000, proc,
             "a few training updates logged to TensorBoard")
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    stdout, stderr = finish(proc, 120)
    assert proc.returncode == 130, stderr
    assert "interrupted at step" in stdout and "--resume" in stderr
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())
    assert 0 < latest["steps"] < 100000
    proc = run_cli("train/ppo.py", "--resume", str(out), "--timesteps", str(latest["steps"] + 128))
    assert proc.returncode == 0, proc.stderr
    assert f"at step {latest['steps']}" in proc.stdout
    # Ctrl-C while the SUMO workers start: a clean exit too, nothing to save yet. It is sent while the
    # forkserver's interpreter starts (a Ctrl-C there once killed it in its site import): the group is frozen
    # (SIGSTOP) when the forkserver is first seen, the state is read off /proc, and the Ctrl-C is queued
    # before the group runs on (SIGCONT), so that it lands in the state the test saw.
    early = subprocess.Popen([*args[:7], str(tmp_path / "early"), *args[8:]], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True, env=FAULTHANDLER_ENV)
    assert early.stdout.readline().startswith("PPO on")  # printed just before the workers start
    server = wait_for(lambda: forkserver_of(early.pid), early, "the forkserver started", poll_s=0.001)
    os.killpg(early.pid, signal.SIGSTOP)
    try:
        wait_for(lambda: all(stopped(p) for p in (early.pid, server)), early, "the process group stopped")
        # the main process blocks SIGINT while its workers start (train.vec), and the forkserver has not yet
        # set it to be ignored (multiprocessing.forkserver.main does once its imports are done)
        assert signal_mask(early.pid, "SigBlk") & SIGINT_BIT, "the main process was past starting its workers"
        assert not signal_mask(server, "SigIgn") & SIGINT_BIT, "the forkserver was past starting"
    except BaseException:
        os.killpg(early.pid, signal.SIGKILL)
        early.communicate()
        raise
    os.killpg(early.pid, signal.SIGINT)  # pending until the group runs on, in the state just read
    os.killpg(early.pid, signal.SIGCONT)
    _out, err = finish(early, 120)
    assert early.returncode == 130 and "Traceback" not in err and "Fatal" not in err, err
    assert "nothing to resume" in err


SIGINT_BIT = 1 << (signal.SIGINT - 1)


def wait_for(state, proc: subprocess.Popen, what: str, timeout: float = 300, poll_s: float = 0.2):
    """Poll ``state()`` until it is true and return it; fail if ``proc`` ends or ``timeout`` passes first."""
    deadline = time.monotonic() + timeout
    while True:
        found = state()
        if found:
            return found
        if proc.poll() is not None:
            pytest.fail(f"the run ended (exit status {proc.returncode}) before {what}: {proc.stderr.read()[-3000:]}")
        if time.monotonic() > deadline:
            hung(proc, f"reached no state of {what} in {timeout} s")
        time.sleep(poll_s)


def forkserver_of(pid: int) -> int | None:
    """The pid of multiprocessing's forkserver among the children of process ``pid`` (Linux: reads /proc)."""
    try:
        children = [int(c) for t in os.listdir(f"/proc/{pid}/task")
                    for c in Path(f"/proc/{pid}/task/{t}/children").read_text().split()]
    except OSError:  # the process or a thread has ended
        return None
    for child in children:
        try:
            if b"forkserver" in Path(f"/proc/{child}/cmdline").read_bytes():
                return child
        except OSError:
            continue
    return None


def proc_status(pid: int) -> dict[str, str]:
    """The fields of /proc/PID/status (its main thread's)."""
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    return {k: v.strip() for k, _, v in (line.partition(":") for line in lines)}


def stopped(pid: int) -> bool:
    return proc_status(pid)["State"].startswith("T")


def signal_mask(pid: int, field: str) -> int:
    """A signal set of /proc/PID/status (``SigBlk``, ``SigIgn``, ...) as an int: bit n - 1 is signal n."""
    return int(proc_status(pid)[field], 16)


# -- the comparison ----------------------------------------------------------------------------------
@pytest.mark.slow
def test_comparison_runs_end_to_end_through_sweeps_and_reuses_its_exported_policies(tmp_path):
    out, sweeps, lib = tmp_path / "results", tmp_path / "sweeps", tmp_path / "models"
    args = ["-m", "train.compare", "--quick", "--timesteps", "128", "--episodes", "2", "--episode-seconds", "300",
            "--lmps", "0.3,0.9", "--out", str(out), "--policies", str(lib), "--sequential"]
    proc = run_cli(*args, "--sweeps", str(sweeps), "--export-policies", timeout=600)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader((out / "comparison.csv").open()))
    labels = {(r["controller"], r["observation"], r["estimator"], r["lmp"]) for r in rows}
    expected = {("fixed-oracle", "-", "-", ""), ("actuated", "-", "-", ""), ("max-pressure", "true", "-", ""),
                ("ppo", "true", "-", "")}
    for lmp in ("0.3", "0.9"):
        expected |= {("max-pressure", "estimated", "paper", lmp), ("ppo", "estimated", "paper", lmp),
                     ("ppo", "true-on-estimated", "paper", lmp)}
    assert labels == expected
    for r in rows:
        if r["mean_delay_s_ci_low"]:
            assert float(r["mean_delay_s_ci_low"]) <= float(r["mean_delay_s"]) <= float(r["mean_delay_s_ci_high"])
        assert r["n"] == ("1" if r["controller"] == "ppo" else "2")  # one training seed; rule-based: 2 episodes
    report = (out / "comparison.md").read_text()
    assert report.count("\n| ") >= len(rows) + 2 and "## Goals, measured" in report
    assert "LMP 0.3: the better estimated-count PPO recipe" in report
    for fig in ("comparison_delay_vs_lmp.png", "comparison_loss_vs_lmp.png", "comparison_counts.png"):
        assert (out / "figures" / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    names = sorted(p.name for p in lib.iterdir())
    assert names == ["ppo-estimated-lmp0.3-seed0", "ppo-estimated-lmp0.9-seed0", "ppo-true-seed0"]
    assert all((lib / n / "model.zip").is_file() and (lib / n / "config.json").is_file() for n in names)
    # a new sweep folder with the same library trains nothing, and gives the same table
    again = run_cli(*args, "--sweeps", str(tmp_path / "sweeps2"), timeout=600)
    assert again.returncode == 0, again.stderr
    results = [json.loads(p.read_text()) for p in (tmp_path / "sweeps2").glob("*/cells/*/result.json")]
    trained = [r for r in results if r["training"] is not None]
    assert len(trained) == 3 and all(r["training"]["reused"] for r in trained)
    assert list(csv.DictReader((out / "comparison.csv").open())) == rows


# -- bad arguments -----------------------------------------------------------------------------------
BAD = [
    ("train/evaluate.py", ["--controller", "webster"], "controller"),
    ("train/evaluate.py", ["--controller", "fixed", "--lmp", "1.5"], "--lmp"),
    ("train/evaluate.py", ["--controller", "fixed", "--episodes", "0"], "--episodes"),
    ("train/evaluate.py", ["--controller", "fixed", "--observation", "perfect"], "--observation"),
    ("train/evaluate.py", ["--controller", "ppo:/no/such/model.zip"], "no such model"),
    ("train/evaluate.py", ["--controller", "max-pressure", "--greens", "30,10"], "--greens"),
    ("train/evaluate.py", ["--controller", "fixed", "--net-file", "/no/such.net.xml", "--route-file", "/no/r.xml"],
     "net_file"),
    ("train/evaluate.py", ["--controller", "fixed", "--delta-time", "-5"], "--delta-time"),
    ("train/evaluate.py", ["--controller", "fixed", "--seed", str(2**32 - 2), "--episodes", "5"], "--seed"),
    ("-m train.evaluate", ["--controller", "fixed", "--model", "kalman"], "--model"),
    ("train/ppo.py", ["--observation", "perfect"], "--observation"),
    ("train/ppo.py", ["--n-envs", "0"], "--n-envs"),
    ("train/ppo.py", ["--n-steps", "100", "--batch-size", "64"], "batch_size"),
    ("train/ppo.py", ["--resume", "/no/such/run"], "--resume"),
    ("train/ppo.py", ["--timesteps", "ten"], "--timesteps"),
    ("-m train.ppo", ["--eval-seed", str(2**32)], "--eval-seed"),
    ("-m train.ppo", ["--seed", str(2**32)], "--seed"),
    ("-m train.ppo", ["--tls-ids", "J0"], "--tls-ids: only with --network"),
    ("-m train.ppo", ["--network", "--tls-id", "J0"], "--tls-id: with --network give --tls-ids"),
    ("-m train.accuracy", ["--warmup", "400", "--episode-seconds", "300"], "--warmup"),
    ("-m train.accuracy", ["--figure", "accuracy.txt"], "--figure"),
    ("-m train.compare", ["--lmps", "0.3,1.5"], "--lmps"),
    ("-m train.compare", ["--spec", "/no/such/spec.toml"], "--spec"),
    ("-m train.compare", ["--quick", "--spec", "train/specs/demo.toml"], "--quick"),
    ("-m train.compare", ["--episodes", "0"], "--episodes"),
    ("-m train.compare", ["--bogus"], "unrecognized"),
    ("train/trace.py", ["--controller", "webster"], "controller"),
    ("train/trace.py", ["--controller", "actuated", "--approach", "4", "--episode-seconds", "30"], "--approach"),
    ("-m train.trace", ["--controller", "actuated", "--granularity", "lane"], "--granularity"),
    ("-m train.accuracy", ["--granularity", "lanes"], "--granularity"),
    ("-m train.headways", ["--seed", "-3"], "--seed"),
    ("-m train.evaluate", ["--controller", "fixed", "--approach-length", "0"], "--approach-length"),
    ("-m train.evaluate", ["--controller", "fixed", "--sumocfg", "/no/such.sumocfg"], "sumocfg"),
]


@pytest.mark.parametrize("script,args,word", BAD, ids=[f"{s.split('/')[-1].split('.')[-1]}:{' '.join(a)}" for s, a, _ in BAD])
def test_bad_arguments_exit_2_with_one_line_and_write_nothing(tmp_path, script, args, word):
    out = tmp_path / "out"
    extra = ["--out", str(out)] if not any(c in script for c in ("evaluate", "trace", "accuracy")) \
        and "--resume" not in args else []
    proc = run_cli(*script.split(), *args, *extra, timeout=120)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and word in lines[0], proc.stderr
    assert not out.exists()


def test_a_closed_output_pipe_ends_a_command_quietly():
    # as `... --list | head -1` once printed a BrokenPipeError traceback: here the reader is gone before the first write
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([PY, "-m", "train.sweep", "train/specs/quick.toml", "--list"], cwd=ROOT, stdout=write,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 141 and proc.stderr == "", proc.stderr


def test_resume_refuses_other_options_and_out_refuses_an_existing_run(tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "latest.json").write_text(json.dumps({"steps": 1, "model": "ckpt_1.zip"}))
    (run / "config.json").write_text(json.dumps({"ppo": {"env": {}}}))
    proc = run_cli("train/ppo.py", "--resume", str(run), "--lmp", "0.5")
    assert proc.returncode == 2 and "only --timesteps" in proc.stderr and proc.stdout == ""
    proc = run_cli("train/ppo.py", "--out", str(run))
    assert proc.returncode == 2 and "already there" in proc.stderr and proc.stdout == ""


@pytest.mark.slow
def test_trace_lists_every_estimation_instant_of_the_approach_next_to_the_truth():
    proc = run_cli("train/trace.py", "--controller", "actuated", "--lmp", "0.9", "--approach", "2",
                   "--episode-seconds", "600", "--seed", "3", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    rows = result["rows"]
    assert result["approach"] == 2 and len(rows) > 10
    times = [r["time_s"] for r in rows]
    assert all(b > a for a, b in zip(times, times[1:]))
    assert all(r["interval_s"] == pytest.approx(b - a) for r, a, b in zip(rows[1:], times, times[1:]))
    assert all(r["probe_departures"] >= 5 for r in rows)  # variable interval: n = 5 probe exits (ties add)
    # the paper's state equation links the rows: prior_k = posterior_{k-1} + (A - Dp) / max(rho, rho_min)
    previous = [5.0] + [r["posterior"] for r in rows[:-1]]  # N+(0) = 5
    for r, before in zip(rows, previous):
        assert r["prior"] == pytest.approx(before + (r["probe_arrivals"] - r["probe_departures"]) / 0.9)
    truth = [r["true_count"] for r in rows if r["true_count"] is not None]
    assert len(truth) >= len(rows) - 1 and all(t >= 0 and t == int(t) for t in truth) and max(truth) > 0


def test_out_of_order_share_counts_overtaking_exits_and_not_ties():
    from train.trace import out_of_order_share

    assert out_of_order_share([]) is None
    assert out_of_order_share([(10.0, 1.0), (12.0, 2.0), (14.0, 3.0)]) == 0.0
    assert out_of_order_share([(10.0, 2.0), (12.0, 1.0), (14.0, 3.0), (16.0, 2.5)]) == 0.5
    assert out_of_order_share([(10.0, 2.0), (10.0, 1.0)]) == 0.0  # same second: no order between them


@pytest.mark.slow
def test_accuracy_scores_the_estimate_every_second_as_the_env_reports_it(tmp_path):
    from train.accuracy import measure

    config = EnvConfig(episode_seconds=600.0, lmp=0.3, cache_dir=str(tmp_path))
    result = measure("actuated", config, episodes=1, seed=3, warmup_s=300.0)
    got, got_lane = result["approach"], result["lane"]
    # the same episode stepped one second at a time: what a controller deciding every second would read
    import gymnasium as gym

    import envs

    env = gym.make(envs.ENV_ID, config=config, delta_time=1.0, signal_control="sumo", sumo_program="actuated")
    env.reset(seed=3)
    errors, truth, lane_errors = [], [], []
    for _ in range(600):
        *_, info = env.step(0)
        if info["sim_time"] > 300.0:
            errors += (info["estimated_counts"] - info["true_counts"]).tolist()
            truth += info["true_counts"].tolist()
            lane_errors += (info["estimated_lane_counts"] - info["true_lane_counts"]).tolist()
    env.close()
    assert got_lane["seconds"] == len(lane_errors) == 300 * 8
    assert got_lane["rmse_veh"] == pytest.approx(math.sqrt(sum(e * e for e in lane_errors) / len(lane_errors)))
    rmse = math.sqrt(sum(e * e for e in errors) / len(errors))
    assert got["seconds"] == len(errors) == 300 * 4
    assert got["rmse_veh"] == pytest.approx(rmse) and got["bias_veh"] == pytest.approx(sum(errors) / len(errors))
    assert got["rrmse_pct"] == pytest.approx(100 * rmse / (sum(truth) / len(truth)))


@pytest.mark.slow
def test_accuracy_command_rows_and_figure(tmp_path):
    fig = tmp_path / "acc.png"
    proc = run_cli("-m", "train.accuracy", "--lmp", "0.1", "0.9", "--model", "paper", "--episodes", "1",
                   "--episode-seconds", "900", "--figure", str(fig), "--json")
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)
    assert [(r["model"], r["lmp"], r["level"]) for r in rows] == [("paper", 0.1, "approach"), ("paper", 0.1, "lane"),
                                                                  ("paper", 0.9, "approach"), ("paper", 0.9, "lane")]
    assert rows[2]["rrmse_pct"] < rows[0]["rrmse_pct"] and rows[0]["mean_true_veh"] == rows[2]["mean_true_veh"] > 0
    assert rows[1]["mean_true_veh"] == pytest.approx(rows[0]["mean_true_veh"] / 2)  # two lane groups an approach
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = run_cli("-m", "train.accuracy", "--lmp", "1.5")
    assert bad.returncode == 2 and bad.stderr == "error: argument --lmp: must be a number in (0, 1], got '1.5'\n"
    assert bad.stdout == ""


def test_configs_round_trip_through_json_as_training_runs_save_them():
    """What config.json keeps reads back to the same typed configuration (the fast loop's check)."""
    import json as json_

    from envs.config import EnvConfig
    from estimation.config import FilterConfig
    from train.config import PPOConfig

    env = EnvConfig(observation="true", lmp=0.6, episode_seconds=900.0, sumo_options=("--step-log", "false"),
                    estimator=FilterConfig(rho=0.6, model="improved", interval=30.0, features=("fifo", "clip")))
    cfg = PPOConfig(env=env, timesteps=4096, seed=7, net_arch=(32, 16), eval_seed=20_000)
    again = PPOConfig.from_json(json_.loads(json_.dumps(cfg.to_json())))
    assert again == cfg and again.env.estimator == env.estimator and isinstance(again.net_arch, tuple)
    assert EnvConfig.from_dict(json_.loads(json_.dumps(EnvConfig().to_dict()))) == EnvConfig()
    with pytest.raises(ValueError, match="unknown environment argument 'lmpp'"):
        EnvConfig.from_dict({"lmpp": 0.3})
    with pytest.raises(ValueError, match="unknown PPO setting"):
        PPOConfig.from_json({"timestep": 5})


@pytest.mark.slow
def test_the_accuracy_bound_is_given_each_lane_groups_demand_and_refuses_an_unknown_one(tmp_path, byo):
    from train.accuracy import BOUND, TrueRateFactory, accuracy

    config = EnvConfig(episode_seconds=900.0, lmp=0.1, cache_dir=str(tmp_path))
    factory = TrueRateFactory(config)
    north_through, north_left = factory.layout.lane_groups[:2]
    first, second = factory.periods
    rate = factory.rate(north_through)
    assert rate(first["begin"], 0) == pytest.approx(sum(first["demand"]["N2C"][m] for m in ("right", "through")) / 3600)
    assert factory.rate(north_left)(second["begin"] + 1, 0) == pytest.approx(second["demand"]["N2C"]["left"] / 3600)
    rows = accuracy("actuated", config, [0.1], ["trajectory", BOUND], episodes=1, seed=4, warmup_s=300.0)
    by = {(r["model"], r["level"]): r for r in rows}
    # the true rate can only help: the vehicles behind the last probe are what the learned rate misses
    assert by[(BOUND, "approach")]["rmse_veh"] < by[("trajectory", "approach")]["rmse_veh"]
    with pytest.raises(InputError, match="--bound: needs the default scenario"):
        TrueRateFactory(EnvConfig(net_file=byo["net_file"], route_file=byo["route_file"], cache_dir=str(tmp_path)))


@pytest.mark.slow
def test_greens_reads_a_fixed_plans_greens_back(capsys):
    from train.greens import main as greens_main

    argv = ["--controller", "fixed", "--greens", "20,10,25,10", "--observation", "true", "--episodes", "2",
            "--seed", "20000", "--episode-seconds", "600", "--json"]
    assert greens_main(argv) == 0
    greens = json.loads(capsys.readouterr().out)["greens"]
    # greens 1-3 are whole in every cycle; green 0 opens the episode and the end may cut it
    assert [round(g["mean_green_s"], 6) for g in greens[1:]] == [10.0, 25.0, 10.0]
    cycle = 20 + 10 + 25 + 10 + 4 * 5  # the greens and a 5 s yellow and all-red after each
    assert greens[1]["shown_per_h"] == pytest.approx(3600 / cycle, abs=6)
    assert greens[0]["mean_green_s"] <= 20.0 + 1e-9
    green_share = sum(g["share"] for g in greens)
    assert 0.7 < green_share < 1.0  # the rest is yellow and all-red
    assert greens_main(argv[:4] + ["--controller", "actuated", "--network"]) == 2
    assert "--network" in capsys.readouterr().err

"""Sweeps (train.sweep): the spec's checks, and real sweeps on real Ray (embedded, and a head started here)
giving the same numbers as the same cells run one by one, resuming from the store, and surviving a killed worker."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from train.sweep import main

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

TINY = """
[sweep]
controllers = ["max-pressure", "ppo"]
observations = ["true-on-estimated"]
lmps = [{lmps}]
models = ["paper"]
train_seeds = [0]
timesteps = 60
eval_episodes = 1
eval_seed = 10000

[scenario]
episode_seconds = 120

[ppo]
n_envs = 1
n_steps = 60
batch_size = 30
n_epochs = 1
"""


def write_spec(folder: Path, text: str, name: str = "spec.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text)
    return path


GOOD = {"sweep": 'controllers = ["fixed"]', "scenario": "", "ppo": ""}


def spec_text(sweep: str = GOOD["sweep"], scenario: str = "", ppo: str = "", extra: str = "") -> str:
    return f"[sweep]\n{sweep}\n[scenario]\n{scenario}\n[ppo]\n{ppo}\n{extra}"


BAD_SPECS = [
    (spec_text(sweep='controllers = ["fixed"]\nlmp = [0.3]'), "[sweep] lmp"),
    (spec_text(sweep='controllers = ["webster2"]'), "[sweep] controllers"),
    (spec_text(sweep='controllers = []'), "[sweep] controllers"),
    (spec_text(sweep='controllers = "ppo"'), "[sweep] controllers"),
    (spec_text(sweep='controllers = ["ppo"]\nobservations = ["perfect"]'), "[sweep] observations"),
    (spec_text(sweep='controllers = ["ppo"]\nlmps = [0.3, 1.5]'), "[sweep] lmps"),
    (spec_text(sweep='controllers = ["ppo"]\nlmps = [0.3, 0.3]'), "[sweep] lmps"),
    (spec_text(sweep='controllers = ["ppo"]\nmodels = ["kalman"]'), "[sweep] models"),
    (spec_text(sweep='controllers = ["ppo"]\ntrain_seeds = [-1]'), "[sweep] train_seeds"),
    (spec_text(sweep='controllers = ["ppo"]\ntimesteps = 0'), "[sweep] timesteps"),
    (spec_text(sweep='controllers = ["ppo"]\ntimesteps = "many"'), "[sweep] timesteps"),
    (spec_text(sweep='controllers = ["ppo"]\neval_episodes = 0'), "[sweep] eval_episodes"),
    (spec_text(sweep=f'controllers = ["ppo"]\neval_seed = {2**32}'), "[sweep] eval_seed"),
    (spec_text(sweep='controllers = ["ppo"]\nlmp_train_seeds = {"0.6" = [1]}'), "[sweep] lmp_train_seeds"),
    (spec_text(scenario="episode_seconds = -5"), "[scenario] episode_seconds"),
    (spec_text(scenario="bogus = 1"), "[scenario] bogus"),
    (spec_text(scenario="lmp = 0.5"), "[scenario] lmp"),
    (spec_text(scenario='observation = "true"'), "[scenario] observation"),
    (spec_text(ppo="learning_rate = 2.0"), "[ppo] learning_rate"),
    (spec_text(ppo="n_steps = 100\nbatch_size = 64"), "[ppo] batch_size"),
    (spec_text(ppo="timesteps = 100"), "[ppo] timesteps"),
    (spec_text(ppo="wings = 2"), "[ppo] wings"),
    (spec_text(ppo="network = true"), "[ppo] network: a sweep trains on one intersection"),
    (spec_text(extra="[tune]\nx = 1"), "[tune]"),
    ("[scenario]\nepisode_seconds = 300\n", "[sweep]"),
    ("[sweep\ncontrollers = 1", "TOML"),
]


@pytest.mark.parametrize("text,word", BAD_SPECS, ids=[w + str(i) for i, (_, w) in enumerate(BAD_SPECS)])
def test_a_wrong_key_or_value_is_one_line_naming_it_exit_2_and_nothing_is_written(tmp_path, capsys, text, word):
    spec = write_spec(tmp_path, text)
    out = tmp_path / "out"
    assert main([str(spec), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert captured.out == "" and len(lines) == 1 and lines[0].startswith("error: ") and word in lines[0], captured
    assert not out.exists()


def test_the_command_exits_2_on_a_missing_spec_and_on_bad_options(tmp_path):
    proc = subprocess.run([PY, "-m", "train.sweep", str(tmp_path / "none.toml")], capture_output=True, text=True,
                          cwd=ROOT, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "none.toml" in proc.stderr
    spec = write_spec(tmp_path, spec_text())
    assert main([str(spec), "--address", "auto", "--workers", "2", "--out", str(tmp_path / "o")]) == 2
    assert main([str(spec), "--sequential", "--workers", "2", "--out", str(tmp_path / "o")]) == 2
    assert main([str(spec), "--address", "127.0.0.1", "--out", str(tmp_path / "o")]) == 2
    assert main([str(spec), "--address", f"127.0.0.1:{free_port()}", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_the_grid_expands_to_one_cell_per_configuration_and_keys_follow_every_field():
    from train.sweeps.cells import expand
    from train.sweeps.spec import from_toml

    spec = from_toml({"sweep": {"controllers": ["fixed", "actuated", "max-pressure", "ppo"],
                                "observations": ["true", "estimated", "true-on-estimated"], "lmps": [0.1, 0.3],
                                "models": ["paper", "improved"], "train_seeds": [0, 1, 2],
                                "lmp_train_seeds": {"0.3": [0, 1, 2, 3, 4]}}})
    cells = expand(spec)
    kinds = [(c.controller, c.kind, c.observation) for c in cells]
    assert kinds.count(("fixed", "evaluate", "-")) == 1 and kinds.count(("actuated", "evaluate", "-")) == 1
    assert kinds.count(("max-pressure", "evaluate", "true")) == 1
    assert kinds.count(("max-pressure", "evaluate", "estimated")) == 4  # 2 LMPs x 2 models
    assert kinds.count(("ppo", "train", "true")) == 3
    assert kinds.count(("ppo", "train", "estimated")) == 2 * 3 + 2 * 5  # LMP 0.3 has 5 seeds
    assert kinds.count(("ppo", "transfer", "true-on-estimated")) == 3 * 4
    assert len({c.key for c in cells}) == len(cells)
    first = next(c for c in cells if c.kind == "transfer")
    assert cells.index(first.source) < cells.index(first)
    assert first.env.observation == "estimated" and first.env.estimator.rho == first.lmp
    again = expand(from_toml({"sweep": {"controllers": ["ppo"], "observations": ["true"], "train_seeds": [0],
                                        "timesteps": 80_000}}))
    longer = expand(from_toml({"sweep": {"controllers": ["ppo"], "observations": ["true"], "train_seeds": [0],
                                         "timesteps": 80_001}}))
    assert again[0].key == next(c for c in cells if c.kind == "train" and c.train_seed == 0).key
    assert again[0].key != longer[0].key


def test_keys_leave_default_valued_fields_out_and_a_policy_library_finds_a_run_by_its_training():
    import dataclasses

    from train.sweeps.cells import expand, policy_name, training_key
    from train.sweeps.spec import from_toml

    plain = expand(from_toml({"sweep": {"controllers": ["ppo"], "observations": ["true"], "train_seeds": [0]}}))[0]
    spelled = expand(from_toml({"sweep": {"controllers": ["ppo"], "observations": ["true"], "train_seeds": [0]},
                                "scenario": {"reward": "waiting", "demand_scale": 1.0}, "ppo": {"gamma": 0.95}}))[0]
    other = expand(from_toml({"sweep": {"controllers": ["ppo"], "observations": ["true"], "train_seeds": [0]},
                              "scenario": {"demand_scale": 1.1}}))[0]
    # a field given at its default value is the same cell (so is a field added to the code with its default)
    assert spelled.key == plain.key and other.key != plain.key
    # the training key ignores the evaluation: the same run evaluated on other seeds is the same policy
    moved = dataclasses.replace(plain, eval_seed=plain.eval_seed + 100)
    assert moved.key != plain.key and training_key(moved.training) == training_key(plain.training)
    assert training_key(other.training) != training_key(plain.training)
    assert policy_name(plain) == "ppo-true-seed0"


def figures(out: Path) -> dict[str, dict]:
    """Every stored cell's evaluation figures, by key (the numbers, without timings)."""
    found = {}
    for path in (out / "cells").glob("*/result.json"):
        r = json.loads(path.read_text())
        found[r["key"]] = {k: v for k, v in r["figures"].items() if k != "wall_s"}
    return found


@pytest.fixture(scope="module")
def sequential(tmp_path_factory):
    """The tiny spec run one cell after another in this process, without Ray."""
    folder = tmp_path_factory.mktemp("sequential")
    spec = write_spec(folder, TINY.format(lmps="0.3"))
    assert main([str(spec), "--sequential", "--out", str(folder / "out")]) == 0
    return figures(folder / "out")


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray at a time (conftest)
def test_embedded_ray_with_two_workers_gives_the_sequential_numbers_and_a_rerun_runs_only_new_cells(
        tmp_path, sequential, capsys):
    spec = write_spec(tmp_path, TINY.format(lmps="0.3"))
    out = tmp_path / "out"
    assert main([str(spec), "--workers", "2", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["ran"] == 3 and summary["failed"] == 0
    assert figures(out) == sequential
    trained = next(p.parent for p in (out / "cells").glob("*/model.zip"))
    assert (trained / "config.json").is_file() and (trained / "vecnormalize.pkl").is_file()
    # a rerun does nothing; a new LMP runs only its own cells (max pressure and the transfer at 0.6)
    assert main([str(spec), "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ran"] == 0
    spec2 = write_spec(tmp_path, TINY.format(lmps="0.3, 0.6"), "spec2.toml")
    assert main([str(spec2), "--sequential", "--out", str(out), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert (again["ran"], again["skipped"]) == (2, 3)
    groups = {(g["controller"], g["observation"], g["lmp"]) for g in again["groups"]}
    assert ("ppo", "true-on-estimated", 0.6) in groups and ("max-pressure", "estimated", 0.6) in groups
    for name in ("summary.csv", "summary.md"):
        assert (out / name).read_text().count("true-on-estimated") >= 2
    assert all(g["standstill_episodes"][0] == 0 and g["standstill_episodes"][1] >= 1 for g in again["groups"])
    assert "| episodes standing still |" in (out / "summary.md").read_text()
    # the stored policy is evaluable by the evaluate command
    from train.evaluate import main as evaluate_main

    assert evaluate_main(["--controller", f"ppo:{trained}", "--observation", "true", "--episodes", "1",
                          "--episode-seconds", "120", "--json"]) == 0
    stored = json.loads((trained / "result.json").read_text())["figures"]
    assert json.loads(capsys.readouterr().out)["mean_delay_s"] == pytest.approx(stored["mean_delay_s"])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray at a time (conftest)
def test_a_head_started_here_on_the_loopback_runs_the_same_spec_joined_by_its_address(tmp_path, sequential):
    ray = str(Path(PY).parent / "ray")
    temp = tempfile.mkdtemp(prefix="rt", dir="/tmp")  # Ray's socket paths must be short
    port, client, agent = free_port(), free_port(), free_port()
    head = subprocess.Popen([ray, "start", "--head", "--block", "--port", str(port), "--num-cpus", "2",
                             "--include-dashboard=false", "--node-ip-address", "127.0.0.1", "--temp-dir", temp,
                             "--ray-client-server-port", str(client), "--dashboard-agent-listen-port", str(agent)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        spec = write_spec(tmp_path, TINY.format(lmps="0.3"))
        deadline = time.time() + 60
        while time.time() < deadline:  # the head is up when its GCS port answers
            with socket.socket() as probe:
                if probe.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.5)
        code = main([str(spec), "--address", f"127.0.0.1:{port}", "--out", str(tmp_path / "out")])
        assert code == 0
        assert figures(tmp_path / "out") == sequential
    finally:  # stop this head only (ray stop would stop every Ray on the machine)
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(3)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(head.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        head.wait(10)
        shutil.rmtree(temp, ignore_errors=True)


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray at a time (conftest)
def test_a_cell_whose_worker_is_killed_mid_cell_is_retried_and_the_sweep_ends_with_the_same_numbers(
        tmp_path, sequential):
    # the tiny spec's training cell alone
    spec = write_spec(tmp_path, TINY.format(lmps="0.3").replace('"max-pressure", ', "").replace(
        '["true-on-estimated"]', '["true"]'))
    out = tmp_path / "out"
    proc = subprocess.Popen([PY, "-m", "train.sweep", str(spec), "--workers", "1", "--out", str(out), "--json"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    import psutil

    from train.sweeps.cells import expand
    from train.sweeps.spec import load

    training = next(c for c in expand(load(spec)) if c.kind == "train")
    started = out / "cells" / training.key / "started.json"
    killed = None
    try:
        deadline = time.time() + 90
        while killed is None and time.time() < deadline and proc.poll() is None:
            if started.is_file():
                time.sleep(1.0)  # the worker is importing and starting SUMO, or training: mid-cell
                worker = psutil.Process(json.loads(started.read_text())["pid"])
                assert "ray" in " ".join(worker.cmdline()) and not (started.parent / "result.json").exists()
                worker.kill()
                killed = started.parent
            time.sleep(0.05)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed is not None, ("no cell was seen running", proc.returncode, stderr[-2000:])
    assert proc.returncode == 0, stderr
    assert json.loads(stdout)["failed"] == 0
    assert json.loads((killed / "started.json").read_text())["starts"] == 2
    assert figures(out) == {training.key: sequential[training.key]}


BAD_TUNE = [
    ("[tune]\ntrials = 0\n", "[tune] trials"),
    ("[tune]\nvalidation_seed = 10000\n", "[tune] validation_seed"),
    ("[tune]\nlearning_rate = [0.01, 0.001]\n", "[tune] learning_rate"),
    ("[tune]\nn_steps = [100]\nbatch_size = [64]\n", "[tune] batch_size"),
    ("[tune]\nwidth = [3]\n", "[tune] width"),
    ("[tune]\n[ppo]\nlearning_rate = 0.1\n", "[ppo] learning_rate"),
]


@pytest.mark.parametrize("text,word", BAD_TUNE, ids=[w for _, w in BAD_TUNE])
def test_a_wrong_search_is_one_line_exit_2(tmp_path, capsys, text, word):
    from train.tune import main as tune_main

    spec = write_spec(tmp_path, text)
    assert tune_main([str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0], err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray at a time (conftest)
def test_tune_writes_the_best_trial_as_a_ppo_table_a_sweep_spec_takes(tmp_path, capsys):
    import tomllib

    from train.sweeps.spec import from_toml
    from train.tune import main as tune_main

    spec = write_spec(tmp_path, "[tune]\ntrials = 2\nbudgets = [60]\nn_steps = [60]\nbatch_size = [30, 60]\n"
                                "report_every = 60\ngrace_period = 60\nvalidation_episodes = 1\n"
                                "[scenario]\nepisode_seconds = 120\n[ppo]\nn_envs = 1\nn_epochs = 1\n")
    assert tune_main([str(spec), "--out", str(tmp_path / "out"), "--workers", "2", "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert len(found["trials"]) == 2 and all(t["error"] is None for t in found["trials"])
    assert found["best_validation_delay_s"] == min(t["validation_delay_s"] for t in found["trials"])
    table = tomllib.loads((tmp_path / "out" / "best.toml").read_text())["ppo"]
    assert table["batch_size"] == found["best"]["batch_size"] and table["n_steps"] == 60
    swept = from_toml({"sweep": {"controllers": ["ppo"]}, "ppo": table})
    assert swept.ppo.learning_rate == pytest.approx(found["best"]["learning_rate"])


def test_the_summary_is_the_mean_over_training_seeds_with_its_t_interval_and_rule_based_cells_keep_theirs(tmp_path):
    from train.figures import METRICS
    from train.stats import mean_ci
    from train.sweeps.cells import expand
    from train.sweeps.spec import from_toml
    from train.sweeps.summary import groups, write

    spec = from_toml({"sweep": {"controllers": ["actuated", "ppo"], "observations": ["true"], "train_seeds": [0, 1, 2]}})
    cells = expand(spec)
    results = {}
    for i, cell in enumerate(cells):
        figures = {m: 10.0 + 3 * i + j for j, m in enumerate(METRICS)}
        figures.update({f"{m}_ci_low": 1.0 for m in METRICS} | {f"{m}_ci_high": 2.0 for m in METRICS})
        figures["per_episode"] = {m: [9.0, 11.0] for m in METRICS}
        results[cell.key] = {"figures": figures}
    found = groups(cells, results)
    assert [(g.controller, g.observation, g.seeds, g.over) for g in found] == [
        ("actuated", "-", (), "episodes"), ("ppo", "true", (0, 1, 2), "training seeds")]
    ppo = found[1].figures["mean_delay_s"]
    assert ppo.values == (13.0, 16.0, 19.0) and (ppo.mean, ppo.ci_low, ppo.ci_high) == mean_ci([13.0, 16.0, 19.0])
    assert ppo.ci_low < 16.0 < ppo.ci_high
    actuated = found[0].figures["mean_delay_s"]
    assert (actuated.mean, actuated.ci_low, actuated.ci_high, actuated.values) == (10.0, 1.0, 2.0, (9.0, 11.0))
    data = write(tmp_path, found, {"spec": "x", "cells": 4})
    assert data["groups"][1]["figures"]["mean_delay_s"]["values"] == [13.0, 16.0, 19.0]
    row = (tmp_path / "summary.csv").read_text().splitlines()[2]
    assert row.startswith("ppo,true,,-,training seeds,3,0;1;2,16,") and row.endswith(",13;16;19,")  # no standstills


def test_list_names_every_cell_of_the_comparisons_spec_and_starts_nothing(tmp_path, capsys):
    assert main([str(ROOT / "train/specs/compare.toml"), "--list", "--out", str(tmp_path / "out")]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    # PPO: 5 seeds on true counts and at LMP 0.3, 3 at 0.1, 0.6 and 0.9; each true-count policy at the 4 LMPs;
    # 3 controllers that read no counts, 2 that read them on true counts and at the 4 LMPs, fixed-probe at the 4 LMPs
    assert lines[-1].startswith("56 cells: 19 training, 20 transfer, 17 evaluation; 0 stored")
    assert len(lines) == 57 and not (tmp_path / "out").exists()


@pytest.mark.parametrize("path", sorted((ROOT / "train/specs").glob("*.toml")), ids=lambda p: p.name)
def test_every_committed_spec_loads_and_expands(path):
    import tomllib

    from train.sweeps import spec as specs
    from train.sweeps.cells import expand

    data = tomllib.loads(path.read_text())
    if "tune" in data:  # a search's spec (python -m train.tune): its trials' configurations validate
        from train.sweeps.tuning import load

        search = load(path)
        assert search.config({"learning_rate": search.learning_rate[1], "n_steps": max(search.n_steps),
                              "batch_size": min(search.batch_size), "gamma": max(search.gamma),
                              "net_width": max(search.net_width), "timesteps": max(search.budgets)}).timesteps > 0
        return
    binary = data.get("scenario", {}).get("sumo_binary")
    if binary and not os.access(binary, os.X_OK):
        pytest.skip(f"{path.name} runs {binary}: make sumo19")
    cells = expand(specs.load(path))
    assert cells and len({c.key for c in cells}) == len(cells)
    # the RESCO PPO specs: 5 training seeds on true counts, each policy also run on the estimates
    if path.stem.startswith("resco-") and path.stem.endswith("-ppo"):
        true = [c for c in cells if c.label.startswith("ppo-true-seed")]
        transfer = [c for c in cells if "true-on-estimated" in c.label]
        assert len(true) == len(transfer) == 5


def test_a_training_key_ignores_the_other_algorithms_fields():
    import dataclasses

    from train.config import PPOConfig
    from train.sweeps.cells import training_key

    ppo, dqn = PPOConfig(), PPOConfig(algorithm="dqn")
    # a PPO run trained when DQN's train_freq defaulted to 1 is the same PPO run (the committed policies are)
    assert training_key(dataclasses.replace(ppo, train_freq=1, buffer_size=10)) == training_key(ppo)
    assert training_key(dataclasses.replace(ppo, n_steps=720, batch_size=240)) != training_key(ppo)
    assert training_key(dataclasses.replace(dqn, n_steps=720, ent_coef=0.0)) == training_key(dqn)
    assert training_key(dataclasses.replace(dqn, train_freq=1)) != training_key(dqn)
    assert training_key(dqn) != training_key(ppo)
    shared = dataclasses.replace(ppo, network=True)  # a policy shared over a network's signals is another run
    assert training_key(shared) != training_key(ppo)
    assert training_key(dataclasses.replace(shared, tls_ids=("J0", "J1"))) != training_key(shared)


def test_standstill_episodes_count_the_episodes_over_the_threshold_and_none_for_older_results():
    from train.sweeps.summary import standstill_count

    assert standstill_count([{"per_episode": {"longest_standstill_s": [12.0, 2681.0]}},
                             {"per_episode": {"longest_standstill_s": [301.0, 300.0]}}]) == (2, 4)
    assert standstill_count([{"per_episode": {"longest_standstill_s": [12.0]}}, {"per_episode": {}}]) is None

"""A sweep cell's key includes the fingerprint of the code it runs (the project's version and a hash of the modules
run_cell reaches): changed code makes new cells instead of reusing results it did not compute, while the policy
library still finds the committed policies by their training configuration."""

from __future__ import annotations

import dataclasses
import json
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from train.sweeps.cells import cell_key, expand, training_key
from train.sweeps.fingerprint import PACKAGES, ROOT, closure, code_fingerprint, source_hash
from train.sweeps.spec import from_toml, load
from train.sweeps.store import RESULT, Library, Store

SPEC = {"sweep": {"controllers": ["max-pressure", "ppo"], "observations": ["true"], "train_seeds": [0]}}


def names(files: list[Path], root: Path = ROOT) -> set[str]:
    return {p.relative_to(root).as_posix() for p in files}


def test_the_closure_is_what_a_cell_imports_and_not_the_commands_or_the_report():
    found = names(closure())
    for module in ("train/sweeps/cells.py", "train/rollouts.py", "train/training.py", "envs/core.py",
                   "envs/junction.py", "estimation/kalman.py", "estimation/trajectory/streaming.py",
                   "agents/pressure.py", "agents/sb3.py", "envs/__init__.py", "train/__init__.py"):
        assert module in found, module
    for module in ("train/compare.py", "train/report.py", "train/goals.py", "train/sweeps/runner.py",
                   "train/sweeps/summary.py", "train/sweeps/store.py", "envs/screenshots.py", "envs/render.py",
                   "envs/window.py", "estimation/reproduce.py"):
        assert module not in found, module


@pytest.fixture
def copy(tmp_path) -> Path:
    """The project's packages copied, to be edited."""
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def test_the_source_hash_follows_the_modules_a_cell_runs_and_only_those(copy):
    before = source_hash(copy)
    assert before == source_hash(ROOT)  # the same text, wherever it is
    (copy / "train" / "compare.py").write_text((copy / "train" / "compare.py").read_text() + "\n# a comment\n")
    (copy / "envs" / "render.py").write_text((copy / "envs" / "render.py").read_text() + "\n# pictures only\n")
    assert source_hash(copy) == before  # the report and the pictures change no cell's numbers
    facts = copy / "envs" / "facts.py"
    facts.write_text(facts.read_text().replace("SATURATION_FLOW_VEH_H_PER_LANE = 1800.0",
                                                     "SATURATION_FLOW_VEH_H_PER_LANE = 1900.0"))
    changed = source_hash(copy)
    assert changed != before
    data = copy / "estimation" / "data" / "tables.json"
    data.write_text(data.read_text() + " ")
    assert source_hash(copy) != changed  # the packages' data files count too


def test_a_cell_made_by_other_code_is_not_reused(tmp_path):
    cell = next(c for c in expand(from_toml(SPEC)) if c.kind == "evaluate")
    data = cell.to_json()
    assert data["code"] == code_fingerprint() and set(data["code"]) == {"version", "source"}
    assert cell.key == cell_key(data, cell.kind, cell.controller)
    stale = cell_key({**data, "code": {**data["code"], "source": "0" * 16}}, cell.kind, cell.controller)
    older = cell_key({**data, "code": {**data["code"], "version": "0.1.0"}}, cell.kind, cell.controller)
    assert len({cell.key, stale, older}) == 3
    store = Store(tmp_path)
    (store.cells / stale).mkdir(parents=True)
    (store.cells / stale / RESULT).write_text(json.dumps({"key": stale, "figures": {}}))
    assert not store.done(cell)  # the stale result is left alone: the cell runs again
    (store.cells / cell.key).mkdir()
    (store.cells / cell.key / RESULT).write_text(json.dumps({"key": cell.key, "figures": {}}))
    assert store.done(cell)


def test_the_key_is_the_same_in_another_process_and_travels_with_a_pickled_cell():
    cell = expand(from_toml(SPEC))[0]
    code = ("from train.sweeps.cells import expand; from train.sweeps.spec import from_toml; "
            f"print(expand(from_toml({SPEC!r}))[0].key)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.stdout.strip() == cell.key, proc.stderr[-2000:]
    again = pickle.loads(pickle.dumps(cell))
    assert again.__dict__.get("_key") == cell.key  # a worker uses the driver's key, not its own files'


def test_how_a_run_is_shown_is_not_part_of_any_key():
    for cell in expand(from_toml(SPEC)):
        shown = dataclasses.replace(cell, env=dataclasses.replace(cell.env, render_mode="human", render_fps=0,
                                                                    sumo_gui=True))
        assert shown.key == cell.key
        if cell.training is not None:
            watched = dataclasses.replace(cell.training, env=dataclasses.replace(cell.training.env, sumo_gui=True))
            assert training_key(watched) == training_key(cell.training)


@pytest.mark.parametrize("name", ["demo", "compare"])
def test_the_committed_policies_are_found_for_every_training_cell_of_the_comparison(name):
    cells = [c for c in expand(load(ROOT / "train" / "specs" / f"{name}.toml")) if c.kind == "train"]
    library = Library(ROOT / "results" / "models")
    missing = [c.label for c in cells if library.files(c.training) is None]
    assert cells and missing == []

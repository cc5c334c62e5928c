"""The demo writes to a run folder of its own and prints its table: the committed report (results/comparison.*,
results/figures/) changes only through the full study's command."""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from train.compare import DEFAULT_SPEC, QUICK_SPEC, REPORT_SPECS, build_parser, default_out, table_lines

ROOT = Path(__file__).resolve().parents[1]


def test_only_the_full_study_writes_the_committed_report_by_default(tmp_path):
    assert default_out([DEFAULT_SPEC]) == Path("runs/demo")
    assert default_out([QUICK_SPEC]) == Path("runs/quick")
    assert default_out(list(REPORT_SPECS)) == Path("results")
    assert default_out(list(reversed(REPORT_SPECS))) == Path("runs/compare-stopbar+compare-models+compare")
    assert default_out([REPORT_SPECS[0]]) == Path("runs/compare")
    assert default_out([tmp_path / "mine.toml"]) == Path("runs/mine")
    assert build_parser().parse_args([]).out is None  # decided from the specs


def test_make_demo_runs_the_demo_spec_into_its_own_folder_which_git_ignores():
    recipe = re.search(r"^demo:.*\n((?:\t.*\n)+)", (ROOT / "Makefile").read_text(), re.M).group(1)
    assert "-m train.compare" in recipe and "--out" not in recipe and "--spec" not in recipe  # demo.toml, runs/demo
    proc = subprocess.run(["git", "check-ignore", "-q", "runs/demo/comparison.md"], cwd=ROOT)
    assert proc.returncode == 0


def test_the_printed_table_aligns_each_group_with_its_interval():
    fig = {"mean": 41.234, "ci_low": 40.0, "ci_high": 42.5, "values": [41.0, 41.5]}
    one = {"mean": 36.0, "ci_low": float("nan"), "ci_high": float("nan"), "values": [36.0]}
    data = {"groups": [{"controller": "actuated", "observation": "-", "model": "-", "lmp": None, "seeds": [],
                        "figures": {"mean_delay_s": {**fig, "values": [1.0] * 10}}},
                       {"controller": "ppo", "observation": "estimated", "model": "paper", "lmp": 0.3, "seeds": [0, 1],
                        "figures": {"mean_delay_s": fig}},
                       {"controller": "ppo", "observation": "true", "model": "-", "lmp": None, "seeds": [0],
                        "figures": {"mean_delay_s": one}}]}
    lines = table_lines(data)
    assert lines[0].split() == ["controller", "observation", "estimator", "LMP", "n", "mean", "delay", "(s)", "[95%",
                                "interval]"]
    assert lines[1].split() == ["actuated", "-", "-", "-", "10", "ep.", "41.2", "[40.0,", "42.5]"]
    assert lines[2].split() == ["ppo", "estimated", "paper", "0.3", "2", "seeds", "41.2", "[40.0,", "42.5]"]
    assert lines[3].split() == ["ppo", "true", "-", "-", "1", "seeds", "36.0"]
    starts = {line.find(word) for line, word in zip(lines, ["mean", "41.2", "41.2", "36.0"])}
    assert len(starts) == 1  # the column lines up


def snapshot() -> dict[str, str]:
    """What ``git status`` says, with the content of every file it names (a file changed again shows)."""
    out = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout
    found = {}
    for line in out.splitlines():
        path = ROOT / line[3:].split(" -> ")[-1]
        found[line] = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "-"
    return found


TINY = """[sweep]
controllers = ["fixed", "max-pressure"]
observations = ["true"]
eval_episodes = 1
eval_seed = 10000

[scenario]
episode_seconds = 60
"""


@pytest.mark.slow
def test_a_demo_run_prints_its_table_and_leaves_git_status_as_it_was(tmp_path):
    name = f"tiny-demo-{tmp_path.name}"
    spec = tmp_path / f"{name}.toml"
    spec.write_text(TINY)
    before = snapshot()
    try:
        proc = subprocess.run([sys.executable, "-m", "train.compare", "--spec", str(spec), "--sequential",
                               "--no-trace"], capture_output=True, text=True, cwd=ROOT, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert snapshot() == before
        assert f"report in runs/{name}/comparison.md" in proc.stdout
        lines = proc.stdout.splitlines()
        rows = [line.split() for line in lines[next(i for i, x in enumerate(lines) if x.startswith("report in")) + 1:]]
        assert rows[0][:5] == ["controller", "observation", "estimator", "LMP", "n"]
        assert rows[1][:5] == ["fixed", "-", "-", "-", "1"] and rows[2][:5] == ["max-pressure", "true", "-", "-", "1"]
        assert (ROOT / "runs" / name / "comparison.md").is_file()
        assert (ROOT / "runs" / name / "figures" / "comparison_delay_vs_lmp.png").is_file()
    finally:
        shutil.rmtree(ROOT / "runs" / name, ignore_errors=True)
        shutil.rmtree(ROOT / "runs" / "sweeps" / name, ignore_errors=True)


def test_an_out_that_is_a_file_is_one_line_before_anything_runs(tmp_path):
    target = tmp_path / "report.md"
    target.write_text("x")
    proc = subprocess.run([sys.executable, "-m", "train.compare", "--out", str(target)], capture_output=True,
                          text=True, cwd=tmp_path, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and proc.stdout == "" and len(lines) == 1 and "--out" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]

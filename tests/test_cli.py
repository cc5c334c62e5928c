"""The estimate command: outputs, and bad input -> one line, exit 2, no partial output."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from estimation.__main__ import OUT_COLUMNS, main
from estimation.trips import write_trips_csv
from tests.conftest import synthetic_approach

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def trips_csv(tmp_path: Path) -> Path:
    path = tmp_path / "trips.csv"
    write_trips_csv(synthetic_approach(vehicles=400), path)
    return path


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_out_has_one_row_per_estimation_instant(trips_csv, tmp_path, capsys):
    out = tmp_path / "est.csv"
    assert main(["estimate", str(trips_csv), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("rrmse", "rmse", "estimates", "mean_interval_s", "max_interval_s"):
        assert isinstance(summary[key], float)
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0]) == OUT_COLUMNS
    assert len(rows) == summary["estimates"] > 5
    times = [float(r["time"]) for r in rows]
    assert times == sorted(times)
    assert all(r["updated"] == "1" for r in rows)  # variable intervals always measure
    # the default rho is the file's probe share
    assert summary["rho"] == pytest.approx(np.mean([1.0 if x else 0.0 for x in synthetic_approach(vehicles=400).is_probe]))


def test_monte_carlo_summary_is_the_mean_over_samples(trips_csv, capsys):
    assert main(["estimate", str(trips_csv), "--lmp", "0.4", "--samples", "30", "--seed", "3", "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(["estimate", str(trips_csv), "--lmp", "0.4", "--samples", "30", "--seed", "3", "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert a == b and a["samples"] == 30 and a["rho"] == 0.4
    assert main(["estimate", str(trips_csv), "--lmp", "0.9", "--samples", "30", "--seed", "3", "--json"]) == 0
    high = json.loads(capsys.readouterr().out)
    assert high["mean_interval_s"] < a["mean_interval_s"]  # more probes, shorter intervals


HEADER = "vehicle_id,entry_time,exit_time,is_probe\n"
BAD_INPUTS = [
    (None, [], "no such file"),
    ("vehicle_id,entry_time\na,1\n", [], "missing column 'exit_time'"),
    (HEADER + "a,1,5,1\nb,x,6,1\n", [], ":3: column 'entry_time': not a number"),
    (HEADER + "a,1,5,1\nb,7,6,1\n", [], ":3: column 'exit_time': exit 6 is before entry 7"),
    (HEADER + "a,1,5,1\na,2,6,1\n", [], ":3: column 'vehicle_id': duplicate vehicle id 'a'"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--lmp", "1.5"], "--lmp: must be in (0, 1]"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--lmp", "0"], "--lmp: must be in (0, 1]"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--sample-size", "0"], "--sample-size: must be >= 1"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--interval", "-20"], "--interval: must be a positive number"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", [], "2 probes, fewer than the sample size 5"),
    (HEADER + "a,1,5,1\nb,2,6,2\n", [], ":3: column 'is_probe': expected 0 or 1"),
]


@pytest.mark.parametrize("text,extra,message", BAD_INPUTS)
def test_bad_input_is_one_line_exit_2_and_no_output(tmp_path, text, extra, message):
    path = tmp_path / "in.csv"
    if text is not None:
        write(path, text)
    out = tmp_path / "est.csv"
    proc = subprocess.run([sys.executable, "-m", "estimation", "estimate", str(path), "--out", str(out), *extra],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert message in lines[0]
    if text is not None and "--" not in message:
        assert str(path) in lines[0]  # names the file
    assert not out.exists() and list(tmp_path.iterdir()) == ([path] if text is not None else [])


def test_reproduce_table1_json_uses_the_paper_columns():
    proc = subprocess.run([sys.executable, "-m", "estimation.reproduce", "table1", "--json"], capture_output=True,
                          text=True, cwd=ROOT, check=True)
    data = json.loads(proc.stdout)
    assert data["table"] == "I"
    assert data["columns"][-3:] == ["n_prior_eq9", "n_prior_eq15", "actual"]
    assert [r[5] for r in data["rows"]][:4] == [15, 5, 15, 15]


def test_improved_model_from_the_command_line(trips_csv, capsys):
    args = ["estimate", str(trips_csv), "--lmp", "0.3", "--samples", "20", "--seed", "1", "--json", "--cycle", "120"]
    assert main(args) == 0
    paper = json.loads(capsys.readouterr().out)
    assert main(args + ["--model", "improved"]) == 0
    improved = json.loads(capsys.readouterr().out)
    assert improved["model"] == "improved" and improved["estimates"] == paper["estimates"]  # same instants
    assert improved["rrmse"] != paper["rrmse"]

"""The estimate command: outputs, and bad input -> one line, exit 2, no partial output."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from estimation.__main__ import OUT_COLUMNS, main
from estimation.batch import run_batch
from estimation.config import FilterConfig
from estimation.trips import read_trips_csv, write_trips_csv

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def trips_csv(tmp_path: Path, synthetic) -> Path:
    path = tmp_path / "trips.csv"
    write_trips_csv(synthetic(vehicles=400), path)
    return path


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_out_has_one_row_per_estimation_instant_and_reads_back_exactly(trips_csv, tmp_path, capsys):
    out = tmp_path / "est.csv"
    assert main(["estimate", str(trips_csv), "--rho", "0.3", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("rrmse", "rmse", "estimates", "mean_interval_s", "max_interval_s", "grid_rrmse", "grid_rmse"):
        assert isinstance(summary[key], float)
    assert summary["rho"] == 0.3 and summary["grid_step_s"] == 1.0
    # the grid scores every second from the first entry to the last exit (what a controller reads)
    trips_ = read_trips_csv(trips_csv)
    assert summary["grid_points"] == int(trips_.exit.max() - trips_.entry.min()) + 1
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0]) == OUT_COLUMNS
    assert len(rows) == summary["estimates"] > 5
    times = [float(r["time"]) for r in rows]
    assert times == sorted(times)
    assert all(r["updated"] == "1" for r in rows)  # variable intervals always measure
    # every number reads back to the float the filter computed (a user can check the filter against theirs)
    trips = read_trips_csv(trips_csv)
    result = run_batch(trips, trips.is_probe, FilterConfig(rho=0.3))
    k = np.flatnonzero(result.valid[0])
    for column in ("time", "interval", "travel_time", "prior", "posterior", "gain", "variance"):
        expected = getattr(result, column)[0, k]
        assert [float(r[column]) for r in rows] == expected.tolist(), column
    assert any(len(r["posterior"]) > 10 for r in rows)  # not rounded to a few digits


def test_rho_is_required_without_lmp(trips_csv):
    proc = subprocess.run([sys.executable, "-m", "estimation", "estimate", str(trips_csv)], capture_output=True,
                          text=True, cwd=ROOT)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--rho" in lines[0] and "--lmp" in lines[0]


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
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--lmp", "1.5"], "--lmp: must be a number in (0, 1]"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--lmp", "0"], "--lmp: must be a number in (0, 1]"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--rho", "2"], "--rho: must be a number in (0, 1]"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--sample-size", "0"], "--sample-size: must be an integer >= 1"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--interval", "-20"], "--interval: must be 'variable' or a positive number"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", [], "2 probes, fewer than the sample size 5"),
    (HEADER + "a,1,5,1\nb,2,6,2\n", [], ":3: column 'is_probe': expected 0 or 1"),
    (b"\x89PNG\r\n\x1a\n\xff\xfe\x00binary", [], "not UTF-8 text"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--lmp", "0.5", "--seed", "-1"], "--seed: must be an integer >= 0"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--interval", "100"], "--interval 100 s is longer than the trips"),
    ("vehicle_id,entry_time,exit_time\n\"" + "x" * 200_000 + "\",1,5\n", [], ":2: not a CSV file"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--model", "trajectory"], "--model trajectory: is built on probe positions"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--green", "57"], "--green: needs --cycle"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--model", "improved", "--green", "57"], "--green: needs --cycle"),
    (HEADER + "a,1,5,1\nb,2,6,1\n", ["--sample-size", "2", "--cycle", "120", "--green", "57"],
     ":1: missing column 'middle_time' (needed by --green"),
]


@pytest.mark.parametrize("text,extra,message", BAD_INPUTS)
def test_bad_input_is_one_line_exit_2_and_no_output(tmp_path, text, extra, message):
    path = tmp_path / "in.csv"
    if isinstance(text, bytes):
        path.write_bytes(text)
    elif text is not None:
        write(path, text)
    out = tmp_path / "est.csv"
    extra = extra if "--lmp" in extra or "--rho" in extra else [*extra, "--rho", "0.3"]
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


@pytest.mark.parametrize("make", ["folder", "below a file"])
def test_out_that_cannot_be_a_file_is_one_line_exit_2_before_any_work(trips_csv, tmp_path, make):
    if make == "folder":
        out = tmp_path / "results"
        out.mkdir()
        (out / "kept.txt").write_text("x")
        expected = f"--out: {out} is a folder; give the file to write"
    else:
        (tmp_path / "notes.txt").write_text("x")
        out = tmp_path / "notes.txt" / "est.csv"
        expected = f"--out: {tmp_path / 'notes.txt'} is a file, so {out} cannot be written below it"
    before = sorted(p.name for p in tmp_path.rglob("*"))
    proc = subprocess.run([sys.executable, "-m", "estimation", "estimate", str(trips_csv), "--rho", "0.3", "--out",
                           str(out)], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.splitlines() == [f"error: {expected}"]
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written, nothing left behind


@pytest.mark.parametrize("where", ["read-only folder", "/proc"])
def test_out_that_fails_at_the_write_is_one_line_exit_2_and_no_partial_file(trips_csv, tmp_path, where):
    """A folder that refuses the file (a read-only one, unless the tests run as root; /proc refuses even root)."""
    folder = tmp_path / "locked" if where == "read-only folder" else Path("/proc")
    if where == "read-only folder":
        folder.mkdir()
        folder.chmod(0o500)
    try:
        if not folder.is_dir() or os.access(folder, os.W_OK) and where != "/proc":
            pytest.skip(f"{folder} does not refuse a new file here")
        proc = subprocess.run([sys.executable, "-m", "estimation", "estimate", str(trips_csv), "--rho", "0.3",
                               "--out", str(folder / "est.csv")], capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 2 and proc.stdout == ""
        lines = proc.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: --out: cannot write {folder / 'est.csv'} ("), lines
        assert [p for p in folder.iterdir() if p.suffix == ".csv" and "est" in p.name] == []  # no partial file
    finally:
        if where == "read-only folder":
            folder.chmod(0o700)


def test_a_bad_parameter_of_the_model_is_one_line_exit_2_before_the_trips_are_read(tmp_path):
    args = ["--rho", "0.3", "--model", "improved", "--cycle", "90", "--green", "100", "--out", str(tmp_path / "e.csv")]
    proc = subprocess.run([sys.executable, "-m", "estimation", "estimate", str(tmp_path / "no-such.csv"), *args],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.splitlines() == ["error: green_s must be a number in (0, 90], got 100.0"]
    assert list(tmp_path.iterdir()) == []


def test_green_needs_no_middle_time_in_a_streaming_run(tmp_path):
    """With --trajectories, --cycle and --green are the signal the streaming estimator is told: no middle_time
    needed (the trajectory model reads the signal)."""
    write(tmp_path / "trips.csv", HEADER + "".join(f"v{i},{10 * i},{10 * i + 30},1\n" for i in range(12)))
    write(tmp_path / "traj.csv", "vehicle_id,time,distance_to_stop_bar,speed\n" +
          "".join(f"v{i},{10 * i + t},{100 - 3 * t},3\n" for i in range(12) for t in range(0, 30, 5)))
    args = ["estimate", str(tmp_path / "trips.csv"), "--rho", "1", "--trajectories", str(tmp_path / "traj.csv"),
            "--length", "100", "--model", "trajectory", "--cycle", "60", "--green", "30", "--json"]
    proc = subprocess.run([sys.executable, "-m", "estimation", *args], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["signal"] is True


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

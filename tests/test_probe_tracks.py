"""``estimate --trajectories``: the trajectory reader, the message stream it feeds, and the streaming run's score."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from estimation.__main__ import STREAM_OUT_COLUMNS, main
from estimation.batch import draw_probes, run_batch, score_grid
from estimation.checks import InputError
from estimation.config import FilterConfig
from estimation.probe_tracks import SignalPlan, messages, read_trajectories
from estimation.trips import Trips, read_trips_csv, write_trips_csv

ROOT = Path(__file__).resolve().parents[1]


def trajectory_csv(trips: Trips, path: Path, length: float = 200.0, step: float = 1.0, lane: bool = False) -> Path:
    """Every vehicle's rows from 2 s before its entry to 2 s after its exit (the extra rows are off the stretch)."""
    lines = ["vehicle_id,time,distance_to_stop_bar,speed" + (",lane" if lane else "")]
    for i in range(len(trips)):
        span = max(trips.exit[i] - trips.entry[i], 1.0)
        for t in np.arange(trips.entry[i] - 2.0, trips.exit[i] + 2.0, step):
            d = max(0.0, length * (trips.exit[i] - t) / span)
            lines.append(f"{trips.vehicle_id[i]},{t:g},{d:g},{length / span:g}" + (f",{i % 2}" if lane else ""))
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture()
def files(tmp_path: Path, synthetic) -> tuple[Path, Path, Trips]:
    trips = synthetic(vehicles=300)
    write_trips_csv(trips, tmp_path / "trips.csv")
    trips = read_trips_csv(tmp_path / "trips.csv")
    return tmp_path / "trips.csv", trajectory_csv(trips, tmp_path / "traj.csv"), trips


def run_json(args: list[str], capsys) -> dict:
    assert main(args) == 0
    return json.loads(capsys.readouterr().out)


# -- the streaming run is the batch run's grid score ----------------------------------------------------------------
@pytest.mark.parametrize("extra", [[], ["--interval", "30"], ["--rho-source", "exit"],
                                   ["--model", "improved", "--cycle", "120", "--green", "57"]])
def test_streaming_grid_score_equals_the_batch_grid_score(files, tmp_path, capsys, extra):
    trips_csv, traj_csv, trips = files
    base = ["estimate", str(trips_csv), "--rho", "0.3", "--json", *extra]
    batch = run_json(base, capsys)
    out = tmp_path / "stream.csv"
    stream = run_json([*base, "--trajectories", str(traj_csv), "--length", "200", "--out", str(out)], capsys)
    assert stream["mode"] == "streaming" and stream["position_reports"] > 1000
    for key in ("grid_rrmse", "grid_rmse", "grid_bias"):
        assert stream[key] == pytest.approx(batch[key], rel=1e-12, abs=1e-12), key
    assert stream["grid_points"] == batch["grid_points"] and stream["grid_step_s"] == 1.0
    # the per-second estimate is the batch grid's estimate itself
    cfg = FilterConfig(rho=0.3, interval=30.0 if "30" in extra else "variable",
                       rho_source="exit" if "exit" in extra else "fixed",
                       model="improved" if "improved" in extra else "paper",
                       cycle_s=120.0 if "120" in extra else None, green_s=57.0 if "57" in extra else None)
    res = run_batch(trips, trips.is_probe, cfg)
    res.grid = score_grid(res, keep=True)
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0]) == STREAM_OUT_COLUMNS
    assert [float(r["time"]) for r in rows] == res.grid.time.tolist()
    np.testing.assert_allclose([float(r["estimate"]) for r in rows], res.grid.estimate[0], rtol=0, atol=1e-9)
    assert [float(r["truth"]) for r in rows] == res.grid.truth.tolist()


def test_monte_carlo_streaming_equals_batch_per_sample(files, capsys):
    trips_csv, traj_csv, trips = files
    args = ["estimate", str(trips_csv), "--lmp", "0.3", "--samples", "4", "--seed", "5", "--json"]
    batch = run_json(args, capsys)
    stream = run_json([*args, "--trajectories", str(traj_csv), "--length", "200"], capsys)
    assert stream["samples"] == 4
    for key in ("grid_rrmse", "grid_rmse", "grid_bias"):
        assert stream[key] == pytest.approx(batch[key], rel=1e-12), key
    # the draws are the batch run's: the same rng, the same probes
    probes = draw_probes(len(trips), 0.3, 4, np.random.default_rng(5))
    grid = score_grid(run_batch(trips, probes, FilterConfig(rho=0.3)))
    assert stream["grid_rmse"] == pytest.approx(float(np.mean(grid.rmse())), rel=1e-12)


def test_text_output_names_the_streaming_run(files, capsys):
    trips_csv, traj_csv, _ = files
    assert main(["estimate", str(trips_csv), "--rho", "0.3", "--trajectories", str(traj_csv), "--length", "200"]) == 0
    text = capsys.readouterr().out
    assert "streaming" in text and "probe position reports" in text and "RRMSE" in text and "bias" in text


# -- only the probes' rows -------------------------------------------------------------------------------------------
def test_changing_a_non_probes_rows_changes_nothing(files, tmp_path, capsys):
    trips_csv, traj_csv, trips = files
    lines = traj_csv.read_text().splitlines()
    non_probe = {str(v) for v, p in zip(trips.vehicle_id, trips.is_probe) if not p}
    probe = {str(v) for v, p in zip(trips.vehicle_id, trips.is_probe) if p}

    def rewrite(ids: set[str], name: str) -> Path:
        out = [lines[0]]
        for line in lines[1:]:
            vid, t, d, v = line.split(",")
            out.append(f"{vid},{t},{float(d) * 0.5 + 3:g},{float(v) + 1:g}" if vid in ids else line)
        (tmp_path / name).write_text("\n".join(out) + "\n")
        return tmp_path / name

    other = rewrite(non_probe, "other.csv")
    keep = trips.is_probe
    grid = np.arange(trips.entry.min(), trips.exit.max() + 1e-9, 1.0)
    signal = SignalPlan(120.0, 57.0)
    a = list(messages(trips, keep, read_trajectories(traj_csv, trips, keep), grid, signal))
    b = list(messages(trips, keep, read_trajectories(other, trips, keep), grid, signal))
    assert a == b and sum(m[0] == "probe_position" for m in a) > 1000
    # the same change to a probe's rows does reach the stream (the comparison can fail)
    c = list(messages(trips, keep, read_trajectories(rewrite(probe, "probe.csv"), trips, keep), grid, signal))
    assert c != a
    # and the command's whole output is the same
    base = ["estimate", str(trips_csv), "--rho", "0.3", "--json", "--length", "200"]
    first = run_json([*base, "--trajectories", str(traj_csv)], capsys)
    second = run_json([*base, "--trajectories", str(other)], capsys)
    first.pop("trajectories"), second.pop("trajectories")
    assert first == second


def test_the_message_stream_of_a_hand_case(tmp_path):
    trips = Trips(vehicle_id=np.array(["a", "b", "c"]), entry=np.array([0.0, 1.5, 0.5]),
                  exit=np.array([3.0, 4.0, 2.0]), is_probe=np.array([True, True, False]))
    path = tmp_path / "t.csv"
    path.write_text("vehicle_id,time,distance_to_stop_bar,speed,lane\n"
                    "b,1.0,99,9,1\n"        # before b enters: off the stretch
                    "b,2.0,50,8,1\n"
                    "c,1.0,40,7,0\n"        # not a probe: never read
                    "a,0.0,60,10,0\n"
                    "a,2.5,10,6,0\n"
                    "a,3.0,0,5,0\n")       # at a's exit: a is gone
    traj = read_trajectories(path, trips, trips.is_probe, lanes=2)
    assert traj.rows == 6 and traj.kept_rows == 3 and sorted(traj.tracks) == [0, 1]
    got = list(messages(trips, trips.is_probe, traj, np.arange(0.0, 4.0 + 1e-9, 1.0),
                        SignalPlan(cycle_s=4.0, green_s=1.0, green_start_s=2.0)))
    assert got == [
        ("probe_entered", 0.0), ("probe_position", 0.0, 0, 60.0, 10.0, 0), ("signal_changed", 0.0, False),
        ("advance", 0.0),
        ("advance", 1.0),
        ("probe_entered", 1.5), ("probe_position", 2.0, 1, 50.0, 8.0, 1), ("signal_changed", 2.0, True),
        ("advance", 2.0),
        ("probe_position", 2.5, 0, 10.0, 6.0, 0), ("probe_exited", 3.0, 0.0, None), ("signal_changed", 3.0, False),
        ("advance", 3.0),
        ("probe_exited", 4.0, 1.5, None), ("advance", 4.0),
    ]
    # probes are numbered by entry, never named: no vehicle id in the stream
    assert not any(isinstance(arg, str) and arg in ("a", "b", "c") for m in got for arg in m[1:])


def test_run_streaming_gives_the_stream_to_the_models_estimator(files, monkeypatch):
    """What make_estimator returns gets every message, with the stretch (no model is registered for this)."""
    import estimation.probe_tracks as probe_tracks
    from estimation.config import Stretch
    from estimation.streaming import StreamingEstimator

    _, traj_csv, trips = files
    calls: list[tuple] = []

    class Recorder(StreamingEstimator):
        def __getattribute__(self, name):
            attr = super().__getattribute__(name)
            if name in ("probe_entered", "probe_exited", "probe_position", "signal_changed", "advance"):
                def record(*args):
                    calls.append((name, *args))
                    return attr(*args)
                return record
            return attr

    made = []

    def factory(config, start_time, stretch):
        made.append((start_time, stretch))
        return Recorder(config, start_time)

    monkeypatch.setattr(probe_tracks, "make_estimator", factory)
    traj = read_trajectories(traj_csv, trips, trips.is_probe)
    stretch = Stretch(length_m=200.0)
    signal = SignalPlan(120.0, 57.0)
    probe_tracks.run_streaming(trips, trips.is_probe, FilterConfig(rho=0.3), traj, stretch, signal)
    grid = np.arange(trips.entry.min(), trips.exit.max() + 1e-9, 1.0)
    assert made == [(float(trips.entry.min()), stretch)]
    assert calls == list(messages(trips, trips.is_probe, traj, grid, signal))


def test_signal_plan_changes():
    plan = SignalPlan(cycle_s=120.0, green_s=57.0, green_start_s=10.0)
    assert plan.changes(0.0, 300.0) == [(0.0, False), (10.0, True), (67.0, False), (130.0, True), (187.0, False),
                                        (250.0, True)]
    assert SignalPlan(60.0, 60.0).changes(5.0, 500.0) == [(5.0, True)]


# -- SUMO FCD ----------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def net(tmp_path_factory) -> Path:
    from estimation.sim.approach import build_network

    return build_network(100.0, tmp_path_factory.mktemp("net"))  # feeder (300 m) -> approach (100 m) -> exit


def fcd(path: Path, steps: dict[float, list[tuple[str, str, float, float]]]) -> Path:
    body = ['<?xml version="1.0" encoding="UTF-8"?>', "<fcd-export>"]
    for t, vehicles in steps.items():
        body.append(f'    <timestep time="{t:.2f}">')
        body += [f'        <vehicle id="{v}" x="0" y="0" angle="90" type="car" speed="{s:g}" pos="{p:g}" lane="{la}" '
                 'slope="0.00"/>' for v, la, p, s in vehicles]
        body.append("    </timestep>")
    body.append("</fcd-export>")
    path.write_text("\n".join(body) + "\n")
    return path


def test_fcd_rows_on_the_approach_edge_are_distances_to_its_end(net, tmp_path):
    trips = Trips(vehicle_id=np.array(["p", "q", "o"]), entry=np.array([1.0, 1.0, 0.0]), exit=np.array([4.0, 9.0, 9.0]),
                  is_probe=np.array([True, True, False]))
    path = fcd(tmp_path / "fcd.xml", {
        0.0: [("p", "feeder_0", 295.0, 10.0), ("o", "approach_0", 10.0, 8.0), ("x", "feeder_0", 1.0, 5.0)],
        1.0: [("p", ":up_0_0", 0.05, 10.0), ("q", "approach_0", 0.0, 9.0), ("o", "approach_0", 18.0, 8.0)],
        2.0: [("p", "approach_0", 10.0, 10.0), ("q", "approach_0", 9.0, 9.0), ("x", "exit_0", 3.0, 5.0)],
        3.0: [("p", "approach_0", 92.5, 2.0)],
        4.0: [("p", "exit_0", 1.0, 3.0)],
    })
    traj = read_trajectories(path, trips, trips.is_probe, net=net)
    assert traj.approach == "approach" and traj.length_m == pytest.approx(100.0) and traj.lanes == 1
    assert traj.rows == 11 and sorted(traj.tracks) == [0, 1]
    p, q = traj.tracks[0], traj.tracks[1]
    assert p.time.tolist() == [2.0, 3.0] and p.distance.tolist() == pytest.approx([90.0, 7.5])
    assert p.speed.tolist() == [10.0, 2.0] and p.lane.tolist() == [0, 0]
    assert q.time.tolist() == [1.0, 2.0] and q.distance.tolist() == pytest.approx([100.0, 91.0])
    same = read_trajectories(path, trips, trips.is_probe, net=net, approach="approach")
    assert same.tracks.keys() == traj.tracks.keys()
    # a non-probe on the approach that is not in the trips: refused
    bad = fcd(tmp_path / "bad.xml", {0.0: [("p", "approach_0", 1.0, 1.0)], 1.0: [("z", "approach_0", 1.0, 1.0)]})
    with pytest.raises(InputError, match=r"bad.xml:7: vehicle 'z' is on the approach 'approach' but not in the trips"):
        read_trajectories(bad, trips, trips.is_probe, net=net)


def test_fcd_from_the_command_line_takes_the_stretch_from_the_net(net, tmp_path, capsys, synthetic):
    trips = synthetic(vehicles=120)
    write_trips_csv(trips, tmp_path / "trips.csv")
    trips = read_trips_csv(tmp_path / "trips.csv")
    steps: dict[float, list] = {}
    for i in range(len(trips)):
        for t in np.arange(np.ceil(trips.entry[i]), trips.exit[i], 1.0):
            pos = 100.0 * (t - trips.entry[i]) / max(trips.exit[i] - trips.entry[i], 1.0)
            steps.setdefault(float(t), []).append((str(trips.vehicle_id[i]), "approach_0", pos, 5.0))
    path = fcd(tmp_path / "fcd.xml", dict(sorted(steps.items())))
    args = ["estimate", str(tmp_path / "trips.csv"), "--rho", "0.3", "--json"]
    batch = run_json(args, capsys)
    stream = run_json([*args, "--trajectories", str(path), "--net", str(net)], capsys)
    assert stream["approach"] == "approach" and stream["stretch"]["length_m"] == pytest.approx(100.0)
    assert stream["stretch"]["lanes"] == 1 and stream["position_reports"] > 100
    assert stream["grid_rmse"] == pytest.approx(batch["grid_rmse"], rel=1e-12)


# -- bad input: one line naming the file and the line, exit 2, no output ------------------------------------------
TRAJ_HEADER = "vehicle_id,time,distance_to_stop_bar,speed\n"
BAD = [
    ("traj.csv", "vehicle_id,time,speed\nv0,1,2\n", [], "traj.csv:1: missing column 'distance_to_stop_bar'"),
    ("traj.csv", TRAJ_HEADER + "v0,1,20,2\nv0,x,20,2\n", [], "traj.csv:3: column 'time': not a number: 'x'"),
    ("traj.csv", TRAJ_HEADER + "v0,1,20,2\nv0,2,20,nan\n", [], "traj.csv:3: column 'speed': not a finite number"),
    ("traj.csv", TRAJ_HEADER + "v0,1,-3,2\n", [], "traj.csv:2: column 'distance_to_stop_bar': must be >= 0"),
    ("traj.csv", TRAJ_HEADER + "v0,1,20,2\nnobody,2,20,2\n", [], "traj.csv:3: vehicle 'nobody' is not in the trips"),
    ("traj.csv", TRAJ_HEADER + "v0,1,20,2\nv1,1,20,2\nv0,1,19,2\n", [],
     "traj.csv:4: vehicle 'v0': time 1 does not increase (after 1 on line 2)"),
    ("traj.csv", TRAJ_HEADER + "v0,1,20\n", [], "traj.csv:2: expected 4 columns, found 3"),
    ("traj.csv", TRAJ_HEADER.strip() + ",lane\nv0,1,20,2,1\n", [], "traj.csv:2: column 'lane': expected a lane index"),
    ("traj.csv", TRAJ_HEADER.strip() + ",lane\nv0,1,20,2,1.5\n", ["--lanes", "2"], "column 'lane'"),
    ("traj.csv", "", [], "traj.csv:1: empty file"),
    ("traj.csv", TRAJ_HEADER + "v0,1,20,2\n", ["--length", None], "--length: give the stretch length"),
    ("traj.csv", TRAJ_HEADER + "v0,1,20,2\n", ["--net", "x.net.xml"], "--net and --approach are for SUMO FCD"),
    ("fcd.xml", "<fcd-export>\n<timestep time='1'>\n<vehicle id='v0' pos='1'\n</fcd-export>\n", [],
     "fcd.xml:4: not well-formed XML"),
    ("fcd.xml", "<fcd-export><timestep time='1'><vehicle id='v0' lane='approach_0' pos='1'/></timestep></fcd-export>\n",
     [], "fcd.xml:1: <vehicle> without attribute 'speed'"),
    ("fcd.xml", "<fcd-export>\n<timestep time='1'>\n<vehicle id='v0' lane='approach_0' pos='a' speed='1'/>"
                "</timestep></fcd-export>\n", [], "fcd.xml:3: vehicle 'v0': attribute 'pos': not a number"),
    ("fcd.xml", "<fcd-export>\n<timestep time='2'><vehicle id='v0' lane='approach_0' pos='1' speed='1'/></timestep>\n"
                "<timestep time='1'><vehicle id='v0' lane='approach_0' pos='2' speed='1'/></timestep></fcd-export>\n",
     [], "fcd.xml:3: vehicle 'v0': time 1 does not increase"),
    ("fcd.xml", "<fcd-export>\n<timestep time='1'><vehicle id='v0' lane='nowhere_0' pos='1' speed='1'/></timestep>"
                "</fcd-export>\n", [], "fcd.xml:2: vehicle 'v0': lane 'nowhere_0' is not in"),
    ("fcd.xml", "<fcd-export/>\n", ["--approach", "nowhere"], "--approach: edge 'nowhere' is not in"),
    ("fcd.xml", "<routes/>\n", [], "fcd.xml:1: expected a SUMO FCD file"),
    ("nofcd.xml", "<fcd-export/>\n", ["--net", None], "needs the network (--net NET.xml)"),
]


@pytest.mark.parametrize("name,text,extra,message", BAD)
def test_bad_trajectories_are_one_line_exit_2_and_no_output(files, net, tmp_path, capsys, name, text, extra, message):
    trips_csv = files[0]
    path = tmp_path / name
    path.write_text(text)
    options = {"--length": "200", "--net": str(net) if name == "fcd.xml" else None}
    for key, value in zip(extra[::2], extra[1::2]):
        options[key] = value
    out = tmp_path / "out.csv"
    args = ["estimate", str(trips_csv), "--rho", "0.3", "--trajectories", str(path), "--out", str(out)]
    for key, value in options.items():
        if value is not None:
            args += [key, value]
    assert main(args) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    if not message.startswith("--"):
        assert str(path) in lines[0]
    assert not out.exists()


def test_trajectory_options_need_trajectories_and_errors_exit_2_from_the_shell(files, tmp_path):
    trips_csv, traj_csv, _ = files
    for extra in (["--length", "200"], ["--lanes", "2"], ["--net", "n.xml"], ["--jam-spacing", "7"]):
        proc = subprocess.run([sys.executable, "-m", "estimation", "estimate", str(trips_csv), "--rho", "0.3", *extra],
                              capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 2 and proc.stdout == ""
        assert "needs --trajectories" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    proc = subprocess.run([sys.executable, "-m", "estimation", "estimate", str(trips_csv), "--rho", "0.3",
                           "--trajectories", str(traj_csv), "--length", "200", "--lanes", "0"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and "--lanes: must be an integer >= 1" in proc.stderr


@pytest.mark.slow
def test_a_real_sumo_fcd_file(net, tmp_path, capsys):
    """SUMO's own --fcd-output on the study's approach network: read, fed, and scored like the batch run."""
    import os
    import xml.etree.ElementTree as ET

    from estimation.sim.approach import pypi_sumo_home, sumo_binary

    routes = tmp_path / "r.rou.xml"
    routes.write_text('<routes><vType id="car" length="5" minGap="1.25"/>'
                      '<route id="r" edges="feeder approach exit"/>'
                      + "".join(f'<vehicle id="v{k}" type="car" route="r" depart="{4 * k}" departSpeed="max"/>'
                                for k in range(60)) + "</routes>")
    out = tmp_path / "fcd.xml"
    subprocess.run([sumo_binary("sumo"), "-n", str(net), "-r", str(routes), "--fcd-output", str(out),
                    "--step-length", "0.5", "--no-step-log", "true", "--no-warnings", "true", "--end", "900"],
                   check=True, capture_output=True, env=dict(os.environ, SUMO_HOME=pypi_sumo_home()))
    entry: dict[str, float] = {}
    exit_: dict[str, float] = {}
    for step in ET.parse(out).getroot():
        t = float(step.get("time"))
        for v in step:
            vid, lane = v.get("id"), v.get("lane")
            if lane == "approach_0":
                entry.setdefault(vid, t)
            elif vid in entry:
                exit_.setdefault(vid, t)
    ids = sorted(exit_, key=lambda v: entry[v])
    assert len(ids) == 60
    trips = Trips(vehicle_id=np.array(ids), entry=np.array([entry[v] for v in ids]),
                  exit=np.array([exit_[v] for v in ids]), is_probe=np.arange(60) % 2 == 0)
    write_trips_csv(trips, tmp_path / "trips.csv")
    args = ["estimate", str(tmp_path / "trips.csv"), "--rho", "0.5", "--json"]
    batch = run_json(args, capsys)
    stream = run_json([*args, "--trajectories", str(out), "--net", str(net), "--cycle", "120", "--green", "60"], capsys)
    assert stream["approach"] == "approach" and stream["stretch"]["length_m"] == pytest.approx(100.0)
    assert stream["position_reports"] > 30 * 10  # 30 probes, several reports each on 100 m
    assert stream["grid_rmse"] == pytest.approx(batch["grid_rmse"], rel=1e-12)


@pytest.mark.parametrize("model", ["paper", "trajectory"])
def test_the_streaming_run_writes_and_scores_each_second_s_variance(files, tmp_path, capsys, model):
    trips_csv, traj_csv, _ = files
    out = tmp_path / "stream.csv"
    summary = run_json(["estimate", str(trips_csv), "--rho", "0.3", "--json", "--model", model, "--trajectories",
                        str(traj_csv), "--length", "200", "--out", str(out)], capsys)
    rows = list(csv.DictReader(out.open()))
    var = np.array([float(r["variance"]) for r in rows])
    err = np.array([float(r["estimate"]) - float(r["truth"]) for r in rows])
    assert np.all(var > 0.0) and len(set(var.tolist())) > 10  # it moves with the probes
    inside = 100.0 * np.mean(np.abs(err) <= 1.959964 * np.sqrt(var) + 1e-9)
    assert summary["grid_calibration_pct"] == pytest.approx(inside)
    assert summary["grid_variance_mean"] == pytest.approx(var.mean())
    batch = run_json(["estimate", str(trips_csv), "--rho", "0.3", "--json"], capsys)
    assert batch["variance_mean"] > 0.0 and 0.0 <= batch["calibration_pct"] <= 100.0

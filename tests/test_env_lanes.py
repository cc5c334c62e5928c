"""Lane groups and the probe trajectory feed of ProbeCountIntersection-v0 (real SUMO)."""

from __future__ import annotations

import numpy as np
import pytest

from envs.layout import DISCHARGING

pytestmark = pytest.mark.slow


class Recorder:
    """A bring-your-own estimator that keeps every call, with positions and the signal."""

    def __init__(self, start_time, unit):
        self.unit = unit
        self.calls = []
        self.n = 0

    def probe_entered(self, t):
        self.calls.append(("entered", t))
        self.n += 1

    def probe_exited(self, t, entry_time, middle_time=None):
        self.calls.append(("exited", t, entry_time))
        self.n -= 1

    def probe_left(self, t):
        self.calls.append(("left", t))
        self.n -= 1

    def probe_position(self, t, probe, distance_m, speed_mps, lane):
        self.calls.append(("position", t, probe, distance_m, speed_mps, lane))

    def signal_changed(self, t, green):
        self.calls.append(("signal", t, green))

    def loop_passed(self, t, vehicles, probes):
        self.calls.append(("loop", t))

    def advance(self, now):
        pass

    def estimate(self):
        return float(self.n)


def _run(make_env, steps=120, seed=5, **kwargs):
    env = make_env(episode_seconds=5 * steps, lmp=0.3, estimator=Recorder, **kwargs)
    env.unwrapped.record_events = True
    env.reset(seed=seed)
    infos = []
    states = {}
    u = env.unwrapped

    def every(env_, t):
        states[t] = u.sumo_api.trafficlight.getRedYellowGreenState(u.tls_id)

    u.every_step = every
    for k in range(steps):
        infos.append(env.step(k // 6 % 4)[4])
    return env, infos, states


def test_a_probe_that_changes_lane_group_moves_from_one_estimate_to_the_other(make_env):
    env, infos, _ = _run(make_env)
    u = env.unwrapped
    events = u.probe_events
    assert any(e[0] == "left" for e in events)  # vehicles change lanes on the approaches
    unit_of = {}
    for e in events:
        if e[0] == "entered":
            assert e[3] not in unit_of or unit_of[e[3]] is None  # no probe is in two units at once
            unit_of[e[3]] = e[1]
        elif e[0] == "left":
            assert unit_of[e[3]] == e[1]
            unit_of[e[3]] = None
        elif e[0] == "exited":
            assert unit_of[e[3]] == e[1]
            unit_of[e[3]] = "out"
    # a lane group and its counter agree: each estimator counts the probes on its group
    assert np.array_equal([e.n for e in u.estimators], infos[-1]["probe_lane_counts"])
    assert np.array_equal(infos[-1]["estimated_lane_counts"], infos[-1]["probe_lane_counts"])
    # every probe exits from the group of the lane it crossed the stop bar on: its reports say so
    assert all(np.array_equal(i["probe_counts"], i["probe_lane_counts"][0::2] + i["probe_lane_counts"][1::2])
               for i in infos)
    assert all((i["true_lane_counts"] >= i["probe_lane_counts"]).all() for i in infos)
    env.close()


def test_probes_report_position_speed_and_lane_every_second_and_the_signal_its_greens(make_env):
    env, infos, states = _run(make_env, steps=60)
    u = env.unwrapped
    by_probe = {}
    for g, est in enumerate(u.estimators):
        group = u.lane_groups[g]
        positions = [c for c in est.calls if c[0] == "position"]
        for _, t, probe, distance, speed, lane in positions:
            assert isinstance(probe, int) and 0.0 <= distance <= group.length + 1e-6
            assert speed >= 0.0 and lane == 0  # one lane per group in the default scenario
            by_probe.setdefault(probe, []).append((t, distance))
    assert len(by_probe) > 20
    for track in by_probe.values():  # a probe's reports, whichever group it was in
        track.sort()
        times = [t for t, _ in track]
        assert np.all(np.diff(times) == 1.0)  # every second, once
        assert np.all(np.diff([d for _, d in track]) <= 1e-9)  # moving toward the stop bar
    for g, est in enumerate(u.estimators):
        # the signal: its first report at the start, then each change, as the state SUMO showed
        signal = [c for c in est.calls if c[0] == "signal"]
        assert signal[0][1] == float(u.config.begin_time)
        links = u.layout.group_links[g]
        for _, t, green in signal[1:]:
            assert green == any(states[t][i] in DISCHARGING for i in links)
        shown = [any(states[t][i] in DISCHARGING for i in links) for t in sorted(states)]
        assert len(signal) == 1 + sum(a != b for a, b in zip(shown, shown[1:])) + (shown[0] != signal[0][2])
    env.close()


def test_approach_granularity_keeps_one_count_per_approach_and_reports_lane_groups(make_env):
    env = make_env(episode_seconds=300, granularity="approach", signal_control="sumo")
    obs, info = env.reset(seed=3)
    assert obs.shape == (4 + 4 + 1,) and "estimated_lane_counts" not in info
    for _ in range(40):
        obs, _, _, _, info = env.step(0)
    assert len(env.unwrapped.estimators) == 4
    assert np.allclose(info["true_counts"], info["true_lane_counts"][0::2] + info["true_lane_counts"][1::2])
    api = env.unwrapped.sumo_api
    assert np.array_equal(info["true_counts"], [api.edge.getLastStepVehicleNumber(e) for e in env.unwrapped.approach_ids])
    env.close()


def _chain_network(folder):
    """A four-leg signal J whose north approach is three short edges and a side road: an upstream signal U,
    300 m to n1, 100 m to n2 (where a side road x joins, 80 m), 150 m to J; the other legs one 250 m edge."""
    import subprocess

    import sumolib

    folder.mkdir(parents=True, exist_ok=True)
    nodes = {"J": (0, 0, "traffic_light"), "n2": (0, 150, "priority"), "n1": (0, 250, "priority"),
             "U": (0, 550, "traffic_light"), "src": (0, 600, "priority"), "x": (-80, 150, "priority"),
             "e": (250, 0, "priority"), "s": (0, -250, "priority"), "w": (-250, 0, "priority")}
    edges = [("src_U", "src", "U", 50), ("U_n1", "U", "n1", 300), ("n1_n2", "n1", "n2", 100), ("n2_J", "n2", "J", 150),
             ("x_n2", "x", "n2", 80), ("J_n", "J", "src", 600)]
    for leg in "esw":
        edges += [(f"{leg}_in", leg, "J", 250), (f"{leg}_out", "J", leg, 150)]
    (folder / "c.nod.xml").write_text("<nodes>\n" + "".join(
        f'  <node id="{n}" x="{x}" y="{y}" type="{t}"/>\n' for n, (x, y, t) in nodes.items()) + "</nodes>\n")
    (folder / "c.edg.xml").write_text("<edges>\n" + "".join(
        f'  <edge id="{e}" from="{a}" to="{b}" numLanes="1" speed="13.89" length="{ln}"/>\n' for e, a, b, ln in edges)
        + "</edges>\n")
    net = folder / "c.net.xml"
    subprocess.run([sumolib.checkBinary("netconvert"), "-n", str(folder / "c.nod.xml"), "-e", str(folder / "c.edg.xml"),
                    "--no-turnarounds", "true", "--no-warnings", "true", "-o", str(net)], check=True, capture_output=True)
    flows = ['  <flow id="main" begin="0" end="3600" from="src_U" to="s_out" probability="0.15" departSpeed="max"/>',
             '  <flow id="side" begin="0" end="3600" from="x_n2" to="e_out" probability="0.08" departSpeed="max"/>',
             '  <flow id="cross" begin="0" end="3600" from="e_in" to="w_out" probability="0.1" departSpeed="max"/>',
             # vehicles whose trip ends inside the north stretch: they leave SUMO without crossing the stop bar
             '  <flow id="local" begin="0" end="3600" from="src_U" to="n1_n2" probability="0.05" departSpeed="max"/>']
    routes = folder / "c.rou.xml"
    routes.write_text("<routes>\n" + "\n".join(flows) + "\n</routes>\n")
    return {"net_file": str(net), "route_file": str(routes), "tls_id": "J"}


def test_an_approach_reaches_across_short_edges_to_its_length_and_stops_at_an_upstream_signal(tmp_path):
    from envs.layout_reader import read_layout

    files = _chain_network(tmp_path / "net")
    layout = read_layout(files["net_file"], "J", approach_length_m=400.0)
    north = next(ap for ap in layout.approaches if ap.edge == "n2_J")
    assert set(north.edges) == {"n2_J", "n1_n2", "U_n1", "x_n2"}
    starts = {sl.lane: sl.start for sl in north.stretch}
    # 400 m: all of n2_J and n1_n2, the last part of U_n1 (cut), and the whole side road
    assert starts["n2_J_0"] == starts["n1_n2_0"] == starts["x_n2_0"] == 0.0
    assert 150.0 < starts["U_n1_0"] < 170.0  # 300 - (400 - 150 - 100 - the junctions' internal lanes)
    assert north.length == pytest.approx(400.0)
    assert dict(north.entries) == {"U_n1_0": starts["U_n1_0"], "x_n2_0": 0.0}
    # shorter than its first edge: one edge, as the default scenario's
    short = read_layout(files["net_file"], "J", approach_length_m=100.0)
    assert next(ap for ap in short.approaches if ap.edge == "n2_J").edges == ("n2_J",)
    # a longer one stops at the upstream signal U
    long = next(ap for ap in read_layout(files["net_file"], "J", approach_length_m=2000.0).approaches if ap.edge == "n2_J")
    assert "src_U" not in long.edges and dict(long.entries)["U_n1_0"] == 0.0


def test_counts_and_probe_distances_on_a_stretch_of_several_edges(make_env, tmp_path):
    files = _chain_network(tmp_path / "net")
    env = make_env(**files, episode_seconds=900, lmp=0.5, estimator=Recorder, signal_control="sumo")
    env.reset(seed=2)
    u = env.unwrapped
    api = u.sumo_api
    north = next(i for i, ap in enumerate(u.layout.approaches) if ap.edge == "n2_J")
    stretch = {sl.lane: sl.start for sl in u.layout.approaches[north].stretch}
    checked = 0
    for _ in range(150):
        *_, info = env.step(0)
        on = [v for lane, start in stretch.items() for v in api.lane.getLastStepVehicleIDs(lane)
              if api.vehicle.getLanePosition(v) >= start]
        assert info["true_counts"][north] == len(on)
        probes_on = {v for v in on if u.junction.tracker.is_probe(v)}
        assert info["probe_counts"][north] == len(probes_on & set(u.junction.tracker.on_stretch))
        checked += len(on)
    assert checked > 500
    assert any(v.startswith("local") for v in u.junction.draws.probes)
    # a probe's reported distance is its driving distance to the stop bar
    est = u.estimators[u.junction.counts.unit_of_group[u.layout.group_of_lane["n2_J_0"]]]
    last = [c for c in est.calls if c[0] == "position" and c[1] == info["sim_time"]]
    assert last
    stop_bar = api.lane.getLength("n2_J_0")
    by_number = {rec[3]: vid for vid, rec in u.junction.tracker.on_stretch.items()}
    last = [c for c in last if "n2_J" in api.vehicle.getRoute(by_number[c[2]])]  # not those whose trip ends before
    assert last
    for _, _, probe, distance, _, _ in last:
        assert distance == pytest.approx(api.vehicle.getDrivingDistance(by_number[probe], "n2_J", stop_bar), abs=3.0)
    env.close()


@pytest.mark.parametrize("model", ["paper", "trajectory"])
def test_what_a_controller_reads_at_its_decisions_does_not_depend_on_an_observer_of_every_second(make_env, model):
    """A model that reads positions works through every second (its reports are complete then), whether or not
    something watches every step: the estimates at the decisions are the same both ways."""
    runs = []
    for watch in (False, True):
        env = make_env(episode_seconds=600, lmp=0.6, signal_control="sumo", estimator={"model": model})
        env.reset(seed=8)
        if watch:
            env.unwrapped.every_step = lambda u, t: u.unit_estimates()
        runs.append([env.step(0)[4]["estimated_lane_counts"] for _ in range(120)])
        env.close()
    assert all(np.array_equal(a, b) for a, b in zip(*runs))
    assert max(float(e.sum()) for e in runs[0]) > 5

"""Bring your own scenario: discovery from the signal's controlled lanes, late routes,
vehicles departing on an approach, sumocfg, and the truth checked against SUMO itself."""

from __future__ import annotations

import numpy as np
import pytest

from envs.layout import GREEN

pytestmark = pytest.mark.slow  # every test here starts SUMO


def test_byo_network_is_discovered_from_the_signals_controlled_lanes(make_env, byo):
    import sumolib

    env = make_env(net_file=byo["net_file"], route_file=byo["route_file"], tls_id="J", episode_seconds=60)
    u = env.unwrapped
    assert sorted(u.approach_ids) == ["e_in", "n_in", "s_in", "w_in"]
    net = sumolib.net.readNet(byo["net_file"], withPrograms=True)
    for ap in u.layout.approaches:
        assert len(ap.lanes) == 2
        assert ap.length == pytest.approx(net.getEdge(ap.edge).getLength()) == pytest.approx(byo["length"], abs=0.5)
        assert ap.jam_capacity == pytest.approx(2 * ap.length / 7.5)
    # greens are the green phases of netconvert's own program; each serves some approach
    program = list(net.getTLS("J").getPrograms().values())[-1]
    own_greens = [p.state for p in program.getPhases() if "y" not in p.state.lower() and any(c in GREEN for c in p.state)]
    assert list(u.green_states) == list(dict.fromkeys(own_greens))
    assert env.action_space.n == len(u.green_states) >= 2
    assert all(len(p) >= 1 for p in u.phase_approaches)
    assert set().union(*map(set, u.phase_approaches)) == {0, 1, 2, 3}
    assert u.demand_veh_h is None


def test_byo_late_begin_truth_matches_sumo_and_departures_on_an_approach_count(make_env, byo):
    env = make_env(net_file=byo["net_file"], route_file=byo["route_file"], tls_id="J", begin_time=300,
                   episode_seconds=600, delta_time=5)
    u = env.unwrapped
    u.record_events = True
    obs, info = env.reset(seed=9)
    assert info["sim_time"] == 300.0
    api = u.sumo_api
    rng = np.random.default_rng(0)
    saw_mid = False
    while True:
        obs, reward, _, truncated, info = env.step(int(rng.integers(0, env.action_space.n)))
        sumo_counts = [api.edge.getLastStepVehicleNumber(e) for e in u.approach_ids]
        assert list(info["true_counts"]) == sumo_counts
        ids = api.edge.getLastStepVehicleIDs("e_in")
        saw_mid |= any(v.startswith("mid.") for v in ids)
        if truncated:
            break
    assert info["sim_time"] == 900.0
    assert saw_mid
    entered = {e[3] for e in u.probe_events if e[0] == "entered"}
    mid_probes = {v for v in u.junction.draws.probes if v.startswith("mid.")}
    assert mid_probes and mid_probes <= entered  # departing on the approach counts as entering
    assert info["episode_summary"]["completed_trips"] > 20


def test_sumocfg_gives_the_same_episode_as_net_and_route_files(make_env, byo):
    a = make_env(sumocfg=byo["sumocfg"], tls_id="J", begin_time=300, episode_seconds=200)
    ra = [a.reset(seed=1)[0]] + [a.step(i % a.action_space.n)[0] for i in range(40)]
    a.close()
    b = make_env(net_file=byo["net_file"], route_file=byo["route_file"], tls_id="J", begin_time=300, episode_seconds=200)
    rb = [b.reset(seed=1)[0]] + [b.step(i % b.action_space.n)[0] for i in range(40)]
    assert all(np.array_equal(x, y) for x, y in zip(ra, rb))
    assert ra[-1][:4].sum() > 0


def test_byo_with_sumo_program_and_fusion_loops_runs(make_env, byo):
    env = make_env(net_file=byo["net_file"], route_file=byo["route_file"], tls_id="J", begin_time=300,
                   episode_seconds=300, signal_control="sumo", estimator={"rho_source": "entrance"}, lmp=0.5)
    env.unwrapped.record_events = True
    env.reset(seed=2)
    for _ in range(60):
        *_, info = env.step(0)
    loops = [e for e in env.unwrapped.probe_events if e[0] == "loop"]
    assert sum(e[3] for e in loops) > 30
    assert info["true_counts"].sum() > 0

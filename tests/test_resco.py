"""RESCO's maps as scenarios (envs/resco.py), the sumo_binary option and RESCO's delay from tripinfo."""

from __future__ import annotations

import importlib.util
import math
import os
import stat

import pytest

from envs import resco
from envs.config import EnvConfig
from estimation.checks import InputError

HAS_SUMO_RL = importlib.util.find_spec("sumo_rl") is not None
needs_maps = pytest.mark.skipif(not HAS_SUMO_RL, reason="the optional extra probecount[resco] (sumo-rl) is not installed")


def test_registry_has_every_map_with_rescos_timing():
    assert set(resco.MAPS) == {"cologne1", "ingolstadt1", "cologne3", "cologne8", "ingolstadt7", "ingolstadt21",
                               "grid4x4", "arterial4x4"}
    for m in resco.MAPS.values():
        assert m.episode_seconds == 3600.0 and m.detection_m == 200.0
        assert (m.delta_time, m.yellow_time) == ((5.0, 2.0) if m.name == "arterial4x4" else (10.0, 3.0))
    assert (resco.MAPS["cologne1"].begin, resco.MAPS["ingolstadt1"].begin) == (25200.0, 57600.0)
    assert len(resco.MAPS["ingolstadt21"].lights) == 21 and len(resco.MAPS["ingolstadt7"].lights) == 7
    assert [m.name for m in resco.MAPS.values() if m.single] == ["cologne1", "ingolstadt1"]


@needs_maps
def test_registry_resolves_the_installed_files():
    for m in resco.MAPS.values():
        net, route = m.files()
        assert os.path.isfile(net) and os.path.isfile(route) and net.endswith(m.net)


def test_missing_extra_names_it(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "sumo_rl" else real(name, *a))
    with pytest.raises(InputError, match=r"scenario 'resco:cologne1' needs the optional extra: "
                                         r"pip install 'probecount\[resco\]'"):
        EnvConfig(scenario="resco:cologne1")


def test_unknown_scenario():
    with pytest.raises(InputError, match="scenario must be one of resco:cologne1"):
        EnvConfig(scenario="resco:nowhere")


@needs_maps
def test_scenario_fields_overrides_and_round_trip():
    c = EnvConfig(scenario="resco:cologne1")
    assert (c.begin_time, c.episode_seconds, c.delta_time, c.yellow_time, c.all_red_time, c.min_green) == \
        (25200.0, 3600.0, 10.0, 3.0, 0.0, 0.0)
    assert c.approach_length_m == 200.0 and c.time_to_teleport == -1 and c.tripinfo
    assert c.tls_id == "GS_cluster_357187_359543" and c.net_file.endswith("cologne1.net.xml")
    assert EnvConfig.from_dict(c.to_dict()) == c and c.to_dict()["net_file"] is None
    short = EnvConfig(scenario="resco:cologne1", episode_seconds=300.0)  # not the default: it wins
    assert short.episode_seconds == 300.0 and short.delta_time == 10.0
    kept = EnvConfig(scenario="resco:cologne1", delta_time=5.0, scenario_overrides=("delta_time",))
    assert kept.delta_time == 5.0 and EnvConfig.from_dict(kept.to_dict()) == kept
    assert EnvConfig(scenario="resco:cologne1", delta_time=5.0).delta_time == 10.0  # the default: the scenario's
    with pytest.raises(InputError, match="net_file: scenario 'resco:cologne1' brings its own network"):
        EnvConfig(scenario="resco:cologne1", net_file=resco.MAPS["ingolstadt1"].files()[0],
                  route_file=resco.MAPS["ingolstadt1"].files()[1])
    with pytest.raises(InputError, match="scenario_overrides: 'lmp'"):
        EnvConfig(scenario="resco:cologne1", scenario_overrides=("lmp",))


@needs_maps
def test_command_line_scenario_options():
    from estimation.cli import Parser
    from train.options import add_scenario_options, env_config

    p = Parser()
    add_scenario_options(p)
    c = env_config(p.parse_args(["--scenario", "resco:ingolstadt1", "--delta-time", "5"]), observation="true")
    assert (c.begin_time, c.delta_time, c.tls_id, c.scenario_overrides) == (57600.0, 5.0, "gneJ207", ("delta_time",))
    assert c.backend == "auto"
    assert env_config(p.parse_args(["--scenario", "resco:cologne1", "--backend", "traci"]), observation="true").backend \
        == "traci"


def test_sumo_binary_must_be_executable(tmp_path):
    script = tmp_path / "sumo"
    script.write_text("#!/bin/sh\n")
    with pytest.raises(InputError, match="sumo_binary: not an executable file"):
        EnvConfig(sumo_binary=str(script))
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    assert EnvConfig(sumo_binary=str(script)).sumo_binary == str(script)
    with pytest.raises(InputError, match="sumo_binary: runs over TraCI"):
        EnvConfig(sumo_binary=str(script), backend="libsumo")


@needs_maps
def test_approaches_end_200_m_upstream():
    from envs.layout_reader import read_layout

    net, _ = resco.MAPS["cologne1"].files()
    long = read_layout(net, "GS_cluster_357187_359543", 7.5, 400.0)
    short = read_layout(net, "GS_cluster_357187_359543", 7.5, 200.0)
    assert max(a.length for a in long.approaches) > 300  # a 351 m stop-bar edge
    assert max(a.length for a in short.approaches) == pytest.approx(200.0)
    cut = [sl for a in short.approaches for sl in a.stretch if sl.offset == 0 and sl.start > 0]
    assert cut and all(sl.length - sl.start == pytest.approx(200.0) for sl in cut)


@needs_maps
@pytest.mark.slow
def test_short_cologne1_episode_reports_rescos_delay_from_tripinfo():
    import gymnasium as gym

    import envs

    env = gym.make(envs.ENV_ID, scenario="resco:cologne1", episode_seconds=300.0, observation="true")
    u = env.unwrapped
    u.keep_tripinfo = True
    try:
        env.reset(seed=20000)
        truncated, k = False, 0
        while not truncated:
            _obs, _r, _term, truncated, info = env.step((k // 3) % u.action_space.n)
            k += 1
        s = info["episode_summary"]
        path = u.tripinfo_path
        mean, n = resco.read_tripinfo_delay(path)
        assert n == s["tripinfo_entries"] > 50 and math.isfinite(s["resco_delay_s"])
        assert s["resco_delay_s"] == pytest.approx((mean * n + s["undeparted_delay_s"]) / (n + s["undeparted_veh"]))
        # every vehicle of the episode is an entry or waits to be inserted, as in the env's own all-vehicles delay
        assert n == s["completed_trips"] + s["vehicles_in_network"]
        assert s["resco_delay_s"] == pytest.approx(s["mean_delay_all_s"], rel=0.02)
        env.reset(seed=20001)  # SUMO was closed at the end: it starts again
        assert u.tripinfo_path != path
        os.unlink(path)
        u.keep_tripinfo = False
    finally:
        env.close()
    assert not os.path.exists(u.tripinfo_path)


def test_rule_based_controllers_default_to_rescos_guard_free_form_on_its_maps_only():
    from agents import RESCO_DEFAULTS, controller_config, make_controller, scenario_defaults

    # no map file is read: these run without the extra
    mp = make_controller("max-pressure", scenario="resco:cologne1")
    assert (mp.switch_threshold, mp.max_red_s, mp.hold_departures) == (0.0, None, None)
    own = make_controller("max-pressure")  # the default intersection keeps its guards
    assert (own.switch_threshold, own.max_red_s, own.hold_departures) == (5.0, 120.0, 3.0)
    assert scenario_defaults("max-pressure", None) == {} and scenario_defaults("actuated", "resco:cologne1") == {}
    # the given arguments win over the scenario's
    given = make_controller('max-pressure:{"switch_threshold": 5, "hold_departures": 3}', scenario="resco:cologne1")
    assert (given.switch_threshold, given.max_red_s, given.hold_departures) == (5.0, None, 3.0)
    assert make_controller("longest-queue", "resco:ingolstadt1", max_red_s=60.0).max_red_s == 60.0
    # the pressure controllers decide at the env's tempo (the map's step, which the scenario sets); on the default
    # intersection at their own
    for name in ("max-pressure-queue", "efficient-pressure"):
        c = make_controller(name, scenario="resco:arterial4x4")
        assert c.decision_s is None and "delta_time" not in c.env_overrides(EnvConfig(delta_time=5.0))
        assert make_controller(name).env_overrides(EnvConfig())["delta_time"] == 10.0
    # stop-bar-greedy keeps its own form (every second, ratio 2, margin 4: with the stall rule the best measured on
    # cologne1 and ingolstadt1), probe-actuated its tempo with actuated's minimum and maximum green, which RESCO's
    # env lacks; the default intersection's env gives them, so nothing changes there
    assert "stop-bar-greedy" not in RESCO_DEFAULTS and scenario_defaults("stop-bar-greedy", "resco:cologne1") == {}
    for scenario in ("resco:cologne1", None):
        greedy = make_controller("stop-bar-greedy", scenario=scenario)
        assert (greedy.decision_s, greedy.ratio, greedy.margin, greedy.stall_s) == (1.0, 2.0, 4.0, 10.0)
    pa = make_controller("probe-actuated", scenario="resco:ingolstadt1")
    assert (pa.decision_s, pa.min_green_s, pa.max_green_s) == (1.0, 10.0, 60.0)
    own = make_controller("probe-actuated")
    assert (own.min_green_s, own.max_green_s) == (None, None)  # the env's: 10 and 60 s on the default intersection
    assert EnvConfig().min_green == 10.0 and EnvConfig().max_green == 60.0
    assert make_controller("efficient-pressure").decision_s == 10
    config = controller_config("max-pressure", "resco:cologne1")
    assert config == {"switch_threshold": 0.0, "max_red_s": None, "min_waiting": 0.5, "hold_departures": None}


@needs_maps
@pytest.mark.slow
def test_evaluate_prints_and_records_the_defaults_it_used(capsys):
    import json

    from train.evaluate import main

    args = ["--controller", "max-pressure", "--scenario", "resco:cologne1", "--observation", "true", "--episodes",
            "1", "--episode-seconds", "60"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert ("controller arguments: switch_threshold=0.0, max_red_s=None, min_waiting=0.5, hold_departures=None "
            "(resco:cologne1's defaults: switch_threshold, max_red_s, hold_departures)") in out
    assert main([*args, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["controller_arguments"]["hold_departures"] is None
    assert result["scenario_defaults"] == {"switch_threshold": 0.0, "max_red_s": None, "hold_departures": None}
    assert main([*args[:2], "--observation", "true", "--episodes", "1", "--episode-seconds", "60", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["scenario_defaults"] == {} and result["controller_arguments"]["hold_departures"] == 3.0
    assert main(["--controller", "probe-actuated", "--scenario", "resco:cologne1", "--observation", "true",
                 "--episodes", "1", "--episode-seconds", "60"]) == 0
    assert ("controller arguments: decision_s=1.0, near_m=50.0, extend_at=0.5, skip_below=0.5, stall_s=10.0, "
            "min_green_s=10.0, max_green_s=60.0 (resco:cologne1's defaults: min_green_s, max_green_s)"
            ) in capsys.readouterr().out
    assert main(["--controller", "max-pressure-queue", "--scenario", "resco:cologne1", "--observation", "true",
                 "--episodes", "1", "--episode-seconds", "60", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["scenario_defaults"] == {"decision_s": None}
    assert result["controller_arguments"] == {"decision_s": None, "near_m": 140.0, "stall_s": 10.0}

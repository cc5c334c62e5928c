"""Bad arguments, the libsumo guard, the TraCI backend, SUMO errors, close(), memory over resets."""

from __future__ import annotations

import gc
import os

import numpy as np
import pytest

from envs import sumo as sumo_mod
from envs.intersection import ProbeCountIntersectionEnv
from envs.sumo import SumoError


@pytest.fixture
def no_sumo_start(monkeypatch):
    def refuse(self, args):
        raise AssertionError("SUMO was started")

    monkeypatch.setattr(sumo_mod.SumoSimulation, "start", refuse)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(observation="counts"), ["observation", "'estimated'", "'true'", "'probe'"]),
        (dict(lmp=0.0), ["lmp", "(0, 1]"]),
        (dict(lmp=1.5), ["lmp", "(0, 1]"]),
        (dict(estimator={"rho": -0.1}), ["rho", "(0, 1]"]),
        (dict(reward="speed"), ["reward", "'waiting'", "'queue'", "'pressure'"]),
        (dict(backend="gui"), ["backend", "'auto'", "'libsumo'", "'traci'"]),
        (dict(signal_control="fixed"), ["signal_control", "'agent'", "'sumo'"]),
        (dict(estimator={"rho_source": "upstream"}), ["rho_source", "'entrance'", "'middle'", "'exit'"]),
        (dict(estimator={"model": "ekf"}), ["model", "'paper'", "'improved'"]),
        (dict(estimator={"sample_size": 0}), ["sample_size"]),
        (dict(estimator={"sampel_size": 5}), ["estimator", "sampel_size"]),
        (dict(estimator="improved"), ["estimator", "FilterConfig", "'module:name'"]),
        (dict(sumo_program="fixed"), ["sumo_program", "'static'", "'actuated'"]),
        (dict(delta_time=2.5, step_length=1.0), ["delta_time", "step_length"]),
        (dict(min_green=30, max_green=20), ["max_green", "min_green"]),
        (dict(render_mode="window"), ["render_mode", "'rgb_array'", "'human'"]),
        (dict(render_fps=4), ["render_fps", "human"]),
        (dict(sumo_gui="yes"), ["sumo_gui"]),
        (dict(sumo_gui=True, backend="libsumo"), ["sumo_gui", "libsumo"]),
        (dict(initial_count=-1), ["initial_count"]),
        (dict(initial_count=float("nan")), ["initial_count"]),
        (dict(initial_count=2, estimator={"n0": 3}), ["initial_count", "n0"]),
        (dict(initial_count=2, estimator={"model": "trajectory"}), ["initial_count", "trajectory"]),
        (dict(tls_id="nosuch"), ["tls_id", "'nosuch'", "valid choices: C"]),
        (dict(net_file="/no/such.net.xml", route_file="/no/such.rou.xml"), ["net_file", "/no/such.net.xml"]),
        (dict(sumocfg="/no/such.sumocfg"), ["sumocfg", "/no/such.sumocfg"]),
    ],
)
def test_bad_arguments_raise_valueerror_naming_them_before_sumo_starts(kwargs, words, no_sumo_start, tmp_path):
    with pytest.raises(ValueError) as err:
        ProbeCountIntersectionEnv(cache_dir=str(tmp_path), **kwargs)
    for w in words:
        assert w in str(err.value), str(err.value)
    assert sumo_mod.libsumo_owner() is None  # nothing was reserved either


@pytest.mark.slow
def test_missing_route_file_and_unknown_tls_in_byo_network(byo, no_sumo_start):
    with pytest.raises(ValueError, match="route_file: no such file: /nope.rou.xml"):
        ProbeCountIntersectionEnv(net_file=byo["net_file"], route_file="/nope.rou.xml")
    with pytest.raises(ValueError, match=r"route_file.*need both"):
        ProbeCountIntersectionEnv(net_file=byo["net_file"])
    with pytest.raises(ValueError, match=r"tls_id 'C' is not a traffic light.*valid choices: J"):
        ProbeCountIntersectionEnv(net_file=byo["net_file"], route_file=byo["route_file"], tls_id="C")


@pytest.mark.slow
def test_a_second_running_libsumo_env_is_refused_at_reset_and_closing_frees_the_slot(make_env):
    first = make_env(episode_seconds=30, backend="libsumo")
    waiting = make_env(episode_seconds=30, backend="libsumo")  # constructing starts and reserves nothing
    assert sumo_mod.libsumo_owner() is None
    first.reset(seed=0)
    assert sumo_mod.libsumo_owner() is first
    with pytest.raises(RuntimeError, match=r"SubprocVecEnv.*backend=\"traci\""):
        waiting.reset(seed=0)
    first.step(0)  # the first one is untouched
    first.close()
    assert sumo_mod.libsumo_owner() is None
    waiting.reset(seed=0)
    assert waiting.step(0)[4]["sim_time"] == 5.0


@pytest.mark.slow
def test_auto_backend_runs_a_second_env_on_traci_with_the_same_trajectory(make_env):
    actions = [0, 1, 2, 3, 0, 2] * 4
    first = make_env(episode_seconds=120)
    second = make_env(episode_seconds=120)
    a = [first.reset(seed=4)[0]] + [first.step(x)[0] for x in actions]
    b = [second.reset(seed=4)[0]] + [second.step(x)[0] for x in actions]  # first still running
    assert (first.unwrapped.backend, second.unwrapped.backend) == ("libsumo", "traci")
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.slow
def test_traci_envs_live_side_by_side_and_match_libsumo(make_env):
    actions = [0, 1, 2, 3, 0, 0, 2, 1] * 5
    lib = make_env(episode_seconds=200)
    ref = [lib.reset(seed=4)[0]] + [lib.step(a)[0] for a in actions]
    lib.close()
    a = make_env(episode_seconds=200, backend="traci")
    b = make_env(episode_seconds=200, backend="traci")
    oa, ob = [a.reset(seed=4)[0]], [b.reset(seed=5)[0]]
    for act in actions:  # interleaved: both simulations alive at once
        oa.append(a.step(act)[0])
        ob.append(b.step(act)[0])
    assert all(np.array_equal(x, y) for x, y in zip(ref, oa))
    assert not all(np.array_equal(x, y) for x, y in zip(oa, ob))


def _bad_routes(tmp_path):
    path = tmp_path / "bad.rou.xml"
    # SUMO reads routes 200 s ahead: the broken one is parsed mid-episode, not at start
    path.write_text(
        "<routes>\n"
        '  <vehicle id="ok" depart="0"><route edges="NF N2C C2S"/></vehicle>\n'
        '  <vehicle id="ok2" depart="300"><route edges="NF N2C C2S"/></vehicle>\n'
        '  <vehicle id="broken" depart="1000"><route edges="NF nosuchedge"/></vehicle>\n'
        "</routes>\n"
    )
    return str(path)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_sumo_error_mid_episode_quotes_sumo_and_the_env_recovers(make_env, tmp_path, backend):
    probe = make_env(episode_seconds=30)  # only to get the default network's path
    net = probe.unwrapped.net_file
    probe.close()
    env = make_env(net_file=net, route_file=_bad_routes(tmp_path), tls_id="C", episode_seconds=900, backend=backend)
    env.reset(seed=0)
    with pytest.raises(SumoError) as err:
        for _ in range(180):
            env.step(0)
    assert "nosuchedge" in str(err.value) and "broken" in str(err.value)
    assert "at t=" in str(err.value)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)  # a fresh start after the error
    assert env.step(0)[4]["sim_time"] == 5.0
    env.close()
    env.close()  # idempotent


@pytest.mark.slow
def test_close_is_idempotent_and_reset_after_close_fails_clearly(make_env):
    env = make_env(episode_seconds=30)
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)
    other = make_env(episode_seconds=30)
    other.reset(seed=1)
    other.close()
    other.close()


def _rss() -> int:
    import psutil

    return psutil.Process(os.getpid()).memory_info().rss


@pytest.mark.slow
def test_500_resets_keep_memory_within_10_percent_of_after_50(make_env):
    env = make_env(episode_seconds=3600, observation="estimated")
    baseline = None
    for i in range(500):
        env.reset(seed=i)
        env.step(i % 4)
        env.step((i + 1) % 4)
        if i == 49:
            gc.collect()
            baseline = _rss()
    gc.collect()
    after = _rss()
    assert after <= 1.10 * baseline, (baseline, after)

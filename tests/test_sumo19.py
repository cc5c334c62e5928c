"""SUMO 1.9.2, the version RESCO was tested with, through ``sumo_binary`` (``make sumo19`` installs it in
.venv-sumo19; ``make test-sumo19`` runs these with it, and .ci/run installs it before ``make test``). Without it
they skip, saying how to get it. test_sweep.py's two spec tests of the sumo19 specs need it too."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SUMO19 = ROOT / ".venv-sumo19" / "bin" / "sumo"

pytestmark = [pytest.mark.slow, pytest.mark.sumo19,
              pytest.mark.skipif(not os.access(SUMO19, os.X_OK), reason="SUMO 1.9.2 is not installed: make sumo19"),
              pytest.mark.skipif(importlib.util.find_spec("sumo_rl") is None,
                                 reason="RESCO's maps need the optional extra probecount[resco] (sumo-rl)")]


def test_a_cologne1_episode_runs_on_sumo_1_9_2_with_rescos_delay_from_tripinfo(make_env):
    env = make_env(scenario="resco:cologne1", sumo_binary=str(SUMO19), episode_seconds=300.0, observation="true")
    obs, info = env.reset(seed=10000)
    u = env.unwrapped
    assert u.backend == "traci" and "1.9.2" in u.sumo_api.getVersion()[1]
    truncated, k = False, 0
    while not truncated:
        obs, reward, _term, truncated, info = env.step((k // 3) % u.action_space.n)
        assert env.observation_space.contains(obs) and math.isfinite(reward)
        k += 1
    s = info["episode_summary"]
    # that SUMO has no trip statistics: the env's own delay is NaN, RESCO's comes from the tripinfo file
    assert math.isnan(s["mean_delay_s"]) and math.isnan(s["completed_trips"])
    assert s["tripinfo_entries"] > 50 and math.isfinite(s["resco_delay_s"]) and s["resco_delay_s"] > 0


def test_the_evaluate_command_runs_a_sumo19_spec_controller(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "train.evaluate", "--scenario", "resco:cologne1", "--sumo-binary",
                           str(SUMO19), "--controller", 'max-pressure:{"switch_threshold": 0, "max_red_s": null, '
                           '"hold_departures": null}', "--observation", "true", "--episodes", "1", "--episode-seconds",
                           "300", "--json"], capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout)
    assert result["mean_delay_s"] is None and result["resco_delay_s"] > 0  # RESCO's delay, as the specs report it


def test_sumo_gui_is_found_beside_the_sumo19_binary():
    from envs.config import EnvConfig

    config = EnvConfig(scenario="resco:cologne1", sumo_binary=str(SUMO19), sumo_gui=True)
    assert config.sumo_gui and config.backend == "auto" and os.access(SUMO19.parent / "sumo-gui", os.X_OK)

"""sumo-gui over TraCI (``sumo_gui=True``, ``--sumo-gui``): a real sumo-gui on a real Xvfb display, its probes
coloured as in the frames, changing no observation, reward or info; and ``python -m envs.screenshots``, which makes
docs/env.md's pictures of the window and of sumo-gui."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from envs.render import PROBE_COLOR, VEHICLE_COLOR
from envs.screenshots import virtual_display
from envs.sumo import SumoError
from tests.fingerprints import DATA, run_case

ROOT = Path(__file__).resolve().parents[1]
RECORDED = json.loads(DATA.read_text())
needs_xvfb = pytest.mark.skipif(shutil.which("Xvfb") is None,
                                reason="Xvfb is not installed (Debian: apt-get install -y xvfb; .ci/run installs it)")


@pytest.mark.slow
def test_sumo_gui_without_a_display_is_a_sumo_error_naming_it_before_anything_starts(make_env, no_display):
    env = make_env(episode_seconds=60, sumo_gui=True)
    with pytest.raises(SumoError, match="DISPLAY is not set"):
        env.reset(seed=0)
    assert not env.unwrapped.core.running


def test_sumo_gui_refuses_libsumo_and_a_binary_without_its_gui(tmp_path):
    from envs.config import EnvConfig
    from estimation.checks import InputError

    with pytest.raises(InputError, match="sumo_gui: sumo-gui runs over TraCI"):
        EnvConfig(sumo_gui=True, backend="libsumo")
    sumo = tmp_path / "bin" / "sumo"
    sumo.parent.mkdir()
    sumo.write_text("#!/bin/sh\n")
    sumo.chmod(0o755)
    with pytest.raises(InputError, match="no sumo-gui beside sumo_binary"):
        EnvConfig(sumo_gui=True, sumo_binary=str(sumo))
    (tmp_path / "bin" / "sumo-gui").write_text("#!/bin/sh\n")
    (tmp_path / "bin" / "sumo-gui").chmod(0o755)
    assert EnvConfig(sumo_gui=True, sumo_binary=str(sumo)).sumo_gui


@pytest.mark.slow  # starts Xvfb and sumo-gui
@needs_xvfb
def test_sumo_gui_runs_over_traci_with_probes_coloured_and_changes_no_number():
    steps = 40
    seen = {}

    def look(env):
        if env.sim_time < 100:
            return
        api = env.sumo_api
        seen["views"] = api.gui.getIDList()
        for vid in api.vehicle.getIDList():
            colour = tuple(api.vehicle.getColor(vid))[:3]
            assert colour == (PROBE_COLOR if env.junction.tracker.is_probe(vid) else VEHICLE_COLOR), vid
            seen["probes"] = seen.get("probes", 0) + env.junction.tracker.is_probe(vid)
            seen["vehicles"] = seen.get("vehicles", 0) + 1

    with virtual_display():
        got = run_case("default", keys=RECORDED["default"]["keys"], overrides={"sumo_gui": True}, steps=steps,
                       each_step=look)["digests"]
    assert got == RECORDED["default"]["digests"][:steps + 1]  # sumo-gui, over TraCI: the same numbers
    assert seen["views"] == ("View #0",) and 0 < seen["probes"] < seen["vehicles"]


@pytest.mark.slow  # starts Xvfb and sumo-gui
@needs_xvfb
def test_the_screenshots_command_pictures_the_window_and_sumo_gui(tmp_path):
    import pygame

    out = tmp_path / "figures"
    proc = subprocess.run([sys.executable, "-m", "envs.screenshots", "--out", str(out), "--steps", "10"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    names = sorted(p.name for p in out.iterdir())
    assert names == ["env_frame.png", "env_sumo_gui.png", "env_window.png"]
    frame, gui, window = (pygame.surfarray.array3d(pygame.image.load(str(out / n))) for n in names)
    assert np.array_equal(frame, window)  # the window shows the frame of the same state
    # sumo-gui's picture: its probes drawn in the probes' orange, the other vehicles in blue
    for colour in (PROBE_COLOR, VEHICLE_COLOR):
        assert int(np.all(np.abs(gui.astype(int) - colour) <= 12, axis=-1).sum()) > 50, colour


def test_the_command_line_takes_sumo_gui_as_a_scenario_option(monkeypatch):
    from train.evaluate import build_parser
    from train.options import env_config, given_options

    args = build_parser().parse_args(["--controller", "actuated"])
    assert args.sumo_gui is None and "--sumo-gui" not in given_options(args) and not env_config(args).sumo_gui
    monkeypatch.setenv("DISPLAY", ":99")  # only looked at: nothing connects to it here
    args = build_parser().parse_args(["--controller", "actuated", "--sumo-gui"])
    assert env_config(args).sumo_gui and "--sumo-gui" in given_options(args)


def test_sumo_gui_without_a_display_is_one_line_exit_2_before_sumo_starts(tmp_path):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "DISPLAY": "", "WAYLAND_DISPLAY": ""}
    proc = subprocess.run([sys.executable, "-m", "train.evaluate", "--controller", "actuated", "--sumo-gui",
                           "--episodes", "1"], capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and proc.stdout == "" and len(lines) == 1, proc.stderr[-2000:]
    assert "--sumo-gui" in lines[0] and "DISPLAY" in lines[0] and not any(tmp_path.iterdir())

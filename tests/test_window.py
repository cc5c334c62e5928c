"""The window of ``render_mode="human"``: a real pygame, headless with SDL's dummy video driver (as highway-env's
tests run it). It shows the frame of every reset and step, says before SUMO starts that it has no display, and
changes no observation, reward or info."""

from __future__ import annotations

import json

import numpy as np
import pytest

from envs.window import Window
from tests.fingerprints import DATA, run_case

RECORDED = json.loads(DATA.read_text())
pytest.importorskip("highway_env")


def screen(window: Window) -> np.ndarray:
    return np.transpose(window._pygame.surfarray.array3d(window.screen), (1, 0, 2))


def test_the_window_paces_at_the_envs_render_fps_unless_told():
    assert Window("t", None, {"render_fps": 4}).fps == 4.0
    assert Window("t", 0, {"render_fps": 4}).fps == 0.0 and Window("t", 12.5).fps == 12.5
    assert Window("t").screen is None  # nothing is opened before the first frame


@pytest.mark.slow
def test_human_mode_shows_each_reset_and_step_in_the_window_and_render_returns_none(make_env, dummy_video):
    env = make_env(episode_seconds=120, render_mode="human", render_fps=0, lmp=0.5)
    env.reset(seed=3)
    window = env.unwrapped.window
    assert window.screen is not None and window.title == "ProbeCountIntersection-v0: C"
    for _ in range(6):
        env.step(0)
    u = env.unwrapped
    shown = screen(window)
    assert np.array_equal(shown, u.junction.frame(u.sumo_api, u.net_file))  # the frame of this very step
    assert env.render() is None
    # closing the window (its QUIT event) stops the showing, not the episode
    pygame = window._pygame
    pygame.event.post(pygame.event.Event(pygame.QUIT))
    env.step(0)
    assert window.closed and window.screen is None
    obs, *_ = env.step(0)
    assert obs.shape == env.observation_space.shape
    env.close()


@pytest.mark.slow
def test_human_mode_without_a_display_says_so_before_sumo_starts(make_env, no_display):
    env = make_env(episode_seconds=60, render_mode="human")
    with pytest.raises(RuntimeError, match=r"needs a display.*DISPLAY.*SDL_VIDEODRIVER=dummy"):
        env.reset(seed=0)
    assert not env.unwrapped.core.running


@pytest.mark.slow
@pytest.mark.parametrize("name,steps", [("default", 60), ("arterial", 15)])
def test_the_window_changes_no_observation_reward_or_info(name, steps, dummy_video):
    got = run_case(name, keys=RECORDED[name]["keys"], overrides={"render_mode": "human", "render_fps": 0},
                   steps=steps)["digests"]
    assert got == RECORDED[name]["digests"][:steps + 1]

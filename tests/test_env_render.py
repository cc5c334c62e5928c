"""render_mode="rgb_array": highway-env graphics (the optional `render` extra), imported lazily."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from envs.render import LABEL_COLOR, PROBE_COLOR, SIGNAL_COLORS, VEHICLE_COLOR

pytestmark = pytest.mark.slow  # every test here starts SUMO


def pixels(frame: np.ndarray, color: tuple[int, int, int]) -> int:
    return int(np.all(frame == np.array(color, dtype=np.uint8), axis=-1).sum())


def test_frame_is_rgb_uint8_with_probes_in_their_colour_and_signal_heads(make_env):
    pytest.importorskip("highway_env")
    env = make_env(episode_seconds=300, render_mode="rgb_array", lmp=0.3)
    env.reset(seed=2)
    for _ in range(30):
        env.step(0)
    frame = env.render()
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8
    assert pixels(frame, PROBE_COLOR) > 50 and pixels(frame, VEHICLE_COLOR) > 50
    state = env.unwrapped.sumo_api.trafficlight.getRedYellowGreenState("C")
    assert "G" in state and "r" in state
    assert pixels(frame, SIGNAL_COLORS["G"]) > 0 and pixels(frame, SIGNAL_COLORS["r"]) > 0
    # each approach's estimated and true counts are written beside it: other estimates, other pixels
    assert pixels(frame, LABEL_COLOR) > 100
    u = env.unwrapped
    u.estimators[0].estimate = lambda: 99.0
    relabelled = env.render()
    changed = np.any(relabelled != frame, axis=-1)
    assert 0 < changed.sum() < 2000  # only the label of approach 0 changed
    # same traffic with every vehicle a probe: nothing left in the non-probe colour
    env.close()
    everyone = make_env(episode_seconds=300, render_mode="rgb_array", lmp=1.0)
    everyone.reset(seed=2)
    for _ in range(30):
        everyone.step(0)
    frame = everyone.render()
    assert pixels(frame, VEHICLE_COLOR) == 0 and pixels(frame, PROBE_COLOR) > 100


def test_no_render_mode_renders_nothing_and_a_missing_extra_is_explained(make_env, monkeypatch):
    env = make_env(episode_seconds=30)
    env.reset(seed=0)
    assert env.render() is None
    env.close()
    monkeypatch.setitem(sys.modules, "highway_env", None)  # as if not installed
    monkeypatch.setitem(sys.modules, "highway_env.road.graphics", None)
    env = make_env(episode_seconds=30, render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(ImportError, match=r"highway-env"):
        env.render()

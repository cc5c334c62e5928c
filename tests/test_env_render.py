"""render_mode="rgb_array": highway-env graphics (the optional `render` extra), imported lazily. The frame: probes in
their colour, signal heads larger than dots, label boxes that never overlap, a panel with the clock, the green and a
legend, a mark where halted vehicles stand beyond the map; and drawing it changes no observation, reward or info."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from envs.render import (
    LABEL_COLOR,
    LABEL_TEMPLATE,
    PANEL_COLOR,
    PANEL_TEXT_COLOR,
    PROBE_COLOR,
    QUEUE_COLOR,
    SIGNAL_COLORS,
    VEHICLE_COLOR,
    IntersectionRenderer,
    unit_labels,
)
from tests.fingerprints import DATA, run_case

pytestmark = pytest.mark.slow  # every test here starts SUMO (or netconvert)
pytest.importorskip("highway_env")

MAP = 600  # the map's side (pixels); the panel is below it


def pixels(frame: np.ndarray, color: tuple[int, int, int]) -> int:
    return int(np.all(frame == np.array(color, dtype=np.uint8), axis=-1).sum())


def test_frame_is_rgb_uint8_with_probes_in_their_colour_and_signal_heads(make_env):
    env = make_env(episode_seconds=300, render_mode="rgb_array", lmp=0.3)
    env.reset(seed=2)
    for _ in range(30):
        env.step(0)
    frame = env.render()
    renderer = env.unwrapped.junction._renderer
    assert frame.shape == (MAP + renderer.panel_px, MAP, 3) and frame.dtype == np.uint8
    assert pixels(frame, PROBE_COLOR) > 50 and pixels(frame, VEHICLE_COLOR) > 50
    state = env.unwrapped.sumo_api.trafficlight.getRedYellowGreenState("C")
    assert "G" in state and "r" in state
    # each approach's estimated and true counts are written beside it: other estimates, other pixels
    assert pixels(frame[:MAP], LABEL_COLOR) > 100
    u = env.unwrapped
    u.estimators[0].estimate = lambda: 99.0
    relabelled = env.render()
    changed = np.any(relabelled != frame, axis=-1)
    assert 0 < changed.sum() < 2000  # only the label of approach 0 changed
    # same traffic with every vehicle a probe: nothing left in the non-probe colour on the map
    env.close()
    everyone = make_env(episode_seconds=300, render_mode="rgb_array", lmp=1.0)
    everyone.reset(seed=2)
    for _ in range(30):
        everyone.step(0)
    frame = everyone.render()
    assert pixels(frame[:MAP], VEHICLE_COLOR) == 0 and pixels(frame[:MAP], PROBE_COLOR) > 100


def test_signal_heads_are_discs_half_a_lane_wide_not_dots(make_env):
    env = make_env(episode_seconds=60, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    renderer = env.unwrapped.junction._renderer
    assert renderer.head_radius >= 5
    state = env.unwrapped.sumo_api.trafficlight.getRedYellowGreenState("C")
    for letter in set(state):  # every head of that colour has at least the pixels of a disc of radius 4
        heads = sum(1 for index, _ in renderer.heads if state[index] == letter)
        assert pixels(frame[:MAP], SIGNAL_COLORS[letter]) >= heads * math.pi * 4 ** 2, letter


def renderers(env) -> list[IntersectionRenderer]:
    u = env.unwrapped
    junctions = list(u.junctions.values()) if hasattr(u, "junctions") else [u.junction]
    return [IntersectionRenderer(j.layout, u.net_file, units=unit_labels(j.units)) for j in junctions]


@pytest.mark.parametrize("scenario", ["default", "approach", "byo", "arterial", "resco:cologne1",
                                      "resco:ingolstadt1", "resco:cologne3", "resco:grid4x4"])
def test_label_boxes_never_overlap_lie_in_the_map_and_hold_their_widest_text(scenario, byo, tmp_path):
    import envs
    from envs.intersection import ProbeCountIntersectionEnv

    cache = str(tmp_path)
    if scenario == "arterial":
        env = envs.parallel_env(cache_dir=cache)
    elif scenario == "resco:grid4x4" or scenario == "resco:cologne3":
        pytest.importorskip("sumo_rl")
        env = envs.parallel_env(scenario=scenario)
    elif scenario.startswith("resco:"):
        pytest.importorskip("sumo_rl")
        env = ProbeCountIntersectionEnv(scenario=scenario)
    elif scenario == "byo":
        env = ProbeCountIntersectionEnv(net_file=byo["net_file"], route_file=byo["route_file"], cache_dir=cache)
    else:
        env = ProbeCountIntersectionEnv(cache_dir=cache, granularity="lane" if scenario == "default" else "approach")
    try:
        for r in renderers(env):
            rects = [rect for rect, _ in r.label_rects]
            assert sum(len(m) for _, m in r.label_rects) == len(r.units)  # every unit has its line
            for i, a in enumerate(rects):
                assert 0 <= a.left and 0 <= a.top and a.right <= r.size and a.bottom <= r.size, (scenario, a)
                assert not any(a.colliderect(b) for b in rects[i + 1:]), (scenario, rects)
            for rect, members in r.label_rects:
                widest = max(r.font.size(r.units[u][1] + LABEL_TEMPLATE)[0] for u in members)
                assert widest <= rect.width and len(members) * r.font.get_linesize() <= rect.height
    finally:
        env.close()


def test_the_panel_has_the_clock_the_green_and_a_legend(make_env):
    env = make_env(episode_seconds=300, render_mode="rgb_array", delta_time=1.0)
    env.reset(seed=0)
    for _ in range(12):  # past the minimum green
        env.step(0)
    env.render()
    u = env.unwrapped
    r = u.junction._renderer
    assert r.green_names == ["N/S R+T", "N/S L", "E/W R+T", "E/W L"]
    state = u.sumo_api.trafficlight.getRedYellowGreenState("C")
    assert r.green_text(state, u.signal) == f"green 1/4: N/S R+T, shown {u.signal.elapsed:.0f} s"
    first = env.render()
    panel = first[MAP:]
    assert pixels(panel, PANEL_COLOR) > 0.5 * panel.shape[0] * panel.shape[1]
    assert pixels(panel, PANEL_TEXT_COLOR) > 200 and pixels(panel, QUEUE_COLOR) > 20  # text, the legend's swatches
    for colour in (PROBE_COLOR, VEHICLE_COLOR, SIGNAL_COLORS["G"], SIGNAL_COLORS["y"], SIGNAL_COLORS["r"]):
        assert pixels(panel, colour) > 10, colour
    env.step(2)  # switch to E-W: yellow (3 s), then all-red, then E-W's green
    state = u.sumo_api.trafficlight.getRedYellowGreenState("C")
    assert u.signal.in_transition
    assert r.green_text(state, u.signal) in ("yellow, then green 3/4: E/W R+T", "all-red, then green 3/4: E/W R+T")
    later = env.render()
    assert np.any(later[MAP:] != panel)  # the clock and the signal moved on


def halted_beyond(api, edge: str, center: tuple[float, float], half: float) -> int:
    n = 0
    for vid in api.edge.getLastStepVehicleIDs(edge):
        x, y = api.vehicle.getPosition(vid)
        if max(abs(x - center[0]), abs(y - center[1])) > half and api.vehicle.getSpeed(vid) < 0.1:
            n += 1
    return n


def test_a_queue_that_runs_off_the_map_is_marked_at_its_edge_with_its_halted_vehicles(make_env):
    env = make_env(episode_seconds=900, render_mode="rgb_array", max_green=900, demand_scale=1.5)
    env.reset(seed=2)
    frame = env.render()
    r = env.unwrapped.junction._renderer
    assert r.queue_marks == [] and pixels(frame[:MAP], QUEUE_COLOR) == 0  # an empty road
    for _ in range(80):  # N-S green for 400 s: E-W queues back up past the map's 100 m
        env.step(0)
    frame = env.render()
    api, u = env.unwrapped.sumo_api, env.unwrapped
    marked = {a: n for a, n, _ in r.queue_marks}
    expected = {a: halted_beyond(api, edge, r.center, r.view_m / 2) for a, edge in enumerate(u.approach_ids)}
    assert marked == {a: n for a, n in expected.items() if n}
    assert {r.sides[a] for a in marked} >= {"E", "W"} and min(marked.values()) > 0
    for _, _, (x, y) in r.queue_marks:  # at the map's edge, in its colour
        assert min(x, y, MAP - 1 - x, MAP - 1 - y) <= 3 * r.head_radius + 1
        assert pixels(frame[max(0, y - 20):y + 20, max(0, x - 20):x + 20], QUEUE_COLOR) > 20


RECORDED = json.loads(DATA.read_text())


@pytest.mark.parametrize("name,steps", [("default", 60), ("default-trajectory", 40), ("arterial", 20)])
def test_drawing_every_step_changes_no_observation_reward_or_info(name, steps):
    got = run_case(name, keys=RECORDED[name]["keys"], overrides={"render_mode": "rgb_array"}, steps=steps,
                   each_step=lambda env: env.render())["digests"]
    assert got == RECORDED[name]["digests"][:steps + 1]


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

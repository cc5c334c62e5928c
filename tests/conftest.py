"""Every fixture of the test suite.

- ``approach``: a synthetic signalized approach built from a seed (no SUMO); ``synthetic``
  builds others (``synthetic(seed=2, headway_s=3.5)``).
- ``make_env``: builds environments (the default scenario cached per session) and closes every
  one after the test, so that a failing test never leaves the process's libsumo slot taken.
- ``byo``: a bring-your-own four-leg network built with netconvert's own signal program;
  ``byo_network(folder, ...)`` builds others.
- ``dummy_video``: SDL's dummy video driver (a pygame window without a screen); ``no_display``: no display at
  all.

Tests that start SUMO or train a policy are marked ``slow`` (``pytest -m "not slow"`` is the
fast loop, ``make test-fast``).

Every process a test starts imports this checkout's code: the checkout's folder is put first on
``PYTHONPATH`` (a script run by path, ``python train/ppo.py``, and its worker processes would otherwise
import whatever checkout the venv's editable install points at).

``make test`` runs the suite on every core (pytest-xdist, ``-n auto --dist loadgroup``). The tests of one
``xdist_group`` run on one worker, one after another: ``"ray"``, the tests that start Ray (never two Ray
clusters at once), and ``"study"``, the tests sharing the study's simulations (a module fixture, made once).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from estimation.trips import Trips

ROOT = Path(__file__).resolve().parents[1]
if os.environ.get("PYTHONPATH", "").split(os.pathsep)[0] != str(ROOT):
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)


def pytest_collection_modifyitems(config, items):
    """On xdist's workers, the slow tests first (each worker collects, and all sort alike): with the longest
    work handed out first, the fast tests fill the workers' ends instead of a 45 s test starting last.

    ``--dist loadgroup`` hands out each xdist_group first anyway (larger work units first), then single tests
    in this order.
    """
    if os.environ.get("PYTEST_XDIST_WORKER"):
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable: collection order within


def synthetic_approach(seed: int = 0, vehicles: int = 600, headway_s: float = 4.0, free_flow_s: float = 36.0,
                       cycle_s: float = 120.0, green_s: float = 57.0, discharge_s: float = 2.0,
                       step: float = 1.0) -> Trips:
    """Poisson arrivals to a signal with a queue discharging at ``discharge_s`` during green.

    Times are rounded to ``step`` like a simulator's records, so ties occur.
    """
    rng = np.random.default_rng(seed)
    entry = np.round(np.cumsum(rng.exponential(headway_s, vehicles)) / step) * step
    exit_ = np.empty(vehicles)
    last = -np.inf
    for i, t_in in enumerate(entry):
        t = max(t_in + free_flow_s, last + discharge_s)
        if t % cycle_s > green_s:
            t = (t // cycle_s + 1) * cycle_s
        exit_[i] = t
        last = t
    exit_ = np.round(exit_ / step) * step
    middle = np.round((entry + free_flow_s / 2) / step) * step
    middle = np.minimum(np.maximum(middle, entry), exit_)
    return Trips(vehicle_id=np.array([f"v{i}" for i in range(vehicles)]), entry=entry, exit=exit_,
                 is_probe=rng.random(vehicles) < 0.3, middle=middle)


def build_byo_network(folder: Path, length: float = 250.0, lanes: int = 2, late_begin: float = 300.0) -> dict:
    """A four-leg intersection, ``lanes`` lanes per approach, netconvert's default signal program.

    Routes start at ``late_begin``; a quarter of the vehicles depart on an approach edge
    itself (they must count as entering at their departure).
    """
    import sumolib

    folder.mkdir(parents=True, exist_ok=True)
    r = length + 20.0
    legs = {"n": (0, r), "e": (r, 0), "s": (0, -r), "w": (-r, 0)}
    nodes = ['<nodes>', '  <node id="J" x="0" y="0" type="traffic_light"/>']
    edges = ["<edges>"]
    for leg, (x, y) in legs.items():
        nodes.append(f'  <node id="{leg}" x="{x}" y="{y}" type="priority"/>')
        edges.append(f'  <edge id="{leg}_in" from="{leg}" to="J" numLanes="{lanes}" speed="13.89" length="{length:g}"/>')
        edges.append(f'  <edge id="{leg}_out" from="J" to="{leg}" numLanes="{lanes}" speed="13.89" length="150"/>')
    nodes.append("</nodes>")
    edges.append("</edges>")
    (folder / "byo.nod.xml").write_text("\n".join(nodes) + "\n")
    (folder / "byo.edg.xml").write_text("\n".join(edges) + "\n")
    net = folder / "byo.net.xml"
    subprocess.run([sumolib.checkBinary("netconvert"), "-n", str(folder / "byo.nod.xml"), "-e", str(folder / "byo.edg.xml"),
                    "--no-turnarounds", "true", "--no-warnings", "true", "-o", str(net)], check=True, capture_output=True)
    flows = ["<routes>"]
    k = 0
    pairs = [("n", "s"), ("s", "n"), ("e", "w"), ("w", "e"), ("n", "e"), ("e", "s"), ("s", "w"), ("w", "n")]
    for a, b in pairs:
        flows.append(f'  <flow id="f{k}" begin="{late_begin:g}" end="{late_begin + 3000:g}" from="{a}_in" to="{b}_out" '
                     f'probability="0.08" departLane="best" departSpeed="max"/>')
        k += 1
    # vehicles that depart part-way along an approach
    flows.append(f'  <flow id="mid" begin="{late_begin:g}" end="{late_begin + 3000:g}" from="e_in" to="w_out" '
                 f'probability="0.05" departLane="best" departPos="{length / 2:g}" departSpeed="max"/>')
    flows.append("</routes>")
    routes = folder / "byo.rou.xml"
    routes.write_text("\n".join(flows) + "\n")
    cfg = folder / "byo.sumocfg"
    cfg.write_text(f'<configuration><input><net-file value="{net.name}"/><route-files value="{routes.name}"/>'
                   f"</input></configuration>\n")
    return {"net_file": str(net), "route_file": str(routes), "sumocfg": str(cfg), "tls_id": "J", "length": length}


@pytest.fixture(scope="session")
def approach() -> Trips:
    return synthetic_approach()


@pytest.fixture(scope="session")
def synthetic():
    """``synthetic(**kwargs)``: a synthetic approach (see :func:`synthetic_approach`)."""
    return synthetic_approach


@pytest.fixture
def make_env(tmp_path_factory):
    """``make_env(**kwargs)`` builds an environment (default scenario cached per session); all are closed after the test."""
    from envs.intersection import ProbeCountIntersectionEnv

    made: list = []
    cache = tmp_path_factory.getbasetemp() / "env-cache"

    def factory(**kwargs):
        kwargs.setdefault("cache_dir", str(cache))
        env = ProbeCountIntersectionEnv(**kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


@pytest.fixture(scope="session")
def byo_network():
    """``byo_network(folder, length=250, lanes=2, late_begin=300)``: build a bring-your-own network."""
    return build_byo_network


@pytest.fixture(scope="session")
def byo(tmp_path_factory) -> dict:
    return build_byo_network(tmp_path_factory.mktemp("byo"))


@pytest.fixture
def dummy_video(monkeypatch):
    """pygame's display without a screen (SDL's dummy video driver), as highway-env's headless runs use it."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")


@pytest.fixture
def no_display(monkeypatch):
    """No display at all: neither X11's nor Wayland's, and no SDL video driver asked for."""
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)

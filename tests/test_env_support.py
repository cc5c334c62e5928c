"""Helpers shared by the environment tests: a second network built with netconvert's own
signal program, and a fixture that closes every environment a test made (a test that
fails must not leave the process's one libsumo slot taken)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from envs.intersection import ProbeCountIntersectionEnv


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


@pytest.fixture
def make_env(tmp_path_factory):
    """``make_env(**kwargs)`` builds an environment (default scenario cached per session); all are closed after the test."""
    made: list[ProbeCountIntersectionEnv] = []
    cache = tmp_path_factory.getbasetemp() / "env-cache"

    def factory(**kwargs) -> ProbeCountIntersectionEnv:
        kwargs.setdefault("cache_dir", str(cache))
        env = ProbeCountIntersectionEnv(**kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


@pytest.fixture(scope="session")
def byo(tmp_path_factory) -> dict:
    return build_byo_network(tmp_path_factory.mktemp("byo"))

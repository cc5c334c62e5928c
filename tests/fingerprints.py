"""Fingerprints of the environments' behaviour: every observation, reward and info of short episodes.

Each case runs one environment (the single-intersection env or the network env) for a few simulated
minutes with a fixed sequence of actions drawn from its own seed, and hashes, step by step, what the env
returns: observation bytes, reward, truncation and every key of ``info`` (nested dicts included) that the
recorded fingerprint lists. Keys added later are not hashed, so new info does not break a fingerprint; a
recorded key that disappears, or any value that changes in its last bit, does.

``tests/data/fingerprints.json`` holds the recorded values, made by 0.2.0's environment (before the core was
rebuilt around one object per signal) with::

    python tests/fingerprints.py --write

and ``tests/test_fingerprints.py`` checks the current code against them. Regenerate only when a change of
behaviour is intended, and say so in CHANGELOG.md. Regenerated since: ``grid4x4`` (its last step), when the
network env's ``longest_standstill_s`` became the longest of any junction's instead of the first junction's.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

DATA = Path(__file__).resolve().parent / "data" / "fingerprints.json"

# name -> (kind, env arguments, steps); kind "single" is ProbeCountIntersection-v0, "network" envs.parallel_env
CASES: dict[str, tuple[str, dict[str, Any], int]] = {
    "default": ("single", {}, 180),
    "default-episode-end": ("single", {"episode_seconds": 600.0, "lmp": 0.1}, 120),
    "default-trajectory": ("single", {"estimator": {"model": "trajectory"}}, 120),
    "default-improved-approach-probe-queue": ("single", {"estimator": {"model": "improved"}, "granularity": "approach",
                                                         "observation": "probe", "reward": "queue"}, 120),
    "default-true-pressure-fusion": ("single", {"observation": "true", "reward": "pressure",
                                                "estimator": {"rho_source": "middle"}}, 120),
    "default-actuated": ("single", {"signal_control": "sumo", "sumo_program": "actuated", "lmp": 0.6}, 120),
    "arterial": ("network", {}, 120),
    "arterial-trajectory": ("network", {"estimator": {"model": "trajectory"}, "lmp": 0.5}, 60),
    "cologne1": ("single", {"scenario": "resco:cologne1", "backend": "traci"}, 60),
    "grid4x4": ("network", {"scenario": "resco:grid4x4", "episode_seconds": 600.0}, 60),
    # sumo-rl's own network with its timing (the throughput benchmark's): random greens back hundreds of vehicles up
    # behind its entrances, waiting to be inserted
    "sumo-rl-single": ("single", {"sumo_rl_net": "single-intersection", "tls_id": "t", "yellow_time": 2.0,
                                  "all_red_time": 0.0, "min_green": 5.0, "max_green": 50.0}, 240),
}
SEED = 12345


def canonical(value: Any, keys: dict[str, list[str]] | None = None, path: str = "") -> bytes:
    """Bytes that change whenever ``value`` does: arrays by dtype, shape and content, floats by ``repr``, dicts by
    the keys recorded for their path that they have (all of them when none is recorded)."""
    if isinstance(value, np.ndarray):
        return f"a{value.dtype.str}{value.shape}".encode() + np.ascontiguousarray(value).tobytes()
    if isinstance(value, (bool, np.bool_)):
        return b"b1" if value else b"b0"
    if isinstance(value, (int, np.integer)):
        return f"i{int(value)}".encode()
    if isinstance(value, (float, np.floating)):
        return f"f{float(value)!r}".encode()
    if isinstance(value, str):
        return f"s{value!r}".encode()
    if value is None:
        return b"n"
    if isinstance(value, dict):
        names = keys.get(path) if keys is not None and path in keys else sorted(map(str, value))
        out = [b"{"]
        for k in names:
            if k in value:  # a key recorded where the recording had it: its loss changes those steps' digests
                out += [k.encode(), b":", canonical(value[k], keys, f"{path}.{k}")]
        return b"".join(out + [b"}"])
    if isinstance(value, (list, tuple)):
        return b"[" + b",".join(canonical(v, keys, path) for v in value) + b"]"
    raise TypeError(f"{path}: cannot fingerprint a {type(value).__name__}")


def dict_keys(value: Any, path: str = "", out: dict[str, list[str]] | None = None) -> dict[str, list[str]]:
    """The keys of every dict inside ``value``, by path, added to those of ``out`` (what a recorded fingerprint
    hashes)."""
    out = {} if out is None else out
    if isinstance(value, dict):
        out[path] = sorted(set(out.get(path, ())) | set(map(str, value)))
        for k, v in value.items():
            dict_keys(v, f"{path}.{k}", out)
    return out


def sumo_rl_net(name: str) -> dict[str, str]:
    """``net_file`` and ``route_file`` of one of the networks the installed ``sumo-rl`` ships (found without
    importing it)."""
    import importlib.util

    folder = Path(importlib.util.find_spec("sumo_rl").origin).parent / "nets" / name
    return {"net_file": str(folder / f"{name}.net.xml"), "route_file": str(folder / f"{name}.rou.xml")}


def run_case(name: str, keys: dict[str, list[str]] | None = None, overrides: dict[str, Any] | None = None,
             steps: int | None = None, each_step: Any = None) -> dict[str, Any]:
    """Run one case; its per-step digests (12 hex digits of the running sha256) and the dict keys it saw.

    :param name: the case.
    :param keys: the dict keys to hash, by path (the recorded ones).
    :param overrides: other env arguments (``render_mode``, ``sumo_gui`` ...: what must change no digest).
    :param steps: the first this many steps only (a digest is of every step before it too).
    :param each_step: called with the env after the reset and after every step (``env.render()``).
    """
    kind, kwargs, recorded_steps = CASES[name]
    steps = recorded_steps if steps is None else steps
    kwargs = {**kwargs, **(overrides or {})}
    if "sumo_rl_net" in kwargs:
        kwargs = {**{k: v for k, v in kwargs.items() if k != "sumo_rl_net"}, **sumo_rl_net(kwargs["sumo_rl_net"])}
    rng = np.random.default_rng(SEED)
    running = hashlib.sha256()
    digests: list[str] = []
    seen: dict[str, list[str]] = {}

    def add(*parts: bytes) -> None:
        for p in parts:
            running.update(p)
        digests.append(running.hexdigest()[:12])

    if kind == "single":
        import gymnasium as gym

        import envs  # noqa: F401  (registers the env)

        env = gym.make("ProbeCountIntersection-v0", **kwargs).unwrapped
        watch = each_step or (lambda env: None)
        try:
            obs, info = env.reset(seed=SEED)
            watch(env)
            dict_keys(info, "info", seen)
            add(canonical(obs), canonical(info, keys, "info"))
            for _ in range(steps):
                obs, reward, terminated, truncated, info = env.step(int(rng.integers(0, env.action_space.n)))
                watch(env)
                dict_keys(info, "info", seen)
                add(canonical(obs), canonical(reward), canonical(terminated), canonical(truncated),
                    canonical(info, keys, "info"))
                if truncated:
                    break
        finally:
            env.close()
    else:
        import envs

        env = envs.parallel_env(**kwargs)
        watch = each_step or (lambda env: None)
        try:
            obs, info = env.reset(seed=SEED)
            watch(env)
            for a in sorted(info):
                dict_keys(info[a], "info", seen)
            add(*(canonical(obs[a]) + canonical(info[a], keys, "info") for a in sorted(obs)))
            for _ in range(steps):
                actions = {a: int(rng.integers(0, env.action_space(a).n)) for a in sorted(env.agents)}
                obs, rewards, terms, truncs, info = env.step(actions)
                if env.agents:
                    watch(env)
                parts = []
                for a in sorted(obs):
                    dict_keys(info[a], "info", seen)
                    parts += [canonical(obs[a]), canonical(rewards[a]), canonical(terms[a]), canonical(truncs[a]),
                              canonical(info[a], keys, "info")]
                add(*parts)
                if not env.agents:
                    break
        finally:
            env.close()
    return {"digests": digests, "keys": seen}


def record(names: list[str]) -> dict[str, Any]:
    """Run ``names`` and return their fingerprints (the JSON :data:`DATA` holds)."""
    out = {}
    for name in names:
        res = run_case(name)
        out[name] = {"steps": len(res["digests"]), "digests": res["digests"], "keys": res["keys"]}
        print(f"{name}: {len(res['digests'])} steps, {res['digests'][-1]}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Record the environments' fingerprints (tests/data/fingerprints.json).")
    p.add_argument("--write", action="store_true", help="write tests/data/fingerprints.json")
    p.add_argument("cases", nargs="*", help="cases to run (default: all)")
    a = p.parse_args(argv)
    names = a.cases or list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        print(f"fingerprints: unknown case {unknown[0]!r}; cases: {', '.join(CASES)}", file=sys.stderr)
        return 2
    data = record(names)
    if a.write:
        old = json.loads(DATA.read_text()) if DATA.is_file() else {}
        old.update(data)
        DATA.parent.mkdir(parents=True, exist_ok=True)
        DATA.write_text(json.dumps(old, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

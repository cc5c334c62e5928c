"""Throughput of the network env (envs.parallel_env) against a bare libsumo loop replaying its signal states.

Simulated seconds per wall second (and per CPU second), median of several runs, on RESCO's grid4x4 (16
signals; sumo-rl's copy of the map, in the benchmark venv) or on the default arterial:

* ``env``: the network env with random actions on every signal, estimated counts at LMP 0.3, RESCO's
  timing on grid4x4 (10 s decisions, 3 s yellow, no all-red, no minimum green, 200 m approaches), without
  the tripinfo file (the bare loop writes none either);
* ``bare (replayed signal)``: a libsumo loop on the same network, routes and SUMO seed that only sets the
  signal states the env set, at the same seconds, and steps (``benchmarks/env_throughput.py``'s bare worker):
  the same traffic, so ``env / bare`` is the env's own overhead. The goal: at least 0.8x on grid4x4.

Each measurement runs in its own subprocess (libsumo allows one simulation per process), alternating. Run:

    .venv/bin/python benchmarks/network_throughput.py --runs 3
    .venv/bin/python benchmarks/network_throughput.py --profile     # where one env run's time goes
    .venv/bin/python benchmarks/network_throughput.py --instructions 600,1800 --network arterial  # instructions
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESCO_TIMING = {"delta_time": 10.0, "yellow_time": 3.0, "all_red_time": 0.0, "min_green": 0.0, "max_green": 3600.0,
                "approach_length_m": 200.0, "time_to_teleport": -1.0}


def grid_files() -> tuple[str, str]:
    """grid4x4's network and RESCO's first route file, from the installed sumo-rl (the ``resco`` extra)."""
    from envs.resco import MAPS, maps_folder

    grid = MAPS["grid4x4"]
    folder = maps_folder("resco:grid4x4") / "grid4x4"
    if not (folder / grid.net).is_file():
        raise SystemExit(f"grid4x4 not found in {folder}: pip install 'probecount[resco]' (or use --network arterial)")
    return str(folder / grid.net), str(folder / grid.route)


def worker_env(network: str, seed: int, seconds: float, record: str, cache_dir: str, profile: bool = False,
               stop: float | None = None) -> dict:
    import cProfile
    import io
    import pstats

    import numpy as np

    import envs

    kwargs: dict = {"observation": "estimated", "lmp": 0.3, "episode_seconds": seconds, "cache_dir": cache_dir}
    if network == "grid4x4":
        net, routes = grid_files()
        kwargs.update(net_file=net, route_file=routes, **RESCO_TIMING)
    env = envs.parallel_env(**kwargs)
    changes: list = []
    for tls in env.possible_agents:
        signal = env.junction(tls).signal
        signal.on_change = lambda state, tls=tls: changes.append((env.sim_time, tls, state))
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    n = {a: int(env.action_space(a).n) for a in env.possible_agents}
    profiler = cProfile.Profile() if profile else None
    c0, t0 = time.process_time(), time.perf_counter()
    steps = 0
    if profiler:
        profiler.enable()
    end = env.config.begin_time + (stop if stop is not None else seconds)
    while env.agents and env.sim_time < end - 1e-9:
        env.step({a: int(rng.integers(0, n[a])) for a in env.agents})
        steps += 1
    if profiler:
        profiler.disable()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if profiler:  # where the env's time goes (cProfile's own cost included): on stderr
        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(15)
        print(text.getvalue(), file=sys.stderr)
    out = {"sim_seconds": env.sim_time - env.config.begin_time, "wall_s": wall, "cpu_s": cpu, "steps": steps,
           "signals": len(env.possible_agents), "net": env.net_file, "routes": ",".join(env.route_files),
           "sumo_seed": env.sumo_seed, "inserted": int(env.sumo_api.simulation.getParameter("", "stats.vehicles.inserted")),
           "loop_file": env.loop_file}
    env.close()
    Path(record).write_text(json.dumps({"changes": changes}))
    return out


def run(argv: list[str], count: bool = False) -> dict:
    """One worker (with ``count``, under callgrind: its instructions in ``instructions``)."""
    from env_throughput import run_worker  # the sibling script (this folder is first on sys.path)

    return run_worker(argv, count=count)


def count_instructions(network: str, spans: tuple[int, int], seed: int, tmp: str) -> dict:
    """Instructions per simulated second of the env and of the bare replay, between the first ``spans[0]`` and
    ``spans[1]`` simulated seconds of one episode (the difference of two runs; see benchmarks/env_throughput.py)."""
    me, bare_worker = str(Path(__file__).resolve()), str(ROOT / "benchmarks" / "env_throughput.py")
    counts: dict[str, list[int]] = {"env": [], "bare (replayed signal)": []}
    for stop in spans:
        record = str(Path(tmp) / f"count-{stop}.json")
        res = run([me, "--worker", "--network", network, "--seed", str(seed), "--seconds", "3600", "--stop", str(stop),
                   "--record", record, "--cache-dir", str(Path(tmp) / "cache")], count=True)
        counts["env"].append(res["instructions"])
        bare = run([bare_worker, "--worker", "bare", "--net", res["net"], "--routes", res["routes"],
                    "--seed", str(res["sumo_seed"]), "--seconds", str(stop), "--replay", record], count=True)
        counts["bare (replayed signal)"].append(bare["instructions"])
        print(f"  {stop} s: " + ", ".join(f"{k} {v[-1]:,}" for k, v in counts.items()), flush=True)
    per_s = {k: (v[1] - v[0]) / (spans[1] - spans[0]) for k, v in counts.items()}
    ratio = per_s["bare (replayed signal)"] / per_s["env"]
    print(f"\n{network}: instructions per simulated second, seconds {spans[0]} to {spans[1]}")
    for k, v in per_s.items():
        print(f"  {k:24s} {v:14,.0f}")
    print(f"  {'env / bare (replayed signal)':32s} {ratio:6.2f}x")
    return {"instructions_per_s": per_s, "ratio": ratio}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=3, help="runs per figure (median reported)")
    p.add_argument("--seconds", type=int, default=3600, help="simulated seconds per run")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--network", choices=["grid4x4", "arterial"], default="grid4x4")
    p.add_argument("--json", action="store_true", help="print the medians and the ratio as JSON at the end")
    p.add_argument("--out", help="also write them, with the command line and the machine's load, to this JSON file")
    p.add_argument("--instructions", metavar="S1,S2", help="count instructions with callgrind instead of timing, "
                   "per simulated second between seconds S1 and S2 of one episode (benchmarks/env_throughput.py)")
    p.add_argument("--stop", type=float, help=argparse.SUPPRESS)
    p.add_argument("--profile", action="store_true", help="one env run under cProfile: its 15 costliest functions")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--record", help=argparse.SUPPRESS)
    p.add_argument("--cache-dir", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.worker:
        print(json.dumps(worker_env(a.network, a.seed, a.seconds, a.record, a.cache_dir, a.profile, a.stop)))
        return 0
    if a.instructions is not None:
        from env_throughput import instruction_spans  # the sibling script (this folder is first on sys.path)

        spans = instruction_spans(a.instructions, p)
        with tempfile.TemporaryDirectory() as tmp:
            print(f"{a.network}: instructions (callgrind), seconds {spans[0]} to {spans[1]} of one episode, seed {a.seed}")
            result = count_instructions(a.network, spans, a.seed, tmp)
        write_out(a.out, argv, {"instructions": result})
        return 0
    if a.profile:
        with tempfile.TemporaryDirectory() as tmp:
            proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", "--profile", "--network",
                                   a.network, "--seed", str(a.seed), "--seconds", str(a.seconds), "--record",
                                   str(Path(tmp) / "replay.json"), "--cache-dir", str(Path(tmp) / "cache")],
                                  capture_output=True, text=True, cwd=str(ROOT))
        print(proc.stderr if proc.returncode == 0 else proc.stderr[-3000:])
        return proc.returncode
    me, bare_worker = str(Path(__file__).resolve()), str(ROOT / "benchmarks" / "env_throughput.py")
    rates: dict[str, dict[str, list[float]]] = {k: {"wall": [], "cpu": []} for k in ("env", "bare (replayed signal)")}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.runs):
            record = str(Path(tmp) / f"replay-{r}.json")
            res = run([me, "--worker", "--network", a.network, "--seed", str(a.seed + r), "--seconds", str(a.seconds),
                       "--record", record, "--cache-dir", str(Path(tmp) / "cache")])
            bare = run([bare_worker, "--worker", "bare", "--net", res["net"], "--routes", res["routes"],
                        "--seed", str(res["sumo_seed"]), "--seconds", str(a.seconds), "--replay", record])
            if bare["inserted"] != res["inserted"]:
                print(f"  warning: the replay inserted {bare['inserted']} vehicles, the env {res['inserted']}")
            for kind, x in (("env", res), ("bare (replayed signal)", bare)):
                rates[kind]["wall"].append(x["sim_seconds"] / x["wall_s"])
                rates[kind]["cpu"].append(x["sim_seconds"] / x["cpu_s"])
            print(f"  run {r + 1}/{a.runs} ({res['signals']} signals, {res['inserted']} vehicles; sim s per wall s): "
                  + ", ".join(f"{k} {v['wall'][-1]:,.0f}" for k, v in rates.items()), flush=True)
    out = {}
    for clock in ("wall", "cpu"):
        med = {k: statistics.median(v[clock]) for k, v in rates.items()}
        ratio = med["env"] / med["bare (replayed signal)"]
        print(f"\n{a.network}: simulated seconds per {clock} second (median of {a.runs} runs)")
        for k, v in med.items():
            print(f"  {k:24s} {v:10,.0f}")
        print(f"  {'env / bare (replayed signal)':32s} {ratio:6.2f}x")
        out[clock] = {"rates": med, "ratio": ratio}
    if a.json:
        print(json.dumps(out))
    write_out(a.out, argv, out)
    return 0


def write_out(path: str | None, argv: list[str] | None, results: dict) -> None:
    """``--out``: the figures, with the command line and the machine's load average."""
    if path:
        import os

        from estimation.files import write_json

        write_json(path, {"command": "python benchmarks/network_throughput.py " + " ".join(argv or sys.argv[1:]),
                          "load_average": list(os.getloadavg()), "results": results})


if __name__ == "__main__":
    sys.exit(main())

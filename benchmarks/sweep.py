"""Sweep speed-up on Ray: the same grid of equal cells with 2 workers against 1, and Ray's own costs.

The grid is ``--cells`` evaluation cells of equal work (the actuated program, ``--episodes`` episodes of
``--episode-seconds`` each; cell i on seeds 20000 + i x episodes, tuning seeds, so the cells differ only by
their traffic). It runs on embedded Ray with 1 worker and with 2 (each run in a fresh store and a fresh Ray),
``--rounds`` times alternately, and reports per run the wall time with and without Ray's start-up, and the
speed-up 1 worker / 2 workers (goal >= 1.8x on 2 cores). Beside it: Ray's start-up (``ray.init``), the round
trip of a no-op task on a warm worker and on a fresh worker process (``max_calls=1``, what every cell gets),
and one cell's work measured inside its worker. Run:

    .venv/bin/python benchmarks/sweep.py --cells 4 --episodes 2 --rounds 2
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time


def grid(cells: int, episodes: int, episode_seconds: float) -> list:
    from envs.config import EnvConfig
    from train.sweeps.cells import Cell

    env = EnvConfig(episode_seconds=episode_seconds, observation="true")
    return [Cell("evaluate", "actuated", "-", None, "-", None, env, episodes, 20_000 + i * episodes)
            for i in range(cells)]


def sweep(cells: list, workers: int, fresh: bool = True) -> dict:
    from train.sweeps.runner import Engine, run
    from train.sweeps.store import Store

    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        out = run(cells, Store(tmp), Engine(workers=workers, fresh_workers=fresh))
    assert not out.failed and out.ran == len(cells), out.failed
    cell_s = [r["wall_s"] for r in out.results.values()]
    return {"workers": workers, "fresh_workers": fresh, "wall_s": out.wall_s, "ray_init_s": out.ray_init_s,
            "without_init_s": out.wall_s - (out.ray_init_s or 0.0), "cell_s_mean": statistics.mean(cell_s)}


def overheads(tasks: int = 20) -> dict:
    import ray

    t0 = time.perf_counter()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    init = time.perf_counter() - t0

    @ray.remote(num_cpus=1)
    def noop() -> int:
        return os.getpid()

    @ray.remote(num_cpus=1, max_calls=1)
    def fresh() -> int:
        return os.getpid()

    ray.get(noop.remote())  # a warm worker
    t0 = time.perf_counter()
    for _ in range(tasks):
        ray.get(noop.remote())
    warm = (time.perf_counter() - t0) / tasks
    t0 = time.perf_counter()
    for _ in range(5):
        ray.get(fresh.remote())
    cold = (time.perf_counter() - t0) / 5
    ray.shutdown()
    return {"ray_init_s": init, "noop_task_warm_s": warm, "noop_task_fresh_process_s": cold}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cells", type=int, default=4)
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--episode-seconds", type=float, default=3600.0)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--reuse-workers", action="store_true", help="also run the grid on reused worker processes")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    load0 = os.getloadavg()
    cells = grid(args.cells, args.episodes, args.episode_seconds)
    runs = []
    for _ in range(args.rounds):
        for workers in (1, 2):
            for fresh in (True, False) if args.reuse_workers else (True,):
                runs.append(sweep(cells, workers, fresh))
                print(json.dumps(runs[-1]), file=sys.stderr, flush=True)
    fresh = [r for r in runs if r["fresh_workers"]]
    one = statistics.median(r["wall_s"] for r in fresh if r["workers"] == 1)
    two = statistics.median(r["wall_s"] for r in fresh if r["workers"] == 2)
    one_x = statistics.median(r["without_init_s"] for r in fresh if r["workers"] == 1)
    two_x = statistics.median(r["without_init_s"] for r in fresh if r["workers"] == 2)
    result = {"cells": args.cells, "episodes": args.episodes, "episode_seconds": args.episode_seconds,
              "cpus": os.cpu_count(), "load_before": load0, "load_after": os.getloadavg(), "runs": runs,
              "median_wall_1_s": one, "median_wall_2_s": two, "speedup": one / two,
              "speedup_without_init": one_x / two_x, **overheads()}
    reused = [r for r in runs if not r["fresh_workers"]]
    if reused:
        result["reused_median_wall_1_s"] = statistics.median(r["wall_s"] for r in reused if r["workers"] == 1)
        result["reused_median_wall_2_s"] = statistics.median(r["wall_s"] for r in reused if r["workers"] == 2)
        result["reused_speedup"] = result["reused_median_wall_1_s"] / result["reused_median_wall_2_s"]
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.cells} cells ({args.episodes} x {args.episode_seconds:g} s actuated each) on {os.cpu_count()} "
              f"CPUs, load {load0[0]:.1f} before / {result['load_after'][0]:.1f} after")
        print(f"  1 worker: {one:.1f} s, 2 workers: {two:.1f} s (medians of {args.rounds}): {result['speedup']:.2f}x "
              f"({result['speedup_without_init']:.2f}x without Ray's start-up)")
        print(f"  Ray start-up {result['ray_init_s']:.2f} s; no-op task round trip {1000 * result['noop_task_warm_s']:.1f} ms "
              f"on a warm worker, {1000 * result['noop_task_fresh_process_s']:.0f} ms on a fresh process; "
              f"one cell's work {statistics.mean(r['cell_s_mean'] for r in runs):.1f} s in its worker")
        if reused:
            print(f"  reused workers: 1 worker {result['reused_median_wall_1_s']:.1f} s, 2 workers "
                  f"{result['reused_median_wall_2_s']:.1f} s: {result['reused_speedup']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())

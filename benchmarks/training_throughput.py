"""End-to-end training throughput: environment steps per second of ``train.training.train``.

For PPO and DQN with :class:`train.config.PPOConfig`'s defaults (the configuration ``python -m train.ppo``
trains; DQN with ``algorithm="dqn"`` and its own defaults), each with 1 and 2 SUMO workers (``n_envs``): a
short run of ``--steps`` steps, reported as the steps trained per second of ``model.learn`` (what a run's
``summary.json`` calls ``steps_per_s``: SUMO, the observation and reward, the policy's forward passes, the
updates and the checkpoint callback together), and the wall time of the whole call (the workers' start
and the model's construction included). Each run is its own process (libsumo runs one simulation per
process), the kinds interleaved round by round so that machine load hits them alike; the ratios are
against the same algorithm's 1-worker run of the same round, their median over the rounds.

    python benchmarks/training_throughput.py [--steps 4000] [--runs 3] [--algorithms ppo,dqn] [--n-envs 1,2]
        [--config '{"train_freq": 1}'] [--json]

The load average before and after is printed: the figures are only comparable on an otherwise idle machine.

    python benchmarks/training_throughput.py --gradient-step 32,120

times one DQN gradient step alone (CPU time, best of 5 x 200 steps, one torch thread) at each minibatch size,
with DQN's default network on a stand-in environment of the default observation's size (no SUMO).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def worker(algorithm: str, n_envs: int, steps: int, config: str | None, folder: str) -> dict:
    """One short training run in this process; its throughput.

    :param algorithm: ``"ppo"`` or ``"dqn"``.
    :param n_envs: SUMO workers.
    :param steps: steps to train.
    :param config: more :class:`train.config.PPOConfig` fields, as JSON (``None``: the defaults).
    :param folder: the run folder.
    """
    from train.config import PPOConfig
    from train.training import train

    extra = json.loads(config) if config else {}
    cfg = PPOConfig(algorithm=algorithm, n_envs=n_envs, timesteps=steps, checkpoint_every=10 * steps,
                    eval_episodes=0, **extra)
    t0 = time.perf_counter()
    summary = train(cfg, Path(folder), progress_bar=False, log=lambda *_: None)
    total = time.perf_counter() - t0
    return {"algorithm": algorithm, "n_envs": n_envs, "steps": summary["steps_this_run"],
            "learn_s": summary["train_wall_s"], "steps_per_s": summary["steps_per_s"], "total_s": total}


def gradient_step_ms(batch_sizes: list[int]) -> dict[int, float]:
    """CPU milliseconds of one DQN gradient step (best of 5 x 200) at each minibatch size."""
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.config import PPOConfig

    torch.set_num_threads(1)
    cfg = PPOConfig(algorithm="dqn")
    size = 8 + 4 + 1 + 4  # the default observation: 8 lane-group counts, the green (one-hot), its time, green memory

    class StandIn(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (size,), np.float32)
        action_space = gym.spaces.Discrete(2)

        def reset(self, seed=None, options=None):
            return np.zeros(size, np.float32), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, False, False, {}

    out = {}
    for batch in batch_sizes:
        model = DQN("MlpPolicy", DummyVecEnv([StandIn]), batch_size=batch, learning_starts=0, device="cpu",
                    policy_kwargs={"net_arch": list(cfg.net_arch)}, seed=0)
        model.learn(500)
        times = []
        for _ in range(5):
            t0 = time.process_time()
            model.train(200, batch)
            times.append((time.process_time() - t0) / 200)
        out[batch] = 1000 * min(times)
    return out


def run_worker(argv: list[str]) -> dict:
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), *argv], capture_output=True, text=True,
                          cwd=str(ROOT))
    if proc.returncode != 0:
        raise RuntimeError(f"worker {' '.join(argv)} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def measure(algorithms: list[str], n_envs: list[int], steps: int, runs: int, config: str | None,
            log=print) -> list[dict]:
    """Every run's result, round by round."""
    results = []
    with tempfile.TemporaryDirectory(prefix="train-throughput-") as tmp:
        for r in range(runs):
            for algorithm in algorithms:
                for n in n_envs:
                    argv = ["--worker", "--algorithm", algorithm, "--n", str(n), "--steps", str(steps),
                            "--folder", str(Path(tmp) / f"{algorithm}-{n}-{r}")]
                    res = run_worker(argv + (["--config", config] if config else []))
                    res["round"] = r
                    results.append(res)
                    log(f"  round {r + 1}/{runs}: {algorithm} n_envs={n}: {res['steps_per_s']:,.0f} steps/s "
                        f"({res['steps']} steps in {res['learn_s']:.1f} s, {res['total_s']:.1f} s in all)", flush=True)
    return results


def table(results: list[dict]) -> list[dict]:
    """Medians per (algorithm, n_envs), and the median ratio to the algorithm's 1-worker run of each round."""
    rows = []
    keys = sorted({(r["algorithm"], r["n_envs"]) for r in results}, key=lambda k: (k[0] != "ppo", k[0], k[1]))
    for algorithm, n in keys:
        mine = [r for r in results if (r["algorithm"], r["n_envs"]) == (algorithm, n)]
        ratios = []
        for r in mine:
            base = [b for b in results if (b["algorithm"], b["n_envs"], b["round"]) == (algorithm, 1, r["round"])]
            if base:
                ratios.append(r["steps_per_s"] / base[0]["steps_per_s"])
        rows.append({"algorithm": algorithm, "n_envs": n, "runs": len(mine),
                     "steps_per_s": statistics.median(r["steps_per_s"] for r in mine),
                     "all_steps_per_s": [round(r["steps_per_s"], 1) for r in mine],
                     "ratio_to_1_worker": statistics.median(ratios) if ratios else None,
                     "total_s": statistics.median(r["total_s"] for r in mine)})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=4000, help="steps per run (default 4000)")
    p.add_argument("--runs", type=int, default=3, help="rounds (default 3)")
    p.add_argument("--algorithms", default="ppo,dqn", help="comma-separated (default ppo,dqn)")
    p.add_argument("--n-envs", default="1,2", help="worker counts, comma-separated (default 1,2)")
    p.add_argument("--config", help="more PPOConfig fields for every run, as JSON")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.add_argument("--gradient-step", metavar="B1,B2", help="only time a DQN gradient step at these minibatch sizes")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--algorithm", help=argparse.SUPPRESS)
    p.add_argument("--n", type=int, help=argparse.SUPPRESS)
    p.add_argument("--folder", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.worker:
        print(json.dumps(worker(a.algorithm, a.n, a.steps, a.config, a.folder)))
        return 0
    if a.gradient_step:
        for batch, ms in gradient_step_ms([int(x) for x in a.gradient_step.split(",")]).items():
            print(f"DQN gradient step, minibatch {batch}: {ms:.2f} ms CPU")
        return 0
    algorithms = a.algorithms.split(",")
    n_envs = sorted({int(x) for x in a.n_envs.split(",")})
    if a.steps < 1 or a.runs < 1 or not set(algorithms) <= {"ppo", "dqn"} or min(n_envs) < 1:
        p.error("--steps and --runs must be >= 1, --algorithms ppo and/or dqn, --n-envs >= 1")
    load0 = os.getloadavg()
    print(f"training throughput: {a.steps} steps per run, {a.runs} round(s), {os.cpu_count()} cores, "
          f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}", flush=True,
          file=sys.stderr if a.json else sys.stdout)  # --json: stdout is the JSON alone
    progress = (lambda *x, **k: print(*x, **k, file=sys.stderr)) if a.json else print
    rows = table(measure(algorithms, n_envs, a.steps, a.runs, a.config, log=progress))
    load1 = os.getloadavg()
    if a.json:
        print(json.dumps({"rows": rows, "load_before": load0, "load_after": load1, "steps": a.steps,
                          "config": json.loads(a.config) if a.config else {}}, indent=1))
        return 0
    print(f"\nload average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    print("| algorithm | workers | steps/s, median (each run) | vs 1 worker | whole run (s) |")
    print("| --- | --- | --- | --- | --- |")
    for row in rows:
        ratio = "-" if row["ratio_to_1_worker"] is None else f"{row['ratio_to_1_worker']:.2f}x"
        each = ", ".join(f"{x:,.0f}" for x in row["all_steps_per_s"])
        print(f"| {row['algorithm'].upper()} | {row['n_envs']} | {row['steps_per_s']:,.0f} ({each}) | {ratio} | "
              f"{row['total_s']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

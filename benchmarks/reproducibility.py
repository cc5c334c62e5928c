"""Whether a scenario's episodes come out the same in every process: the same seeds, the same actions.

```
python benchmarks/reproducibility.py [--scenario resco:cologne1] [--backend libsumo] [--processes 4] [--episodes 3] [--json]
```

Each of ``--processes`` fresh processes runs ``--episodes`` episodes (reset seeds 10000, 10001, ...) one after
the other in one environment, every episode with the same fixed cycle of actions (each green for three
decisions in turn), and hashes its observations. An episode reproduces when every process gives one hash. On
RESCO's cologne1 with libsumo, the first episode of a process always does and later ones not always; with
TraCI they do (docs/resco.md). Not a test: how often a run diverges is a rate, measured here.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def worker(scenario: str | None, backend: str, episodes: int) -> list[dict]:
    """One process's episodes: per episode, the hash of its observations and its delay."""
    import gymnasium as gym
    import numpy as np

    import envs
    from envs.config import EnvConfig

    config = EnvConfig(scenario=scenario, observation="true", backend=backend) if scenario else \
        EnvConfig(observation="true", backend=backend)
    env = gym.make(envs.ENV_ID, config=config)
    n = int(env.action_space.n)
    out = []
    for k in range(episodes):
        obs, info = env.reset(seed=10000 + k)
        h = hashlib.sha1(np.asarray(obs).tobytes())
        done, i = False, 0
        while not done:
            obs, _, terminated, truncated, info = env.step((i // 3) % n)  # each green for 3 decisions
            h.update(np.asarray(obs).tobytes())
            done, i = terminated or truncated, i + 1
        out.append({"hash": h.hexdigest()[:12], "delay_s": info["episode_summary"]["mean_delay_all_s"]})
    env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    from estimation.cli import positive_int

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default=None, help="resco:NAME (default: the default scenario)")
    p.add_argument("--backend", default="libsumo", choices=("libsumo", "traci"))
    p.add_argument("--processes", type=positive_int("--processes"), default=4)
    p.add_argument("--episodes", type=positive_int("--episodes"), default=3)
    p.add_argument("--json", action="store_true", help="print one JSON object: each episode's outcomes and counts")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.scenario, args.backend, args.episodes)))
        return 0
    cmd = [sys.executable, __file__, "--worker", "--backend", args.backend, "--episodes", str(args.episodes)]
    cmd += ["--scenario", args.scenario] if args.scenario else []
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
             for _ in range(args.processes)]
    runs = []
    for proc in procs:
        out, _ = proc.communicate()
        if proc.returncode != 0:
            print(f"error: a worker failed (exit {proc.returncode})", file=sys.stderr)
            return 1
        runs.append(json.loads(out.strip().splitlines()[-1]))
    episodes = []
    for k in range(args.episodes):
        outcomes = Counter((r[k]["hash"], round(r[k]["delay_s"], 3)) for r in runs)
        episodes.append({"seed": 10000 + k, "outcomes": [{"delay_s": delay, "processes": n}
                                                         for (_, delay), n in outcomes.most_common()]})
    if args.json:
        print(json.dumps({"scenario": args.scenario or "default", "backend": args.backend,
                          "processes": args.processes, "episodes": episodes}))
        return 0
    print(f"{args.scenario or 'default scenario'}, {args.backend}, {args.processes} processes, same seeds and actions:")
    for k, e in enumerate(episodes):
        shown = ", ".join(f"{o['delay_s']} s x{o['processes']}" for o in e["outcomes"])
        print(f"  episode {k + 1} (seed {e['seed']}): {len(e['outcomes'])} outcome(s): {shown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What RESCO's delay costs: episodes of a RESCO map with the env's ``tripinfo`` on and off (docs/resco.md).

```
python benchmarks/tripinfo_cost.py [--map cologne1] [--episodes 3] [--repeats 2]
```

The same scenario, its settings given as a bring-your-own network (``tripinfo`` off) and as the
scenario (``tripinfo`` on: a tripinfo file per episode, SUMO closed at each episode's end and
started again at the next reset), fixed time (SUMO's program: the env's overhead is smallest, so
the relative cost is largest); the wall time of ``episodes`` episodes, best of ``repeats``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from agents import make_controller
from envs.config import EnvConfig
from train.rollouts import evaluate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--map", default="cologne1")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--repeats", type=int, default=2)
    a = p.parse_args()
    on = EnvConfig(scenario=f"resco:{a.map}", observation="true")
    off = replace(on, scenario=None, tripinfo=False)
    for name, cfg in (("tripinfo off", off), ("tripinfo on", on)):
        best = float("inf")
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            r = evaluate(make_controller("fixed"), cfg, a.episodes, 20000)
            best = min(best, time.perf_counter() - t0)
        print(f"{a.map} {name}: {best / a.episodes:.2f} s per episode, delay {r['mean_delay_s']:.2f} s, "
              f"RESCO's {r['resco_delay_s']:.2f} s")


if __name__ == "__main__":
    main()

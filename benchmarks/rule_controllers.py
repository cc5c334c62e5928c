"""Rule-based controllers with their parameters varied, on the default scenario: how their defaults were set.

Each ``--variant`` is ``NAME`` or ``NAME:JSON`` (a controller of ``agents.CONTROLLER_CLASSES`` and its keyword
arguments), evaluated as ``python -m train.evaluate`` does (episode ``i`` resets with seed ``S+i``) in
``--workers`` processes (the project installed, or ``PYTHONPATH=.``). Tune on seeds 20000 and above; the
held-out seeds (10000+) only report::

    python benchmarks/rule_controllers.py --seed 20000 --episodes 6 --observation true \\
        --variant max-pressure --variant 'max-pressure:{"switch_threshold": 0}'

Prints one line per variant (mean delay of every vehicle due, its 95% interval, the queue) and, with
``--json PATH``, writes every variant's figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from estimation.checks import InputError
from estimation.cli import run_command


def parse_variant(text: str) -> tuple[str, dict]:
    """``NAME`` or ``NAME:JSON`` -> (name, keyword arguments)."""
    name, sep, kwargs = text.partition(":")
    if not sep:
        return name, {}
    try:
        value = json.loads(kwargs)
    except json.JSONDecodeError as exc:
        raise InputError(f"--variant {text!r}: not JSON after the name ({exc})") from None
    if not isinstance(value, dict):
        raise InputError(f"--variant {text!r}: expected a JSON object of keyword arguments")
    return name, value


def run_variant(job: tuple[str, dict, dict, int, int]) -> dict:
    """One variant's evaluation (a worker's job)."""
    from agents import make_controller
    from envs.config import EnvConfig
    from train.options import set_single_thread
    from train.rollouts import evaluate

    name, kwargs, env, episodes, seed = job
    set_single_thread()
    t0 = time.perf_counter()
    result = evaluate(make_controller(name, **kwargs), EnvConfig(**env), episodes, seed)
    result["wall_s"] = time.perf_counter() - t0
    return result


def _main(argv: Sequence[str] | None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/rule_controllers.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--variant", action="append", required=True, help="NAME or NAME:JSON (repeatable)")
    parser.add_argument("--observation", default="true", choices=("true", "estimated", "probe"))
    parser.add_argument("--lmp", type=float, default=0.3)
    parser.add_argument("--model", default=None, help="estimator model (default: the env's, paper)")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--seed", type=int, default=20000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--env", default="{}", help="more environment arguments, as JSON (e.g. '{\"min_green\": 5}')")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    from agents import CONTROLLER_CLASSES

    variants = [parse_variant(v) for v in args.variant]
    for name, _kw in variants:
        if name not in CONTROLLER_CLASSES:
            raise InputError(f"--variant: unknown controller {name!r}")
    try:
        extra = json.loads(args.env)
    except json.JSONDecodeError as exc:
        raise InputError(f"--env: not JSON ({exc})") from None
    env = {"observation": args.observation, "lmp": args.lmp, **extra}
    if args.model:
        env["estimator"] = {"model": args.model}
    jobs = [(name, kw, env, args.episodes, args.seed) for name, kw in variants]
    if args.workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=args.workers, mp_context=mp.get_context("spawn")) as pool:
            results = list(pool.map(run_variant, jobs))
    else:
        results = [run_variant(job) for job in jobs]
    out = []
    for (name, kw), r in zip(variants, results):
        print(f"{name} {json.dumps(kw)} {args.observation} {args.env}: delay {r['mean_delay_s']:.1f} s "
              f"[{r['mean_delay_s_ci_low']:.1f}, {r['mean_delay_s_ci_high']:.1f}], queue {r['mean_queue_veh']:.1f} veh "
              f"({r['wall_s']:.0f} s)", flush=True)
        out.append({"controller": name, "kwargs": kw, "env": env, "seed": args.seed, "episodes": args.episodes, **r})
    if args.json is not None:
        from estimation.files import json_safe, write_text

        write_text(args.json, json.dumps(json_safe(out), indent=1) + "\n")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())

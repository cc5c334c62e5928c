"""PPO (stable-baselines3) on ProbeCountIntersection-v0, one SUMO per worker process.

```
python -m train.ppo [--observation estimated|true|probe] [--lmp 0.3] [--timesteps N] [--seed K]
       [--n-envs E] [--out DIR] [--checkpoint-every STEPS] [--eval-episodes K] [--eval-seed S]
       [PPO options] [scenario options]
python -m train.ppo --resume DIR [--timesteps N]
```

(also ``python train/ppo.py`` and the ``probecount-train`` entry point). Writes into ``DIR``:
``config.json`` (the run's exact configuration), ``tb/`` (TensorBoard logs), ``checkpoints/``
(every ``--checkpoint-every`` steps, the last one also as ``latest.zip`` with ``latest.json``),
and at the end ``model.zip`` (with ``vecnormalize.pkl``), ``summary.json`` (steps, wall time)
and ``eval.json`` (the policy and the fixed-time plan on held-out traffic seeds
``S .. S+K-1``, which training never uses: training environments reset with seeds of their
own, :func:`train.config.training_seed`).

``--resume DIR`` continues the run in ``DIR`` from its last checkpoint with the saved
configuration (only ``--timesteps`` may be given, to change the total), the step count
continuing. Ctrl-C (SIGINT) saves a checkpoint, then exits with status 130; a run killed
otherwise loses only the steps since its last checkpoint. Bad arguments: one line on stderr,
exit status 2, nothing written.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.features import ACTIONS, FEATURES
from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, positive_float, positive_int, run_command
from estimation.files import write_json
from train.config import EVAL_SEED, SEED_SPACE, PPOConfig
from train.options import OBSERVATION_CHOICES, add_scenario_options, check_layout, env_config, given_options

RUN_OPTIONS = ("observation", "lmp", "seed", "n_envs", "out", "checkpoint_every", "eval_episodes", "eval_seed",
               "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma", "ent_coef", "features", "actions")
PPO_FIELDS = ("timesteps", "seed", "n_envs", "checkpoint_every", "eval_episodes", "eval_seed", "n_steps",
              "batch_size", "n_epochs", "learning_rate", "gamma", "ent_coef", "features", "actions")


def build_parser() -> argparse.ArgumentParser:
    d = PPOConfig()
    p = Parser(prog="python -m train.ppo", description=__doc__.split("\n\n")[0])
    p.add_argument("--observation", choices=OBSERVATION_CHOICES, help="counts the policy sees (default estimated)")
    p.add_argument("--lmp", type=lmp_arg(), help="probe share (default 0.3)")
    p.add_argument("--timesteps", type=positive_int("--timesteps"), help=f"total steps (default {d.timesteps})")
    p.add_argument("--seed", type=number_arg("--seed", 0, SEED_SPACE - 1, integer=True), help=f"seed (default {d.seed})")
    p.add_argument("--n-envs", type=positive_int("--n-envs"), help=f"SUMO worker processes (default {d.n_envs})")
    p.add_argument("--out", help="run folder (default runs/ppo-<observation>-lmp<LMP>-seed<K>)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.add_argument("--checkpoint-every", type=positive_int("--checkpoint-every"),
                   help=f"steps between checkpoints (default {d.checkpoint_every})")
    p.add_argument("--eval-episodes", type=number_arg("--eval-episodes", 0, integer=True),
                   help=f"held-out evaluation episodes (default {d.eval_episodes}; 0: none)")
    p.add_argument("--eval-seed", type=number_arg("--eval-seed", 0, SEED_SPACE - 1, integer=True),
                   help=f"first held-out seed (default {EVAL_SEED})")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--network", action="store_true",
                   help="every signal of the network, one policy shared by all (independent PPO with parameter "
                        "sharing; implied by a multi-signal --scenario; default network: the arterial)")
    p.add_argument("--tls-ids", help="with --network: the signals, comma-separated (default all)")
    g = p.add_argument_group("PPO")
    g.add_argument("--n-steps", type=positive_int("--n-steps"), help=f"steps per env per update (default {d.n_steps})")
    g.add_argument("--batch-size", type=positive_int("--batch-size"), help=f"minibatch (default {d.batch_size})")
    g.add_argument("--n-epochs", type=positive_int("--n-epochs"), help=f"epochs per update (default {d.n_epochs})")
    g.add_argument("--learning-rate", type=positive_float("--learning-rate"), help=f"(default {d.learning_rate:g})")
    g.add_argument("--gamma", type=positive_float("--gamma"), help=f"discount per decision (default {d.gamma:g})")
    g.add_argument("--ent-coef", type=number_arg("--ent-coef", 0.0), help=f"entropy bonus (default {d.ent_coef:g})")
    g.add_argument("--features", choices=FEATURES,
                   help=f"extra observation features (default {d.features}; see agents/features.py)")
    g.add_argument("--actions", choices=ACTIONS,
                   help=f"keep/advance in plan order, or the env's next-green choice (default {d.actions})")
    add_scenario_options(p)
    return p


def config_from_args(args: argparse.Namespace) -> tuple[PPOConfig, Path]:
    """The configuration and run folder of a new run.

    :param args: parsed arguments.
    :raises InputError: inconsistent arguments.
    """
    env = env_config(args, observation=args.observation or "estimated", lmp=args.lmp or 0.3)
    if not is_network(args, env):
        check_layout(env)
    fields = {name: getattr(args, name) for name in PPO_FIELDS if getattr(args, name) is not None}
    cfg = PPOConfig(env=env, **fields)
    if args.out:
        out = Path(args.out)
    else:
        out = Path("runs") / f"ppo-{env.observation}-lmp{env.lmp:g}-seed{cfg.seed}"
    if (out / "checkpoints" / "latest.json").is_file() or (out / "model.zip").is_file():
        raise InputError(f"--out {out}: a run is already there (continue it with --resume {out}, or choose another folder)")
    return cfg, out


def resume_config(args: argparse.Namespace) -> tuple[PPOConfig, Path]:
    """The saved configuration of the run to resume (``--timesteps`` may change its total).

    :raises InputError: other options given, or nothing to resume.
    """
    from train.checkpoints import Checkpoints
    from train.training import read_config

    given = [f"--{n.replace('_', '-')}" for n in RUN_OPTIONS if getattr(args, n) is not None] + given_options(args)
    if given:
        raise InputError(f"--resume: uses the run's saved configuration; only --timesteps may be given, not {given[0]}")
    out = Path(args.resume)
    try:
        cfg = read_config(out)
    except InputError as exc:
        raise InputError(f"--resume {exc}") from None
    if Checkpoints(out).latest() is None:
        raise InputError(f"--resume {out}: no checkpoint to resume from")
    if args.timesteps is not None:
        cfg = dataclasses.replace(cfg, timesteps=args.timesteps)
    return cfg, out


def is_network(args: argparse.Namespace, env: object) -> bool:
    """Whether the run trains one policy shared by every signal of a network (``--network``, or a multi-signal
    ``--scenario``)."""
    from train.network import is_network_config

    return bool(getattr(args, "network", False)) or is_network_config(env)


def _main_network(args: argparse.Namespace) -> int:
    """``--network``: independent PPO with parameter sharing (:mod:`train.network_ppo`)."""
    if args.resume:
        raise InputError("--resume: not for --network runs yet")
    cfg, out = config_from_args(args)
    from train.network_ppo import evaluate_shared, train_shared
    from train.options import set_single_thread
    from train.training import write_config

    set_single_thread()
    write_config(out, cfg, {"network": True, "tls_ids": args.tls_ids})
    env = cfg.env
    print(f"shared PPO on every signal of {env.scenario or env.net_file or 'the default arterial'} "
          f"({env.observation} counts, LMP {env.lmp:g}), {cfg.timesteps} signal decisions, {cfg.n_envs} network(s), "
          f"run folder {out}", flush=True)
    summary = train_shared(cfg, out, tls_ids=args.tls_ids, progress_bar=not args.no_progress)
    print(f"trained to step {summary['timesteps']} in {summary['train_wall_s']:.0f} s "
          f"({summary['steps_per_s']:.0f} steps/s); model {out / 'model.zip'}", flush=True)
    if cfg.eval_episodes > 0:
        evaluate_shared(out, cfg, tls_ids=args.tls_ids)
    return 0


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.tls_ids is not None and not args.network:
        raise InputError("--tls-ids: only with --network")
    if not args.resume and is_network(args, env_config(args, observation=args.observation or "estimated",
                                                         lmp=args.lmp or 0.3)):
        return _main_network(args)
    cfg, out = resume_config(args) if args.resume else config_from_args(args)
    from train.checkpoints import Checkpoints
    from train.options import set_single_thread
    from train.training import evaluate_run, train, write_config

    set_single_thread()  # torch is imported here, before the line below: a Ctrl-C after it meets no import
    write_config(out, cfg, {"resumed": True} if args.resume else None)
    env = cfg.env
    print(f"PPO on ProbeCountIntersection-v0 ({env.observation} counts, LMP {env.lmp:g}, "
          f"{env.filter_config.model} estimator), {cfg.timesteps} steps, {cfg.n_envs} SUMO worker(s), run folder {out}",
          flush=True)
    try:
        summary = train(cfg, out, resume=bool(args.resume), progress_bar=not args.no_progress)
    except KeyboardInterrupt:
        if Checkpoints(out).latest() is not None:
            print(f"stopped; continue with: python -m train.ppo --resume {out}", file=sys.stderr)
        else:
            print("stopped before the first training step; nothing to resume", file=sys.stderr)
        exit_watchdog()
        return 130
    print(f"trained to step {summary['timesteps']} in {summary['train_wall_s']:.0f} s "
          f"({summary['steps_per_s']:.0f} steps/s); model {out / 'model.zip'}", flush=True)
    write_json(out / "summary.json", summary)
    if cfg.eval_episodes > 0:
        try:
            evaluate_run(out, cfg)
        except KeyboardInterrupt:
            print(f"evaluation interrupted; the model is saved in {out / 'model.zip'}", file=sys.stderr)
            return 130
    return 0


def exit_watchdog(seconds: float = 60.0) -> None:
    """After Ctrl-C: if the process has not exited ``seconds`` later (a worker or a library holding the
    interpreter's shutdown), print every thread's stack to stderr and exit (status 1)."""
    import faulthandler

    sys.stderr.flush()
    faulthandler.dump_traceback_later(seconds, exit=True)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.ppo``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())

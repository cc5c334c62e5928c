"""PPO or DQN (stable-baselines3), MaskablePPO or RecurrentPPO (sb3-contrib) on ProbeCountIntersection-v0, or one
policy shared by every signal of a network (``--network``, PPO and DQN), one SUMO per worker process.

```
python -m train.ppo [--algorithm ppo|dqn|maskable-ppo|recurrent-ppo] [--observation estimated|true|probe] [--lmp 0.3]
       [--timesteps N] [--decision-s 1] [--observe counts,queue,arriving] [--lmp-range 0.1,0.9]
       [--seed K] [--n-envs E] [--out DIR] [--checkpoint-every STEPS] [--eval-episodes K] [--eval-seed S]
       [--net-arch 64,64] [--network [--tls-ids ID,ID,...]] [--pretrain stop-bar-greedy [--pretrain-episodes 8]
       [--pretrain-epochs 60]] [PPO options] [DQN options] [scenario options]
python -m train.ppo --resume DIR [--timesteps N]
```

(also ``python train/ppo.py`` and the ``probecount-train`` entry point; ``python -m train.dqn`` and
``probecount-dqn`` are the same command with ``--algorithm dqn`` the default). Writes into ``DIR``:
``config.json`` (the run's exact configuration), ``tb/`` (TensorBoard logs), ``checkpoints/``
(every ``--checkpoint-every`` steps, the last one also as ``latest.zip`` with ``latest.json``),
and at the end ``model.zip`` (with ``vecnormalize.pkl``; DQN's checkpoints also keep the replay buffer),
``summary.json`` (steps, wall time)
and ``eval.json`` (the policy and the fixed-time plan on held-out traffic seeds
``S .. S+K-1``, which training never uses: training environments reset with seeds of their
own, :func:`train.config.training_seed`).

``--network`` (implied by a multi-signal ``--scenario`` such as ``resco:grid4x4``) trains one policy on every
signal of the network (the default: the arterial of :mod:`envs.arterial`; independent learners with parameter
sharing, docs/network.md): the steps are signal decisions, ``--n-envs`` counts copies of the network, and
``eval.json`` holds the policy's and max pressure's network figures with the per-signal breakdown. Everything
else is the same for one intersection and a network (:func:`train.training.train`).

``--pretrain CONTROLLER`` (PPO and MaskablePPO, ``--actions phase``) first clones a rule-based controller's
decisions into the new policy (:mod:`train.pretrain`: its action distribution by cross-entropy, its value network on
the teacher's returns; ``pretrain.json`` in ``DIR``), then PPO fine-tunes it for ``--timesteps`` (0: the clone
alone). The teacher must decide at the policy's tempo on what it observes (stop-bar-greedy: ``--decision-s 1
--observe counts,queue,arriving``).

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
from train.config import ALGORITHM_FIELDS, ALGORITHMS, EVAL_SEED, SEED_SPACE, PPOConfig
from train.options import OBSERVATION_CHOICES, add_scenario_options, env_config, given_options, runs_network

DQN_FIELDS = ALGORITHM_FIELDS["dqn"]
INTERFACE_FIELDS = ("decision_s", "observe", "lmp_range", "lstm_hidden_size")  # the policy's tempo, state, LMPs, LSTM
PRETRAIN_FIELDS = ("pretrain", "pretrain_episodes", "pretrain_epochs")  # cloned from a teacher first (train.pretrain)
RUN_OPTIONS = ("algorithm", "observation", "lmp", "seed", "n_envs", "out", "checkpoint_every", "eval_episodes",
               "eval_seed", "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma", "gae_lambda", "ent_coef",
               "features", "actions", "net_arch", *DQN_FIELDS, *INTERFACE_FIELDS, *PRETRAIN_FIELDS)
PPO_FIELDS = ("timesteps", "seed", "n_envs", "checkpoint_every", "eval_episodes", "eval_seed", "n_steps",
              "batch_size", "n_epochs", "learning_rate", "gamma", "gae_lambda", "ent_coef", "features", "actions",
              "net_arch", *DQN_FIELDS, *INTERFACE_FIELDS, *PRETRAIN_FIELDS)
PPO_ONLY = ("n_steps", "n_epochs", "gae_lambda", "ent_coef")
DQN_DEFAULTS = PPOConfig(algorithm="dqn")


def net_arch_arg(text: str) -> tuple[int, ...]:
    """``--net-arch 128,128``: hidden layer widths, comma-separated."""
    try:
        widths = tuple(int(x) for x in text.split(","))
    except ValueError:
        widths = ()
    if not widths or min(widths) < 1:
        raise argparse.ArgumentTypeError(f"must be layer widths >= 1 separated by commas, got {text!r}")
    return widths


def observe_arg(text: str) -> tuple[str, ...]:
    """``--observe counts,queue,arriving``: the per-unit quantities, comma-separated."""
    from envs.config import UNIT_QUANTITIES

    names = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [n for n in names if n not in UNIT_QUANTITIES]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"must be some of {', '.join(UNIT_QUANTITIES)} separated by commas, "
                                         f"got {text!r}")
    return names


def lmp_range_arg(text: str) -> tuple[float, float]:
    """``--lmp-range 0.1,0.9``: the lowest and highest LMP."""
    try:
        low, high = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be two LMPs LOW,HIGH with 0 < LOW <= HIGH <= 1, got {text!r}") from None
    if not 0.0 < low <= high <= 1.0:
        raise argparse.ArgumentTypeError(f"must be two LMPs LOW,HIGH with 0 < LOW <= HIGH <= 1, got {text!r}")
    return low, high


def build_parser(prog: str = "python -m train.ppo", algorithm: str = "ppo") -> argparse.ArgumentParser:
    """The command's parser.

    :param prog: the command's name in its messages.
    :param algorithm: ``--algorithm``'s default.
    """
    d = PPOConfig()
    dqn = DQN_DEFAULTS
    p = Parser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("--algorithm", choices=ALGORITHMS,
                   help="stable-baselines3's PPO or DQN, sb3-contrib's MaskablePPO (the minimum green as an action "
                        f"mask) or RecurrentPPO (an LSTM policy) (default {algorithm})")
    p.add_argument("--observation", choices=OBSERVATION_CHOICES, help="counts the policy sees (default estimated)")
    p.add_argument("--lmp", type=lmp_arg(), help="probe share (default 0.3)")
    p.add_argument("--timesteps", type=number_arg("--timesteps", 0, integer=True),
                   help=f"total steps (default {d.timesteps}; 0 with --pretrain: the cloned policy alone)")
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
    p.add_argument("--net-arch", type=net_arch_arg, help="hidden layer widths of the networks, comma-separated "
                   f"(default {','.join(map(str, d.net_arch))})")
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
    g.add_argument("--gae-lambda", type=number_arg("--gae-lambda", 0.0, 1.0, low_open=True),
                   help=f"GAE lambda (default {d.gae_lambda:g})")
    g.add_argument("--ent-coef", type=number_arg("--ent-coef", 0.0), help=f"entropy bonus (default {d.ent_coef:g})")
    g.add_argument("--features", choices=FEATURES,
                   help=f"extra observation features (default {d.features}; see agents/features.py)")
    g.add_argument("--actions", choices=ACTIONS,
                   help=f"keep/advance in plan order, or the env's next-green choice (default {d.actions})")
    g.add_argument("--decision-s", type=positive_float("--decision-s"),
                   help="seconds between the policy's decisions (default: --delta-time's, 5); with --algorithm "
                        "maskable-ppo the minimum green is an action mask")
    g.add_argument("--observe", type=observe_arg,
                   help="what the policy observes per lane group, comma-separated: counts, queue (halting vehicles), "
                        "arriving (moving within 50 m of the stop bar) (default counts)")
    g.add_argument("--lmp-range", type=lmp_range_arg, metavar="LOW,HIGH",
                   help="each training episode at an LMP drawn from [LOW, HIGH] (one policy for every LMP; "
                        "estimated or probe counts; --lmp is then the evaluation's)")
    g.add_argument("--lstm-hidden-size", type=positive_int("--lstm-hidden-size"),
                   help=f"--algorithm recurrent-ppo: the LSTM's width (default {d.lstm_hidden_size})")
    b = p.add_argument_group("behaviour cloning (PPO, MaskablePPO; --actions phase)")
    b.add_argument("--pretrain", metavar="CONTROLLER",
                   help="clone a rule-based controller's decisions (stop-bar-greedy) into the new policy before PPO "
                        "fine-tunes it (default: none, a random start)")
    b.add_argument("--pretrain-episodes", type=positive_int("--pretrain-episodes"),
                   help=f"the teacher's episodes, on training traffic seeds (default {d.pretrain_episodes})")
    b.add_argument("--pretrain-epochs", type=number_arg("--pretrain-epochs", 0, integer=True),
                   help=f"passes of the fit over the teacher's decisions (default {d.pretrain_epochs})")
    q = p.add_argument_group("DQN (with --algorithm dqn; --batch-size, --learning-rate, --gamma are shared)")
    q.add_argument("--buffer-size", type=positive_int("--buffer-size"),
                   help=f"replay buffer, transitions (default {dqn.buffer_size})")
    q.add_argument("--learning-starts", type=number_arg("--learning-starts", 0, integer=True),
                   help=f"transitions before the first update (default {dqn.learning_starts})")
    q.add_argument("--exploration-fraction", type=number_arg("--exploration-fraction", 0.0, 1.0, low_open=True),
                   help=f"share of the steps over which epsilon falls from 1 (default {dqn.exploration_fraction:g})")
    q.add_argument("--exploration-final-eps", type=number_arg("--exploration-final-eps", 0.0, 1.0),
                   help=f"final epsilon (default {dqn.exploration_final_eps:g})")
    q.add_argument("--target-update-interval", type=positive_int("--target-update-interval"),
                   help=f"transitions between target network updates (default {dqn.target_update_interval})")
    q.add_argument("--train-freq", type=positive_int("--train-freq"),
                   help=f"vec-env steps between gradient phases (default {dqn.train_freq})")
    q.add_argument("--gradient-steps", type=positive_int("--gradient-steps"),
                   help=f"gradient steps per phase (default {dqn.gradient_steps})")
    p.set_defaults(default_algorithm=algorithm)
    add_scenario_options(p)
    return p


def config_from_args(args: argparse.Namespace) -> tuple[PPOConfig, Path]:
    """The configuration and run folder of a new run.

    :param args: parsed arguments.
    :raises InputError: inconsistent arguments.
    """
    algorithm = args.algorithm or args.default_algorithm
    given = {name: getattr(args, name) for name in PPO_FIELDS if getattr(args, name) is not None}
    other = (*(PPO_ONLY if algorithm == "dqn" else DQN_FIELDS),
             *(("lstm_hidden_size",) if algorithm != "recurrent-ppo" else ()))
    wrong = [f"--{n.replace('_', '-')}" for n in other if n in given]
    if wrong:
        raise InputError(f"{wrong[0]} is not a {algorithm.upper()} option (--algorithm {algorithm})")
    env = env_config(args, observation=args.observation or "estimated", lmp=args.lmp or 0.3)
    network = runs_network(args, env)
    cfg = PPOConfig(env=env, algorithm=algorithm, network=network, tls_ids=args.tls_ids, **given)
    if args.out:
        out = Path(args.out)
    else:
        out = Path("runs") / f"{algorithm}-{env.observation}-lmp{env.lmp:g}-seed{cfg.seed}"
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
    given += ["--network"] * bool(args.network) + ["--tls-ids"] * (args.tls_ids is not None)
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


def _main(argv: Sequence[str] | None, prog: str = "python -m train.ppo", algorithm: str = "ppo") -> int:
    args = build_parser(prog, algorithm).parse_args(argv)
    cfg, out = resume_config(args) if args.resume else config_from_args(args)
    from train.checkpoints import Checkpoints
    from train.options import set_single_thread
    from train.training import evaluate_run, train, write_config

    set_single_thread()  # torch is imported here, before the line below: a Ctrl-C after it meets no import
    write_config(out, cfg, {"resumed": True} if args.resume else None)
    print(heading(cfg, out), flush=True)
    try:
        summary = train(cfg, out, resume=bool(args.resume), progress_bar=not args.no_progress)
    except KeyboardInterrupt:
        if Checkpoints(out).latest() is not None:
            print(f"stopped; continue with: {prog} --resume {out}", file=sys.stderr)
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


def heading(cfg: PPOConfig, out: Path) -> str:
    """The line a run starts with: what trains where, for how long, on how many SUMO workers."""
    env = cfg.env
    lmp = f"LMP {cfg.lmp_range[0]:g}-{cfg.lmp_range[1]:g} drawn per episode" if cfg.lmp_range else f"LMP {env.lmp:g}"
    counts = f"{env.observation} counts, {lmp}"
    if cfg.decision_s is not None or cfg.observe is not None:
        counts += f", {'+'.join(cfg.train_env.observe)} every {cfg.train_env.delta_time:g} s"
    if cfg.network:
        where = env.scenario or env.net_file or env.sumocfg or "the default arterial"
        return (f"shared {cfg.algorithm.upper()} on every signal of {where} ({counts}), {cfg.timesteps} signal "
                f"decisions, {cfg.n_envs} network(s), run folder {out}")
    return (f"{cfg.algorithm.upper()} on ProbeCountIntersection-v0 ({counts}, {env.filter_config.model} estimator), "
            f"{cfg.timesteps} steps, {cfg.n_envs} SUMO worker(s), run folder {out}")


def exit_watchdog(seconds: float = 60.0) -> None:
    """After Ctrl-C: if the process has not exited ``seconds`` later (a worker or a library holding the
    interpreter's shutdown), print every thread's stack to stderr and exit (status 1)."""
    import faulthandler

    sys.stderr.flush()
    faulthandler.dump_traceback_later(seconds, exit=True)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.ppo``; returns the exit status."""
    return run_command(_main, argv)


def main_with(argv: Sequence[str] | None, prog: str, algorithm: str) -> int:
    """The command under another name, with another default ``--algorithm`` (``python -m train.dqn``).

    :param argv: the arguments (default ``sys.argv[1:]``).
    :param prog: the command's name in its messages.
    :param algorithm: ``--algorithm``'s default.
    """
    return run_command(lambda a: _main(a, prog, algorithm), argv)


if __name__ == "__main__":
    sys.exit(main())

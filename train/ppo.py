"""PPO (stable-baselines3) on ProbeCountIntersection-v0, one SUMO per worker process.

```
python train/ppo.py [--observation estimated|true|probe] [--lmp 0.3] [--timesteps N] [--seed K]
       [--n-envs E] [--out DIR] [--checkpoint-every STEPS] [--eval-episodes K] [--eval-seed S]
       [PPO options] [scenario options]
python train/ppo.py --resume DIR [--timesteps N]
```

Writes into ``DIR``: ``config.json`` (the run's exact configuration), ``tb/`` (TensorBoard
logs), ``checkpoints/`` (every ``--checkpoint-every`` steps, the last one also as
``latest.zip`` with ``latest.json``), and at the end ``model.zip`` (with ``vecnormalize.pkl``,
the reward normaliser's statistics), ``summary.json`` (steps, wall time) and ``eval.json``
(the policy and the fixed-time plan on held-out traffic seeds ``S .. S+K-1``, which
training never uses: training episodes are seeded from ``--seed``).

The defaults (``python train/ppo.py``: estimated counts at LMP 0.3, 100,000 steps, two
workers) train a policy better than fixed time in about four minutes on two cores; see
docs/comparison.md for the measurement.

``--resume DIR`` continues the run in ``DIR`` from its last checkpoint with the saved
configuration (only ``--timesteps`` may be given, to change the total), the step count
continuing (``reset_num_timesteps=False``). Ctrl-C (SIGINT) saves a checkpoint, then
exits with status 130; a run killed otherwise loses only the steps since its last
checkpoint. Bad arguments: one line on stderr, exit status 2, nothing written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as `python train/ppo.py`
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from train.common import (OBSERVATION_CHOICES, OneLineParser, UsageError, add_scenario_options, check_env_kwargs,
                          check_layout, fail, lmp_value, positive_float, positive_int, scenario_kwargs)

CONFIG_FILE = "config.json"
EVAL_SEED = 10_000


@dataclass(frozen=True)
class PPOConfig:
    """One training run: environment, PPO hyperparameters, budget and evaluation.

    :param env_kwargs: :class:`envs.config.EnvConfig` fields of the training environments.
    :param timesteps: total environment steps (decisions) to train for.
    :param seed: seeds PPO and the training environments (worker ``i`` resets first with ``seed + i``).
    :param n_envs: training environments, one SUMO process each (SubprocVecEnv; 1: in process).
    :param n_steps: steps per environment per PPO update.
    :param batch_size: minibatch size.
    :param n_epochs: passes over each rollout.
    :param learning_rate: Adam step size.
    :param gamma: discount factor (per decision).
    :param gae_lambda: GAE lambda.
    :param clip_range: PPO clip range.
    :param ent_coef: entropy bonus.
    :param net_arch: hidden layer sizes of the policy and value networks.
    :param features: extra observation features (:mod:`agents.features`): ``"green-memory"`` or ``"none"``.
    :param actions: the policy's actions (:mod:`agents.features`): ``"cycle"`` (keep/advance in plan order) or ``"phase"`` (the environment's).
    :param normalize_reward: scale rewards by a running estimate of the return's spread (VecNormalize, observations untouched).
    :param checkpoint_every: steps between checkpoints.
    :param eval_episodes: held-out episodes evaluated at the end (0: none).
    :param eval_seed: first held-out reset seed.
    """

    env_kwargs: dict[str, Any] = field(default_factory=dict)
    timesteps: int = 100_000
    seed: int = 0
    n_envs: int = 2
    n_steps: int = 360
    batch_size: int = 120
    n_epochs: int = 10
    learning_rate: float = 1e-3
    gamma: float = 0.95
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.01
    net_arch: tuple[int, ...] = (64, 64)
    features: str = "green-memory"
    actions: str = "cycle"
    normalize_reward: bool = True
    checkpoint_every: int = 10_000
    eval_episodes: int = 5
    eval_seed: int = EVAL_SEED

    def __post_init__(self) -> None:
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))
        object.__setattr__(self, "net_arch", tuple(int(x) for x in self.net_arch))
        for name in ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1; got {value!r}")
        if isinstance(self.eval_episodes, bool) or not isinstance(self.eval_episodes, int) or self.eval_episodes < 0:
            raise ValueError(f"eval_episodes must be an integer >= 0; got {self.eval_episodes!r}")
        for name, low, high in (("learning_rate", 0.0, 1.0), ("gamma", 0.0, 1.0), ("gae_lambda", 0.0, 1.0),
                                ("clip_range", 0.0, 10.0), ("ent_coef", -1e-12, 10.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (low < value <= high):
                raise ValueError(f"{name} must be in ({max(low, 0):g}, {high:g}]; got {value!r}")
        if (self.n_steps * self.n_envs) % self.batch_size != 0:
            raise ValueError(f"batch_size ({self.batch_size}) must divide n_steps * n_envs ({self.n_steps * self.n_envs})")
        if not self.net_arch or any(x < 1 for x in self.net_arch):
            raise ValueError(f"net_arch must be positive layer sizes; got {self.net_arch!r}")
        from agents.features import ACTIONS, FEATURES

        if self.features not in FEATURES:
            raise ValueError(f"features must be one of {', '.join(repr(f) for f in FEATURES)}; got {self.features!r}")
        if self.actions not in ACTIONS:
            raise ValueError(f"actions must be one of {', '.join(repr(a) for a in ACTIONS)}; got {self.actions!r}")
        check_env_kwargs(self.env_kwargs)

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``config.json``."""
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> PPOConfig:
        """The configuration saved by :meth:`to_json`.

        :param data: the parsed ``config.json`` (its ``ppo`` entry).
        """
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


# -- environments ---------------------------------------------------------------------------
def _env_factory(env_kwargs: dict[str, Any], features: str, actions: str, in_worker: bool):
    def make():
        if in_worker:
            # Ctrl-C is the main process's to handle (see make_vec_env)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            from train.common import set_single_thread

            set_single_thread()
        import gymnasium as gym

        import envs
        from agents.features import wrap

        return wrap(gym.make(envs.ENV_ID, **env_kwargs), features, actions)

    return make


def make_vec_env(cfg: PPOConfig) -> Any:
    """The training VecEnv: SubprocVecEnv of ``n_envs`` workers (DummyVecEnv for one), monitored.

    :param cfg: the run's configuration.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if cfg.n_envs == 1:
        venv = DummyVecEnv([_env_factory(cfg.env_kwargs, cfg.features, cfg.actions, in_worker=False)])
    else:
        venv = SubprocVecEnv([_env_factory(cfg.env_kwargs, cfg.features, cfg.actions, in_worker=True)
                              for _ in range(cfg.n_envs)], start_method="forkserver")
    venv = VecMonitor(venv)
    venv.seed(cfg.seed)
    return venv


# -- checkpoints ------------------------------------------------------------------------------
class Checkpoints:
    """Checkpoints of a run in ``DIR/checkpoints``: ``ckpt_<steps>.zip`` (+ ``vecnormalize_<steps>.pkl``),
    the last as ``latest.zip`` and ``latest.json``. Files are written then renamed, so a
    run killed while saving leaves the previous checkpoint intact.

    :param folder: the run folder.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder) / "checkpoints"

    def save(self, model: Any, venv: Any) -> Path:
        """Save the model (and the reward normaliser's statistics) at its current step count.

        :param model: the PPO model.
        :param venv: the training VecEnv (a VecNormalize is saved with the model).
        """
        from stable_baselines3.common.vec_env import VecNormalize

        self.folder.mkdir(parents=True, exist_ok=True)
        steps = int(model.num_timesteps)
        path = self.folder / f"ckpt_{steps}.zip"
        tmp = self.folder / f".ckpt_{steps}.{os.getpid()}.zip"
        model.save(str(tmp))
        os.replace(tmp, path)
        norm = None
        if isinstance(venv, VecNormalize):
            norm = self.folder / f"vecnormalize_{steps}.pkl"
            tmp_norm = self.folder / f".vecnormalize_{steps}.{os.getpid()}.pkl"
            venv.save(str(tmp_norm))
            os.replace(tmp_norm, norm)
        latest = self.folder / "latest.zip"
        tmp_latest = self.folder / f".latest.{os.getpid()}.zip"
        model.save(str(tmp_latest))
        os.replace(tmp_latest, latest)
        info = {"steps": steps, "model": path.name, "vecnormalize": norm.name if norm else None}
        tmp_json = self.folder / f".latest.{os.getpid()}.json"
        tmp_json.write_text(json.dumps(info))
        os.replace(tmp_json, self.folder / "latest.json")
        return path

    def latest(self) -> dict[str, Any] | None:
        """``{"steps", "model", "vecnormalize"}`` of the last checkpoint (paths absolute), or ``None``."""
        meta = self.folder / "latest.json"
        if not meta.is_file():
            return None
        info = json.loads(meta.read_text())
        info["model"] = str(self.folder / info["model"])
        if info.get("vecnormalize"):
            info["vecnormalize"] = str(self.folder / info["vecnormalize"])
        return info


class StopRequest:
    """Ctrl-C during training: the first SIGINT asks training to stop at the next step (so
    that no pipe to a worker is left half-read), a second one stops at once."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> StopRequest:
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def _checkpoint_callback(checkpoints: Checkpoints, every: int, venv: Any, stop: StopRequest):
    from stable_baselines3.common.callbacks import BaseCallback

    class PeriodicCheckpoint(BaseCallback):
        """Save a checkpoint each time ``every`` more steps have been taken; end training on a stop request."""

        def __init__(self) -> None:
            super().__init__()
            self.next_at = 0

        def _on_training_start(self) -> None:
            self.next_at = (self.model.num_timesteps // every + 1) * every

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self.next_at:
                checkpoints.save(self.model, venv)
                self.next_at = (self.model.num_timesteps // every + 1) * every
            return not stop.requested

    return PeriodicCheckpoint()


# -- training ---------------------------------------------------------------------------------
def write_config(out: Path, cfg: PPOConfig, extra: dict[str, Any] | None = None) -> None:
    """``DIR/config.json``: the configuration and the versions it ran with.

    :param out: the run folder.
    :param cfg: the configuration.
    :param extra: more entries (``resumed_from`` ...).
    """
    from importlib.metadata import version

    versions = {}
    for pkg in ("stable_baselines3", "torch", "gymnasium", "eclipse-sumo", "numpy"):
        try:
            versions[pkg] = version(pkg)
        except Exception:  # noqa: BLE001
            versions[pkg] = "unknown"
    data = {"algorithm": "PPO", "env_id": "ProbeCountIntersection-v0", "ppo": cfg.to_json(), "versions": versions,
            **(extra or {})}
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{CONFIG_FILE}.{os.getpid()}"
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, out / CONFIG_FILE)


def read_config(out: Path) -> PPOConfig:
    """The configuration saved in a run folder.

    :param out: the run folder.
    :raises UsageError: no readable ``config.json``.
    """
    path = Path(out) / CONFIG_FILE
    try:
        data = json.loads(path.read_text())
        return PPOConfig.from_json(data["ppo"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"--resume {out}: no usable {CONFIG_FILE} ({exc})") from None


def train(cfg: PPOConfig, out: Path, resume: bool = False, progress_bar: bool = True,
          log: Any = print) -> dict[str, Any]:
    """Train (or continue training) and save; returns the run's summary.

    :param cfg: the configuration.
    :param out: the run folder.
    :param resume: continue from ``out``'s last checkpoint.
    :param progress_bar: show SB3's progress bar.
    :param log: where progress lines go.
    :raises KeyboardInterrupt: after saving a checkpoint, on Ctrl-C.
    """
    from train.common import set_single_thread

    set_single_thread()
    out = Path(out)
    with StopRequest() as stop:
        return _train(cfg, out, resume, progress_bar, log, stop)


def _train(cfg: PPOConfig, out: Path, resume: bool, progress_bar: bool, log: Any, stop: StopRequest) -> dict[str, Any]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    checkpoints = Checkpoints(out)
    try:
        venv = make_vec_env(cfg)
    except (EOFError, ConnectionError) as exc:
        # Ctrl-C while the workers start reaches them before they ignore it: nothing trained yet
        if stop.requested:
            raise KeyboardInterrupt from None
        raise RuntimeError(f"a SUMO worker process died while starting ({type(exc).__name__})") from exc
    latest = checkpoints.latest() if resume else None
    if resume and latest is None:
        venv.close()
        raise UsageError(f"--resume {out}: no checkpoint to resume from")
    if cfg.normalize_reward:
        if latest is not None and latest.get("vecnormalize"):
            venv = VecNormalize.load(latest["vecnormalize"], venv)
            venv.training = True
        else:
            venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=cfg.gamma)
    if latest is not None:
        model = PPO.load(latest["model"], env=venv, device="cpu", tensorboard_log=str(out / "tb"))
        # fresh workers: seed them from the step count (reproducible, and not the first run's seeds)
        venv.seed(cfg.seed + int(model.num_timesteps))
        log(f"resuming from {latest['model']} at step {model.num_timesteps}")
    else:
        model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
                    learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
                    clip_range=cfg.clip_range, ent_coef=cfg.ent_coef, seed=cfg.seed, device="cpu",
                    policy_kwargs={"net_arch": list(cfg.net_arch)}, tensorboard_log=str(out / "tb"), verbose=0)
    remaining = max(0, cfg.timesteps - int(model.num_timesteps))
    t0 = time.perf_counter()
    steps0 = int(model.num_timesteps)
    callback = _checkpoint_callback(checkpoints, cfg.checkpoint_every, venv, stop)
    try:
        if remaining > 0 and not stop.requested:
            model.learn(total_timesteps=remaining, reset_num_timesteps=False, callback=callback,
                        tb_log_name="PPO", progress_bar=progress_bar)
    except KeyboardInterrupt:  # a second Ctrl-C: the workers may be mid-message, leave them to exit
        path = checkpoints.save(model, venv)
        log(f"interrupted at step {model.num_timesteps}: checkpoint {path}")
        raise
    if stop.requested:
        path = checkpoints.save(model, venv)
        log(f"interrupted at step {model.num_timesteps}: checkpoint {path}")
        venv.close()
        raise KeyboardInterrupt
    train_s = time.perf_counter() - t0
    checkpoints.save(model, venv)
    model.save(str(out / "model.zip"))
    if isinstance(venv, VecNormalize):
        venv.save(str(out / "vecnormalize.pkl"))
    venv.close()
    summary = {"timesteps": int(model.num_timesteps), "steps_this_run": int(model.num_timesteps) - steps0,
               "train_wall_s": train_s,
               "steps_per_s": (int(model.num_timesteps) - steps0) / train_s if train_s > 0 else math.nan}
    return summary


def evaluate_run(out: Path, cfg: PPOConfig, log: Any = print) -> dict[str, Any]:
    """Evaluate the saved policy and the fixed-time plan on the held-out seeds; writes ``eval.json``.

    :param out: the run folder (``model.zip`` is evaluated).
    :param cfg: the configuration (its environment and evaluation settings).
    :param log: where the result line goes.
    """
    from agents import FixedTimeController, make_controller
    from train.evaluate import evaluate, json_safe

    env_kwargs = dict(cfg.env_kwargs)
    ppo = evaluate(make_controller(f"ppo:{out / 'model.zip'}"), env_kwargs, cfg.eval_episodes, cfg.eval_seed)
    fixed = evaluate(FixedTimeController(), env_kwargs, cfg.eval_episodes, cfg.eval_seed)
    gain = 1.0 - ppo["mean_delay_s"] / fixed["mean_delay_s"] if fixed["mean_delay_s"] > 0 else math.nan
    result = {"ppo": ppo, "fixed": fixed, "delay_reduction_vs_fixed": gain,
              "seeds": list(range(cfg.eval_seed, cfg.eval_seed + cfg.eval_episodes))}
    (out / "eval.json").write_text(json.dumps(json_safe(result), indent=1))
    log(f"held-out seeds {cfg.eval_seed}..{cfg.eval_seed + cfg.eval_episodes - 1}: PPO mean delay "
        f"{ppo['mean_delay_s']:.1f} s [{ppo['mean_delay_s_ci_low']:.1f}, {ppo['mean_delay_s_ci_high']:.1f}], "
        f"fixed time {fixed['mean_delay_s']:.1f} s [{fixed['mean_delay_s_ci_low']:.1f}, "
        f"{fixed['mean_delay_s_ci_high']:.1f}]: {100 * gain:+.1f}% delay reduction")
    return result


# -- command line -----------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    d = PPOConfig()
    p = OneLineParser(prog="python train/ppo.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--observation", choices=OBSERVATION_CHOICES, help="counts the policy sees (default estimated)")
    p.add_argument("--lmp", type=lmp_value, help="probe share (default 0.3)")
    p.add_argument("--timesteps", type=positive_int("--timesteps"), help=f"total steps (default {d.timesteps})")
    p.add_argument("--seed", type=int, help=f"seed (default {d.seed})")
    p.add_argument("--n-envs", type=positive_int("--n-envs"), help=f"SUMO worker processes (default {d.n_envs})")
    p.add_argument("--out", help="run folder (default runs/ppo-<observation>-lmp<LMP>-seed<K>)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.add_argument("--checkpoint-every", type=positive_int("--checkpoint-every"),
                   help=f"steps between checkpoints (default {d.checkpoint_every})")
    p.add_argument("--eval-episodes", type=int, help=f"held-out evaluation episodes (default {d.eval_episodes}; 0: none)")
    p.add_argument("--eval-seed", type=int, help=f"first held-out seed (default {d.eval_seed})")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = p.add_argument_group("PPO")
    g.add_argument("--n-steps", type=positive_int("--n-steps"), help=f"steps per env per update (default {d.n_steps})")
    g.add_argument("--batch-size", type=positive_int("--batch-size"), help=f"minibatch (default {d.batch_size})")
    g.add_argument("--n-epochs", type=positive_int("--n-epochs"), help=f"epochs per update (default {d.n_epochs})")
    g.add_argument("--learning-rate", type=positive_float("--learning-rate"), help=f"(default {d.learning_rate:g})")
    g.add_argument("--gamma", type=positive_float("--gamma"), help=f"discount per decision (default {d.gamma:g})")
    g.add_argument("--ent-coef", type=float, help=f"entropy bonus (default {d.ent_coef:g})")
    g.add_argument("--features", choices=("none", "green-memory"),
                   help=f"extra observation features (default {d.features}; see agents/features.py)")
    g.add_argument("--actions", choices=("cycle", "phase"),
                   help=f"keep/advance in plan order, or the env's next-green choice (default {d.actions})")
    add_scenario_options(p)
    return p


RUN_OPTIONS = ("observation", "lmp", "seed", "n_envs", "out", "checkpoint_every", "eval_episodes", "eval_seed",
               "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma", "ent_coef", "features", "actions")


def config_from_args(args: argparse.Namespace) -> tuple[PPOConfig, Path]:
    """The configuration and run folder of a new run.

    :param args: parsed arguments.
    :raises UsageError: inconsistent arguments.
    """
    env_kwargs: dict[str, Any] = {"observation": args.observation or "estimated", "lmp": args.lmp or 0.3,
                                  **scenario_kwargs(args)}
    check_env_kwargs(env_kwargs)
    check_layout(env_kwargs)
    fields = {}
    for name in ("timesteps", "seed", "n_envs", "checkpoint_every", "eval_episodes", "eval_seed", "n_steps",
                 "batch_size", "n_epochs", "learning_rate", "gamma", "ent_coef", "features", "actions"):
        value = getattr(args, name)
        if value is not None:
            fields[name] = value
    try:
        cfg = PPOConfig(env_kwargs=env_kwargs, **fields)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.out:
        out = Path(args.out)
    else:
        out = Path("runs") / f"ppo-{env_kwargs['observation']}-lmp{env_kwargs['lmp']:g}-seed{cfg.seed}"
    if (out / "checkpoints" / "latest.json").is_file() or (out / "model.zip").is_file():
        raise UsageError(f"--out {out}: a run is already there (continue it with --resume {out}, or choose another folder)")
    return cfg, out


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.resume:
            given = [f"--{n.replace('_', '-')}" for n in RUN_OPTIONS if getattr(args, n) is not None]
            given += [f"--{n.replace('_', '-')}" for n in ("net_file", "route_file", "tls_id", "begin_time",
                                                           "episode_seconds", "delta_time", "sample_size",
                                                           "rho_source", "model") if getattr(args, n) is not None]
            if given:
                raise UsageError(f"--resume: uses the run's saved configuration; only --timesteps may be given, not {given[0]}")
            out = Path(args.resume)
            cfg = read_config(out)
            if Checkpoints(out).latest() is None:
                raise UsageError(f"--resume {out}: no checkpoint to resume from")
            if args.timesteps is not None:
                cfg = dataclasses.replace(cfg, timesteps=args.timesteps)
        else:
            cfg, out = config_from_args(args)
    except UsageError as exc:
        return fail(str(exc))
    write_config(out, cfg, {"resumed": bool(args.resume)} if args.resume else None)
    print(f"PPO on ProbeCountIntersection-v0 ({cfg.env_kwargs}), {cfg.timesteps} steps, {cfg.n_envs} SUMO "
          f"worker(s), run folder {out}", flush=True)
    try:
        summary = train(cfg, out, resume=bool(args.resume), progress_bar=not args.no_progress)
    except KeyboardInterrupt:
        if Checkpoints(out).latest() is not None:
            print(f"stopped; continue with: python train/ppo.py --resume {out}", file=sys.stderr)
        else:
            print("stopped before the first training step; nothing to resume", file=sys.stderr)
        return 130
    print(f"trained to step {summary['timesteps']} in {summary['train_wall_s']:.0f} s "
          f"({summary['steps_per_s']:.0f} steps/s); model {out / 'model.zip'}", flush=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if cfg.eval_episodes > 0:
        try:
            evaluate_run(out, cfg)
        except KeyboardInterrupt:
            print(f"evaluation interrupted; the model is saved in {out / 'model.zip'}", file=sys.stderr)
            return 130
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C before training started (parsing, imports): no traceback
        sys.exit(130)

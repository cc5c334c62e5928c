"""Training a PPO or DQN policy on one intersection (ProbeCountIntersection-v0) or one shared by every signal of a
network (the network env), and evaluating the saved policy.

A run folder holds ``config.json`` (the run's exact configuration, its algorithm included), ``tb/``
(TensorBoard logs), ``checkpoints/`` (:class:`train.checkpoints.Checkpoints`; a DQN run's also hold its
replay buffer), and at the end ``model.zip`` (with ``vecnormalize.pkl``, the reward normaliser's statistics),
``summary.json`` and ``eval.json`` (and, for a policy cloned from a teacher first, ``pretrain.json``:
:mod:`train.pretrain`'s figures, also in the summary).

Both algorithms, on one intersection or a network, train through :func:`train` on the environments of
:func:`train.vec.make_vec_env` (one SUMO per worker; on a network, an entry per signal), with the same reward
normalisation, seeds, checkpoints, Ctrl-C handling and ``--resume``; :func:`evaluate_run` evaluates the saved
policy beside a baseline through :func:`train.rollouts.evaluate`.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

from agents.sb3 import algorithm_class
from estimation.checks import InputError
from estimation.files import atomic_path, write_json
from train.checkpoints import Checkpoints, StopRequest, checkpoint_callback
from train.config import TRAINING_VERSION, PPOConfig, saved_config, training_seed
from train.vec import make_vec_env

CONFIG_FILE = "config.json"
PRETRAIN_FILE = "pretrain.json"  # a cloned policy's figures (train.pretrain), kept in the run's summary
ENV_IDS = {False: "ProbeCountIntersection-v0", True: "probecount_network_v0"}  # config.json's env_id


def write_config(out: Path, cfg: PPOConfig, extra: dict[str, Any] | None = None) -> None:
    """``DIR/config.json``: the configuration and the versions it ran with.

    :param out: the run folder.
    :param cfg: the configuration.
    :param extra: more entries (``resumed`` ...).
    """
    from importlib.metadata import version

    versions = {}
    for pkg in ("stable_baselines3", "sb3_contrib", "torch", "gymnasium", "eclipse-sumo", "numpy"):
        try:
            versions[pkg] = version(pkg)
        except Exception:  # noqa: BLE001
            versions[pkg] = "unknown"
    network = {"network": True, "tls_ids": ",".join(cfg.tls_ids) if cfg.tls_ids else None} if cfg.network else {}
    data = {"algorithm": cfg.algorithm.upper(), "env_id": ENV_IDS[cfg.network], "ppo": cfg.to_json(),
            "versions": versions, "training_version": TRAINING_VERSION, **network, **(extra or {})}
    write_json(Path(out) / CONFIG_FILE, data)


def read_config(out: Path) -> PPOConfig:
    """The configuration saved in a run folder.

    :param out: the run folder.
    :raises InputError: no readable ``config.json``.
    """
    path = Path(out) / CONFIG_FILE
    try:
        return saved_config(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{out}: no usable {CONFIG_FILE} ({exc})") from None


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
    from train.options import set_single_thread

    set_single_thread()
    with StopRequest() as stop:
        return _train(cfg, Path(out), resume, progress_bar, log, stop)


def _start(cfg: PPOConfig, out: Path, resume: bool, log: Any, stop: StopRequest) -> tuple[Any, Any, int]:
    """The model and its training environments, new or from the last checkpoint, and their first reset seed."""
    from stable_baselines3.common.vec_env import VecNormalize

    try:
        venv = make_vec_env(cfg)
    except (EOFError, ConnectionError) as exc:
        # a worker died: a Ctrl-C sent to it alone can still do that (the group's is blocked while they start,
        # train.vec); nothing trained yet
        if stop.requested:
            raise KeyboardInterrupt from None
        raise RuntimeError(f"a SUMO worker process died while starting ({type(exc).__name__})") from exc
    if stop.requested:  # Ctrl-C while the workers started (they do not receive it): nothing trained yet
        venv.close()
        raise KeyboardInterrupt
    latest = Checkpoints(out).latest() if resume else None
    if resume and latest is None:
        venv.close()
        raise InputError(f"--resume {out}: no checkpoint to resume from")
    if cfg.normalize_reward:
        if latest is not None and latest.get("vecnormalize"):
            venv = VecNormalize.load(latest["vecnormalize"], venv)
            venv.training = True
        else:
            venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=cfg.gamma)
    cls = algorithm_class(cfg.algorithm)
    if latest is not None:
        model = cls.load(latest["model"], env=venv, device="cpu", tensorboard_log=str(out / "tb"))
        if latest.get("replay_buffer"):
            model.load_replay_buffer(latest["replay_buffer"])
        log(f"resuming from {latest['model']} at step {model.num_timesteps}")
    else:
        model = new_model(cfg, venv, str(out / "tb"))
        if cfg.pretrain is not None:  # cloned from the teacher before PPO's first step (train.pretrain)
            from estimation.files import write_json
            from train.pretrain import pretrain

            try:
                write_json(out / PRETRAIN_FILE, pretrain(cfg, model, venv, log))
            except BaseException:
                venv.close()
                raise
    # after the model: SB3 seeds its environments with the model's seed; training seeds are never held-out ones
    first = training_seed(cfg.seed, int(model.num_timesteps))
    venv.seed(first)
    return model, venv, first


def new_model(cfg: PPOConfig, venv: Any, tensorboard_log: str | None) -> Any:
    """A new, untrained model of ``cfg.algorithm`` with ``cfg``'s hyperparameters on ``venv``.

    :param cfg: the configuration.
    :param venv: the training VecEnv.
    :param tensorboard_log: the TensorBoard folder (``None``: no logs).
    """
    common = {"learning_rate": cfg.learning_rate, "gamma": cfg.gamma, "batch_size": cfg.batch_size, "seed": cfg.seed,
              "device": "cpu", "policy_kwargs": {"net_arch": list(cfg.net_arch)}, "tensorboard_log": tensorboard_log,
              "verbose": 0}
    if cfg.algorithm == "dqn":
        from stable_baselines3 import DQN

        return DQN("MlpPolicy", venv, buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts,
                   exploration_fraction=cfg.exploration_fraction, exploration_final_eps=cfg.exploration_final_eps,
                   target_update_interval=cfg.target_update_interval, train_freq=cfg.train_freq,
                   gradient_steps=cfg.gradient_steps, **common)
    ppo = {"n_steps": cfg.n_steps, "n_epochs": cfg.n_epochs, "gae_lambda": cfg.gae_lambda, "clip_range": cfg.clip_range,
           "ent_coef": cfg.ent_coef}
    if cfg.algorithm == "recurrent-ppo":  # the LSTM before the actor's and the critic's layers (one each)
        common["policy_kwargs"]["lstm_hidden_size"] = cfg.lstm_hidden_size
        return algorithm_class(cfg.algorithm)("MlpLstmPolicy", venv, **ppo, **common)
    return algorithm_class(cfg.algorithm)("MlpPolicy", venv, **ppo, **common)


def _train(cfg: PPOConfig, out: Path, resume: bool, progress_bar: bool, log: Any, stop: StopRequest) -> dict[str, Any]:
    from stable_baselines3.common.vec_env import VecNormalize

    checkpoints = Checkpoints(out)
    model, venv, first = _start(cfg, out, resume, log, stop)
    seeds = [first + i for i in range(cfg.n_envs)]  # each worker's (network's) first reset (SB3's VecEnv.seed)
    remaining = max(0, cfg.timesteps - int(model.num_timesteps))
    t0 = time.perf_counter()
    steps0 = int(model.num_timesteps)
    callback = checkpoint_callback(checkpoints, cfg.checkpoint_every, venv, stop)
    try:
        if remaining > 0 and not stop.requested:
            model.learn(total_timesteps=remaining, reset_num_timesteps=False, callback=callback,
                        tb_log_name=cfg.algorithm.upper(), progress_bar=progress_bar)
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
    with atomic_path(out / "model.zip") as tmp:
        model.save(str(tmp))
    if isinstance(venv, VecNormalize):
        with atomic_path(out / "vecnormalize.pkl") as tmp:
            venv.save(str(tmp))
    venv.close()
    steps = int(model.num_timesteps)
    summary = {"timesteps": steps, "steps_this_run": steps - steps0, "train_wall_s": train_s,
               "steps_per_s": (steps - steps0) / train_s if train_s > 0 else math.nan, "reset_seeds": seeds}
    if (out / PRETRAIN_FILE).is_file():
        summary["pretrain"] = json.loads((out / PRETRAIN_FILE).read_text())
    if cfg.network:  # the keys of a network run's summary before it had checkpoints
        summary.update(reset_seed=first, network=True)
    return summary


def evaluate_run(out: Path, cfg: PPOConfig, log: Any = print) -> dict[str, Any]:
    """Evaluate the saved policy and a baseline on the held-out seeds; writes ``eval.json``: the policy's figures
    under ``cfg.algorithm`` (``"ppo"`` or ``"dqn"``) and, on one intersection, the fixed-time plan's under
    ``"fixed"`` with the policy's ``delay_reduction_vs_fixed``, on a network max pressure's under
    ``"max_pressure"`` (:func:`train.rollouts.evaluate`: the network's figures with the per-signal breakdown).

    :param out: the run folder (``model.zip`` is evaluated).
    :param cfg: the configuration (its algorithm, environment and evaluation settings).
    :param log: where the result line goes.
    """
    from train.rollouts import evaluate

    baseline, key, label = ("max-pressure", "max_pressure", "max pressure") if cfg.network \
        else ("fixed", "fixed", "fixed time")
    where = {"network": cfg.network, "tls_ids": cfg.tls_ids}
    policy = evaluate(f"{cfg.algorithm}:{Path(out) / 'model.zip'}", cfg.env, cfg.eval_episodes, cfg.eval_seed, **where)
    base = evaluate(baseline, cfg.env, cfg.eval_episodes, cfg.eval_seed, **where)
    result: dict[str, Any] = {cfg.algorithm: policy, key: base}
    seeds = f"held-out seeds {cfg.eval_seed}..{cfg.eval_seed + cfg.eval_episodes - 1}"
    figures = {name: f"{r['mean_delay_s']:.1f} s [{r['mean_delay_s_ci_low']:.1f}, {r['mean_delay_s_ci_high']:.1f}]"
               for name, r in result.items()}
    if cfg.network:
        line = f"{seeds}: shared {cfg.algorithm.upper()} network delay {figures[cfg.algorithm]}, {label} {figures[key]}"
    else:
        gain = 1.0 - policy["mean_delay_s"] / base["mean_delay_s"] if base["mean_delay_s"] > 0 else math.nan
        result["delay_reduction_vs_fixed"] = gain
        line = (f"{seeds}: {cfg.algorithm.upper()} mean delay {figures[cfg.algorithm]}, {label} {figures[key]}: "
                f"{100 * gain:+.1f}% delay reduction")
    result["seeds"] = list(range(cfg.eval_seed, cfg.eval_seed + cfg.eval_episodes))
    write_json(Path(out) / "eval.json", result)
    log(line)
    return result

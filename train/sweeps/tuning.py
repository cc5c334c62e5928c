"""A Ray Tune search over PPO's hyperparameters on one scenario, with ASHA's early stopping.

Each trial trains PPO in steps of ``report_every`` and, after each, evaluates the policy on
``validation_episodes`` episodes from ``validation_seed`` (tuning seeds: 20000 and up by default, never the
held-out evaluation seeds 10000..19999), reporting their mean delay; ASHA stops the trials that trail at each
rung. The best configuration is written as a ``[ppo]`` table for a sweep's spec (:func:`fragment`).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from envs.config import EnvConfig
from estimation.checks import InputError, choice, number
from train.config import EVAL_SEED, SEED_SPACE, PPOConfig

TUNE_SEED = 20_000  # the first tuning seed: held-out evaluation seeds are below it
METRIC = "validation_delay_s"
TUNE_KEYS = ("observation", "lmp", "model", "trials", "budgets", "learning_rate", "n_steps", "batch_size", "gamma",
             "net_width", "report_every", "grace_period", "validation_episodes", "validation_seed", "seed")


def _ints(where: str, value: Any, low: int = 1) -> tuple[int, ...]:
    if not isinstance(value, (list, tuple)) or not value:
        raise InputError(f"{where}: expected a non-empty list, got {value!r}")
    return tuple(number(where, v, low, integer=True) for v in value)


@dataclass(frozen=True)
class TuneSpec:
    """A search: the scenario, the base training run and the search space.

    :param scenario: the environment (``[scenario]``); trained and validated on ``observation`` counts.
    :param ppo: the base training run (``[ppo]``); the search sets the fields below.
    :param observation: ``"true"`` or ``"estimated"``.
    :param lmp: the estimated counts' LMP.
    :param model: their estimator model.
    :param trials: sampled configurations.
    :param budgets: training budgets (steps) to choose from; ASHA's longest is their maximum.
    :param learning_rate: the log-uniform range of the learning rate.
    :param n_steps: choices of steps per environment per update.
    :param batch_size: choices of minibatch size (each must divide every ``n_steps`` x ``n_envs``).
    :param gamma: choices of the discount factor.
    :param net_width: choices of the hidden layers' width (two layers).
    :param report_every: training steps between validations.
    :param grace_period: steps a trial trains before ASHA may stop it.
    :param validation_episodes: episodes of each validation.
    :param validation_seed: their first reset seed (tuning seeds, never held-out ones).
    :param seed: the trials' training seed.
    """

    scenario: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    observation: str = "estimated"
    lmp: float = 0.3
    model: str = "paper"
    trials: int = 8
    budgets: tuple[int, ...] = (20_000, 40_000, 80_000)
    learning_rate: tuple[float, float] = (1e-4, 3e-3)
    n_steps: tuple[int, ...] = (120, 360, 720)
    batch_size: tuple[int, ...] = (60, 120)
    gamma: tuple[float, ...] = (0.9, 0.95, 0.99)
    net_width: tuple[int, ...] = (32, 64, 128)
    report_every: int = 10_000
    grace_period: int = 10_000
    validation_episodes: int = 2
    validation_seed: int = TUNE_SEED
    seed: int = 0

    def __post_init__(self) -> None:
        from estimation.models import MODELS

        w = "[tune]"
        choice(f"{w} observation", self.observation, ("true", "estimated"))
        number(f"{w} lmp", self.lmp, 0.0, 1.0, low_open=True)
        choice(f"{w} model", self.model, MODELS)
        number(f"{w} trials", self.trials, 1, integer=True)
        object.__setattr__(self, "budgets", _ints(f"{w} budgets", self.budgets))
        lr = self.learning_rate
        if not isinstance(lr, (list, tuple)) or len(lr) != 2:
            raise InputError(f"{w} learning_rate: expected [low, high], got {lr!r}")
        lo, hi = (number(f"{w} learning_rate", x, 0.0, 1.0, low_open=True) for x in lr)
        if lo > hi:
            raise InputError(f"{w} learning_rate: low {lo:g} above high {hi:g}")
        object.__setattr__(self, "learning_rate", (lo, hi))
        object.__setattr__(self, "n_steps", _ints(f"{w} n_steps", self.n_steps))
        object.__setattr__(self, "batch_size", _ints(f"{w} batch_size", self.batch_size))
        if not isinstance(self.gamma, (list, tuple)) or not self.gamma:
            raise InputError(f"{w} gamma: expected a non-empty list, got {self.gamma!r}")
        object.__setattr__(self, "gamma", tuple(number(f"{w} gamma", g, 0.0, 1.0, low_open=True) for g in self.gamma))
        object.__setattr__(self, "net_width", _ints(f"{w} net_width", self.net_width))
        for name in ("report_every", "grace_period", "validation_episodes"):
            number(f"{w} {name}", getattr(self, name), 1, integer=True)
        number(f"{w} validation_seed", self.validation_seed, TUNE_SEED, SEED_SPACE - self.validation_episodes,
               integer=True)  # at or above 20000: never a held-out evaluation seed
        number(f"{w} seed", self.seed, 0, SEED_SPACE - 1, integer=True)
        for n in self.n_steps:
            for b in self.batch_size:
                if (n * self.ppo.n_envs) % b:
                    raise InputError(f"{w} batch_size: {b} does not divide n_steps x n_envs ({n} x {self.ppo.n_envs})")
        if self.scenario.factory is not None:
            raise InputError("[scenario] estimator: give a table of FilterConfig fields, not a factory")
        self.config({"learning_rate": lo, "n_steps": self.n_steps[0], "batch_size": self.batch_size[0],
                     "gamma": self.gamma[0], "net_width": self.net_width[0], "timesteps": self.budgets[0]})

    @property
    def env(self) -> EnvConfig:
        """The environment trials train and validate on."""
        if self.observation == "true":
            return dataclasses.replace(self.scenario, observation="true")
        estimator = dataclasses.replace(self.scenario.filter_config, rho=self.lmp, model=self.model)
        return dataclasses.replace(self.scenario, observation="estimated", lmp=self.lmp, estimator=estimator)

    def space(self) -> dict[str, Any]:
        """The search space, in Ray Tune's terms."""
        from ray import tune

        return {"learning_rate": tune.loguniform(*self.learning_rate), "n_steps": tune.choice(list(self.n_steps)),
                "batch_size": tune.choice(list(self.batch_size)), "gamma": tune.choice(list(self.gamma)),
                "net_width": tune.choice(list(self.net_width)), "timesteps": tune.choice(list(self.budgets))}

    def config(self, sample: dict[str, Any]) -> PPOConfig:
        """A trial's training run from its sampled values.

        :param sample: ``learning_rate``, ``n_steps``, ``batch_size``, ``gamma``, ``net_width``, ``timesteps``.
        """
        w = int(sample["net_width"])
        try:
            return dataclasses.replace(self.ppo, env=self.env, seed=self.seed, eval_episodes=0,
                                       learning_rate=float(sample["learning_rate"]), n_steps=int(sample["n_steps"]),
                                       batch_size=int(sample["batch_size"]), gamma=float(sample["gamma"]),
                                       net_arch=(w, w), timesteps=int(sample["timesteps"]))
        except InputError as exc:
            raise InputError(f"[tune] {exc}") from None


def load(path: str | Path) -> TuneSpec:
    """The search in a TOML file: ``[tune]``, ``[scenario]`` and ``[ppo]`` (a ``[sweep]`` table is left alone, so
    a sweep's spec with a ``[tune]`` table serves both).

    :raises InputError: a wrong table, key or value, naming it.
    """
    from train.sweeps.spec import PPO_OWN, SCENARIO_OWN, check_one_intersection, table

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    try:
        for name in data:
            if name not in ("tune", "scenario", "ppo", "sweep") or not isinstance(data[name], dict):
                raise InputError(f"unknown table [{name}] (tables: tune, scenario, ppo, sweep)")
        tune = data.get("tune", {})
        for key in tune:
            if key not in TUNE_KEYS:
                raise InputError(f"[tune] {key}: unknown key (keys: {', '.join(TUNE_KEYS)})")
        own = PPO_OWN + ("learning_rate", "n_steps", "batch_size", "gamma", "net_arch")
        scenario = table("[scenario]", data.get("scenario", {}), EnvConfig, SCENARIO_OWN, "environment argument")
        check_one_intersection("[ppo]", data.get("ppo", {}))
        ppo = table("[ppo]", data.get("ppo", {}), PPOConfig, (), "PPO setting")
        searched = sorted(set(data.get("ppo", {})) & set(own) - {"env"})
        if searched:
            raise InputError(f"[ppo] {searched[0]}: searched or set by the search ([tune]), not here")
        args = {k: tuple(v) if isinstance(v, list) else v for k, v in tune.items()}
        return TuneSpec(scenario=scenario, ppo=ppo, **args)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


def trial(sample: dict[str, Any], spec: TuneSpec) -> None:
    """One trial (a Ray Tune function trainable): train in steps of ``report_every``, validate after each.

    :param sample: the sampled hyperparameters.
    :param spec: the search.
    """
    import tempfile

    from ray import tune

    from train.rollouts import evaluate
    from train.training import train, write_config

    cfg = spec.config(sample)
    folder = Path(tempfile.mkdtemp(prefix="tune-trial-"))
    write_config(folder, cfg)
    done = 0
    while done < cfg.timesteps:
        resume = done > 0
        done = min(cfg.timesteps, done + spec.report_every)
        train(dataclasses.replace(cfg, timesteps=done), folder, resume=resume, progress_bar=False, log=lambda *a: None)
        figures = evaluate(f"ppo:{folder / 'model.zip'}", spec.env, spec.validation_episodes, spec.validation_seed)
        tune.report({"timesteps": done, METRIC: figures["mean_delay_s"]})


def run(spec: TuneSpec, out: Path, address: str | None = None, workers: int | None = None) -> dict[str, Any]:
    """The search; returns the best configuration and every trial's last result.

    :param spec: the search.
    :param out: Tune's folder (``OUT/tune``) and the best configuration's (``OUT/best.toml``, ``OUT/best.json``).
    :param address: a Ray cluster (``None``: embedded).
    :param workers: embedded Ray's CPUs.
    """
    import ray
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler

    from train.sweeps.runner import Engine, start_ray

    started, _ = start_ray(Engine(address=address, workers=workers))
    try:
        scheduler = ASHAScheduler(time_attr="timesteps", max_t=max(spec.budgets), grace_period=spec.grace_period,
                                  reduction_factor=2)
        trainable = tune.with_resources(tune.with_parameters(trial, spec=spec), {"cpu": spec.ppo.n_envs})
        tuner = tune.Tuner(trainable, param_space=spec.space(),
                           tune_config=tune.TuneConfig(metric=METRIC, mode="min", scheduler=scheduler,
                                                       num_samples=spec.trials),
                           run_config=tune.RunConfig(name="tune", storage_path=str(Path(out).resolve()), verbose=0))
        grid = tuner.fit()
        best = grid.get_best_result(metric=METRIC, mode="min", scope="last")
        trials = [{"config": r.config, "timesteps": (r.metrics or {}).get("timesteps"),
                   METRIC: (r.metrics or {}).get(METRIC), "error": str(r.error) if r.error else None} for r in grid]
    finally:
        if started:
            ray.shutdown()
    return {"best": best.config, "best_" + METRIC: best.metrics.get(METRIC), "trials": trials}


def fragment(spec: TuneSpec, found: dict[str, Any], command: str) -> str:
    """The best configuration as a ``[ppo]`` table for a sweep's spec (its budget as a comment for ``[sweep]``)."""
    cfg = spec.config(found["best"])
    metric = found["best_" + METRIC]
    lines = [f"# {command}", f"# best of {spec.trials} trials: mean delay {metric:.2f} s on tuning seeds "
             f"{spec.validation_seed}..{spec.validation_seed + spec.validation_episodes - 1} "
             f"(never the held-out evaluation seeds from {EVAL_SEED}); {spec.observation} counts"
             + (f" at LMP {spec.lmp:g} ({spec.model})" if spec.observation == "estimated" else ""),
             "[ppo]", f"learning_rate = {cfg.learning_rate!r}", f"n_steps = {cfg.n_steps}",
             f"batch_size = {cfg.batch_size}", f"gamma = {cfg.gamma!r}", f"net_arch = {list(cfg.net_arch)}", "",
             "# its training budget, for [sweep]:", f"# timesteps = {cfg.timesteps}", ""]
    if not math.isfinite(metric):
        lines.insert(1, "# (no trial reported a finite delay)")
    return "\n".join(lines)

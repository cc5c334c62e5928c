"""The comparison's cells, as typed objects: which PPO policies are trained, which controllers are
evaluated on which observation, and the results looked up by those fields.

A :class:`Policy` is one PPO training run; a :class:`Row` one line of the comparison's table (a
controller fed true or estimated counts at one LMP, with its :class:`~train.rollouts.EvalJob`);
:class:`Results` holds each row's evaluation and finds a row by what it is, not by a label.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from envs.config import EnvConfig
from estimation.checks import InputError, number
from estimation.config import MODELS, FilterConfig
from train.config import EVAL_SEED, SEED_SPACE, PPOConfig, check_eval_seeds
from train.rollouts import EvalJob

DEFAULT_LMPS = (0.1, 0.3, 0.6, 0.9)


@dataclass(frozen=True)
class CompareConfig:
    """Settings of one comparison run.

    :param lmps: LMPs of the estimated-count controllers.
    :param timesteps: PPO training steps per policy.
    :param episodes: K, held-out evaluation episodes per controller.
    :param seed: S, the first held-out reset seed.
    :param train_seed: seed of every PPO run.
    :param episode_seconds: episode length (training and evaluation), s.
    :param workers: evaluation processes.
    :param improved: also evaluate max pressure on the ``improved`` estimator.
    :param n_envs: SUMO workers per PPO run.
    :param checkpoint_every: PPO checkpoint interval (steps).
    """

    lmps: tuple[float, ...] = DEFAULT_LMPS
    timesteps: int = 80_000
    episodes: int = 10
    seed: int = EVAL_SEED
    train_seed: int = 0
    episode_seconds: float = 3600.0
    workers: int = 2
    improved: bool = True
    n_envs: int = 2
    checkpoint_every: int = 20_000

    def __post_init__(self) -> None:
        object.__setattr__(self, "lmps", tuple(number("lmps", x, 0.0, 1.0, low_open=True) for x in self.lmps))
        if not self.lmps:
            raise InputError("lmps must not be empty")
        if len(set(self.lmps)) != len(self.lmps):
            raise InputError(f"lmps must be distinct; got {self.lmps!r}")
        for name in ("timesteps", "episodes", "workers", "n_envs", "checkpoint_every"):
            number(name, getattr(self, name), 1, integer=True)
        number("train_seed", self.train_seed, 0, SEED_SPACE - 1, integer=True)
        check_eval_seeds("seed", self.seed, self.episodes)
        number("episode_seconds", self.episode_seconds, 0.0, low_open=True)
        EnvConfig(episode_seconds=self.episode_seconds)  # the environment's own checks

    def env(self, observation: str, lmp: float = 0.3, model: str = "paper") -> EnvConfig:
        """The environment of a cell: the default scenario, this comparison's episode length."""
        estimator = None if model == "paper" else FilterConfig(rho=lmp, model=model)
        return EnvConfig(observation=observation, lmp=lmp, estimator=estimator, episode_seconds=self.episode_seconds)


@dataclass(frozen=True)
class Policy:
    """A PPO policy to train.

    :param observation: ``"true"`` or ``"estimated"``.
    :param lmp: the LMP of its estimated counts (``None`` for true counts).
    :param env: its training environment.
    """

    observation: str
    lmp: float | None
    env: EnvConfig

    @property
    def label(self) -> str:
        """Its folder name's stem: ``ppo-true`` or ``ppo-estimated-lmp<P>``."""
        return "ppo-true" if self.lmp is None else f"ppo-estimated-lmp{self.lmp:g}"


def policies(cfg: CompareConfig) -> list[Policy]:
    """The PPO policies to train: on the true counts, and on the estimated counts at each LMP."""
    out = [Policy("true", None, cfg.env("true"))]
    out += [Policy("estimated", lmp, cfg.env("estimated", lmp)) for lmp in cfg.lmps]
    return out


def ppo_config(cfg: CompareConfig, policy: Policy) -> PPOConfig:
    """The training run of ``policy``: PPOConfig's defaults with this comparison's budget and seed."""
    return PPOConfig(env=policy.env, timesteps=cfg.timesteps, seed=cfg.train_seed, n_envs=cfg.n_envs,
                     checkpoint_every=cfg.checkpoint_every, eval_episodes=0)


@dataclass(frozen=True)
class Row:
    """One line of the comparison's table.

    :param kind: ``fixed``, ``actuated``, ``max-pressure``, ``ppo`` or ``ppo-trained-true`` (the policy
        trained on true counts, fed the estimated counts).
    :param observation: ``"-"`` (the controller reads no counts), ``"true"`` or ``"estimated"``.
    :param estimator: ``"-"``, or the estimator model of the estimated counts.
    :param lmp: the LMP of the estimated counts (``None`` otherwise).
    :param job: what is evaluated.
    """

    kind: str
    observation: str
    estimator: str
    lmp: float | None
    job: EvalJob

    @property
    def label(self) -> str:
        """A short name for logs and the JSON report."""
        parts = [self.kind] + ([self.observation] if self.observation not in ("-", "estimated") else [])
        parts += [self.estimator] if self.kind == "max-pressure" and self.estimator != "-" else []
        parts += [f"lmp{self.lmp:g}"] if self.lmp is not None else []
        return "-".join(parts)


def rows(cfg: CompareConfig, trained: dict[Policy, str]) -> list[Row]:
    """Every controller x observation x LMP to evaluate, on the same seeds.

    :param cfg: the comparison's settings.
    :param trained: each trained policy's model path.
    """

    def row(kind: str, controller: str, observation: str, estimator: str, lmp: float | None, env: EnvConfig) -> Row:
        return Row(kind, observation, estimator, lmp, EvalJob(controller, env, cfg.episodes, cfg.seed))

    out = [row("fixed", "fixed", "-", "-", None, cfg.env("true")),
           row("actuated", "actuated", "-", "-", None, cfg.env("true")),
           row("max-pressure", "max-pressure", "true", "-", None, cfg.env("true"))]
    for model in (MODELS if cfg.improved else ("paper",)):
        out += [row("max-pressure", "max-pressure", "estimated", model, lmp, cfg.env("estimated", lmp, model))
                for lmp in cfg.lmps]
    for policy, path in trained.items():
        out.append(row("ppo", f"ppo:{path}", policy.observation, "-" if policy.lmp is None else "paper", policy.lmp,
                       policy.env))
    true_policy = next(p for p in trained if p.lmp is None)
    # the policy trained on true counts, run on estimated counts: the estimates' effect alone
    out += [row("ppo-trained-true", f"ppo:{trained[true_policy]}", "estimated", "paper", lmp,
                cfg.env("estimated", lmp)) for lmp in cfg.lmps]
    return out


@dataclass(frozen=True)
class Result:
    """A row and its evaluation (:func:`train.rollouts.summarize`'s figures, with ``wall_s``)."""

    row: Row
    figures: dict[str, Any]

    def __getitem__(self, key: str) -> Any:
        return self.figures[key]


class Results(list):
    """The comparison's results, in table order, found by what a row is."""

    def get(self, kind: str, observation: str = "-", estimator: str = "-", lmp: float | None = None) -> Result | None:
        """The result of that row, or ``None``."""
        for r in self:
            row = r.row
            if (row.kind, row.observation, row.estimator) == (kind, observation, estimator) and row.lmp == lmp:
                return r
        return None

    def series(self, kind: str, estimator: str, lmps: tuple[float, ...]) -> list[tuple[float, Result]]:
        """The estimated-count results of ``kind`` at each of ``lmps`` that was evaluated."""
        found = [(lmp, self.get(kind, "estimated", estimator, lmp)) for lmp in lmps]
        return [(lmp, r) for lmp, r in found if r is not None]

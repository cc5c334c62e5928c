"""One training run's configuration (PPO or DQN), and the seeds of training and evaluation.

Seeds: an evaluation episode resets with a seed below :data:`SEED_SPACE` (2^32); a training
environment's reset seeds are at or above it (:func:`training_seed`), so training never meets
a held-out traffic seed, whatever ``--seed``, ``--eval-seed`` or resume point is chosen.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from envs.config import EnvConfig
from estimation.checks import InputError, number

EVAL_SEED = 10_000  # the first held-out traffic seed by default
# what training does beyond PPOConfig's fields (reward, training seeds, env behaviour): bump it when that changes,
# so that a comparison does not reuse a policy trained by other code
TRAINING_VERSION = 3  # 3: the default scenario's heterogeneous drivers and the lane-group probe feed
SEED_SPACE = 2**32  # evaluation reset seeds are in [0, SEED_SPACE), training reset seeds at or above it
# the fields of PPOConfig that only one algorithm reads (the other's runs train the same whatever they hold)
ALGORITHM_FIELDS = {
    "ppo": ("n_steps", "n_epochs", "gae_lambda", "clip_range", "ent_coef"),
    "dqn": ("buffer_size", "learning_starts", "exploration_fraction", "exploration_final_eps", "target_update_interval",
            "train_freq", "gradient_steps"),
    "recurrent-ppo": ("lstm_hidden_size",),
}
# stable-baselines3's PPO and DQN, sb3-contrib's MaskablePPO (actions masked while a green is younger than its
# minimum) and RecurrentPPO (an LSTM policy)
ALGORITHMS = ("ppo", "dqn", "maskable-ppo", "recurrent-ppo")
# the ALGORITHM_FIELDS groups each algorithm reads (the PPO variants read PPO's)
READS = {"ppo": ("ppo",), "dqn": ("dqn",), "maskable-ppo": ("ppo",), "recurrent-ppo": ("ppo", "recurrent-ppo")}
LMP_RANGE = (0.1, 0.9)  # the range of a policy trained over random LMPs


def unread_fields(algorithm: str) -> set[str]:
    """The algorithm-specific fields of :class:`PPOConfig` that ``algorithm`` does not read (its runs train the same
    whatever they hold).

    :param algorithm: one of :data:`ALGORITHMS`.
    """
    read = READS[algorithm]
    return {f for group, names in ALGORITHM_FIELDS.items() if group not in read for f in names}


def training_seed(seed: int, steps_done: int) -> int:
    """The first reset seed of a run's training environments (worker ``i`` resets first with it plus ``i``).

    A hash of the run's ``seed`` and the steps already trained (a resumed run meets new traffic),
    placed at or above :data:`SEED_SPACE`, where no evaluation seed is.

    :param seed: the run's seed.
    :param steps_done: environment steps trained before these environments start.
    """
    state = np.random.SeedSequence([int(seed) % 2**63, int(steps_done)]).generate_state(2, np.uint32)
    return SEED_SPACE + (int(state[0]) << 32 | int(state[1])) // 2  # < 2^32 + 2^63: room for the workers


PRETRAIN_STREAM = 0x4243  # the teacher's traffic seeds' stream ("BC"), apart from PPO's training seeds


def teacher_seeds(seed: int, episodes: int) -> list[int]:
    """The traffic seeds of the teacher's episodes: a hash of the run's ``seed``, at or above
    :data:`SEED_SPACE` (where no held-out seed is) and apart from PPO's own training seeds.

    :param seed: the run's seed.
    :param episodes: how many.
    """
    state = np.random.SeedSequence([int(seed) % 2**63, PRETRAIN_STREAM]).generate_state(2, np.uint32)
    first = SEED_SPACE + (int(state[0]) << 32 | int(state[1])) // 2
    return [first + i for i in range(int(episodes))]


def check_eval_seeds(name: str, seed: int, episodes: int) -> int:
    """Check that evaluation reset seeds ``seed .. seed + episodes - 1`` are held-out seeds.

    :raises InputError: a seed outside [0, 2^32).
    """
    number(name, seed, 0, SEED_SPACE - max(episodes, 1), integer=True)
    return seed


@dataclass(frozen=True)
class PPOConfig:
    """One training run: environment, algorithm and its hyperparameters, budget and evaluation.

    The name stays ``PPOConfig`` (:data:`TrainConfig` is the same class): ``algorithm`` chooses PPO or DQN.
    The fields from ``n_steps`` to ``ent_coef`` are PPO's, those from ``buffer_size`` on DQN's (SB3's names
    and meanings); the rest are shared. DQN's defaults are set for this environment beside RESCO's IDQN
    (docs/training.md lists both and SB3's own).

    :param env: the training environments' configuration.
    :param timesteps: total environment steps (decisions) to train for.
    :param seed: seeds the algorithm, and (through :func:`training_seed`) the training environments.
    :param n_envs: training environments, one SUMO process each (SubprocVecEnv; 1: in process).
    :param algorithm: ``"ppo"`` or ``"dqn"`` (stable-baselines3's), ``"maskable-ppo"`` (sb3-contrib's MaskablePPO: the
        actions are masked to the current green while it is younger than ``min_green`` or in a transition) or
        ``"recurrent-ppo"`` (sb3-contrib's RecurrentPPO, an LSTM policy); a ``config.json`` without it is PPO.
    :param n_steps: PPO: steps per environment per update.
    :param batch_size: minibatch size (PPO: of each epoch's pass over the rollout; DQN: replayed transitions
        per gradient step).
    :param n_epochs: PPO: passes over each rollout.
    :param learning_rate: Adam step size.
    :param gamma: discount factor (per decision).
    :param gae_lambda: GAE lambda.
    :param clip_range: PPO clip range.
    :param ent_coef: entropy bonus.
    :param net_arch: hidden layer sizes of the policy and value networks (DQN: of the Q network).
    :param features: extra observation features (:mod:`agents.features`): ``"green-memory"`` or ``"none"``.
    :param actions: the policy's actions (:mod:`agents.features`): ``"cycle"`` (keep/advance in plan order)
        or ``"phase"`` (the environment's).
    :param normalize_reward: scale rewards by a running estimate of the return's spread (VecNormalize,
        observations untouched; DQN's replay buffer keeps the raw rewards and scales a sampled batch by the
        statistics of the moment).
    :param buffer_size: DQN: replay buffer size (transitions, all workers together).
    :param learning_starts: DQN: transitions collected before the first gradient step.
    :param exploration_fraction: DQN: share of ``timesteps`` over which epsilon falls linearly from 1.
    :param exploration_final_eps: DQN: epsilon after that.
    :param target_update_interval: DQN: transitions between copies of the Q network to the target network.
    :param train_freq: DQN: vec-env steps (each ``n_envs`` transitions) between gradient phases.
    :param gradient_steps: DQN: gradient steps per phase.
    :param checkpoint_every: steps between checkpoints.
    :param eval_episodes: held-out episodes evaluated at the end (0: none).
    :param eval_seed: first held-out reset seed.
    :param network: one policy shared by every signal of the network env (``env`` names the network; its default
        is the arterial of :mod:`envs.arterial`): each signal's decisions are steps (``timesteps``, ``n_steps`` and
        ``checkpoint_every`` count them), its observation padded to the longest and its actions to the most
        (docs/network.md), ``n_envs`` copies of the network.
    :param tls_ids: with ``network``: the signals (``None``: every one).
    :param decision_s: seconds between the policy's decisions (the training environment's ``delta_time``; the SB3
        controller runs the policy at it); ``None``: the environment's.
    :param observe: what the policy observes per unit (the environment's ``observe``: ``counts``, ``queue``,
        ``arriving``; the SB3 controller asks for it); ``None``: the environment's.
    :param lmp_range: ``(low, high)``: each training episode draws its LMP uniformly from it (the probe draws and the
        estimators' rho follow; :class:`train.vec.RandomLMP`), one policy for every LMP; ``None``: the environment's
        LMP. Estimated or probe observations only.
    :param lstm_hidden_size: RecurrentPPO: the LSTM's width (the actor and the critic each have one).
    :param pretrain: a rule-based controller (``"stop-bar-greedy"``, or with arguments
        ``'stop-bar-greedy:{"ratio": 4}'``) whose decisions a new PPO or MaskablePPO policy is first cloned from
        (:mod:`train.pretrain`: its action distribution by cross-entropy, its value network on the teacher's
        returns), then fine-tuned for ``timesteps`` (0: the cloned policy alone);
        ``None``: a random start. The policy's actions must be ``"phase"``, the teacher's tempo and observation the
        training environment's.
    :param pretrain_episodes: the teacher's episodes (on training traffic seeds, :func:`teacher_seeds`).
    :param pretrain_epochs: passes of the fit over the teacher's decisions.
    """

    env: EnvConfig = field(default_factory=EnvConfig)
    timesteps: int = 100_000
    seed: int = 0
    n_envs: int = 2
    algorithm: str = "ppo"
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
    buffer_size: int = 50_000
    learning_starts: int = 1_000
    exploration_fraction: float = 0.3
    exploration_final_eps: float = 0.02
    target_update_interval: int = 1_000
    train_freq: int = 4
    gradient_steps: int = 1
    checkpoint_every: int = 10_000
    eval_episodes: int = 5
    eval_seed: int = EVAL_SEED
    network: bool = False
    tls_ids: tuple[str, ...] | None = None
    decision_s: float | None = None
    observe: tuple[str, ...] | None = None
    lmp_range: tuple[float, float] | None = None
    lstm_hidden_size: int = 64
    pretrain: str | None = None
    pretrain_episodes: int = 4
    pretrain_epochs: int = 30

    def __post_init__(self) -> None:
        from agents.features import ACTIONS, FEATURES
        from estimation.checks import choice

        if not isinstance(self.env, EnvConfig):
            raise InputError(f"env must be an EnvConfig, got {type(self.env).__name__}")
        object.__setattr__(self, "net_arch", tuple(self.net_arch))
        choice("algorithm", self.algorithm, ALGORITHMS)
        number("timesteps", self.timesteps, 0 if self.pretrain is not None else 1, integer=True)
        for name in ("n_envs", "n_steps", "batch_size", "n_epochs", "checkpoint_every", "buffer_size",
                     "target_update_interval", "train_freq", "gradient_steps"):
            number(name, getattr(self, name), 1, integer=True)
        number("seed", self.seed, 0, SEED_SPACE - 1, integer=True)  # SB3 seeds numpy, which takes 32 bits
        number("eval_episodes", self.eval_episodes, 0, integer=True)
        check_eval_seeds("eval_seed", self.eval_seed, self.eval_episodes)
        for name in ("learning_rate", "gamma", "gae_lambda"):
            number(name, getattr(self, name), 0.0, 1.0, low_open=True)
        number("clip_range", self.clip_range, 0.0, 10.0, low_open=True)
        number("ent_coef", self.ent_coef, 0.0, 10.0)
        number("learning_starts", self.learning_starts, 0, integer=True)
        number("exploration_fraction", self.exploration_fraction, 0.0, 1.0, low_open=True)
        number("exploration_final_eps", self.exploration_final_eps, 0.0, 1.0)
        if self.algorithm != "dqn" and (self.n_steps * self.n_envs) % self.batch_size != 0:
            raise InputError(f"batch_size ({self.batch_size}) must divide n_steps * n_envs ({self.n_steps * self.n_envs})")
        if self.algorithm == "dqn" and self.buffer_size < max(self.batch_size, self.n_envs):
            raise InputError(f"buffer_size ({self.buffer_size}) must hold at least batch_size ({self.batch_size}) "
                             f"and n_envs ({self.n_envs}) transitions")
        if not self.net_arch:
            raise InputError("net_arch must have at least one layer")
        for width in self.net_arch:
            number("net_arch", width, 1, integer=True)
        choice("features", self.features, FEATURES)
        choice("actions", self.actions, ACTIONS)
        if not isinstance(self.network, bool):
            raise InputError(f"network must be true or false, got {self.network!r}")
        if self.tls_ids is not None:
            ids = self.tls_ids.split(",") if isinstance(self.tls_ids, str) else self.tls_ids
            object.__setattr__(self, "tls_ids", tuple(str(t).strip() for t in ids if str(t).strip()))
            if not self.network:
                raise InputError("tls_ids: only for a network run (network = true)")
        number("lstm_hidden_size", self.lstm_hidden_size, 1, integer=True)
        self._check_interface()
        self._check_pretrain()

    def _check_pretrain(self) -> None:
        """``pretrain``: a rule-based teacher, for a PPO or MaskablePPO policy choosing the next green on one
        intersection."""
        number("pretrain_episodes", self.pretrain_episodes, 1, integer=True)
        number("pretrain_epochs", self.pretrain_epochs, 0, integer=True)
        if self.pretrain is None:
            return
        from agents import CONTROLLER_CLASSES

        if self.pretrain.partition(":")[0] not in CONTROLLER_CLASSES:
            raise InputError(f"pretrain: must be a rule-based controller ({', '.join(CONTROLLER_CLASSES)}, each "
                             f"with its arguments as NAME:{{json}} if need be), got {self.pretrain!r}")
        if self.algorithm not in ("ppo", "maskable-ppo") or self.network:
            what = "a policy shared over a network's signals" if self.network else f"algorithm {self.algorithm}"
            raise InputError(f"pretrain: PPO or MaskablePPO on one intersection, not {what}")
        if self.actions != "phase":
            raise InputError(f"pretrain: the teacher chooses the next green; actions must be 'phase', "
                             f"not {self.actions!r}")
        from train.pretrain import make_teacher

        make_teacher(self.pretrain, self)  # its tempo and observation are the training environment's

    def _check_interface(self) -> None:
        """``decision_s``, ``observe`` and ``lmp_range``: normalised, and the training environment they make checked."""
        if self.decision_s is not None:
            object.__setattr__(self, "decision_s", float(number("decision_s", self.decision_s, 0.0, low_open=True)))
        if self.observe is not None:
            observe = (self.observe,) if isinstance(self.observe, str) else tuple(self.observe)
            object.__setattr__(self, "observe", observe)
        if self.lmp_range is not None:
            lmps = self.lmp_range
            if isinstance(lmps, str):
                lmps = lmps.split(",")
            try:
                low, high = (float(x) for x in lmps)
            except (TypeError, ValueError):
                raise InputError(f"lmp_range must be two LMPs, low and high; got {self.lmp_range!r}") from None
            number("lmp_range", low, 0.0, 1.0, low_open=True)
            number("lmp_range", high, low, 1.0)
            object.__setattr__(self, "lmp_range", (low, high))
            if self.env.observation == "true":
                raise InputError("lmp_range: the policy observes true counts, which no LMP changes "
                                 "(train on estimated or probe counts)")
            if self.env.factory is not None:
                raise InputError("lmp_range: an episode's LMP sets the estimators' rho; an estimator factory keeps "
                                 "its own")
        if self.network and (self.algorithm in ("maskable-ppo", "recurrent-ppo") or self.lmp_range is not None):
            what = f"algorithm {self.algorithm}" if self.lmp_range is None else "lmp_range"
            raise InputError(f"{what}: one intersection only (not a policy shared over a network's signals)")
        for name, field_name, value in (("decision_s", "delta_time", self.decision_s),
                                        ("observe", "observe", self.observe)):
            if value is not None:
                try:
                    dataclasses.replace(self.env, **{field_name: value})
                except InputError as exc:
                    raise InputError(f"{name}: {exc}") from None

    @property
    def train_env(self) -> EnvConfig:
        """The training environments' configuration: :attr:`env` with ``decision_s`` as its ``delta_time`` and
        ``observe`` as its own (where given)."""
        changes: dict[str, Any] = {}
        if self.decision_s is not None:
            changes["delta_time"] = self.decision_s
        if self.observe is not None:
            changes["observe"] = self.observe
        return dataclasses.replace(self.env, **changes) if changes else self.env

    def teacher_seeds(self) -> list[int]:
        """The traffic seeds of the ``pretrain`` teacher's episodes (:func:`teacher_seeds`)."""
        return teacher_seeds(self.seed, self.pretrain_episodes)

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``config.json``."""
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        data["env"] = self.env.to_dict()
        data["net_arch"] = list(self.net_arch)
        data["tls_ids"] = list(self.tls_ids) if self.tls_ids is not None else None
        for name in ("observe", "lmp_range"):
            data[name] = list(getattr(self, name)) if getattr(self, name) is not None else None
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> PPOConfig:
        """The configuration saved by :meth:`to_json`.

        :param data: the parsed ``config.json`` (its ``ppo`` entry; one written before ``algorithm`` existed is PPO).
        :raises InputError: an unknown or a bad field.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise InputError(f"unknown PPO setting {unknown[0]!r}")
        data = dict(data)
        data["env"] = EnvConfig.from_dict(data.get("env", {}))
        return cls(**data)


def saved_config(data: dict[str, Any]) -> PPOConfig:
    """The configuration a run folder's ``config.json`` holds (:func:`train.training.write_config`); a network run
    written before :class:`PPOConfig` had ``network`` says so at the top (``"network": true``, ``"tls_ids"``).

    :param data: the parsed ``config.json``.
    :raises InputError: an unknown or a bad field.
    :raises KeyError: no ``ppo`` entry.
    """
    ppo = dict(data["ppo"])
    if "network" not in ppo and data.get("network"):
        ppo.update(network=True, tls_ids=data.get("tls_ids"))
    return PPOConfig.from_json(ppo)


TrainConfig = PPOConfig  # the same class: PPOConfig names it from the time it held PPO's settings only

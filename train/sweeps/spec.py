"""A sweep's specification: a TOML file read into a frozen :class:`SweepSpec`, every key checked on load.

```toml
[sweep]
controllers = ["fixed", "actuated", "max-pressure", "ppo"]
observations = ["true", "estimated", "true-on-estimated"]
lmps = [0.1, 0.3, 0.6, 0.9]
models = ["paper"]
train_seeds = [0, 1, 2]
timesteps = 80000
eval_episodes = 10
eval_seed = 10000

[scenario]          # envs.config.EnvConfig's arguments (observation and lmp are the sweep's)
episode_seconds = 3600

[ppo]               # train.config.PPOConfig's hyperparameters (python -m train.tune writes this table)
learning_rate = 0.001
```

A wrong key or value raises :class:`estimation.checks.InputError` naming it (``[sweep] lmps: ...``).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from envs.config import EnvConfig
from estimation.checks import InputError, number
from train.config import ALGORITHMS, EVAL_SEED, SEED_SPACE, PPOConfig, check_eval_seeds

LEARNED = ALGORITHMS  # trained, then evaluated: ppo, dqn, maskable-ppo, recurrent-ppo
# read no counts (nor probes): one cell, not one per observation; fixed-oracle and fixed-detector are the control
# branch's Webster plans from the demand and from loop detectors
COUNTLESS = ("fixed", "actuated", "fixed-oracle", "fixed-detector")
OBSERVATIONS = ("true", "estimated", "true-on-estimated")
SWEEP_KEYS = ("controllers", "observations", "lmps", "models", "train_seeds", "timesteps", "eval_episodes",
              "eval_seed", "lmp_train_seeds")
TABLES = ("sweep", "scenario", "ppo")
# PPOConfig fields the sweep sets itself
PPO_OWN = ("env", "timesteps", "seed", "eval_episodes", "eval_seed", "algorithm")
SCENARIO_OWN = ("observation", "lmp")
NETWORK_FIELDS = ("network", "tls_ids")  # PPOConfig fields of a policy shared over a network: not in a sweep


def check_one_intersection(where: str, values: dict[str, Any]) -> None:
    """A ``[ppo]`` table trains on one intersection: its cells evaluate the policy there.

    :raises InputError: ``<where> network: ...`` (or ``tls_ids``).
    """
    for key in NETWORK_FIELDS:
        if key in values:
            raise InputError(f"{where} {key}: a sweep trains on one intersection (a policy shared over a network's "
                             "signals: python -m train.ppo --network)")


def rule_based() -> tuple[str, ...]:
    """The evaluation-only controllers, as :func:`agents.make_controller` names them."""
    from agents import CONTROLLER_CLASSES

    return tuple(CONTROLLER_CLASSES)


def reads_counts(controller: str) -> bool:
    """Whether a rule-based controller reads the counts (``fixed`` and ``actuated`` do not)."""
    from agents import CONTROLLER_CLASSES

    name = controller.partition(":")[0]
    cls = CONTROLLER_CLASSES.get(name)
    return name not in COUNTLESS and bool(getattr(cls, "reads_counts", True))


def has_algorithm_field() -> bool:
    """Whether :class:`train.config.PPOConfig` has the ``algorithm`` field (``"ppo"`` or ``"dqn"``)."""
    return "algorithm" in {f.name for f in dataclasses.fields(PPOConfig)}


def _list(where: str, value: Any, kind: type | tuple[type, ...]) -> tuple:
    if not isinstance(value, (list, tuple)) or not value:
        raise InputError(f"{where}: expected a non-empty list, got {value!r}")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, kind):
            raise InputError(f"{where}: bad entry {v!r}")
    if len(set(value)) != len(value):
        raise InputError(f"{where}: entries must be distinct, got {list(value)!r}")
    return tuple(value)


def _seeds(where: str, value: Any) -> tuple[int, ...]:
    seeds = _list(where, value, int)
    for s in seeds:
        number(where, s, 0, SEED_SPACE - 1, integer=True)
    return seeds


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs: the grid and the settings every cell shares.

    :param controllers: ``ppo``, ``dqn``, ``maskable-ppo``, ``recurrent-ppo`` (trained, then evaluated) and
        rule-based controllers by their :func:`agents.make_controller` names.
    :param observations: ``true``, ``estimated`` and ``true-on-estimated`` (a policy trained on true counts,
        evaluated on the estimates).
    :param lmps: LMPs of the estimated counts.
    :param models: estimator models of the estimated counts (:data:`estimation.models.MODELS`).
    :param train_seeds: training seeds of every learned cell.
    :param timesteps: training steps per learned cell (0 with ``[ppo] pretrain``: the cloned policy alone).
    :param eval_episodes: K, held-out episodes per evaluation.
    :param eval_seed: S, the first held-out reset seed (episode i resets with S + i).
    :param scenario: the environment every cell starts from (``[scenario]``); the cells set its observation,
        LMP and estimator model.
    :param ppo: the training run every learned cell starts from (``[ppo]``); the cells set its environment,
        seed and budget. With ``lmp_range`` (one policy over random LMPs), a training seed's policy is trained once
        and evaluated at every LMP of ``lmps``.
    :param lmp_train_seeds: training seeds at some LMPs instead of ``train_seeds`` (``{0.3: (0, 1, 2, 3, 4)}``).
    """

    controllers: tuple[str, ...]
    observations: tuple[str, ...] = ("true", "estimated")
    lmps: tuple[float, ...] = (0.3,)
    models: tuple[str, ...] = ("paper",)
    train_seeds: tuple[int, ...] = (0,)
    timesteps: int = 80_000
    eval_episodes: int = 10
    eval_seed: int = EVAL_SEED
    scenario: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    lmp_train_seeds: dict[float, tuple[int, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from estimation.models import MODELS

        w = "[sweep]"
        known = (*LEARNED, *rule_based())
        object.__setattr__(self, "controllers", _list(f"{w} controllers", self.controllers, str))
        for c in self.controllers:
            if c.partition(":")[0] in rule_based() and ":" in c:
                from agents import make_controller

                make_controller(c)  # its arguments checked now, before any task starts
                continue
            if c not in known:
                raise InputError(f"{w} controllers: unknown controller {c!r} (one of {', '.join(known)})")
        if "dqn" in self.controllers and not has_algorithm_field():
            raise InputError(f"{w} controllers: dqn needs PPOConfig's 'algorithm' field (DQN training), "
                             "which this version does not have")
        object.__setattr__(self, "observations", _list(f"{w} observations", self.observations, str))
        for o in self.observations:
            if o not in OBSERVATIONS:
                raise InputError(f"{w} observations: unknown observation {o!r} (one of {', '.join(OBSERVATIONS)})")
        lmps = _list(f"{w} lmps", self.lmps, (int, float))
        for x in lmps:
            number(f"{w} lmps", x, 0.0, 1.0, low_open=True)
        object.__setattr__(self, "lmps", tuple(float(x) for x in lmps))
        object.__setattr__(self, "models", _list(f"{w} models", self.models, str))
        for m in self.models:
            if m not in MODELS:
                raise InputError(f"{w} models: unknown model {m!r} (one of {', '.join(MODELS)})")
        object.__setattr__(self, "train_seeds", _seeds(f"{w} train_seeds", self.train_seeds))
        # 0: a policy cloned from its teacher and not fine-tuned ([ppo] pretrain, train.pretrain)
        number(f"{w} timesteps", self.timesteps, 0 if getattr(self.ppo, "pretrain", None) else 1, integer=True)
        number(f"{w} eval_episodes", self.eval_episodes, 1, integer=True)
        check_eval_seeds(f"{w} eval_seed", self.eval_seed, self.eval_episodes)
        if not isinstance(self.lmp_train_seeds, dict):
            raise InputError(f"{w} lmp_train_seeds: expected a table of \"LMP\" = [seeds], got {self.lmp_train_seeds!r}")
        by_lmp = {}
        for key, seeds in self.lmp_train_seeds.items():
            try:
                lmp = float(key)
            except ValueError:
                raise InputError(f"{w} lmp_train_seeds: {key!r} is not an LMP") from None
            if lmp not in self.lmps:
                raise InputError(f"{w} lmp_train_seeds: {key!r} is not one of lmps")
            by_lmp[lmp] = _seeds(f"{w} lmp_train_seeds.{key}", seeds)
        object.__setattr__(self, "lmp_train_seeds", by_lmp)
        if not isinstance(self.scenario, EnvConfig):
            raise InputError(f"scenario must be an EnvConfig, got {type(self.scenario).__name__}")
        if self.scenario.factory is not None:
            raise InputError("[scenario] estimator: a sweep sets the estimator model of each cell ([sweep] models); "
                             "give a table of FilterConfig fields, not a factory")
        if not isinstance(self.ppo, PPOConfig):
            raise InputError(f"ppo must be a PPOConfig, got {type(self.ppo).__name__}")
        if self.ppo.lmp_range is not None:
            learned = [c for c in self.controllers if c in LEARNED]
            if learned and set(self.observations) != {"estimated"}:
                raise InputError("[ppo] lmp_range: a policy over random LMPs trains on the estimates: "
                                 "[sweep] observations = [\"estimated\"]")
            if self.lmp_train_seeds:
                raise InputError("[sweep] lmp_train_seeds: with [ppo] lmp_range one policy serves every LMP "
                                 "(train_seeds)")
        self.ppo_config(self.scenario, self.train_seeds[0])  # the budget with [ppo]'s batch sizes

    def seeds_at(self, lmp: float | None) -> tuple[int, ...]:
        """The training seeds of a learned cell at ``lmp`` (``None``: true counts)."""
        return self.lmp_train_seeds.get(lmp, self.train_seeds) if lmp is not None else self.train_seeds

    def env(self, observation: str, lmp: float | None = None, model: str = "paper") -> EnvConfig:
        """A cell's environment: the scenario fed ``observation`` counts (estimated: at ``lmp`` by ``model``).

        :param observation: ``"true"`` or ``"estimated"``.
        :param lmp: the LMP of estimated counts.
        :param model: the estimator model of estimated counts.
        """
        if observation != "estimated":
            return dataclasses.replace(self.scenario, observation=observation)
        assert lmp is not None
        estimator = dataclasses.replace(self.scenario.filter_config, rho=lmp, model=model)
        return dataclasses.replace(self.scenario, observation=observation, lmp=lmp, estimator=estimator)

    def ppo_config(self, env: EnvConfig, seed: int, algorithm: str = "ppo") -> PPOConfig:
        """A learned cell's training run: ``[ppo]`` with this sweep's budget, ``seed`` and environment.

        :raises InputError: ``[ppo] ...``: the budget does not fit the batch sizes.
        """
        extra = {"algorithm": algorithm} if has_algorithm_field() else {}
        try:
            return dataclasses.replace(self.ppo, **extra, env=env, timesteps=self.timesteps, seed=seed,
                                       eval_episodes=0, eval_seed=self.eval_seed)
        except InputError as exc:
            raise InputError(f"[ppo] {exc}") from None


def table(where: str, values: dict[str, Any], cls: type, own: tuple[str, ...], what: str) -> Any:
    """``cls(**values)``, a TOML table as a config: a key in ``own`` (set by the sweep) or not a field of ``cls``
    is an error naming it, and so is a value ``cls`` refuses.

    :param where: the table, for messages (``"[ppo]"``).
    :param values: its keys and values.
    :param cls: the config class (``EnvConfig``, ``PPOConfig``).
    :param own: keys the caller sets itself.
    :param what: what a key is, for messages.
    :raises InputError: ``<where> <key>: ...``.
    """
    names = {f.name for f in dataclasses.fields(cls)}
    for key in values:
        if key in own:
            raise InputError(f"{where} {key}: set by the sweep ([sweep]), not here")
        if key not in names:
            raise InputError(f"{where} {key}: unknown {what}")
    try:
        return cls(**values)
    except (InputError, TypeError) as exc:
        raise InputError(f"{where} {exc}") from None


def from_toml(data: dict[str, Any], where: str = "spec") -> SweepSpec:
    """A spec from parsed TOML.

    :param data: the TOML document.
    :param where: the file, for messages.
    :raises InputError: a wrong table, key or value.
    """
    for name in data:
        if name not in TABLES:
            raise InputError(f"{where}: unknown table [{name}] (tables: {', '.join(TABLES)})")
        if not isinstance(data[name], dict):
            raise InputError(f"{where}: {name} must be a table ([{name}])")
    sweep = data.get("sweep")
    if sweep is None:
        raise InputError(f"{where}: no [sweep] table")
    for key in sweep:
        if key not in SWEEP_KEYS:
            raise InputError(f"{where}: [sweep] {key}: unknown key (keys: {', '.join(SWEEP_KEYS)})")
    if "controllers" not in sweep:
        raise InputError(f"{where}: [sweep] controllers: missing")
    args = {k: (tuple(v) if isinstance(v, list) else v) for k, v in sweep.items()}
    try:
        scenario = table("[scenario]", data.get("scenario", {}), EnvConfig, SCENARIO_OWN, "environment argument")
        check_one_intersection("[ppo]", data.get("ppo", {}))
        ppo = table("[ppo]", data.get("ppo", {}), PPOConfig, PPO_OWN, "PPO setting")
        return SweepSpec(**args, scenario=scenario, ppo=ppo)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None


def load(path: str | Path) -> SweepSpec:
    """The spec in a TOML file.

    :raises InputError: no such file, bad TOML, or a wrong key or value (the message names the file and key).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    return from_toml(data, str(path))

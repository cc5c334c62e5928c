"""A sweep's cells: one training run and its evaluation, or one evaluation, and what a cell does when it runs.

A :class:`Cell` is typed and complete: its :meth:`Cell.key` hashes every field that changes its numbers (the
environment, the training run, the evaluation seeds) with :data:`train.config.TRAINING_VERSION` and the fingerprint
of the code it runs (:func:`train.sweeps.fingerprint.code_fingerprint`), so a stored result is reused only by the
same cell run by the same code. :func:`expand` turns a :class:`~train.sweeps.spec.SweepSpec` into
its cells; :func:`run_cell` runs one in this process (Ray's tasks call it too), in a scratch folder, and
returns what the store keeps (:class:`CellOutput`).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from envs.config import DISPLAY_FIELDS, EnvConfig
from train.config import TRAINING_VERSION, PPOConfig, unread_fields
from train.sweeps.spec import LEARNED, SweepSpec, reads_counts

KINDS = ("evaluate", "train", "transfer")
# the files a training cell keeps: the policy and what loads it (python -m train.evaluate --controller ppo:DIR)
MODEL_FILES = ("model.zip", "vecnormalize.pkl", "config.json", "summary.json")


@dataclass(frozen=True)
class Cell:
    """One task of a sweep.

    :param kind: ``"evaluate"`` (a rule-based controller), ``"train"`` (train a policy, then evaluate it on its
        own environment) or ``"transfer"`` (evaluate the policy of ``source`` on the estimated counts of ``env``:
        one trained on true counts, or one trained over random LMPs at another LMP).
    :param controller: ``ppo``, ``dqn`` or a rule-based controller's name.
    :param observation: ``"-"`` (the controller reads no counts), ``"true"``, ``"estimated"`` or
        ``"true-on-estimated"``.
    :param lmp: the LMP of the estimated counts (``None``: none are read).
    :param model: the estimator model of the estimated counts (``"-"``: none).
    :param train_seed: the training seed (``None``: nothing is trained).
    :param env: the evaluation environment.
    :param episodes: K, held-out episodes.
    :param eval_seed: S, the first held-out reset seed.
    :param training: the training run (``train`` cells).
    :param source: the cell whose policy is evaluated (``transfer`` cells).
    """

    kind: str
    controller: str
    observation: str
    lmp: float | None
    model: str
    train_seed: int | None
    env: EnvConfig
    episodes: int
    eval_seed: int
    training: PPOConfig | None = None
    source: Cell | None = field(default=None, compare=False)

    def to_json(self) -> dict[str, Any]:
        """Every field, as plain data (the source as its key), and the fingerprint of the code that runs it."""
        from train.sweeps.fingerprint import code_fingerprint

        return {"kind": self.kind, "controller": self.controller, "observation": self.observation, "lmp": self.lmp,
                "model": self.model, "train_seed": self.train_seed, "env": self.env.to_dict(),
                "episodes": self.episodes, "eval_seed": self.eval_seed,
                "training": self.training.to_json() if self.training else None,
                "source": self.source.key if self.source else None, "training_version": TRAINING_VERSION,
                "code": code_fingerprint()}

    @property
    def key(self) -> str:
        """The cell's store key: a hash of :meth:`to_json` (its full configuration, the training code's version and
        the fingerprint of the code it runs), the environment's and the training's fields at their defaults left
        out, so that a field added to the code with a default that changes nothing keeps its key, and the fields of
        how a run is shown (:data:`envs.config.DISPLAY_FIELDS`) left out. Computed once per cell (a pickled cell
        keeps it: a worker uses the driver's key)."""
        cached = self.__dict__.get("_key")
        if cached is None:
            cached = cell_key(self.to_json(), self.kind, self.controller)
            object.__setattr__(self, "_key", cached)
        return cached

    @property
    def group(self) -> tuple[str, str, float | None, str]:
        """What the summary groups by: everything but the training seed."""
        return self.controller, self.observation, self.lmp, self.model

    @property
    def label(self) -> str:
        """A short name for logs: ``ppo-estimated-lmp0.3-paper-seed1``."""
        parts = [self.controller] + ([self.observation] if self.observation != "-" else [])
        parts += [f"lmp{self.lmp:g}"] if self.lmp is not None else []
        parts += [self.model] if self.model != "-" else []
        parts += [f"seed{self.train_seed}"] if self.train_seed is not None else []
        return "-".join(parts)

    @property
    def cpus(self) -> int:
        """CPUs the cell's task asks for: a training cell's SUMO workers (``n_envs``), else 1."""
        return self.training.n_envs if self.training is not None and self.training.n_envs > 1 else 1


def cell_key(data: dict[str, Any], kind: str, controller: str) -> str:
    """A cell's key from its :meth:`Cell.to_json` (16 hex digits of a sha256).

    :param data: the cell as plain data, with its ``code`` fingerprint.
    :param kind: the cell's kind.
    :param controller: its controller.
    """
    data = dict(data)
    if kind == "evaluate":  # a rule-based controller's defaults: a changed default is another cell
        data["controller_defaults"] = controller_defaults(controller)
    data["env"] = _lean(data["env"], _env_defaults())
    if data["training"] is not None:
        data["training"] = _lean_training(data["training"])
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def probes_only(name: str) -> bool:
    """Whether a rule-based controller reads probe data whatever the observation (``fixed-probe``): it has
    estimated cells only."""
    from agents import CONTROLLER_CLASSES

    return bool(getattr(CONTROLLER_CLASSES.get(name.partition(":")[0]), "probes_only", False))


def controller_defaults(name: str) -> dict[str, str]:
    """A rule-based controller's constructor defaults (``repr`` of each), what its cell's key records of it."""
    import inspect

    from agents import CONTROLLER_CLASSES

    cls = CONTROLLER_CLASSES.get(name.partition(":")[0])
    if cls is None:
        return {}
    return {p.name: repr(p.default) for p in inspect.signature(cls.__init__).parameters.values()
            if p.default is not inspect.Parameter.empty}


def training_key(training: PPOConfig) -> str:
    """A training run's key: a hash of its configuration (fields at their defaults, and the other algorithm's
    fields, left out) and :data:`train.config.TRAINING_VERSION`; two cells with the same key train the same
    policy. It leaves the code's fingerprint out: a policy library (:class:`train.sweeps.store.Library`) finds a
    policy trained by older code (the cell that evaluates it is keyed by the code, so its figures are this code's)."""
    data = {**_lean_training(training.to_json()), "training_version": TRAINING_VERSION}
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def policy_name(cell: Cell) -> str:
    """A trained policy's name in a policy library: ``ppo-true-seed0``, ``ppo-estimated-lmp0.3-seed1``
    (``-<model>`` after the LMP for an estimator model other than the paper's)."""
    if cell.observation == "true":
        return f"{cell.controller}-true-seed{cell.train_seed}"
    model = "" if cell.model in ("-", "paper") else f"-{cell.model}"
    return f"{cell.controller}-{cell.observation}-lmp{cell.lmp:g}{model}-seed{cell.train_seed}"


def _lean(data: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """``data`` without the entries equal to their default, nor those of how a run is shown
    (:data:`envs.config.DISPLAY_FIELDS`: a window or sumo-gui changes no number)."""
    return {k: v for k, v in data.items() if k not in DISPLAY_FIELDS and (k not in defaults or defaults[k] != v)}


def _lean_training(data: dict[str, Any]) -> dict[str, Any]:
    """A training configuration's JSON (:meth:`PPOConfig.to_json`) without its fields at their defaults, those of its
    environment included, and the fields only the other algorithm reads (a PPO run trained before a DQN default
    changed keeps its key)."""
    other = unread_fields(data.get("algorithm", "ppo"))
    lean = {k: v for k, v in _lean(data, _training_defaults()).items() if k not in other}
    return {**lean, "env": _lean(data["env"], _env_defaults())}


def _env_defaults() -> dict[str, Any]:
    return EnvConfig().to_dict()


def _training_defaults() -> dict[str, Any]:
    return {k: v for k, v in PPOConfig().to_json().items() if k != "env"}


def expand(spec: SweepSpec) -> list[Cell]:
    """The cells of a spec, training cells before the cells that evaluate their policies.

    Rule-based controllers: ``fixed`` and ``actuated`` read no counts, one cell; the others one cell on true
    counts and one per LMP and model on estimated counts (``true-on-estimated`` is the same for them, so it
    adds none). Learned ones: a training cell per observation (true counts; estimated at each LMP and model)
    and training seed, and with ``true-on-estimated`` the true-count policy of each seed evaluated at each LMP
    and model.
    """
    k, s = spec.eval_episodes, spec.eval_seed
    estimated = [(lmp, model) for lmp in spec.lmps for model in spec.models]
    out: list[Cell] = []
    for c in spec.controllers:
        if c in LEARNED:
            continue
        if not reads_counts(c):
            out.append(Cell("evaluate", c, "-", None, "-", None, spec.env("true"), k, s))
            continue
        if "true" in spec.observations and not probes_only(c):
            out.append(Cell("evaluate", c, "true", None, "-", None, spec.env("true"), k, s))
        if "estimated" in spec.observations or "true-on-estimated" in spec.observations:
            out += [Cell("evaluate", c, "estimated", lmp, m, None, spec.env("estimated", lmp, m), k, s)
                    for lmp, m in estimated]
    transfers: list[Cell] = []
    for c in spec.controllers:
        if c not in LEARNED:
            continue
        if "true" in spec.observations or "true-on-estimated" in spec.observations:
            env = spec.env("true")
            for seed in spec.seeds_at(None):
                trained = Cell("train", c, "true", None, "-", seed, env, k, s, spec.ppo_config(env, seed, c))
                out.append(trained)
                if "true-on-estimated" in spec.observations:
                    transfers += [Cell("transfer", c, "true-on-estimated", lmp, m, seed,
                                       spec.env("estimated", lmp, m), k, s, source=trained) for lmp, m in estimated]
        if "estimated" in spec.observations and spec.ppo.lmp_range is not None:
            # one policy over random LMPs per training seed and model: trained once (at the first LMP's
            # environment; its episodes draw their own), evaluated at every LMP
            for m in spec.models:
                first = spec.env("estimated", spec.lmps[0], m)
                for seed in spec.train_seeds:
                    trained = Cell("train", c, "estimated", spec.lmps[0], m, seed, first, k, s,
                                   spec.ppo_config(first, seed, c))
                    out.append(trained)
                    transfers += [Cell("transfer", c, "estimated", lmp, m, seed, spec.env("estimated", lmp, m), k, s,
                                       source=trained) for lmp in spec.lmps[1:]]
        elif "estimated" in spec.observations:
            for lmp, m in estimated:
                env = spec.env("estimated", lmp, m)
                out += [Cell("train", c, "estimated", lmp, m, seed, env, k, s, spec.ppo_config(env, seed, c))
                        for seed in spec.seeds_at(lmp)]
    return out + transfers


@dataclass(frozen=True)
class CellOutput:
    """What a cell hands back to the store.

    :param figures: :func:`train.rollouts.evaluate`'s figures of its evaluation.
    :param training: the training run's summary (``train`` cells), else ``None``.
    :param files: files to keep in the cell's folder (a training cell's policy), by name.
    :param wall_s: the cell's wall time.
    :param host: where it ran.
    """

    figures: dict[str, Any]
    training: dict[str, Any] | None
    files: dict[str, bytes]
    wall_s: float
    host: str


def _policy(cell: Cell, folder: Path) -> str:
    return f"{cell.controller}:{folder / 'model.zip'}"


def run_cell(cell: Cell, workdir: Path, source_files: dict[str, bytes] | None = None) -> CellOutput:
    """Run one cell here: train (``train`` cells) and evaluate.

    :param cell: the cell.
    :param workdir: an empty scratch folder (the training run's folder).
    :param source_files: a ``transfer`` cell's policy: its training cell's files; for a ``train`` cell, the
        files of the same training run done before (a policy library's, :func:`training_key`): it is evaluated,
        not trained again.
    :raises ValueError: a ``transfer`` cell without ``source_files``.
    """
    import socket

    from train.options import set_single_thread
    from train.rollouts import evaluate

    t0 = time.perf_counter()
    if cell.controller in LEARNED:  # torch, one thread; a rule-based cell does not import it
        set_single_thread()
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    training = None
    files: dict[str, bytes] = {}
    if cell.kind == "evaluate":
        figures = evaluate(cell.controller, cell.env, cell.episodes, cell.eval_seed)
    elif cell.kind == "train":
        from estimation.files import write_json
        from train.training import train, write_config

        assert cell.training is not None
        if source_files and "model.zip" in source_files:  # its policy, trained before (a policy library's)
            for name, data in source_files.items():
                (workdir / name).write_bytes(data)
            training = json.loads(source_files["summary.json"]) if "summary.json" in source_files else {}
            training = {**training, "reused": True}
        else:
            write_config(workdir, cell.training, {"sweep_cell": cell.key})
            training = train(cell.training, workdir, progress_bar=False, log=lambda *a: None)
            write_json(workdir / "summary.json", training)
        figures = evaluate(_policy(cell, workdir), cell.env, cell.episodes, cell.eval_seed)
        files = {name: (workdir / name).read_bytes() for name in MODEL_FILES if (workdir / name).is_file()}
    elif cell.kind == "transfer":
        if not source_files or "model.zip" not in source_files:
            raise ValueError(f"cell {cell.label}: no policy from its training cell")
        policy = workdir / "policy"
        policy.mkdir(exist_ok=True)
        for name, data in source_files.items():
            (policy / name).write_bytes(data)
        figures = evaluate(_policy(cell, policy), cell.env, cell.episodes, cell.eval_seed)
    else:
        raise ValueError(f"unknown cell kind {cell.kind!r}")
    return CellOutput(figures, training, files, time.perf_counter() - t0, socket.gethostname())

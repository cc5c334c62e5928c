"""Behaviour cloning: a new PPO or MaskablePPO policy starts from a rule-based teacher's decisions
(``PPOConfig.pretrain``, ``[ppo] pretrain = "stop-bar-greedy"`` in a sweep spec) before PPO fine-tunes it.

Why: MaskablePPO deciding every second from a random start (train/specs/learn-pilot.toml) ended six times
actuated's delay, while stop-bar-greedy (:class:`agents.stopbar.StopBarGreedy`), a rule on the same stop-bar
observation and tempo, is 6 % below actuated. A policy cloned from it starts where the rule is, and PPO only has to
improve on it (or is seen to destroy it: ``timesteps = 0`` keeps the cloned policy alone).

How (:func:`pretrain`, called by :func:`train.training.train` on a new run): the teacher drives
``pretrain_episodes`` episodes of the training environment (the policy's observation, features and action mask) on
training traffic seeds (:func:`train.config.teacher_seeds`: at or above :data:`train.config.SEED_SPACE`, never a held-out one);
every (observation, mask, teacher action, reward) is kept (:class:`Demonstrations`). The policy's action
distribution is then fitted to the teacher's actions by cross-entropy (with the mask, as MaskablePPO applies it)
for ``pretrain_epochs`` passes, and its value network to the teacher's discounted returns of the normalised reward
(the reward normaliser's statistics are warmed with the teacher's returns first), so that PPO's first advantages
are not those of a random critic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimation.checks import InputError

BC_LEARNING_RATE = 1e-3  # Adam's step while cloning
BC_BATCH_SIZE = 256
VF_COEF = 0.5  # the value loss's weight beside the cross-entropy


@dataclass
class Demonstrations:
    """A teacher's decisions, one row per decision.

    :param obs: the policy's observations (with its features), ``(N, d)``.
    :param masks: the actions allowed at each (MaskablePPO's mask), ``(N, n)``.
    :param actions: the teacher's actions, ``(N,)``.
    :param rewards: the environment's reward after each, ``(N,)``.
    :param dones: the decision ended its episode, ``(N,)``.
    :param kept: the current green at each decision (the action that keeps it), ``(N,)``.
    """

    obs: np.ndarray
    masks: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    kept: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def free(self) -> np.ndarray:
        """The decisions where the mask allowed more than one action (the others teach nothing)."""
        return self.masks.sum(axis=1) > 1

    @property
    def switches(self) -> np.ndarray:
        """The free decisions where the teacher asked for another green than the current one."""
        return self.free & (self.actions != self.kept)


def make_teacher(name: str, cfg: Any) -> Any:
    """The teacher controller ``name`` for the run ``cfg``, checked against the policy's training environment: the
    teacher must decide at the policy's tempo on what the policy observes.

    :param name: a rule-based controller (:data:`agents.CONTROLLER_CLASSES`), ``NAME:{json}`` with its arguments.
    :param cfg: the run's :class:`train.config.PPOConfig`.
    :raises InputError: an unknown name or argument, or a teacher that needs another environment than the policy's.
    """
    from agents import CONTROLLER_CLASSES, make_controller

    if name.partition(":")[0] not in CONTROLLER_CLASSES:
        raise InputError(f"pretrain: must be a rule-based controller ({', '.join(CONTROLLER_CLASSES)}), got {name!r}")
    try:
        teacher = make_controller(name, scenario=cfg.env.scenario)
    except InputError as exc:
        raise InputError(f"pretrain: {exc}") from None
    env = cfg.train_env
    wants = teacher.env_overrides(env) if hasattr(teacher, "env_overrides") else {}
    for key, value in wants.items():
        have = getattr(env, key)
        same = tuple(have) == tuple(value) if key == "observe" else have == value
        if not same:
            option = {"delta_time": "decision_s", "observe": "observe"}.get(key, key)
            raise InputError(f"pretrain {name}: the teacher needs {key} = {value!r}, the policy's training "
                             f"environment has {have!r} (set {option} to match: --{option.replace('_', '-')}, or [ppo] "
                             f"{option} in a sweep spec)")
    return teacher


def collect(cfg: Any, teacher_name: str, seeds: list[int]) -> Demonstrations:
    """The teacher's decisions over one episode per seed of the policy's training environment.

    :param cfg: the run's :class:`train.config.PPOConfig` (its ``train_env``, ``features``, ``actions``).
    :param teacher_name: the teacher (:func:`make_teacher`).
    :param seeds: the episodes' traffic seeds.
    :raises RuntimeError: the teacher took an action the mask forbids (the mask and the teacher disagree on the
        minimum green).
    """
    import gymnasium as gym

    import envs
    from agents.features import ActionMaskWrapper, wrap

    if cfg.actions != "phase":
        raise InputError(f"pretrain: the teacher chooses the next green; actions must be 'phase', not {cfg.actions!r}")
    teacher = make_teacher(teacher_name, cfg)
    base = ActionMaskWrapper(gym.make(envs.ENV_ID, config=cfg.train_env), "phase")
    env = wrap(base, cfg.features, "phase", mask=False)
    width = int(base.observation_space.shape[0])
    rows: dict[str, list] = {k: [] for k in ("obs", "masks", "actions", "rewards", "dones", "kept")}
    try:
        for seed in seeds:
            obs, info = env.reset(seed=int(seed))
            teacher.reset(base)
            done = False
            while not done:
                mask = base.action_masks()
                action = int(teacher.act(obs[:width], info))
                if not mask[action]:
                    raise RuntimeError(f"pretrain {teacher_name}: the teacher asked for green {action}, which the "
                                       f"action mask forbids ({mask.tolist()})")
                rows["obs"].append(np.asarray(obs, dtype=np.float32))
                rows["masks"].append(mask)
                rows["actions"].append(action)
                rows["kept"].append(int(info["phase"]))
                obs, reward, terminated, truncated, info = env.step(action)
                done = bool(terminated or truncated)
                rows["rewards"].append(float(reward))
                rows["dones"].append(done)
    finally:
        env.close()
    demos = Demonstrations(obs=np.stack(rows["obs"]), masks=np.stack(rows["masks"]),
                           actions=np.asarray(rows["actions"], dtype=np.int64),
                           rewards=np.asarray(rows["rewards"], dtype=np.float64),
                           dones=np.asarray(rows["dones"], dtype=bool),
                           kept=np.asarray(rows["kept"], dtype=np.int64))
    return demos


def discounted_returns(rewards: np.ndarray, dones: np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = r_t + gamma * G_{t+1}``, restarting after each episode's last decision (no bootstrap there).

    :param rewards: per decision.
    :param dones: the decision ended its episode.
    :param gamma: the discount per decision.
    """
    out = np.zeros(len(rewards))
    g = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        if dones[t]:
            g = 0.0
        g = float(rewards[t]) + gamma * g
        out[t] = g
    return out


def warm_normaliser(venv: Any, demos: Demonstrations, gamma: float) -> np.ndarray:
    """Feed the teacher's running discounted returns to a ``VecNormalize``'s return statistics (as its own
    ``step_wait`` would have) and return the teacher's rewards as it now scales them; the raw rewards when ``venv``
    normalises nothing.

    :param venv: the training VecEnv (a ``VecNormalize`` or not).
    :param demos: the teacher's decisions.
    :param gamma: the normaliser's discount.
    """
    from stable_baselines3.common.vec_env import VecNormalize

    if not isinstance(venv, VecNormalize) or not venv.norm_reward:
        return demos.rewards.copy()
    running = np.zeros(len(demos.rewards))
    ret = 0.0
    for t, r in enumerate(demos.rewards):
        ret = ret * gamma + float(r)
        running[t] = ret
        if demos.dones[t]:
            ret = 0.0
    venv.ret_rms.update(running)
    scale = np.sqrt(venv.ret_rms.var + venv.epsilon)
    return np.clip(demos.rewards / scale, -venv.clip_reward, venv.clip_reward)


def fit(model: Any, demos: Demonstrations, returns: np.ndarray, epochs: int, seed: int = 0,
        learning_rate: float = BC_LEARNING_RATE, batch_size: int = BC_BATCH_SIZE) -> dict[str, float]:
    """Fit ``model``'s policy to the teacher: cross-entropy of its (masked) action distribution on the teacher's
    actions, plus :data:`VF_COEF` times the squared error of its value on ``returns``; returns the fit's figures
    (:func:`agreement` after it, the last epoch's losses).

    :param model: a new SB3 ``PPO`` or sb3-contrib ``MaskablePPO`` model.
    :param demos: the teacher's decisions.
    :param returns: the value targets, one per decision.
    :param epochs: passes over the decisions.
    :param seed: the minibatches' shuffling.
    :param learning_rate: Adam's step.
    :param batch_size: decisions per gradient step.
    """
    import torch as th

    policy = model.policy
    masked = hasattr(policy, "action_dist") and "Maskable" in type(policy.action_dist).__name__
    obs = th.as_tensor(demos.obs, dtype=th.float32)
    actions = th.as_tensor(demos.actions, dtype=th.long)
    masks = th.as_tensor(demos.masks, dtype=th.bool)
    targets = th.as_tensor(returns, dtype=th.float32)
    optimiser = th.optim.Adam(policy.parameters(), lr=learning_rate)
    rng = np.random.default_rng(seed)
    policy.set_training_mode(True)
    ce = vf = float("nan")
    for _ in range(int(epochs)):
        ce_sum = vf_sum = 0.0
        order = rng.permutation(len(demos))
        for start in range(0, len(order), batch_size):
            idx = th.as_tensor(order[start:start + batch_size])
            kwargs = {"action_masks": masks[idx]} if masked else {}
            values, log_prob, _entropy = policy.evaluate_actions(obs[idx], actions[idx], **kwargs)
            ce_loss = -log_prob.mean()
            vf_loss = th.nn.functional.mse_loss(values.flatten(), targets[idx])
            loss = ce_loss + VF_COEF * vf_loss
            optimiser.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(policy.parameters(), 0.5)
            optimiser.step()
            ce_sum += float(ce_loss.detach()) * len(idx)
            vf_sum += float(vf_loss.detach()) * len(idx)
        ce, vf = ce_sum / len(demos), vf_sum / len(demos)
    policy.set_training_mode(False)
    return {**agreement(model, demos), "cross_entropy": ce, "value_mse": vf}


def predict(model: Any, demos: Demonstrations) -> np.ndarray:
    """The policy's deterministic actions on the teacher's observations (with the masks, for a masked policy)."""
    kwargs = {"action_masks": demos.masks} if hasattr(model, "policy") and \
        "Maskable" in type(model.policy.action_dist).__name__ else {}
    actions, _ = model.predict(demos.obs, deterministic=True, **kwargs)
    return np.asarray(actions).reshape(-1)


def agreement(model: Any, demos: Demonstrations) -> dict[str, float]:
    """How often the policy's deterministic action is the teacher's: over the free decisions (the mask allowed
    more than one action), over the teacher's switches among them, and over the keeps.

    :param model: the SB3 model.
    :param demos: the teacher's decisions.
    """
    same = predict(model, demos) == demos.actions
    free, switches = demos.free, demos.switches
    keeps = free & ~switches

    def share(rows: np.ndarray) -> float:
        return float(same[rows].mean()) if rows.any() else float("nan")

    return {"agreement_free": share(free), "agreement_switch": share(switches), "agreement_keep": share(keeps),
            "free_decisions": int(free.sum()), "switch_decisions": int(switches.sum())}


def pretrain(cfg: Any, model: Any, venv: Any, log: Any = print) -> dict[str, Any]:
    """Clone ``cfg.pretrain``'s decisions into ``model`` (a new model of ``cfg``): collect, warm the reward
    normaliser, fit; returns what :func:`train.training.train` keeps in the run's summary under ``pretrain``.

    :param cfg: the run's :class:`train.config.PPOConfig`.
    :param model: its new, untrained model.
    :param venv: its training VecEnv (``VecNormalize`` when ``cfg.normalize_reward``).
    :param log: where the result line goes.
    """
    t0 = time.perf_counter()
    seeds = cfg.teacher_seeds()
    demos = collect(cfg, cfg.pretrain, seeds)
    collect_s = time.perf_counter() - t0
    rewards = warm_normaliser(venv, demos, cfg.gamma)
    returns = discounted_returns(rewards, demos.dones, cfg.gamma)
    figures = fit(model, demos, returns, cfg.pretrain_epochs, seed=cfg.seed)
    out = {"teacher": cfg.pretrain, "episodes": len(seeds), "first_seed": seeds[0], "decisions": len(demos),
           **figures, "collect_s": collect_s, "wall_s": time.perf_counter() - t0}
    log(f"pretrained on {cfg.pretrain}'s {len(demos)} decisions ({len(seeds)} episodes): the policy takes the "
        f"teacher's action on {100 * figures['agreement_free']:.1f} % of the free decisions, "
        f"{100 * figures['agreement_switch']:.1f} % of its switches")
    return out

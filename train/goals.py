"""The comparison's goals, measured on its results."""

from __future__ import annotations

from dataclasses import dataclass

from train.cells import CompareConfig, Results


@dataclass(frozen=True)
class Goal:
    """One goal: what it asks, what was measured, and whether it is met (``None``: a reference, not a goal)."""

    goal: str
    measured: str
    met: bool | None


def goals(cfg: CompareConfig, results: Results) -> list[Goal]:
    """The goals, measured on ``results``.

    :param cfg: the comparison's settings.
    :param results: the evaluation results.
    """
    out = []
    fixed, ppo_true = results.get("fixed"), results.get("ppo", "true")
    if fixed and ppo_true:
        gain = 1.0 - ppo_true["mean_delay_s"] / fixed["mean_delay_s"]
        out.append(Goal("PPO on true counts beats fixed time by >= 15% mean delay",
                        f"{100 * gain:.1f}% lower delay ({ppo_true['mean_delay_s']:.1f} s vs "
                        f"{fixed['mean_delay_s']:.1f} s)", gain >= 0.15))
    est03 = results.get("ppo", "estimated", "paper", 0.3)
    if ppo_true and est03:
        gap = est03["mean_delay_s"] / ppo_true["mean_delay_s"] - 1.0
        out.append(Goal("PPO on estimated counts at LMP 0.3 within 10% of PPO on true counts",
                        f"{100 * gap:+.1f}% ({est03['mean_delay_s']:.1f} s vs {ppo_true['mean_delay_s']:.1f} s)",
                        gap <= 0.10))
    deployed03 = results.get("ppo-trained-true", "estimated", "paper", 0.3)
    if ppo_true and deployed03:  # the other recipe: train on true counts in simulation, deploy on the estimates
        gap = deployed03["mean_delay_s"] / ppo_true["mean_delay_s"] - 1.0
        out.append(Goal("the same, for PPO trained on true counts and fed the estimated counts at LMP 0.3",
                        f"{100 * gap:+.1f}% ({deployed03['mean_delay_s']:.1f} s vs {ppo_true['mean_delay_s']:.1f} s)",
                        gap <= 0.10))
    lmps = tuple(sorted(cfg.lmps, reverse=True))
    mp_true = results.get("max-pressure", "true")
    mp = results.series("max-pressure", "paper", lmps)
    if mp_true and mp:
        gaps = [(lmp, r["mean_delay_s"] / mp_true["mean_delay_s"] - 1.0) for lmp, r in mp]
        text = ", ".join(f"LMP {lmp:g}: {100 * g:+.1f}%" for lmp, g in gaps)
        out.append(Goal("max pressure on estimated counts degrades gracefully as LMP falls "
                        "(criterion used here: within 50% of its true-count delay at every LMP)",
                        f"delay vs true counts: {text}", max(g for _, g in gaps) <= 0.5))
    ppo = results.series("ppo", "paper", lmps)
    if ppo_true and ppo:
        text = ", ".join(f"LMP {lmp:g}: {100 * (r['mean_delay_s'] / ppo_true['mean_delay_s'] - 1):+.1f}%"
                         for lmp, r in ppo)
        out.append(Goal("published anchor (Ducrocq and Farhi 2023, a DQN on connected-vehicle detections "
                        "only): 20-40% delay lost at 10-40% penetration, 50-80% below 10%",
                        f"PPO on estimated counts, delay vs PPO on true counts: {text}", None))
    return out

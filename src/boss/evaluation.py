"""Evaluation of a language-conditioned policy on primitive skills (``boss eval-skills``).

The scene poses the episodes (:meth:`~boss.envs.scene.Scene.skill_eval_batch`): each one tests
one primitive the way the scene's dataset poses it, with the scripted expert having played
what comes before it. This module runs them all in one batch with one forward pass of the
policy per step, until each skill completes or its ``max_steps_per_skill`` steps (the scene's
T by default) are spent, and reports success per skill type.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np
import torch

from boss.config import SkillEvalConfig
from boss.envs.scene import Scene
from boss.trajectory import FrameHistory


class LanguagePolicy(Protocol):
    """What evaluation needs from a policy: its outputs for a batch of stacked observations
    (the scene's observation keys in order, then the language embedding)."""

    def policy_outputs(self, *inputs): ...


def policy_actions(policy: LanguagePolicy, scene: Scene, obs: dict, language: torch.Tensor,
                   mask: np.ndarray | None, greedy: bool, generator) -> np.ndarray:
    """One action per row of ``obs`` from ``policy`` in ``scene``'s action space."""
    with torch.no_grad():
        outputs = policy.policy_outputs(*(obs[k] for k in scene.obs_keys), language)
    return scene.actions.choose(outputs, mask, greedy, generator)


def evaluate_skills(policy: LanguagePolicy, embed, config: SkillEvalConfig, scene: Scene,
                    history: int = 1, observation: dict | None = None) -> dict:
    """Success of ``policy`` per primitive skill type of ``scene``. ``embed(list[str]) ->
    [N, 384]``; ``observation`` holds the view settings the policy was trained with."""
    config.validate()
    started = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    torch_rng = torch.Generator().manual_seed(config.seed)
    tests = scene.skill_eval_batch(config, rng, observation)
    language = embed([text or "-" for text in tests.languages])

    def act(obs):
        return policy_actions(policy, scene, obs, language, tests.action_mask, config.greedy,
                              torch_rng)

    steps, success = run_skill_episodes(np.array(tests.valid), act, tests.step,
                                        lambda: tests.obs, history)
    tests.close()
    return _report(tests, steps, success, config, scene, time.perf_counter() - started)


def run_skill_episodes(active: np.ndarray, act, step, observations, history: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Step every ``active`` episode's env until its skill completes or times out; returns
    the steps each took and whether its skill completed. ``act(stacked obs) -> actions``,
    ``step(actions, active) -> outcome`` (``skill_completed``, ``timed_out``),
    ``observations()``: the batch's obs."""
    active = active.copy()
    steps = np.zeros(len(active), np.int64)
    success = np.zeros(len(active), bool)
    frames = FrameHistory(observations(), history)
    while active.any():
        outcome = step(act(frames.stacked()), active)
        frames.push(observations())
        steps += active
        ended = active & (outcome.skill_completed | outcome.timed_out)
        success[ended] = outcome.skill_completed[ended]
        active &= ~ended
    return steps, success


def skill_type_row(steps: np.ndarray, success: np.ndarray) -> dict:
    """Success of one skill type's valid episodes (their steps and outcomes)."""
    wins = steps[success]
    return {"episodes": len(steps), "successes": len(wins),
            "success_rate": round(len(wins) / len(steps), 4) if len(steps) else None,
            "mean_steps_when_successful": (round(float(np.mean(wins)), 1)
                                           if len(wins) else None)}


def _report(tests, steps: np.ndarray, success: np.ndarray, config: SkillEvalConfig,
            scene: Scene, seconds: float) -> dict:
    valid = np.array(tests.valid)
    kinds = np.array(tests.kinds)
    by_kind = {}
    for kind in tests.kind_order:
        rows = valid & (kinds == kind)
        by_kind[kind] = skill_type_row(steps[rows], success[rows])
    rates = [row["success_rate"] for row in by_kind.values() if row["success_rate"] is not None]
    return {
        "scene": scene.name, "floorplans": config.floorplans, **tests.report_fields,
        "episodes_per_type": config.episodes, "greedy": config.greedy, "seed": config.seed,
        "max_steps_per_skill": config.max_steps_per_skill or scene.steps_per_skill,
        "success_rate_mean_over_types": round(float(np.mean(rates)), 4) if rates else None,
        "success_rate_overall": (round(float(success[valid].mean()), 4) if valid.any()
                                 else None),
        "skill_types": by_kind,
        "setup_failures": int((~valid).sum()),
        "seconds": round(seconds, 1),
    }

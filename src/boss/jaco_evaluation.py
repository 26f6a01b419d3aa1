"""Primitive-skill evaluation in the Jaco kitchen (``boss eval-skills`` on a Jaco checkpoint).

Each episode poses one primitive the way the dataset does: in a training arrangement (jittered)
or the held-out one, the scripted expert first plays what comes before it (a put starts with
the bowl picked up), then the policy gets the primitive's annotation and at most
``max_steps_per_skill`` steps. Episodes of all skill types run in one batch with one forward
pass of the policy per step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from boss.config import SkillEvalConfig
from boss.envs.jaco import scene as S
from boss.envs.jaco.batch import JacoBatch
from boss.envs.jaco.skills import PRIMITIVES, JacoSkill
from boss.evaluation import (
    choose_hybrid_actions,
    run_skill_episodes,
    skill_type_row,
    success_means,
)
from boss.trajectory import JACO_OBS_KEYS

JACO_STEPS_PER_SKILL = 100
SETUP_STEPS = 150


@dataclass
class _Episode:
    skill: JacoSkill
    language: str = ""
    success: bool = False
    steps: int = 0
    valid: bool = True


def evaluate_jaco_skills(policy, embed, config: SkillEvalConfig, history: int = 1,
                         observation: dict | None = None) -> dict:
    """Success of ``policy`` (a Jaco :class:`~learner.iql.IQLLearner`) per primitive skill.
    ``config.floorplans``: ``train`` poses episodes in the training arrangements, ``unseen`` in
    the held-out one. ``observation`` is unused (the kitchen has no view settings)."""
    config.validate()
    started = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    torch_rng = torch.Generator().manual_seed(config.seed)
    held_out = config.floorplans == "unseen"
    arrangements = [a.name for a in S.ARRANGEMENTS if a.held_out == held_out]
    max_steps = config.max_steps_per_skill or JACO_STEPS_PER_SKILL
    episodes = [_Episode(skill) for skill in PRIMITIVES for _ in range(config.episodes)]
    batch = JacoBatch(len(episodes), max_steps_per_primitive=SETUP_STEPS)
    for env, ep in enumerate(episodes):
        setup = [] if ep.skill.verb == "pick" else [PRIMITIVES[0]]
        batch.reset(env, [*setup, ep.skill], arrangements[int(rng.integers(len(arrangements)))],
                    seed=int(rng.integers(2**31)))
    _play_setup(batch, episodes)
    for env, ep in enumerate(episodes):
        batch.envs[env].max_steps_per_primitive = max_steps
        batch.envs[env].steps_on_skill = 0
        ep.language = batch.info[env]["language"]
    language = embed([ep.language for ep in episodes])

    def act(obs):
        outputs = policy.policy_outputs(*(obs[k] for k in JACO_OBS_KEYS), language)
        return choose_hybrid_actions(outputs, config.greedy, torch_rng)

    run_skill_episodes(episodes, act, batch.step, lambda: batch.obs, history)
    batch.close()
    return _report(episodes, config, arrangements, max_steps, time.perf_counter() - started)


def _play_setup(batch: JacoBatch, episodes: list[_Episode]) -> None:
    """The expert plays each put's pick; an episode whose setup fails is left out."""
    setting_up = np.array([ep.skill.verb == "put" for ep in episodes])
    while setting_up.any():
        outcome = batch.step(batch.expert_actions(np.flatnonzero(setting_up)), setting_up)
        for env in np.flatnonzero(outcome.skill_completed | outcome.timed_out):
            episodes[env].valid = bool(outcome.skill_completed[env])
            setting_up[env] = False


def _report(episodes: list[_Episode], config: SkillEvalConfig, arrangements: list[str],
            max_steps: int, seconds: float) -> dict:
    by_skill = {str(skill): skill_type_row([ep for ep in episodes
                                            if ep.skill == skill and ep.valid])
                for skill in PRIMITIVES}
    return {
        "scene": "jaco", "floorplans": config.floorplans, "arrangements": arrangements,
        "episodes_per_type": config.episodes, "greedy": config.greedy, "seed": config.seed,
        "max_steps_per_skill": max_steps, **success_means(by_skill, episodes),
        "skill_types": by_skill,
        "setup_failures": sum(not ep.valid for ep in episodes),
        "seconds": round(seconds, 1),
    }

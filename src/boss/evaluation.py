"""Evaluation of a language-conditioned policy on primitive skills (``boss eval-skills``).

Each episode poses one primitive skill the way the dataset does: a task family is sampled in a
floorplan, the scripted expert plays the primitives before the one under test (so a Heat starts
with the object in hand, as in ALFRED), then the policy gets the primitive's annotation and at
most ``max_steps_per_skill`` steps. Episodes are stratified over the seven skill types and run
in one batched world, with one batched forward pass of the policy per step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from boss.config import SkillEvalConfig
from boss.envs.household import floorplan as F
from boss.envs.household.expert import Expert, SkillInfeasible
from boss.envs.household.language import annotate
from boss.envs.household.skills import ALFRED_NAMES, Skill, SkillKind
from boss.envs.household.state import HouseState
from boss.envs.household.tasks import family_skills, random_start, sample_family_task
from boss.envs.household.world import HouseholdWorld
from boss.trajectory import FrameHistory

HOUSEHOLD_STEPS_PER_SKILL = 40  # the paper's T


class LanguagePolicy(Protocol):
    """What evaluation needs from a policy: logits for a batch of stacked observations."""

    def action_logits(self, view: torch.Tensor, held: torch.Tensor, direction: torch.Tensor,
                      language: torch.Tensor) -> torch.Tensor: ...


@dataclass
class _Episode:
    plan: F.Floorplan
    expert: Expert
    chain: list[Skill]
    target: int  # index in chain of the primitive under test
    language: str = ""
    success: bool = False
    steps: int = 0
    valid: bool = True


def _pose_episode(kind: SkillKind, split: str, rng: np.random.Generator, world: HouseholdWorld,
                  env: int, experts: dict) -> _Episode:
    plans = [F.get_floorplan(i) for i in F.floorplan_ids(split)]
    for _ in range(1000):
        plan = plans[rng.integers(len(plans))]
        arrangement = (F.sample_arrangement(plan, rng) if plan.randomize_objects
                       else plan.arrangement)
        world.load(env, plan, arrangement, random_start(plan, rng), refresh=False)
        task = sample_family_task(HouseState.of(world, env), rng)
        if task is None:
            continue
        chain = family_skills(*task)
        positions = [i for i, s in enumerate(chain) if s.kind == kind]
        if positions:
            target = positions[int(rng.integers(len(positions)))]
            world.set_skills(env, chain[:target + 1])
            return _Episode(plan, experts.setdefault(plan.id, Expert(plan)), chain, target)
    raise RuntimeError(f"could not pose a {ALFRED_NAMES[kind]} episode")  # pragma: no cover




def evaluate_skills(policy: LanguagePolicy, embed, config: SkillEvalConfig,
                    history: int = 1, observation: dict | None = None) -> dict:
    """Success of ``policy`` per primitive skill type. ``embed(list[str]) -> [N, 384]``;
    ``observation`` holds the view settings the policy was trained with (view_size,
    view_centered, see_through_walls)."""
    config.validate()
    started = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    torch_rng = torch.Generator().manual_seed(config.seed)
    kinds = [k for k in SkillKind for _ in range(config.episodes)]
    n = len(kinds)
    # setup may run several primitives of up to 60 expert steps each before the test begins
    world = HouseholdWorld(n, max_steps_per_skill=60, **(observation or {}))
    experts: dict[str, Expert] = {}
    episodes = [_pose_episode(k, config.floorplans, rng, world, env, experts)
                for env, k in enumerate(kinds)]
    world.refresh(np.arange(n))
    _play_setup(world, episodes)

    for env, ep in enumerate(episodes):
        if ep.valid:
            world.set_skills(env, [ep.chain[ep.target]])
            ep.language = annotate(ep.chain[ep.target], HouseState.of(world, env), ep.expert, rng)
    world.max_steps_per_skill = config.max_steps_per_skill or HOUSEHOLD_STEPS_PER_SKILL
    language = embed([ep.language or "-" for ep in episodes])

    def act(obs):
        logits = policy.action_logits(obs["view"], obs["held"], obs["direction"], language)
        return choose_actions(logits, world.action_mask, config.greedy, torch_rng)

    run_skill_episodes(episodes, act, world.step, lambda: world.obs, history)
    return _report(episodes, kinds, config, time.perf_counter() - started)


def run_skill_episodes(episodes, act, step, observations, history: int) -> None:
    """Step every valid episode's env until its skill completes or times out, recording
    ``steps`` and ``success``. ``act(stacked obs) -> actions``, ``step(actions, active) ->
    outcome`` (``skill_completed``, ``timed_out``), ``observations()``: the batch's obs."""
    active = np.array([ep.valid for ep in episodes])
    frames = FrameHistory(observations(), history)
    while active.any():
        outcome = step(act(frames.stacked()), active)
        frames.push(observations())
        for env in np.flatnonzero(active):
            episodes[env].steps += 1
            if outcome.skill_completed[env] or outcome.timed_out[env]:
                episodes[env].success = bool(outcome.skill_completed[env])
                active[env] = False


def skill_type_row(episodes) -> dict:
    """Success of one skill type's valid ``episodes``."""
    wins = [ep for ep in episodes if ep.success]
    return {"episodes": len(episodes), "successes": len(wins),
            "success_rate": round(len(wins) / len(episodes), 4) if episodes else None,
            "mean_steps_when_successful": (round(float(np.mean([e.steps for e in wins])), 1)
                                           if wins else None)}


def success_means(by_type: dict, episodes) -> dict:
    """The mean success over skill types and over all valid episodes."""
    rates = [row["success_rate"] for row in by_type.values() if row["success_rate"] is not None]
    valid = [ep for ep in episodes if ep.valid]
    return {"success_rate_mean_over_types": round(float(np.mean(rates)), 4) if rates else None,
            "success_rate_overall": round(sum(ep.success for ep in valid) / len(valid), 4)
            if valid else None}


def choose_actions(logits: torch.Tensor, mask: np.ndarray, greedy: bool,
                   generator: torch.Generator) -> np.ndarray:
    """One action per row among the unmasked ones: the most likely, or sampled."""
    logits = logits.masked_fill(~torch.from_numpy(mask), float("-inf"))
    if greedy:
        return logits.argmax(-1).numpy()
    return torch.multinomial(torch.softmax(logits, -1), 1, generator=generator)[:, 0].numpy()


def choose_hybrid_actions(outputs, greedy: bool, generator: torch.Generator | None = None
                          ) -> np.ndarray:
    """Rows of ``[dx, dy, dz, gripper]`` from the Jaco policy's (loc, scale, gripper logits):
    the mean and the most likely command, or a sample."""
    loc, scale, gripper_logits = outputs
    if greedy:
        delta, command = loc, gripper_logits.argmax(-1)
    else:
        delta = loc + scale * torch.randn(loc.shape, generator=generator)
        command = torch.multinomial(torch.softmax(gripper_logits, -1), 1, generator=generator)[:, 0]
    return torch.cat([delta.clamp(-1, 1), command.unsqueeze(-1).to(delta.dtype)], -1).numpy()


def _play_setup(world: HouseholdWorld, episodes: list[_Episode]) -> None:
    """Let the expert play each episode's primitives before its target; invalidate failures."""
    for _ in range(60 * 8):
        acting = np.array([world.chain_pos[e] < ep.target and ep.valid
                           for e, ep in enumerate(episodes)])
        if not acting.any():
            return
        actions = np.zeros(len(episodes), np.int64)
        for env in np.flatnonzero(acting):
            ep = episodes[env]
            try:
                actions[env] = ep.expert.act(HouseState.of(world, env),
                                             ep.chain[world.chain_pos[env]])
            except SkillInfeasible:
                ep.valid, acting[env] = False, False
        outcome = world.step(actions, acting)
        for env in np.flatnonzero(outcome.timed_out):
            episodes[env].valid = False


def _report(episodes: list[_Episode], kinds, config: SkillEvalConfig, seconds: float) -> dict:
    by_kind = {ALFRED_NAMES[kind]: skill_type_row(
        [ep for ep, k in zip(episodes, kinds, strict=True) if k == kind and ep.valid])
        for kind in SkillKind}
    return {
        "floorplans": config.floorplans, "episodes_per_type": config.episodes,
        "greedy": config.greedy, "seed": config.seed, **success_means(by_kind, episodes),
        "skill_types": by_kind,
        "setup_failures": sum(not ep.valid for ep in episodes),
        "seconds": round(seconds, 1),
    }

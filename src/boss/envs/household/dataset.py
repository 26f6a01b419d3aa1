"""The language-annotated primitive-skill dataset of the household (BOSS's D^L).

Generation drives a batch of training households with the scripted expert through ALFRED-style
task families and cuts the experience into one trajectory per primitive skill, each with its
own natural-language annotation. A share of episodes take ε-random actions, so offline RL has
sub-optimal data to improve on; every trajectory records its ε.

Written in the format of :mod:`boss.data.dataset`. A transition row holds ``view``, ``held``,
``direction``, ``action_mask``, ``action`` and ``("next", ·)`` with the next observation,
``reward``, ``done``, ``terminated``, ``truncated``, plus ``episode`` (trajectory id, TorchRL's
default trajectory key), ``step``, ``annotation_id``, ``skill_kind``, ``floorplan_id`` and
``epsilon``; ``strings.json`` lists the floorplans and the household episodes (task,
instruction, skill chain) trajectories came from.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tqdm import tqdm

from boss.data.dataset import (
    length_text,
    measured_fields,
    percent_text,
    write_dataset,
)
from boss.envs.household import floorplan as F
from boss.envs.household.expert import Expert, SkillInfeasible
from boss.envs.household.language import annotate
from boss.envs.household.skills import ALFRED_NAMES, Skill, SkillKind
from boss.envs.household.spec import OBS_KEYS, DatasetConfig
from boss.envs.household.state import HouseState
from boss.envs.household.tasks import (
    family_instruction,
    family_skills,
    random_start,
    sample_family_task,
)
from boss.envs.household.world import NUM_ACTIONS, HouseholdWorld
from boss.inputs import refuse_to_overwrite


@dataclass
class _Slot:
    """What one env of the generating batch is doing."""

    expert: Expert | None = None
    skills: list[Skill] = field(default_factory=list)
    epsilon: float = 0.0
    episode: int = -1  # index of the household episode (task) being played
    traj: int = -1  # current trajectory id, -1 when between trajectories
    step: int = 0


@dataclass
class _Tables:
    annotations: dict[str, int] = field(default_factory=dict)
    skills: dict[str, int] = field(default_factory=dict)

    @staticmethod
    def intern(table: dict[str, int], text: str) -> int:
        return table.setdefault(text, len(table))


class _Generator:
    def __init__(self, config: DatasetConfig):
        self.config = config
        self.plans = [F.get_floorplan(i) for i in F.floorplan_ids("train")]
        self.experts = {p.id: Expert(p) for p in self.plans}
        self.plan_index = {p.id: i for i, p in enumerate(self.plans)}
        n = config.num_parallel_envs
        self.world = HouseholdWorld(n, config.view_size, config.max_steps_per_skill,
                                    config.view_centered, config.see_through_walls)
        self.rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(config.seed).spawn(n)]
        self.slots = [_Slot() for _ in range(n)]
        self.tables = _Tables()
        self.traj_meta: list[dict] = []  # by trajectory id, as started
        self.episodes: list[dict] = []  # the household episodes (tasks) trajectories come from
        # Trajectories are kept in the order they *started*, so that long ones are not
        # under-represented: the dataset is the first N complete ones of the started sequence.
        self.ended: list[bool] = []
        self.kept: list[bool] = []
        self.prefix_end = 0  # every trajectory id below this has ended
        self.kept_in_prefix = 0
        self.dropped = 0
        self.blocks: list[dict[str, np.ndarray]] = []

    # --- episodes and trajectories ----------------------------------------------------------

    def start_episode(self, env: int) -> None:
        rng, slot = self.rngs[env], self.slots[env]
        while True:
            plan = self.plans[rng.integers(len(self.plans))]
            self.world.load(env, plan, F.sample_arrangement(plan, rng), random_start(plan, rng))
            task = sample_family_task(HouseState.of(self.world, env), rng)
            if task is not None:
                break
        slot.expert = self.experts[plan.id]
        slot.skills = family_skills(*task)
        noisy = rng.random() < self.config.noisy_fraction
        slot.epsilon = float(rng.choice(self.config.noise_epsilons)) if noisy else 0.0
        slot.episode = len(self.episodes)
        self.episodes.append({
            "floorplan": plan.id, "family": task[0], "args": list(task[1]),
            "instruction": family_instruction(*task, template=int(rng.integers(1000))),
            "skills": [str(s) for s in slot.skills], "epsilon": slot.epsilon})
        self.world.set_skills(env, slot.skills)
        self.start_trajectory(env)

    def start_trajectory(self, env: int) -> None:
        slot = self.slots[env]
        skill = slot.skills[self.world.chain_pos[env]]
        state = HouseState.of(self.world, env)
        text = annotate(skill, state, slot.expert, self.rngs[env])
        slot.traj, slot.step = len(self.traj_meta), 0
        self.ended.append(False)
        self.kept.append(False)
        self.traj_meta.append({
            "household_episode": slot.episode,
            "position": int(self.world.chain_pos[env]),
            "annotation_id": _Tables.intern(self.tables.annotations, text),
            "skill_id": _Tables.intern(self.tables.skills, str(skill)),
            "skill_kind": int(skill.kind),
            "floorplan_id": self.plan_index[state.plan.id],
            "epsilon": slot.epsilon,
            "success": False,
            "length": 0,
        })

    def end_trajectory(self, env: int, success: bool, keep: bool = True) -> None:
        slot = self.slots[env]
        meta = self.traj_meta[slot.traj]
        meta["success"], meta["length"] = success, slot.step
        keep = keep and slot.step > 0
        self.dropped += not keep
        self.ended[slot.traj], self.kept[slot.traj] = True, keep
        while self.prefix_end < len(self.ended) and self.ended[self.prefix_end]:
            self.kept_in_prefix += self.kept[self.prefix_end]
            self.prefix_end += 1
        slot.traj = -1

    # --- stepping ---------------------------------------------------------------------------

    def choose_actions(self) -> tuple[np.ndarray, np.ndarray]:
        world = self.world
        actions = np.zeros(world.num_envs, np.int64)
        acting = np.ones(world.num_envs, bool)
        for env, slot in enumerate(self.slots):
            rng = self.rngs[env]
            if slot.epsilon and rng.random() < slot.epsilon:
                actions[env] = rng.choice(np.flatnonzero(world.action_mask[env]))
                continue
            skill = slot.skills[world.chain_pos[env]]
            try:
                actions[env] = slot.expert.act(HouseState.of(world, env), skill)
            except SkillInfeasible:  # noise made the skill impossible: drop the trajectory
                acting[env] = False
        return actions, acting

    def step(self) -> None:
        world = self.world
        for env in np.flatnonzero([s.traj < 0 for s in self.slots]):
            self.start_episode(int(env))
        actions, acting = self.choose_actions()
        before = {k: world.obs[k].copy() for k in OBS_KEYS}
        mask = world.action_mask.copy()
        outcome = world.step(actions, acting)
        rows = np.flatnonzero(acting)
        block = {f"obs/{k}": v[rows] for k, v in before.items()}
        block.update({f"next/{k}": world.obs[k][rows].copy() for k in OBS_KEYS})
        block["action_mask"] = mask[rows]
        block["action"] = actions[rows]
        block["reward"] = outcome.reward[rows]
        block["terminated"] = outcome.skill_completed[rows]
        block["truncated"] = outcome.timed_out[rows]
        block["episode"] = np.array([self.slots[e].traj for e in rows], np.int64)
        block["step"] = np.array([self.slots[e].step for e in rows], np.int64)
        self.blocks.append(block)
        for env in rows:
            self.slots[env].step += 1
        for env in np.flatnonzero(~acting):
            # its last recorded step has no done flag, so it is not a complete trajectory
            self.end_trajectory(int(env), success=False, keep=False)
        for env in np.flatnonzero(outcome.skill_completed):
            self.end_trajectory(int(env), success=True)
            if not outcome.chain_completed[env]:
                self.start_trajectory(int(env))
        for env in np.flatnonzero(outcome.timed_out):
            self.end_trajectory(int(env), success=False)

    # --- assembling -------------------------------------------------------------------------

    def assemble(self, num_trajectories: int):
        """The first ``num_trajectories`` kept trajectories in start order, renumbered."""
        keep = np.flatnonzero(self.kept[:self.prefix_end])[:num_trajectories]
        new_id = np.full(len(self.traj_meta), -1, np.int64)
        new_id[keep] = np.arange(len(keep))
        traj = new_id[np.concatenate([b["episode"] for b in self.blocks])]
        step = np.concatenate([b["step"] for b in self.blocks])
        rows = np.flatnonzero(traj >= 0)
        rows = rows[np.lexsort((step[rows], traj[rows]))]
        columns = {"episode": traj[rows]}
        for key in list(self.blocks[0]):
            if key != "episode":  # one key at a time, to keep peak memory near 2x one column
                columns[key] = np.concatenate([b.pop(key) for b in self.blocks])[rows]
        self.blocks = []
        meta = [self.traj_meta[t] for t in keep]
        return columns, meta


def _transitions_tensordict(columns: dict[str, np.ndarray], meta: list[dict]) -> TensorDict:
    n = len(columns["action"])
    per_traj = {k: np.array([m[k] for m in meta]) for k in meta[0]}
    traj = columns["episode"]
    done = columns["terminated"] | columns["truncated"]
    t = torch.from_numpy
    return TensorDict({
        "view": t(columns["obs/view"]),
        "held": t(columns["obs/held"]),
        "direction": t(columns["obs/direction"].astype(np.uint8)),
        "action_mask": t(columns["action_mask"]),
        "action": t(columns["action"]),
        "episode": t(traj),
        "step": t(columns["step"].astype(np.int32)),
        "annotation_id": t(per_traj["annotation_id"][traj].astype(np.int32)),
        "skill_kind": t(per_traj["skill_kind"][traj].astype(np.int8)),
        "floorplan_id": t(per_traj["floorplan_id"][traj].astype(np.int16)),
        "epsilon": t(per_traj["epsilon"][traj].astype(np.float32)),
        "next": {
            "view": t(columns["next/view"]),
            "held": t(columns["next/held"]),
            "direction": t(columns["next/direction"].astype(np.uint8)),
            "reward": t(columns["reward"].astype(np.float32)[:, None]),
            "done": t(done[:, None]),
            "terminated": t(columns["terminated"][:, None]),
            "truncated": t(columns["truncated"][:, None]),
        },
    }, batch_size=[n])


def _trajectories_tensordict(columns: dict[str, np.ndarray], meta: list[dict]) -> TensorDict:
    traj = columns["episode"]
    starts = np.searchsorted(traj, np.arange(len(meta)))
    col = lambda k, dtype: torch.from_numpy(np.array([m[k] for m in meta], dtype))  # noqa: E731
    return TensorDict({
        "start": torch.from_numpy(starts.astype(np.int64)),
        "length": col("length", np.int32),
        "annotation_id": col("annotation_id", np.int32),
        "skill_id": col("skill_id", np.int32),
        "skill_kind": col("skill_kind", np.int8),
        "floorplan_id": col("floorplan_id", np.int16),
        "epsilon": col("epsilon", np.float32),
        "success": col("success", bool),
        "household_episode": col("household_episode", np.int32),
        "position": col("position", np.int16),
    }, batch_size=[len(meta)])


def _summary(meta: list[dict], num_transitions: int) -> dict:
    by_kind = {}
    for kind in SkillKind:
        rows = [m for m in meta if m["skill_kind"] == kind]
        expert = [m for m in rows if m["epsilon"] == 0.0]
        noisy = [m for m in rows if m["epsilon"] > 0.0]
        rate = lambda ms: round(sum(m["success"] for m in ms) / len(ms), 4) if ms else None  # noqa: E731,E501
        by_kind[ALFRED_NAMES[kind]] = {
            "trajectories": len(rows), "expert": len(expert), "noisy": len(noisy),
            "expert_success_rate": rate(expert), "noisy_success_rate": rate(noisy),
            "mean_length": round(float(np.mean([m["length"] for m in rows])), 2) if rows else None,
        }
    return {
        "num_trajectories": len(meta),
        "num_transitions": num_transitions,
        "num_expert_trajectories": sum(m["epsilon"] == 0.0 for m in meta),
        "num_noisy_trajectories": sum(m["epsilon"] > 0.0 for m in meta),
        "skill_types": by_kind,
    }


def generate_dataset(out: Path, config: DatasetConfig, overwrite: bool = False,
                     progress: bool = True) -> dict:
    """Generate the dataset into ``out`` atomically; returns the manifest."""
    config.validate()
    out = Path(out)
    refuse_to_overwrite(out, overwrite)
    started = time.perf_counter()
    gen = _Generator(config)
    bar = tqdm(total=config.num_trajectories, unit="traj", disable=not progress,
               desc="household dataset")
    while gen.kept_in_prefix < config.num_trajectories:
        gen.step()
        bar.update(min(gen.kept_in_prefix, config.num_trajectories) - bar.n)
    bar.close()
    columns, meta = gen.assemble(config.num_trajectories)
    generation_s = time.perf_counter() - started

    transitions = _transitions_tensordict(columns, meta)
    used_episodes = sorted({m["household_episode"] for m in meta})
    strings = {
        "annotations": list(gen.tables.annotations),
        "episodes": {str(i): gen.episodes[i] for i in used_episodes},
        "skills": list(gen.tables.skills),
        "floorplans": [p.id for p in gen.plans],
        "skill_kinds": [ALFRED_NAMES[k] for k in SkillKind],
    }

    def manifest(size: int) -> dict:
        return {
            "format": "boss-household-dataset",
            "config": asdict(config),
            **_summary(meta, len(transitions)),
            "num_household_episodes": len(used_episodes),
            "dropped_trajectories": gen.dropped,
            "num_annotations": len(strings["annotations"]),
            "num_actions": NUM_ACTIONS,
            **measured_fields(transitions, OBS_KEYS, len(meta), started, generation_s, size),
        }

    return write_dataset(out, transitions, _trajectories_tensordict(columns, meta), strings,
                         manifest)


def summary_rows(manifest: dict) -> list[str]:
    """The per-skill-type table `boss dataset household` prints under the counts."""
    lines = [f"{'skill type':<14}{'trajs':>7}{'expert':>8}{'noisy':>7}"
             f"{'expert ok':>11}{'noisy ok':>10}{'mean len':>10}"]
    for name, row in manifest["skill_types"].items():
        lines.append(f"{name:<14}{row['trajectories']:>7}{row['expert']:>8}{row['noisy']:>7}"
                     f"{percent_text(row['expert_success_rate']):>11}"
                     f"{percent_text(row['noisy_success_rate']):>10}"
                     f"{length_text(row['mean_length']):>10}")
    return lines

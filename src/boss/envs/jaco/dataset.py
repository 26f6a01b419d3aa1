"""The Jaco kitchen's language-annotated primitive-skill dataset (the paper's 6k teleoperated
demonstrations, here from the scripted expert with teleoperation-like noise).

Generation plays chains in the training arrangements: the bowl starts on the table, the
expert picks it up, puts it in a random one of sink, dish rack and plate, picks it up again,
and so on for ``max_chain_skills`` primitives or until one fails (times out). The chain is cut
into one trajectory per primitive at the detectors' successes, each with its own annotation; a
failed primitive is stored as a failed trajectory. Every chain draws its noise level.

Written in the format of :mod:`boss.data.dataset`. A transition row holds ``ee`` [9],
``objects`` [13], ``fingers`` [6], ``action`` [4] (``ACTION_LAYOUT``: the displacement in units of
the 2 cm step, then the gripper command 0 open / 1 stay / 2 close as a float) and ``("next",
·)`` as in the household, plus ``episode``, ``step``, ``annotation_id``, ``skill_kind`` (index
into ``PRIMITIVES``), ``arrangement_id`` and ``noise``.
"""

from __future__ import annotations

import time
from dataclasses import asdict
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
from boss.envs.jaco import scene as S
from boss.envs.jaco.env import JacoKitchenEnv
from boss.envs.jaco.skills import PRIMITIVES, JacoSkill
from boss.envs.jaco.spec import OBS_KEYS, JacoDatasetConfig
from boss.inputs import refuse_to_overwrite

ACTION_LAYOUT = ("delta_x", "delta_y", "delta_z", "gripper")
SKILL_NAMES = tuple(str(s) for s in PRIMITIVES)
PUTS = tuple(s for s in PRIMITIVES if s.verb == "put")


def play_chain(rng: np.random.Generator, length: int) -> list[JacoSkill]:
    """pick, put somewhere, pick, put somewhere, ... (``length`` primitives)."""
    return [PRIMITIVES[0] if i % 2 == 0 else PUTS[int(rng.integers(len(PUTS)))]
            for i in range(length)]


def action_vector(action: dict) -> np.ndarray:
    """The env's dict action as one row of ``ACTION_LAYOUT``."""
    return np.array([*action["delta"], action["gripper"]], np.float32)


def _obs_row(obs: dict) -> dict[str, np.ndarray]:
    return {key: obs[key] for key in OBS_KEYS}


class _Recorder:
    """Steps one env through chains and keeps the per-step columns and per-trajectory rows."""

    def __init__(self, config: JacoDatasetConfig):
        self.config = config
        self.arrangements = [a.name for a in S.ARRANGEMENTS if not a.held_out]
        self.env = JacoKitchenEnv(jitter_m=config.jitter_m,
                                  max_steps_per_primitive=config.max_steps_per_skill)
        self.rng = np.random.default_rng(config.seed)
        self.columns: dict[str, list] = {k: [] for k in (
            *(f"obs/{k}" for k in OBS_KEYS), *(f"next/{k}" for k in OBS_KEYS), "action",
            "reward", "terminated", "truncated", "episode", "step")}
        self.meta: list[dict] = []
        self.annotations: dict[str, int] = {}
        self.episodes: list[dict] = []

    def play(self, limit: int) -> None:
        """One chain; stops early once ``limit`` trajectories exist."""
        config, rng, env = self.config, self.rng, self.env
        arrangement = self.arrangements[int(rng.integers(len(self.arrangements)))]
        chain = play_chain(rng, config.max_chain_skills)
        noise = float(rng.choice(config.noise_levels))
        env.expert_noise, env.expert_pause_prob = noise, config.pause_prob
        obs, info = env.reset(seed=int(rng.integers(2**31)),
                              options={"skills": chain, "arrangement": arrangement})
        episode = len(self.episodes)
        self.episodes.append({"arrangement": arrangement, "skills": [str(s) for s in chain],
                              "noise": noise})
        self._start(info, episode, arrangement, noise, chain)
        while True:
            action = env.expert_action()
            next_obs, reward, terminated, truncated, info = env.step(action)
            meta = self.meta[-1]
            self._append(obs, next_obs, action, reward, info["skill_completed"], truncated,
                         len(self.meta) - 1, meta["length"])
            meta["length"] += 1
            obs = next_obs
            if info["skill_completed"]:
                meta["success"] = True
            if terminated or truncated or len(self.meta) > limit:
                break
            if info["skill_completed"]:
                self._start(info, episode, arrangement, noise, chain)
        self.episodes[-1]["completed"] = info["skills_completed"]

    def _start(self, info: dict, episode: int, arrangement: str, noise: float,
               chain: list[JacoSkill]) -> None:
        position = info["skills_completed"]
        self.meta.append({
            "annotation_id": self.annotations.setdefault(info["language"],
                                                         len(self.annotations)),
            "skill_kind": SKILL_NAMES.index(str(chain[position])),
            "arrangement_id": self.arrangements.index(arrangement),
            "noise": noise, "success": False, "length": 0,
            "chain_episode": episode, "position": position})

    def _append(self, obs, next_obs, action, reward, completed, truncated, traj, step) -> None:
        c = self.columns
        for key, value in _obs_row(obs).items():
            c[f"obs/{key}"].append(value)
        for key, value in _obs_row(next_obs).items():
            c[f"next/{key}"].append(value)
        c["action"].append(action_vector(action))
        c["reward"].append(np.float32(reward))
        c["terminated"].append(bool(completed))
        c["truncated"].append(bool(truncated) and not completed)
        c["episode"].append(traj)
        c["step"].append(step)

    def finished(self, num_trajectories: int) -> tuple[dict[str, np.ndarray], list[dict]]:
        """The first ``num_trajectories`` trajectories that ended (the last one of a chain cut
        short by the limit has no done flag and is dropped)."""
        c = {k: np.stack(v) if k.startswith(("obs/", "next/")) or k == "action" else np.array(v)
             for k, v in self.columns.items()}
        keep = np.flatnonzero(c["episode"] < num_trajectories)
        return {k: v[keep] for k, v in c.items()}, self.meta[:num_trajectories]


def _transitions(columns: dict[str, np.ndarray], meta: list[dict]) -> TensorDict:
    traj = columns["episode"]
    per = {k: np.array([m[k] for m in meta]) for k in ("annotation_id", "skill_kind",
                                                         "arrangement_id", "noise")}
    t = torch.from_numpy
    done = columns["terminated"] | columns["truncated"]
    return TensorDict({
        **{k: t(columns[f"obs/{k}"]) for k in OBS_KEYS},
        "action": t(columns["action"]),
        "episode": t(traj.astype(np.int64)),
        "step": t(columns["step"].astype(np.int32)),
        "annotation_id": t(per["annotation_id"][traj].astype(np.int32)),
        "skill_kind": t(per["skill_kind"][traj].astype(np.int8)),
        "arrangement_id": t(per["arrangement_id"][traj].astype(np.int8)),
        "noise": t(per["noise"][traj].astype(np.float32)),
        "next": {
            **{k: t(columns[f"next/{k}"]) for k in OBS_KEYS},
            "reward": t(columns["reward"][:, None]),
            "done": t(done[:, None]),
            "terminated": t(columns["terminated"][:, None]),
            "truncated": t(columns["truncated"][:, None]),
        },
    }, batch_size=[len(traj)])


def _trajectories(columns: dict[str, np.ndarray], meta: list[dict]) -> TensorDict:
    starts = np.searchsorted(columns["episode"], np.arange(len(meta)))
    col = lambda k, dtype: torch.from_numpy(np.array([m[k] for m in meta], dtype))  # noqa: E731
    return TensorDict({
        "start": torch.from_numpy(starts.astype(np.int64)), "length": col("length", np.int32),
        "annotation_id": col("annotation_id", np.int32),
        "skill_id": col("skill_kind", np.int32),  # one skill per kind in the kitchen
        "skill_kind": col("skill_kind", np.int8),
        "arrangement_id": col("arrangement_id", np.int8), "noise": col("noise", np.float32),
        "success": col("success", bool), "chain_episode": col("chain_episode", np.int32),
        "position": col("position", np.int16),
    }, batch_size=[len(meta)])


def _summary(meta: list[dict]) -> dict:
    by_kind = {}
    for kind, name in enumerate(SKILL_NAMES):
        rows = [m for m in meta if m["skill_kind"] == kind]
        by_kind[name] = {
            "trajectories": len(rows),
            "expert_success_rate": round(sum(m["success"] for m in rows) / len(rows), 4)
            if rows else None,
            "mean_length": round(float(np.mean([m["length"] for m in rows])), 2)
            if rows else None,
            "success_rate_by_noise": {
                str(n): round(float(np.mean([m["success"] for m in rows if m["noise"] == n])), 4)
                for n in sorted({m["noise"] for m in rows})},
        }
    return by_kind


def generate_dataset(out: Path, config: JacoDatasetConfig, overwrite: bool = False,
                     progress: bool = True) -> dict:
    """Generate the kitchen's dataset into ``out`` atomically; returns the manifest."""
    config.validate()
    out = Path(out)
    refuse_to_overwrite(out, overwrite)
    started = time.perf_counter()
    recorder = _Recorder(config)
    bar = tqdm(total=config.num_trajectories, unit="traj", disable=not progress,
               desc="jaco dataset")
    while len(recorder.meta) <= config.num_trajectories:
        recorder.play(config.num_trajectories)
        bar.update(min(len(recorder.meta), config.num_trajectories) - bar.n)
    bar.close()
    recorder.env.close()
    columns, meta = recorder.finished(config.num_trajectories)
    generation_s = time.perf_counter() - started
    transitions = _transitions(columns, meta)
    used = sorted({m["chain_episode"] for m in meta})
    strings = {"annotations": list(recorder.annotations), "skills": list(SKILL_NAMES),
               "arrangements": recorder.arrangements, "skill_kinds": list(SKILL_NAMES),
               "episodes": {str(i): recorder.episodes[i] for i in used}}

    def manifest(size: int) -> dict:
        return {
            "format": "boss-jaco-dataset",
            "config": asdict(config),
            "num_trajectories": len(meta),
            "num_transitions": len(transitions),
            "num_chains": len(used),
            "num_annotations": len(strings["annotations"]),
            "skill_types": _summary(meta),
            "action": {"layout": list(ACTION_LAYOUT), "delta_unit_m": 0.02,
                       "gripper": ["open", "stay", "close"],
                       "gripper_counts": np.bincount(columns["action"][:, 3].astype(int),
                                                     minlength=3).tolist()},
            **measured_fields(transitions, OBS_KEYS, len(meta), started, generation_s, size),
        }

    return write_dataset(out, transitions, _trajectories(columns, meta), strings, manifest)


def summary_rows(manifest: dict) -> list[str]:
    """The per-skill table and gripper counts `boss dataset jaco` prints under the counts."""
    lines = [f"{'skill':<20}{'trajs':>7}{'expert ok':>11}{'mean len':>10}   ok by noise"]
    for name, row in manifest["skill_types"].items():
        noise = "  ".join(f"{n}: {percent_text(r)}"
                          for n, r in row["success_rate_by_noise"].items())
        lines.append(f"{name:<20}{row['trajectories']:>7}"
                     f"{percent_text(row['expert_success_rate']):>11}"
                     f"{length_text(row['mean_length']):>10}   {noise}")
    counts = manifest["action"]["gripper_counts"]
    lines.append("gripper commands: " + ", ".join(
        f"{n} {c}" for n, c in zip(manifest["action"]["gripper"], counts, strict=True)))
    return lines

"""The on-disk format every boss dataset shares (household and Jaco kitchen alike).

A dataset directory holds::

    manifest.json       format, scene, counts, settings, seeds, versions, timings
    strings.json        the annotation and skill tables that ids point into, the scenes
                        (floorplans or table arrangements) and the episodes trajectories came from
    transitions/        memory-mapped TensorDict, one row per step (TorchRL-loadable)
    trajectories/       memory-mapped TensorDict, one row per trajectory (start, length, ...)

Transition rows carry the scene's observation keys, ``action`` (and ``action_mask`` where
actions are discrete), ``("next", ·)`` with the next observation, ``reward``, ``done``,
``terminated`` and ``truncated``, and ``episode`` (trajectory id), ``step``, ``annotation_id``.
Writing is atomic: a staging directory is filled and renamed over ``out``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from boss.inputs import check_dataset_dir

FORMAT_VERSION = 1
# a scene's dataset says whose it is in its format: "boss-household-dataset", "boss-jaco-dataset"
_FORMAT = re.compile(r"boss-([a-z0-9_]+)-dataset")


def measured_fields(transitions: TensorDict, obs_keys, num_trajectories: int,
                    started: float, generation_s: float, size: int) -> dict:
    """The manifest's fields every scene's dataset has: its observation layout, how long it
    took and how fast, its size on disk and the library versions that wrote it."""
    return {
        "observation": {k: {"shape": list(transitions[k].shape[1:]),
                            "dtype": str(transitions[k].dtype)} for k in obs_keys},
        "generation_seconds": round(generation_s, 2),
        "total_seconds": round(time.perf_counter() - started, 2),
        "steps_per_second": round(len(transitions) / generation_s, 1),
        "trajectories_per_second": round(num_trajectories / generation_s, 1),
        "bytes_on_disk": size,
        "versions": versions(),
    }


def percent_text(rate: float | None) -> str:
    """A manifest's success rate as a summary prints it ("-" where there were no episodes)."""
    return "-" if rate is None else f"{100 * rate:.1f}%"


def length_text(length: float | None) -> str:
    return "-" if length is None else f"{length:.1f}"


def scene_of_format(name: object) -> str | None:
    """The scene a dataset format names, or None where it is not a boss dataset format."""
    match = _FORMAT.fullmatch(name) if isinstance(name, str) else None
    return match.group(1) if match else None


def versions() -> dict[str, str]:
    import gymnasium
    import tensordict
    import torchrl

    import boss
    return {"boss": boss.__version__, "numpy": np.__version__, "torch": torch.__version__,
            "tensordict": tensordict.__version__, "torchrl": torchrl.__version__,
            "gymnasium": gymnasium.__version__}


def write_dataset(out: Path, transitions: TensorDict, trajectories: TensorDict, strings: dict,
                  manifest: Callable[[int], dict]) -> dict:
    """Write a dataset atomically into ``out``; ``manifest(bytes_of_the_tensors)`` gives the
    manifest, which is returned."""
    staging = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        transitions.memmap_(staging / "transitions")
        trajectories.memmap_(staging / "trajectories")
        (staging / "strings.json").write_text(json.dumps(strings, indent=1))
        size = sum(f.stat().st_size for f in staging.rglob("*") if f.is_file())
        written = {"format_version": FORMAT_VERSION, **manifest(size),
                   "content_sha256": content_sha256(staging)}
        if scene_of_format(written.get("format")) is None:
            raise ValueError(f"unknown dataset format {written.get('format')!r}")
        (staging / "manifest.json").write_text(json.dumps(written, indent=2))
        _replace_dir(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return written


def content_sha256(path: Path) -> str:
    """sha256 over a dataset's data (its tensors and strings, by relative path), not its
    manifest, which also holds timings: two generations with the same settings and code
    have the same content hash."""
    import hashlib

    path = Path(path)
    digest = hashlib.sha256()
    files = sorted(f for f in path.rglob("*")
                   if f.is_file() and (f.suffix == ".memmap" or f.name == "strings.json"))
    for f in files:
        digest.update(str(f.relative_to(path)).encode() + b"\0")
        with f.open("rb") as handle:
            for block in iter(lambda: handle.read(1 << 22), b""):
                digest.update(block)
    return digest.hexdigest()


def dataset_fingerprint(path: Path) -> str:
    """The dataset's content hash: recorded in its manifest when written, computed for
    datasets written before that."""
    manifest = json.loads((Path(path) / "manifest.json").read_text())
    return manifest.get("content_sha256") or content_sha256(path)


def _replace_dir(staging: Path, out: Path) -> None:
    """Move the finished ``staging`` dir to ``out``; the old ``out`` survives until then."""
    if out.exists():
        retired = out.parent / f".{out.name}.old-{os.getpid()}"
        out.rename(retired)
        staging.rename(out)
        if retired.is_dir():
            shutil.rmtree(retired, ignore_errors=True)
        else:
            retired.unlink()
    else:
        staging.rename(out)


@dataclass(frozen=True)
class SkillDataset:
    """A generated dataset, loaded memory-mapped."""

    path: Path
    manifest: dict
    transitions: TensorDict
    trajectories: TensorDict
    annotations: list[str]
    skills: list[str]
    scenes: list[str]  # floorplans (household) or table arrangements (Jaco kitchen)
    episodes: dict[str, dict]  # episode id -> what was played (task or chain of skills)

    @property
    def scene(self) -> str:
        """The scene whose dataset this is (``household``, ``jaco``)."""
        return scene_of_format(self.manifest["format"])

    @property
    def observation_keys(self) -> tuple[str, ...]:
        return tuple(self.manifest["observation"])

    @property
    def discrete_actions(self) -> bool:
        return "action_mask" in self.transitions.keys()

    @classmethod
    def load(cls, path: Path) -> SkillDataset:
        path = check_dataset_dir(path)
        try:
            manifest = json.loads((path / "manifest.json").read_text())
            strings = json.loads((path / "strings.json").read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"{path} is not a readable boss dataset: {err}") from None
        if scene_of_format(manifest.get("format")) is None:
            raise ValueError(f"{path} is not a boss dataset (format {manifest.get('format')!r})")
        if manifest.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path} has dataset format {manifest.get('format_version')}, this "
                             f"boss reads format {FORMAT_VERSION}; regenerate it")
        try:
            transitions = TensorDict.load_memmap(path / "transitions")
            trajectories = TensorDict.load_memmap(path / "trajectories")
        except Exception as err:  # tensordict raises several types for damaged files
            raise ValueError(f"{path}: cannot load the memory-mapped tensors ({err})") from None
        if (len(transitions) != manifest["num_transitions"]
                or len(trajectories) != manifest["num_trajectories"]):
            raise ValueError(f"{path}: tensor sizes disagree with manifest.json")
        scenes = strings.get("floorplans", strings.get("arrangements", []))
        return cls(path, manifest, transitions, trajectories, strings["annotations"],
                   strings["skills"], scenes, strings["episodes"])

    def replay_buffer(self, batch_size: int = 64):
        """A TorchRL replay buffer sampling transitions uniformly from the memory-mapped data."""
        from torchrl.data import ReplayBuffer, TensorStorage
        from torchrl.data.replay_buffers import RandomSampler

        return ReplayBuffer(storage=TensorStorage(self.transitions), sampler=RandomSampler(),
                            batch_size=batch_size)

    def trajectory(self, index: int) -> TensorDict:
        start, length = int(self.trajectories["start"][index]), int(
            self.trajectories["length"][index])
        return self.transitions[start:start + length]

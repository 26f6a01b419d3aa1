"""Checkpoints: written atomically, read with ``torch.load(weights_only=True)``.

A checkpoint holds the learner's state (networks, target networks, optimiser, update count),
the RNG states, the resolved configuration and a format version. It is written to a temporary
file beside the target and renamed over it, so a crash mid-write never leaves a broken file
where a good one was.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from boss.config import ConfigError, TrainedConfig
from boss.inputs import CheckpointError, check_checkpoint_file

FORMAT = "boss-checkpoint"
FORMAT_VERSION = 1


def trained_config(payload: dict, checkpoint: Path) -> TrainedConfig:
    """The typed configuration of a loaded checkpoint payload (no networks are built: a
    driver that only checks a checkpoint imports neither TorchRL nor TensorDict)."""
    try:
        return TrainedConfig.from_dict(payload["config"], where=f"checkpoint {checkpoint}")
    except ConfigError as err:
        raise CheckpointError(str(err)) from None


def first_sentence(err: BaseException, limit: int = 120) -> str:
    """What ``err`` says, cut to its first line and sentence (a one-line error's detail)."""
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    text = text.split(". ")[0].rstrip(".")
    if not text:
        return type(err).__name__
    return text if len(text) <= limit else text[:limit - 1] + "…"


def rng_state() -> dict:
    state = np.random.get_state()
    return {"torch": torch.get_rng_state(),
            "numpy": {"keys": torch.from_numpy(state[1].astype(np.int64)), "pos": int(state[2]),
                      "has_gauss": int(state[3]), "cached_gaussian": float(state[4])}}


def restore_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"],
                         n["has_gauss"], n["cached_gaussian"]))


def save_checkpoint(path: Path, learner_state: dict, config: dict, extra: dict | None = None
                    ) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "format_version": FORMAT_VERSION,
               "config_json": json.dumps(config, sort_keys=True), "learner": learner_state,
               "rng": rng_state(), **(extra or {})}
    _remove_dead_writers_files(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as stream:
            torch.save(payload, stream)
            stream.flush()
            os.fsync(stream.fileno())  # on disk before it takes the name: a crash after the
        os.replace(tmp, path)          # rename never finds a name on a half-written file
        _fsync_directory(path.parent)
    finally:
        tmp.unlink(missing_ok=True)


def _remove_dead_writers_files(path: Path) -> None:
    """Temporary files of ``path`` that a killed writer (SIGKILL: no ``finally``) left."""
    for tmp in path.parent.glob(f".{path.name}.tmp-*"):
        pid = tmp.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            tmp.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def _fsync_directory(folder: Path) -> None:
    """Make a rename in ``folder`` durable (where the platform can open a directory)."""
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def slim_checkpoint(source: Path, dest: Path) -> dict:
    """Write ``source`` without its optimiser state into ``dest`` (networks, target networks,
    update count, configuration, RNG states): the form a checkpoint is shipped in. A learner
    loading it starts AdamW afresh (zero moments). Returns the update count and the size."""
    payload = load_checkpoint(source)
    learner = dict(payload["learner"])
    dropped = learner.pop("optimizer", None)
    if dropped is None:
        raise CheckpointError(f"checkpoint {source} holds no optimiser state to drop")
    extra = {k: v for k, v in payload.items()
             if k not in ("format", "format_version", "config", "learner")}
    # the source's RNG states (in extra), not this process's
    save_checkpoint(dest, learner, portable_config(payload["config"]),
                    {**extra, "optimizer_dropped": True})
    return {"updates": int(learner["step"]), "bytes": Path(dest).stat().st_size}


def portable_config(config: dict) -> dict:
    """``config`` without this machine's path of the dataset, which is found by its content
    hash instead (``boss.pretrained.dataset_for``); the hash is taken from the dataset where
    the checkpoint has none. A dataset that is gone and has no recorded hash keeps its path."""
    from boss.data.dataset import dataset_fingerprint

    dataset = dict(config.get("dataset", {}))
    path = dataset.get("path") or ""
    if not dataset.get("content_sha256") and path and (Path(path) / "manifest.json").is_file():
        dataset["content_sha256"] = dataset_fingerprint(Path(path))
    if dataset.get("content_sha256"):
        dataset["path"] = ""
    return {**config, "dataset": dataset}


def load_checkpoint(path: Path) -> dict:
    """The checkpoint's payload with ``config`` decoded; CheckpointError when unusable."""
    path = check_checkpoint_file(path)
    try:
        payload = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as err:  # bytes that do not unpickle fail in many ways
        raise CheckpointError(f"checkpoint {path} is corrupt or not a checkpoint "
                              f"({first_sentence(err)})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a boss checkpoint")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path} has checkpoint format {payload.get('format_version')}; "
                              f"this boss reads format {FORMAT_VERSION}")
    payload["config"] = json.loads(payload.pop("config_json"))
    return payload


def check_compatible(saved: dict, wanted: dict, keys: tuple[str, ...], path: Path) -> None:
    """Raise CheckpointError naming the first setting in ``keys`` that differs."""
    for key in keys:
        if saved.get(key) != wanted.get(key):
            raise CheckpointError(f"checkpoint {path} was trained with {key}={saved.get(key)}, "
                                  f"but this run has {key}={wanted.get(key)}")

"""The files a command is given, checked before it imports torch or the learner: a wrong
path is refused in about a second instead of after the seconds those imports take."""

from __future__ import annotations

from pathlib import Path


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable or does not fit the requested configuration."""


def check_checkpoint_file(path: Path) -> Path:
    """``path``, if a file is there; CheckpointError naming what is there otherwise."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"checkpoint {path} is a directory, not a checkpoint file")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    return path


def check_dataset_dir(path: Path) -> Path:
    """``path``, if it holds a dataset's manifest; FileNotFoundError otherwise (what the
    manifest says is checked where the dataset loads)."""
    path = Path(path)
    manifest_file = path / "manifest.json"
    if not manifest_file.is_file():
        raise FileNotFoundError(f"{path} is not a boss dataset: {manifest_file} is missing")
    return path


def refuse_to_overwrite(out: Path, overwrite: bool) -> None:
    """FileExistsError if ``out`` is a file or a non-empty directory, unless ``overwrite``."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not overwrite:
        raise FileExistsError(f"{out} already exists and is not empty; pass --overwrite to "
                              "replace it")

"""The household policy shipped with boss: the main job (``boss quickstart``) and the committed
reports start from it, so nobody has to pretrain to reproduce them.

``household-60k.pt`` is a ``boss pretrain`` checkpoint after 60,000 IQL updates on the default
25,000-trajectory dataset (seed 0), at the network sizes its record names (chosen on the
validation floorplan), slimmed by ``boss checkpoint slim``: networks, target networks, update
count, configuration and RNG states, without the AdamW moments; a learner loading it starts
AdamW afresh. ``household-60k.json`` records how it was made, its sha256 and the content hash
of the dataset it was trained on; the dataset is not shipped (439 MB) but regenerated, bit for
bit, by ``boss dataset household`` with the same settings (:func:`dataset_for` does it when a
command needs the data and finds it nowhere).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent


def file_sha256(path: Path) -> str:
    """sha256 of a file's bytes, read in blocks (checkpoints, report inputs)."""
    import hashlib

    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class ShippedCheckpoint:
    """A shipped checkpoint and its record (``NAME.json`` beside ``NAME.pt``)."""

    name: str

    @property
    def checkpoint(self) -> Path:
        return HERE / f"{self.name}.pt"

    @property
    def record(self) -> dict:
        return json.loads((HERE / f"{self.name}.json").read_text())

    @property
    def num_trajectories(self) -> int:
        return int(self.record["dataset"]["num_trajectories"])

    @property
    def seed(self) -> int:
        return int(self.record["dataset"]["seed"])

    @property
    def updates(self) -> int:
        return int(self.record["updates"])

    @property
    def network(self):
        """Its network sizes (a :class:`~boss.config.NetworkConfig`): what the main job's
        ``--pretrain`` trains by default, so that it makes a policy like the shipped one."""
        from boss.config import NetworkConfig

        return NetworkConfig(**self.record.get("network", {}))

    def verify(self) -> Path:
        """The checkpoint's path, once its bytes are the recorded ones."""
        if not self.checkpoint.is_file():
            raise FileNotFoundError(f"the shipped checkpoint {self.checkpoint} is missing; "
                                    "pass --pretrain to train one")
        digest = file_sha256(self.checkpoint)
        if digest != self.record["sha256"]:
            raise ValueError(f"{self.checkpoint} is not the shipped checkpoint (sha256 "
                             f"{digest[:12]}, recorded {str(self.record['sha256'])[:12]}); "
                             "restore it from git or pass --pretrain")
        return self.checkpoint

    def check_dataset_settings(self, num_trajectories: int, seed: int) -> None:
        """Refuse dataset settings the shipped policy was not trained with."""
        want = (self.num_trajectories, self.seed)
        if (num_trajectories, seed) != want:
            raise ValueError(f"the shipped policy was pretrained on {want[0]} trajectories with "
                             f"seed {want[1]}, not {num_trajectories} with seed {seed}; pass "
                             "--pretrain to pretrain on other data")

    def check_dataset(self, content_sha256: str, where: Path) -> None:
        """Refuse a dataset whose content is not the shipped policy's offline data."""
        want = self.record["dataset"]["content_sha256"]
        if content_sha256 != want:
            raise ValueError(f"{where} is not the dataset the shipped policy was trained on "
                             f"(content {content_sha256[:12]}, expected {want[:12]}: the "
                             "generator changed since); pass --pretrain, or regenerate "
                             "the shipped checkpoint (README)")


SHIPPED = ShippedCheckpoint("household-60k")
MAIN_JOB_DATASET = Path("runs") / "quickstart" / "dataset"  # the main job's default --out


def dataset_for(dataset, given: Path | None = None) -> Path:
    """Where a checkpoint's offline data (``dataset``: its :class:`~boss.config.DatasetRef`)
    is on this machine: ``given`` (--dataset), else the directory it names, else the main
    job's dataset (runs/quickstart/dataset) when that has the content hash it records; the
    shipped policy's data, found nowhere, is regenerated there, bit for bit (about 30 s, said
    in one line). FileNotFoundError (one line) otherwise."""
    if given is not None:
        return Path(given)
    import sys

    from boss.data.dataset import dataset_fingerprint  # TensorDict: only when it must look

    if dataset.path and (Path(dataset.path) / "manifest.json").is_file():
        return Path(dataset.path)
    want = dataset.content_sha256
    where = f" {dataset.path}" if dataset.path else ""
    if not want:
        raise FileNotFoundError(f"the checkpoint's dataset{where} is not on this machine; "
                                "pass --dataset")
    local = MAIN_JOB_DATASET
    if (local / "manifest.json").is_file() and dataset_fingerprint(local) == want:
        return local
    if want != SHIPPED.record["dataset"]["content_sha256"]:
        raise FileNotFoundError(f"the checkpoint's dataset{where} (content {want[:12]}) is not "
                                "on this machine; pass --dataset")
    if (local / "manifest.json").is_file():
        raise FileNotFoundError(f"{local} holds other data than the shipped policy's; pass "
                                "--dataset, or move it away to have it regenerated")
    from boss.envs.scene import get_scene

    print(f"boss: the shipped policy's dataset is not on this machine; generating it into "
          f"{local} (about 30 s)", file=sys.stderr, flush=True)
    scene = get_scene("household")
    scene.generate_dataset(local, scene.dataset_config(num_trajectories=dataset.num_trajectories,
                                                       seed=dataset.seed))
    SHIPPED.check_dataset(dataset_fingerprint(local), local)
    return local

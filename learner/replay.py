"""Replay for the learner: the offline dataset plus online experience, mixed 50/50 per batch.

Both sides are TorchRL replay buffers: the offline one is a :class:`TensorStorage` over the
dataset's memory-mapped transitions (nothing is copied into RAM), the online one a
:class:`LazyTensorStorage` that bootstrapping fills. Batches carry ``language`` (the frozen
sentence embedding of the row's annotation, looked up in a shared :class:`LanguageTable`) and
observations with a leading history axis (``view: [B, K, k, k, C]``, ``ee: [B, K, 9]``).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorStorage
from torchrl.data.replay_buffers import RandomSampler

from boss.data.dataset import SkillDataset
from boss.models.language import LanguageTable
from boss.trajectory import history_index, next_history
from learner.nstep import NSTEP_KEYS, nstep_terms


def as_tensordicts(parts: list[dict]) -> list[TensorDict]:
    """Rows of :func:`learner.rows.episode_rows` (one dict per label) as TensorDicts."""
    return [TensorDict(part, batch_size=[len(part["action"])]) for part in parts]


def with_language_ids(parts: list[TensorDict], ids: list[int]) -> list[TensorDict]:
    """``parts`` (one per label) with every row's ``language_id`` set to its label's id."""
    for part, language_id in zip(parts, ids, strict=True):
        part["language_id"] = torch.full((len(part),), language_id, dtype=torch.int64)
    return parts


class MixedReplay:
    """Samples batches half from the offline dataset and half from online data; with
    ``skill_rows`` (CIC) online rows only, each conditioned on the skill vector stored in
    it (``skill``) instead of a language id: the paper mixes no offline data into CIC's
    batches, "because the language embeddings from the old data are not compatible with the
    online collected data labeled with CIC-learned skill embeddings"."""

    def __init__(self, dataset: SkillDataset, language: LanguageTable, batch_size: int,
                 history: int = 1, online_capacity: int = 200_000, advantage_steps: int = 1,
                 gamma: float = 0.97, skill_rows: bool = False):
        self.dataset = dataset
        self.skill_rows = skill_rows
        self.language = language
        self.batch_size = batch_size
        self.history = history
        self.obs_keys = dataset.observation_keys
        # rows carry the n-step fields of learner.nstep when the actor's advantage needs them
        self.advantage_steps, self.gamma = advantage_steps, gamma
        nstep = ((*NSTEP_KEYS, *(("nstep", k) for k in self.obs_keys))
                 if advantage_steps > 1 else ())
        # the row layout of boss.trajectory, for this scene's observations and actions
        self.transition_keys = (*self.obs_keys, "action", "language_id", "label_success",
                                *(("action_mask",) if dataset.discrete_actions else ()), *nstep,
                                *(("skill",) if skill_rows else ()))
        self.next_keys = (*self.obs_keys, "reward", "done", "terminated")
        # dataset annotation id -> row of the language table
        self.offline_language = torch.tensor(language.add(dataset.annotations))
        self.offline = ReplayBuffer(storage=TensorStorage(dataset.transitions),
                                    sampler=RandomSampler())
        self.online = ReplayBuffer(storage=LazyTensorStorage(online_capacity),
                                   sampler=RandomSampler())

    def extend_online(self, transitions: TensorDict) -> None:
        """Add online transitions: the transition keys and ("next", next keys), observations
        with their history axis already stacked by the actor that collected them."""
        keys = self.transition_keys
        if len(self.online):
            stored = self.stored_keys()
            if "label_success" not in stored:
                keys = tuple(k for k in keys if k != "label_success")  # resumed from before it
        self.online.extend(transitions.select(*keys, *(("next", k) for k in self.next_keys)))

    def dump_bytes(self) -> int:
        """What a dump of the online buffer writes: TorchRL's ``dumps`` writes the storage's
        whole capacity, however few rows are stored (0 while nothing is stored: no storage
        yet)."""
        if not len(self.online):
            return 0
        row = self.online.storage[0]
        per_row = sum(t.numel() * t.element_size()
                      for t in row.values(include_nested=True, leaves_only=True))
        return per_row * self.online.storage.max_size

    def stored_keys(self):
        """The keys of the online rows stored so far (a resumed replay may predate some)."""
        stored = self.online.storage[0].keys()
        if (self.advantage_steps > 1) != ("nstep_return" in stored):
            had = "with" if "nstep_return" in stored else "without"
            again = ("the --advantage-steps it ran with" if had == "with"
                     else "--advantage-steps 1")
            raise ValueError(f"this run's replay was stored {had} the n-step fields: resume "
                             f"it with {again}")
        return stored

    def sample(self) -> TensorDict:
        if self.skill_rows:
            return self._skill_batch()
        online_n = self.batch_size // 2 if len(self.online) else 0
        parts = [self._offline_batch(self.batch_size - online_n)]
        if online_n:
            online = self.online.sample(online_n)
            if "label_success" not in online.keys():  # a replay saved before the key existed
                online["label_success"] = torch.ones(online_n)
            parts.append(online)
        batch = torch.cat(parts) if len(parts) > 1 else parts[0]
        return self._with_language(batch)

    def _skill_batch(self) -> TensorDict:
        """A batch of online rows only, conditioned on their skills (CIC)."""
        if not len(self.online):
            raise ValueError("a CIC batch is drawn from online rows only, and none is stored "
                             "yet")
        batch = self.online.sample(self.batch_size)
        if "skill" not in batch.keys():
            raise ValueError("the online rows carry no skill vectors: this replay was not "
                             "stored by a CIC run")
        batch["language"] = batch["skill"]
        batch["next", "language"] = batch["skill"]
        return batch

    def _offline_batch(self, n: int) -> TensorDict:
        rows, info = self.offline.sample(n, return_info=True)
        index = torch.as_tensor(info["index"])
        out = self._offline_rows(rows, index)
        if self.advantage_steps > 1:
            self._add_offline_nstep(out, rows, index)
        return out

    def _add_offline_nstep(self, out: TensorDict, rows: TensorDict, index: torch.Tensor
                           ) -> None:
        """The n-step fields of offline rows, within each row's trajectory (one primitive,
        stored contiguously)."""
        transitions = self.dataset.transitions
        length = self.dataset.trajectories["length"][rows["episode"].long()].long()
        last = index + length - 1 - rows["step"].long()
        ret, discount, end = nstep_terms(transitions["next", "reward"].reshape(-1),
                                         transitions["next", "terminated"].reshape(-1),
                                         index, last, self.advantage_steps, self.gamma)
        out["nstep_return"], out["nstep_discount"] = ret, discount
        # only the next observations of the end rows, with their history
        after = {k: transitions["next", k][end] for k in self.obs_keys}
        if self.history == 1:
            later = {k: v.unsqueeze(1) for k, v in after.items()}
        else:
            past = self._past(end, rows["step"].long() + (end - index))
            later = {k: next_history(past[k], after[k]) for k in self.obs_keys}
        out["nstep"] = TensorDict(later, batch_size=out.batch_size)

    def _past(self, index: torch.Tensor, step: torch.Tensor) -> dict[str, torch.Tensor]:
        """The observations of dataset rows ``index`` (at ``step`` of their trajectory) with
        their history axis: [n, K, ...] per key, the first frame repeated before a start."""
        frames = history_index(index, step, self.history).reshape(-1)  # [n * K]
        transitions = self.dataset.transitions
        return {k: transitions[k][frames].reshape(len(index), self.history,
                                                  *transitions[k].shape[1:])
                for k in self.obs_keys}

    def _offline_rows(self, rows: TensorDict, index: torch.Tensor) -> TensorDict:
        """Stored transitions as replay rows: language ids, observations with their history."""
        n = len(index)
        out = TensorDict({
            "action": rows["action"],
            "language_id": self.offline_language[rows["annotation_id"].long()],
            "label_success": torch.ones(n),  # the offline data is imitated whole
            "next": {"reward": rows["next", "reward"], "done": rows["next", "done"],
                     "terminated": rows["next", "terminated"]},
        }, batch_size=[n])
        if "action_mask" in self.transition_keys:
            out["action_mask"] = rows["action_mask"]
        if self.history == 1:
            for key in self.obs_keys:
                out[key] = rows[key].unsqueeze(1)
                out["next", key] = rows["next", key].unsqueeze(1)
            return out
        past = self._past(index, rows["step"].long())
        for key in self.obs_keys:
            out[key] = past[key]
            out["next", key] = next_history(past[key], rows["next", key])
        return out

    def _with_language(self, batch: TensorDict) -> TensorDict:
        language = self.language.vectors[batch["language_id"].long()]
        batch["language"] = language
        batch["next", "language"] = language
        return batch

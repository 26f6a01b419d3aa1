"""A bootstrapping episode and its relabelled trajectories: what the loop (``boss.bootstrap``)
produces, the learner stores, the episode logs record and the LLM service names."""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np
import torch

from boss.trajectory import history_index, next_history


@dataclass
class Segment:
    """One primitive attempted in an episode: steps [start, end)."""

    annotation: str
    start: int
    end: int
    success: bool


@dataclass
class Label:
    """A relabelled trajectory: steps [start, end) of the episode under ``language``, with
    reward 1 at each step in ``reward_steps`` (completions of the primitives it covers) and a
    terminal last step only if ``success``."""

    language: str
    start: int
    end: int
    reward_steps: tuple[int, ...]
    kind: str  # summary, concatenation, primitive or instruction (oracle)
    success: bool


@dataclass
class FirstSkillDiagnostics:
    """How well the first-skill distribution targets skills that can be done from the start
    state (privileged: the scene's scripted expert decides; the agent never sees it)."""

    values: dict[str, float]  # V(s1, z) per library skill
    completable: dict[str, bool]
    feasible_mass: float  # mass of the distribution the episode sampled from
    feasible_mass_by_rule: dict[str, float]  # the same for each of DIAGNOSTIC_RULES


@dataclass
class Episode:
    """A finished bootstrapping episode with everything needed to store and log it."""

    floorplan: str
    chain: list[str]  # library skills chosen, in order
    segments: list[Segment]
    frames: list[dict[str, np.ndarray]]  # observation before each step, and the last one
    actions: list[int] | list[np.ndarray]  # action ids, or [dx, dy, dz, gripper] rows
    masks: list[np.ndarray | None]  # None where actions are continuous
    rewards: list[float]
    labels: list[Label] = field(default_factory=list)
    summary: str | None = None
    added_skill: str | None = None
    llm_transcripts: list[dict] = field(default_factory=list)
    first_skill_probs: dict[str, float] = field(default_factory=dict)
    first_skill: FirstSkillDiagnostics | None = None
    skill_starts: list[int] = field(default_factory=list)  # step at which each chain skill began
    policy_version: int = 0  # of the weights the episode was collected with
    library_version: int = 0
    llm_ms: float = 0.0  # time spent waiting for the LLM
    images: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (step, RGB frame)
    values: list[float] = field(default_factory=list)  # V(s_t, z_t) per step, if logged
    task: str | None = None  # the evaluation task's instruction (oracle episodes only)
    episode_id: str = ""  # set by whoever logs it (``w0-i0-00012``: worker, incarnation, index)
    added_primitives: tuple[Hashable, ...] = ()  # of ``added_skill`` (hidden from the agent)
    start_state: dict = field(default_factory=dict)  # what replays it (SkillEnv.start_state)
    # its labels' replay rows, built by the worker that collected it (learner.rows's
    # episode_rows: a dict of tensors per label); None until then, and for an episode read
    # back from the logs
    rows: list | None = None
    # its labels' sentence embeddings [labels, 384], from the same worker's embedder, so that
    # the learner's process does not run the language model on every new chain name
    label_embeddings: object = None
    # CIC's skill vector z [skill_dim] float32, what the policy was conditioned on for the
    # whole episode (boss.cic_practice); None in every other method's episodes, which are
    # conditioned on language
    skill: np.ndarray | None = None

    @property
    def language_spans(self) -> list[tuple[str, int, int]]:
        """(language the policy was given, first step, end step) per chain skill."""
        # none in a CIC episode, which follows a skill vector and no text
        ends = [*self.skill_starts[1:], self.length] if self.skill_starts else []
        return list(zip(self.chain, self.skill_starts, ends, strict=True))

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def episode_return(self) -> float:
        return float(sum(self.rewards))

    @property
    def outcome(self) -> str:
        return "success" if self.segments and all(s.success for s in self.segments) else "failure"

    @property
    def executed(self) -> list[str]:
        """Annotations of the primitives attempted so far, in order."""
        return [s.annotation for s in self.segments]

    @property
    def attempted_chain(self) -> bool:
        """A second skill was attempted, so the first one succeeded whole (the paper stores
        the attempted chain only then)."""
        return len(self.chain) >= 2


def concatenate_annotations(annotations: list[str]) -> str:
    """A chain's plain name: its primitives' annotations as consecutive sentences."""
    return " ".join(a.strip().rstrip(".") + "." for a in annotations)


def relabel(episode: Episode, summary: str | None) -> list[Label]:
    """The paper's three relabellings: every primitive segment with its own annotation; when a
    second skill was attempted, the attempted chain (up to where it ended, failed or not) with
    the concatenated annotations and with the LLM's summary. Rewards mark completed
    primitives; a chain label is terminal only if every primitive of it succeeded. An oracle
    episode is also labelled, whole, with its task's instruction."""
    labels = [Label(s.annotation, s.start, s.end, (s.end - 1,) if s.success else (),
                    "primitive", s.success) for s in episode.segments]
    completions = tuple(s.end - 1 for s in episode.segments if s.success)
    success = episode.outcome == "success"
    if episode.attempted_chain:
        span = (0, episode.segments[-1].end)
        concatenation = concatenate_annotations(episode.executed)
        labels.append(Label(concatenation, *span, completions, "concatenation", success))
        if summary and summary != concatenation:
            labels.append(Label(summary, *span, completions, "summary", success))
    if episode.task is not None:
        labels.append(Label(episode.task, 0, episode.length, completions, "instruction",
                            success))
    return labels


def labelled_transitions(episode: Episode, label: Label, language_id: int,
                         history: int = 1) -> dict[str, torch.Tensor]:
    """The steps of ``label`` as replay rows (``boss.trajectory``'s layout): observations
    with a history axis that starts at the label's first step, as the offline data does, and
    ``label_success`` (1.0 on every row of a label that succeeded)."""
    steps = torch.arange(label.start, label.end)
    rows = history_index(steps, steps - label.start, history)  # [T, K]
    reward = torch.from_numpy(np.isin(steps.numpy(), label.reward_steps).astype(np.float32))
    last = steps == label.end - 1
    out = {"action": torch.from_numpy(np.array([episode.actions[t] for t in steps])),
           "language_id": torch.full((len(steps),), language_id, dtype=torch.int64),
           "label_success": torch.full((len(steps),), float(label.success))}
    if episode.masks[0] is not None:  # discrete actions
        out["action_mask"] = torch.from_numpy(np.stack([episode.masks[t] for t in steps]))
    nxt = {"reward": reward[:, None], "done": last[:, None],
           "terminated": (last & label.success)[:, None]}
    for key in episode.frames[0]:
        frames = torch.from_numpy(np.stack([frame[key] for frame in episode.frames]))
        out[key] = frames[rows]
        nxt[key] = next_history(out[key], frames[steps + 1])
    out["next"] = nxt
    return out

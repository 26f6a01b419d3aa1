"""Skill bootstrapping: the BOSS loop (the paper's Algorithm 1), free of Ray.

One :class:`Bootstrapper` practises in one floorplan with a batch of households. Per episode:

1. reset; sample the first skill z from the library with probabilities from V(s1, z);
2. execute it with pi(a | s, z), epsilon-greedy, at most ``max_steps_per_primitive`` steps per
   primitive it contains;
3. on success ask the LLM for the next skill given the executed chain (primitives only by
   default, chains of at most ``max_chain_skills``) and execute it; stop at failure, timeout
   or the cap;
4. reward 1 per completed primitive (the environment's detectors; the agent only sees
   language);
5. relabel: the whole chain with the LLM's summary, the whole chain with the concatenated
   primitive annotations, every primitive segment with its own annotation; add the summary to
   the library as a composite skill (only for chains whose skills all succeeded, unless
   configured otherwise).

The learner side (IQL updates on 50/50 offline/online batches) and the distribution over Ray
workers live elsewhere (``learner/``, ``actors/``); this module turns policies and an LLM into
labelled experience and a growing library.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from boss.envs.household import floorplan as F
from boss.envs.household.render import render_world
from boss.envs.household.skills import Skill
from boss.envs.household.tasks import suite_floorplan
from boss.envs.household.world import HouseholdWorld
from boss.evaluation import OBS_KEYS, choose_actions, stack_frames

NEXT_SKILL_MODES = ("llm", "random", "oracle")


@dataclass(frozen=True)
class BootstrapConfig:
    """The BOSS loop (defaults: the paper's appendix)."""

    floorplan: str = "unseen-0"
    """Target floorplan; its primitive skills form the initial library."""
    next_skill: str = "llm"
    """How the next skill is chosen: llm (BOSS), random (BOSS-Rand) or oracle (each episode
    is one of the floorplan's evaluation tasks, its primitives in their true order, also
    labelled with the task's instruction; no LLM, no library growth: the upper bound)."""
    max_chain_skills: int = 2
    """Most library skills chained in one episode (the paper's M)."""
    next_skill_primitives_only: bool = True
    """Only primitive skills may follow the first one (the paper's appendix)."""
    max_steps_per_primitive: int = 40
    """Step budget per primitive (the paper's T)."""
    epsilon: float = 0.05
    """Probability of a uniformly random feasible action (epsilon-greedy)."""
    first_skill_temperature: float = 1.0
    """First skill drawn with probability proportional to max(V, 0)^(1/temperature);
    1 is the paper's normalised values."""
    add_only_successful_chains: bool = True
    """Add a chain to the library only if all its skills succeeded (the paper's intent; the
    reference code also added attempted chains)."""
    repeat_next_skill: bool = False
    """Allow the next skill to be the one just executed (the paper does not exclude it; a
    repeated primitive, e.g. picking up the knife twice, teaches no new chain)."""
    seed: int = 0

    def validate(self) -> None:
        if self.next_skill not in NEXT_SKILL_MODES:
            raise ValueError(f"next_skill must be one of {', '.join(NEXT_SKILL_MODES)}, got "
                             f"{self.next_skill!r}")
        if self.max_chain_skills < 1 or self.max_steps_per_primitive < 1:
            raise ValueError("max_chain_skills and max_steps_per_primitive must be positive")
        if not 0 <= self.epsilon <= 1 or self.first_skill_temperature <= 0:
            raise ValueError("epsilon must be in [0, 1] and first_skill_temperature > 0")


# --- the skill library -----------------------------------------------------------------------


@dataclass(frozen=True)
class LibrarySkill:
    text: str
    primitives: tuple[Skill, ...]  # hidden from the agent; the environment rewards these
    annotations: tuple[str, ...]  # the primitives' own language

    @property
    def is_composite(self) -> bool:
        return len(self.primitives) > 1


@dataclass
class SkillLibrary:
    """The floorplan's skills, versioned: every addition bumps ``version``."""

    skills: list[LibrarySkill] = field(default_factory=list)
    version: int = 0

    @classmethod
    def initial(cls, floorplan: str) -> SkillLibrary:
        """The primitive skills the floorplan's evaluation tasks use, as in the paper."""
        entry = suite_floorplan(floorplan)
        by_text: dict[str, Skill] = {}
        for task in entry.tasks:
            by_text.update(zip(task.primitives, task.skills, strict=True))
        return cls([LibrarySkill(t, (by_text[t],), (t,)) for t in entry.skill_library])

    @property
    def texts(self) -> list[str]:
        return [s.text for s in self.skills]

    def primitive_indices(self) -> list[int]:
        return [i for i, s in enumerate(self.skills) if not s.is_composite]

    def add(self, skill: LibrarySkill) -> bool:
        """Add a composite unless its name or its primitive chain is already known."""
        if any(s.text == skill.text or s.annotations == skill.annotations for s in self.skills):
            return False
        self.skills.append(skill)
        self.version += 1
        return True

    def to_json(self) -> dict:
        return {"version": self.version,
                "skills": [{"text": s.text, "annotations": list(s.annotations),
                            "num_primitives": len(s.primitives)} for s in self.skills]}


# --- episodes --------------------------------------------------------------------------------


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
    reward 1 at each step in ``reward_steps`` (completions of the primitives it covers)."""

    language: str
    start: int
    end: int
    reward_steps: tuple[int, ...]
    kind: str  # summary, concatenation, primitive or instruction (oracle)
    success: bool


@dataclass
class Episode:
    """A finished bootstrapping episode with everything needed to store and log it."""

    floorplan: str
    chain: list[str]  # library skills chosen, in order
    segments: list[Segment]
    frames: list[dict[str, np.ndarray]]  # observation before each step, and the last one
    actions: list[int]
    masks: list[np.ndarray]
    rewards: list[float]
    labels: list[Label] = field(default_factory=list)
    summary: str | None = None
    added_skill: str | None = None
    llm_transcripts: list[dict] = field(default_factory=list)
    first_skill_probs: dict[str, float] = field(default_factory=dict)
    skill_starts: list[int] = field(default_factory=list)  # step at which each chain skill began
    policy_version: int = 0  # of the weights the episode was collected with
    library_version: int = 0
    llm_ms: float = 0.0  # time spent waiting for the LLM
    images: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (step, RGB frame)
    task: str | None = None  # the evaluation task's instruction (oracle episodes only)

    @property
    def language_spans(self) -> list[tuple[str, int, int]]:
        """(language the policy was given, first step, end step) per chain skill."""
        ends = [*self.skill_starts[1:], self.length]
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


def concatenate_annotations(annotations: list[str]) -> str:
    """A chain's plain name: its primitives' annotations as consecutive sentences."""
    return " ".join(a.strip().rstrip(".") + "." for a in annotations)


def relabel(episode: Episode, summary: str | None) -> list[Label]:
    """The three relabellings: every primitive segment with its own annotation; for chains of
    several primitives, the succeeded span with the concatenated annotations and with the
    summary. An oracle episode is also labelled, whole, with its task's instruction (reward
    per completed primitive, terminal only if the task was completed)."""
    labels = [Label(s.annotation, s.start, s.end, (s.end - 1,) if s.success else (),
                    "primitive", s.success) for s in episode.segments]
    done = [s for s in episode.segments if s.success]
    if len(done) >= 2:
        span = (done[0].start, done[-1].end)
        completions = tuple(s.end - 1 for s in done)
        concatenation = concatenate_annotations([s.annotation for s in done])
        labels.append(Label(concatenation, *span, completions, "concatenation", True))
        if summary and summary != concatenation:
            labels.append(Label(summary, *span, completions, "summary", True))
    if episode.task is not None:
        labels.append(Label(episode.task, 0, episode.length, tuple(s.end - 1 for s in done),
                            "instruction", episode.outcome == "success"))
    return labels


# --- the loop --------------------------------------------------------------------------------


class Bootstrapper:
    """Runs BOSS episodes in ``num_envs`` households of one floorplan, in lockstep.

    ``policy_logits(obs, language) -> [B, A]`` and ``values(obs, language) -> [B]`` take
    observations with a history axis; ``embed(list[str]) -> [N, 384]``; ``propose(texts,
    chain) -> (probs, transcript)`` and ``summarize(chain) -> (name, transcript)`` are the LLM.
    """

    def __init__(self, config: BootstrapConfig, library: SkillLibrary, policy_logits: Callable,
                 values: Callable, embed: Callable, propose: Callable, summarize: Callable,
                 num_envs: int = 4, history: int = 1, observation: dict | None = None,
                 frame_every: int = 0, add_skill: Callable | None = None):
        config.validate()
        self.config, self.library = config, library
        self.policy_logits, self.values, self.embed = policy_logits, values, embed
        self.propose, self.summarize = propose, summarize
        self.history = history
        self.frame_every = frame_every  # render a picture every this many steps (0: never)
        # where new composites go: this library, or (distributed) the learner's, which then
        # sends the new version back
        self.add_skill = add_skill or library.add
        self.policy_version = 0  # stamped on episodes; the rollout worker keeps it current
        self.plan = F.get_floorplan(config.floorplan)
        self.entry = suite_floorplan(config.floorplan)
        self.rng = np.random.default_rng(config.seed)
        self.torch_rng = torch.Generator().manual_seed(config.seed)
        self.world = HouseholdWorld(num_envs, max_steps_per_skill=config.max_steps_per_primitive,
                                    **(observation or {}))
        self._episodes: list[Episode | None] = [None] * num_envs
        self._frames: list[list[dict]] = [[] for _ in range(num_envs)]
        self._language: list[str] = [""] * num_envs
        self._pending: list[LibrarySkill | None] = [None] * num_envs  # skill being executed
        self._task: list = [None] * num_envs  # the evaluation task (oracle mode)
        self._prims_done = np.zeros(num_envs, np.int64)

    # Algorithm 1, per env: reset and sample the first skill by value
    def _reset(self, env: int) -> None:
        task = self.entry.tasks[int(self.rng.integers(len(self.entry.tasks)))]
        self.world.load(env, self.plan, task.arrangement, task.start, skills=())
        obs = {k: self.world.obs[k][env].copy() for k in OBS_KEYS}
        oracle = self.config.next_skill == "oracle"
        self._task[env] = task if oracle else None
        if oracle:
            probs = np.array([float(t == task.primitives[0]) for t in self.library.texts])
        else:
            probs = self._first_skill_probs(obs)
        skill = self.library.skills[int(self.rng.choice(len(probs), p=probs))]
        episode = Episode(self.config.floorplan, [skill.text], [], [obs], [], [], [],
                          task=task.instruction if oracle else None)
        episode.policy_version = self.policy_version
        episode.library_version = self.library.version
        episode.first_skill_probs = {t: round(float(p), 5)
                                     for t, p in zip(self.library.texts, probs, strict=True)}
        self._episodes[env] = episode
        self._start_skill(env, skill)

    def _first_skill_probs(self, obs: dict) -> np.ndarray:
        n = len(self.library.skills)
        batch = {k: torch.from_numpy(np.repeat(obs[k][None, None], n, 0)).expand(
            n, self.history, *obs[k].shape) for k in OBS_KEYS}
        v = self.values(batch, self.embed(self.library.texts)).double().numpy()
        weights = np.clip(v, 1e-6, None) ** (1.0 / self.config.first_skill_temperature)
        return weights / weights.sum()

    def _start_skill(self, env: int, skill: LibrarySkill) -> None:
        for primitive in skill.primitives:
            self.world.append_skill(env, primitive)
        self._pending[env] = skill
        self._language[env] = skill.text
        self._episodes[env].skill_starts.append(self._episodes[env].length)
        self._prims_done[env] = 0

    def _next_skill(self, env: int) -> LibrarySkill:
        episode = self._episodes[env]
        candidates = (self.library.primitive_indices() if self.config.next_skill_primitives_only
                      else list(range(len(self.library.skills))))
        if not self.config.repeat_next_skill:
            last = episode.chain[-1]
            others = [i for i in candidates if self.library.skills[i].text != last]
            candidates = others or candidates
        texts = [self.library.skills[i].text for i in candidates]
        if self.config.next_skill == "random":
            probs = np.full(len(texts), 1 / len(texts))
        else:
            started = time.perf_counter()
            probs, transcript = self.propose(texts, episode.chain)
            episode.llm_ms += (time.perf_counter() - started) * 1000
            probs = np.asarray(probs, dtype=np.float64)
            episode.llm_transcripts.append(transcript)
        choice = candidates[int(self.rng.choice(len(texts), p=probs / probs.sum()))]
        return self.library.skills[choice]

    def step(self) -> list[Episode]:
        """One action in every household; returns the episodes that finished."""
        for env in range(self.world.num_envs):
            if self._episodes[env] is None:
                self._reset(env)
        for env in range(self.world.num_envs):
            if not self._frames[env]:
                self._frames[env] = [self._episodes[env].frames[-1]] * self.history
            episode = self._episodes[env]
            if self.frame_every and episode.length % self.frame_every == 0:
                episode.images.append((episode.length, render_world(self.world, env)))
        actions, mask = self._act()
        outcome = self.world.step(actions)
        finished = []
        for env in range(self.world.num_envs):
            episode = self._episodes[env]
            obs = {k: self.world.obs[k][env].copy() for k in OBS_KEYS}
            episode.actions.append(int(actions[env]))
            episode.masks.append(mask[env].copy())
            episode.rewards.append(float(outcome.reward[env]))
            episode.frames.append(obs)
            self._frames[env] = self._frames[env][1:] + [obs]
            if outcome.skill_completed[env]:
                self._complete_primitive(env)
            if outcome.timed_out[env]:
                self._fail_primitive(env)
            if self._pending[env] is None:  # chain done, failed or capped
                finished.append(self._finish(env))
        return finished

    def _act(self) -> tuple[np.ndarray, np.ndarray]:
        obs = stack_frames([{k: np.stack([f[i][k] for f in self._frames]) for k in OBS_KEYS}
                            for i in range(self.history)])
        logits = self.policy_logits(obs, self.embed(self._language))
        mask = self.world.action_mask.copy()
        actions = choose_actions(logits, mask, greedy=False, generator=self.torch_rng)
        explore = self.rng.random(len(actions)) < self.config.epsilon
        for env in np.flatnonzero(explore):
            actions[env] = self.rng.choice(np.flatnonzero(mask[env]))
        return actions, mask

    def _complete_primitive(self, env: int) -> None:
        episode, skill = self._episodes[env], self._pending[env]
        index = int(self._prims_done[env])
        start = episode.segments[-1].end if episode.segments else 0
        episode.segments.append(Segment(skill.annotations[index], start, episode.length, True))
        self._prims_done[env] += 1
        if self._prims_done[env] == len(skill.primitives):
            if self.config.next_skill == "oracle":
                self._next_oracle_skill(env)
            elif len(episode.chain) < self.config.max_chain_skills:
                nxt = self._next_skill(env)
                episode.chain.append(nxt.text)
                self._start_skill(env, nxt)
            else:
                self._pending[env] = None

    def _next_oracle_skill(self, env: int) -> None:
        """The task's next primitive, or the end of the episode after its last one."""
        episode, task = self._episodes[env], self._task[env]
        if len(episode.chain) < task.length:
            nxt = self._skill(task.primitives[len(episode.chain)])
            episode.chain.append(nxt.text)
            self._start_skill(env, nxt)
        else:
            self._pending[env] = None

    def _fail_primitive(self, env: int) -> None:
        episode, skill = self._episodes[env], self._pending[env]
        index = int(self._prims_done[env])
        start = episode.segments[-1].end if episode.segments else 0
        episode.segments.append(Segment(skill.annotations[index], start, episode.length, False))
        self._pending[env] = None

    def _finish(self, env: int) -> Episode:
        episode = self._episodes[env]
        succeeded = [s for s in episode.segments if s.success]
        if len(succeeded) >= 2 and episode.task is None:
            started = time.perf_counter()
            name, transcript = self.summarize([s.annotation for s in succeeded])
            episode.llm_ms += (time.perf_counter() - started) * 1000
            episode.summary = name
            episode.llm_transcripts.append(transcript)
        episode.labels = relabel(episode, episode.summary)
        eligible = episode.outcome == "success" or not self.config.add_only_successful_chains
        if episode.summary and eligible:
            primitives = tuple(p for text in episode.chain
                               for p in self._skill(text).primitives)[:len(succeeded)]
            added = self.add_skill(LibrarySkill(
                episode.summary, primitives, tuple(s.annotation for s in succeeded)))
            episode.added_skill = episode.summary if added else None
        self._episodes[env] = None
        self._frames[env] = []
        self.world.set_skills(env, [])
        return episode

    def _skill(self, text: str) -> LibrarySkill:
        return next(s for s in self.library.skills if s.text == text)


def labelled_transitions(episode: Episode, label: Label, language_id: int,
                         history: int = 1) -> dict[str, torch.Tensor]:
    """The steps of ``label`` as replay rows (the layout of ``learner.replay``): observations
    with a history axis that starts at the label's first step, as the offline data does."""
    steps = np.arange(label.start, label.end)
    back = np.arange(history - 1, -1, -1)
    rows = np.maximum(steps[:, None] - back[None, :], label.start)  # [T, K]
    next_rows = np.concatenate([rows[:, 1:], steps[:, None] + 1], axis=1)  # drop oldest, add s'
    reward = np.isin(steps, label.reward_steps).astype(np.float32)
    last = steps == label.end - 1
    terminated = last & label.success
    out = {"action": torch.tensor([episode.actions[t] for t in steps]),
           "action_mask": torch.from_numpy(np.stack([episode.masks[t] for t in steps])),
           "language_id": torch.full((len(steps),), language_id, dtype=torch.int64)}
    nxt = {"reward": torch.from_numpy(reward)[:, None],
           "done": torch.from_numpy(last)[:, None],
           "terminated": torch.from_numpy(terminated)[:, None]}
    for key in OBS_KEYS:
        frames = np.stack([episode.frames[t][key] for t in range(len(episode.frames))])
        out[key] = torch.from_numpy(frames[rows])
        nxt[key] = torch.from_numpy(frames[next_rows])
    out["next"] = nxt
    return out


def learner_callables(learner) -> tuple[Callable, Callable]:
    """(policy_logits, values) of an :class:`~learner.iql.IQLLearner` for the Bootstrapper."""
    from tensordict import TensorDict

    def policy_logits(obs, language):
        return learner.action_logits(obs["view"], obs["held"], obs["direction"], language)

    def values(obs, language):
        batch = TensorDict({**obs, "language": language}, batch_size=[len(language)])
        return learner.values(batch)

    return policy_logits, values


def llm_callables(llm) -> tuple[Callable, Callable]:
    """(propose, summarize) of an ``LLMService`` or ``LLMPool`` for the Bootstrapper."""

    def propose(texts, chain):
        answer = llm.propose(texts, chain)
        return answer.value, answer.transcript

    def summarize(chain):
        answer = llm.summarize(chain)
        return answer.value, answer.transcript

    return propose, summarize


def no_llm_callables() -> tuple[Callable, Callable]:
    """(propose, summarize) of a run without an LLM (``--no-llm``, the oracle): chains are
    named by concatenating their annotations; asking for a proposal is a bug."""

    def propose(texts, chain):
        raise RuntimeError("this run has no LLM: the next skill must be random or oracle")

    def summarize(chain):
        name = concatenate_annotations(chain)
        return name, {"operation": "summarize", "source": "concatenation", "chain": list(chain),
                      "summary": name}

    return propose, summarize


def practise(boss: Bootstrapper, learner, replay, language_table, num_env_steps: int,
             updates_per_episode: int = 15, on_episode: Callable | None = None) -> dict:
    """Algorithm 1's outer loop in one process: collect episodes, store every relabelled
    trajectory as online data, and run ``updates_per_episode`` IQL updates (batches half
    offline, half online) per finished episode."""
    from tensordict import TensorDict

    env_steps = updates = episodes = 0
    while env_steps < num_env_steps:
        finished = boss.step()
        env_steps += boss.world.num_envs
        for episode in finished:
            for label in episode.labels:
                rows = labelled_transitions(episode, label, language_table.add([label.language])[0],
                                            boss.history)
                replay.extend_online(TensorDict(rows, batch_size=[label.end - label.start]))
            for _ in range(updates_per_episode):
                learner.update(replay.sample())
                updates += 1
            episodes += 1
            if on_episode is not None:
                on_episode(episode)
    return {"env_steps": env_steps, "updates": updates, "episodes": episodes,
            "library_size": len(boss.library.skills), "library_version": boss.library.version}


def episode_metadata(episode: Episode) -> dict:
    """What an episode log and ``boss episodes ls`` show about an episode."""
    return {"floorplan": episode.floorplan, "chain": episode.chain,
            "return": episode.episode_return, "length": episode.length,
            "outcome": episode.outcome, "summary": episode.summary,
            "added_skill": episode.added_skill, "task": episode.task,
            "segments": [asdict(s) for s in episode.segments],
            "labels": [asdict(label) for label in episode.labels]}


def library_json(library: SkillLibrary) -> str:
    return json.dumps(library.to_json(), indent=2)

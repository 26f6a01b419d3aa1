"""Skill bootstrapping: the BOSS loop (the paper's Algorithm 1), free of Ray.

One :class:`Bootstrapper` practises in one target scene with a batch of environments (any
:class:`~boss.envs.skill_env.SkillEnv`). Per episode:

1. reset to one of the scene's start states; sample the first skill z from the library with
   probabilities from V(s1, z) (``first_skill_distribution``);
2. execute it with pi(a | s, z), epsilon-greedy, at most ``max_steps_per_primitive`` steps per
   primitive it contains;
3. once the whole first skill succeeded, ask the LLM for the next skill given the primitives
   executed so far and execute it; stop at a failure, a timeout or ``max_chain_skills``;
4. reward 1 per completed primitive (the scene's detectors; the agent only sees language);
5. relabel (``relabel``): every primitive segment with its own annotation and, when a second
   skill was attempted, the whole attempted chain with the LLM's summary and with the
   concatenated annotations; add the summary to the library as a composite skill (only for
   chains whose skills all succeeded, unless ``add_only_successful_chains`` is off).

:func:`practise` is Algorithm 1's outer loop: it feeds finished episodes to a learner (IQL
updates on 50/50 offline/online batches, ``learner/online.py``) and takes its newer weights and
library back. The same function runs in one process and inside every Ray rollout worker.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
import torch

from boss.config import BootstrapConfig
from boss.envs.skill_env import SkillEnv
from boss.episode import (
    Episode,
    FirstSkillDiagnostics,
    Segment,
    concatenate_annotations,
    relabel,
)
from boss.library import LibrarySkill, SkillLibrary
from boss.trajectory import FrameHistory, LockstepEpisodes, repeated

# the rules whose mass on feasible first skills every episode records, for comparison
DIAGNOSTIC_RULES = {"uniform": ("proportional", float("inf")),
                    "proportional": ("proportional", 1.0),
                    "softmax_t1": ("softmax", 1.0), "softmax_t0.1": ("softmax", 0.1)}


def first_skill_distribution(values: np.ndarray, rule: str, temperature: float) -> np.ndarray:
    """The first-skill distribution from V(s1, z) over the library. ``proportional`` with an
    infinite temperature is uniform."""
    values = np.asarray(values, dtype=np.float64)
    if rule == "softmax":
        weights = np.exp((values - values.max()) / temperature)
    else:
        weights = np.clip(values, 1e-6, None) ** (1.0 / temperature)
    return weights / weights.sum()


# --- the skill library -----------------------------------------------------------------------


# --- the loop --------------------------------------------------------------------------------


class Bootstrapper(LockstepEpisodes):
    """Runs BOSS episodes in every environment of ``env``, in lockstep.

    ``policy(obs, language)`` and ``values(obs, language) -> [B]`` take observations with a
    history axis; the policy returns logits [B, A] where the scene's actions are discrete (it
    has an action mask) and (loc, scale, gripper logits) in the Jaco kitchen;
    ``embed(list[str]) -> [N, 384]``; ``propose(texts, executed) -> (probs, transcript)`` and
    ``summarize(executed) -> (name, transcript)`` are the LLM, given the annotations of the
    primitives executed so far.
    """

    def __init__(self, config: BootstrapConfig, env: SkillEnv, library: SkillLibrary,
                 policy: Callable, values: Callable, embed: Callable, propose: Callable,
                 summarize: Callable, history: int = 1, frame_every: int = 0,
                 log_values: bool = False):
        config.validate()
        self.config, self.env, self.library = config, env, library
        self.policy, self.values, self.embed = policy, values, embed
        self.propose, self.summarize = propose, summarize
        self.history = history
        self.frame_every = frame_every  # render a picture every this many steps (0: never)
        self.log_values = log_values  # V(s, z) of every step into the episode (for its log)
        # the steps whose V(s, z) is still to be computed: (policy input, language, episode
        # per env); computed in one batch when an episode finishes (see _log_values)
        self._unvalued: list[tuple[dict, torch.Tensor, list[Episode]]] = []
        # where new composites go: this library, or (Practice) the learner's, which sends
        # the new version back
        self.add_skill = library.add
        self.policy_version = 0  # stamped on episodes; practise() keeps it current
        self.tasks = env.tasks()
        self.rng = np.random.default_rng(config.seed)
        self.torch_rng = torch.Generator().manual_seed(config.seed)
        n = env.num_envs
        self._episodes: list[Episode | None] = [None] * n
        self._frames: FrameHistory | None = None  # what the policy sees, per env
        self._language: list[str] = [""] * n
        self._pending: list[LibrarySkill | None] = [None] * n  # skill being executed
        self._task: list = [None] * n  # the evaluation task (oracle mode)
        self._prims_done = np.zeros(n, np.int64)

    # Algorithm 1, per env: reset and sample the first skill by value
    def _reset(self, env: int) -> None:
        task = self.tasks[int(self.rng.integers(len(self.tasks)))]
        self.env.reset(env, task.start)
        obs = self.env.observation(env)
        oracle = self.config.next_skill == "oracle"
        self._task[env] = task if oracle else None
        values = self._first_skill_values(obs)
        if oracle:
            probs = np.array([float(t == task.annotations[0]) for t in self.library.texts])
        else:
            probs = first_skill_distribution(values, self.config.first_skill_rule,
                                             self.config.first_skill_temperature)
        skill = self.library.skills[int(self.rng.choice(len(probs), p=probs))]
        episode = Episode(self.config.floorplan, [skill.text], [], [obs], [], [], [],
                          task=task.instruction if oracle else None)
        episode.policy_version = self.policy_version
        episode.library_version = self.library.version
        episode.start_state = self.env.start_state(env)
        episode.first_skill_probs = {t: round(float(p), 5)
                                     for t, p in zip(self.library.texts, probs, strict=True)}
        episode.first_skill = self._diagnostics(task.start, values, probs)
        self._episodes[env] = episode
        self._start_skill(env, skill)

    def _first_skill_values(self, obs: dict) -> np.ndarray:
        batch = repeated({k: v[None] for k, v in obs.items()}, len(self.library.skills),
                         self.history)
        return self.values(batch, self.embed(self.library.texts)).double().numpy()

    def _diagnostics(self, start: int, values: np.ndarray,
                     probs: np.ndarray) -> FirstSkillDiagnostics:
        feasible = np.array([self.env.completable(start, s.primitives)
                             for s in self.library.skills])
        by_rule = {name: round(float(first_skill_distribution(values, *rule)[feasible].sum()), 5)
                   for name, rule in DIAGNOSTIC_RULES.items()}
        texts = self.library.texts
        return FirstSkillDiagnostics(
            {t: round(float(v), 5) for t, v in zip(texts, values, strict=True)},
            dict(zip(texts, map(bool, feasible), strict=True)),
            round(float(probs[feasible].sum()), 5), by_rule)

    def _start_skill(self, env: int, skill: LibrarySkill) -> None:
        for primitive in skill.primitives:
            self.env.append_skill(env, primitive)
        self._pending[env] = skill
        self._language[env] = skill.text
        self._episodes[env].skill_starts.append(self._episodes[env].length)
        self._prims_done[env] = 0

    def _next_skill(self, env: int) -> LibrarySkill:
        episode = self._episodes[env]
        candidates = (self.library.primitive_indices() if self.config.next_skill_primitives_only
                      else list(range(len(self.library.skills))))
        texts = [self.library.skills[i].text for i in candidates]
        # no repeat of the last primitive (also after a composite); it is removed from the
        # answer, not from the prompt, so every proposal of a library version shares one
        # prompt prefix and the LLM's KV cache holds it
        allowed = np.array([self.config.repeat_next_skill or t != episode.executed[-1]
                            for t in texts])
        if not allowed.any():
            allowed[:] = True
        if self.config.next_skill == "random":
            probs = allowed.astype(np.float64)  # normalised below
        else:
            started = time.perf_counter()
            # the prompt lists what was executed: the primitives, also those of a composite
            probs, transcript = self.propose(texts, episode.executed)
            episode.llm_ms += (time.perf_counter() - started) * 1000
            # "t": the step the proposed skill starts at (where a viewer shows the call)
            episode.llm_transcripts.append({**transcript, "t": episode.length})
            probs = np.asarray(probs, dtype=np.float64) * allowed
            if probs.sum() <= 0:  # all the mass was on the repeat
                probs = allowed.astype(np.float64)
        choice = candidates[int(self.rng.choice(len(texts), p=probs / probs.sum()))]
        return self.library.skills[choice]

    def step(self) -> list[Episode]:
        """One action in every environment; returns the episodes that finished."""
        self._start_step()
        obs, language = self._frames.stacked(), self.embed(self._language)
        actions, mask = self._act(obs, language)
        if self.log_values:
            self._unvalued.append((obs, language, list(self._episodes)))
        outcome = self.env.step(actions)
        self._frames.push(self.env.observations())
        finished = []
        for env in range(self.env.num_envs):
            episode = self._episodes[env]
            obs = self.env.observation(env)
            episode.actions.append(int(actions[env]) if mask is not None
                                   else actions[env].copy())
            episode.masks.append(mask[env].copy() if mask is not None else None)
            episode.rewards.append(float(outcome.reward[env]))
            episode.frames.append(obs)
            if outcome.skill_completed[env]:
                self._complete_primitive(env)
            if outcome.timed_out[env]:
                self._fail_primitive(env)
            if self._pending[env] is None:  # chain done, failed or capped
                finished.append(self._finish(env))
        if finished:
            self._log_values()
        return finished

    def _log_values(self) -> None:
        """V(s, z) of every step not yet valued (what the critic thought of the state under
        the language the policy was given; it changes nothing the loop does) into each step's
        episode, in one batched critic pass. Called when an episode finishes, before
        :class:`Practice` can load newer weights, so every value is the one the acting weights
        give; one pass of many rows costs a fraction of one small pass per step."""
        if not self._unvalued:
            return
        obs = {k: torch.cat([o[k] for o, _, _ in self._unvalued]) for k in self._unvalued[0][0]}
        language = torch.cat([lang for _, lang, _ in self._unvalued])
        values = np.asarray(self.values(obs, language), np.float64)
        n = self.env.num_envs
        for step, (_, _, episodes) in enumerate(self._unvalued):
            for env, episode in enumerate(episodes):
                episode.values.append(round(float(values[step * n + env]), 5))
        self._unvalued = []

    def _act(self, obs: dict, language) -> tuple[np.ndarray, np.ndarray | None]:
        outputs = self.policy(obs, language)
        mask = self.env.action_mask()  # None where actions are continuous
        explore = self.rng.random(self.env.num_envs) < self.config.epsilon
        actions = self.env.actions.choose(outputs, mask, greedy=False, generator=self.torch_rng)
        for env in np.flatnonzero(explore):  # epsilon-greedy: a uniformly random action
            actions[env] = self.env.actions.random(self.rng, None if mask is None else mask[env])
        return actions, mask

    def _end_segment(self, env: int, success: bool) -> None:
        episode, skill = self._episodes[env], self._pending[env]
        start = episode.segments[-1].end if episode.segments else 0
        episode.segments.append(Segment(skill.annotations[int(self._prims_done[env])], start,
                                        episode.length, success))

    def _complete_primitive(self, env: int) -> None:
        self._end_segment(env, True)
        self._prims_done[env] += 1
        episode, skill = self._episodes[env], self._pending[env]
        if self._prims_done[env] < len(skill.primitives):
            return
        if self.config.next_skill == "oracle":
            task = self._task[env]
            more = len(episode.chain) < len(task.annotations)
            nxt = self.library.get(task.annotations[len(episode.chain)]) if more else None
        elif len(episode.chain) < self.config.max_chain_skills:
            nxt = self._next_skill(env)
        else:
            nxt = None
        if nxt is None:
            self._pending[env] = None
        else:
            episode.chain.append(nxt.text)
            self._start_skill(env, nxt)

    def _fail_primitive(self, env: int) -> None:
        self._end_segment(env, False)
        self._pending[env] = None

    def _finish(self, env: int) -> Episode:
        episode = self._episodes[env]
        if episode.attempted_chain and episode.task is None:
            started = time.perf_counter()
            name, transcript = self.summarize(episode.executed)
            episode.llm_ms += (time.perf_counter() - started) * 1000
            episode.summary = name
            episode.llm_transcripts.append({**transcript, "t": episode.length})
        episode.labels = relabel(episode, episode.summary)
        eligible = episode.outcome == "success" or not self.config.add_only_successful_chains
        if episode.summary and eligible:
            primitives = tuple(p for text in episode.chain for p in self.library.get(text)
                               .primitives)[:len(episode.segments)]
            added = self.add_skill(LibrarySkill(episode.summary, primitives,
                                                tuple(episode.executed)))
            episode.added_skill = episode.summary if added else None
            episode.added_primitives = primitives if added else ()
        self._episodes[env] = None
        self.env.clear_skills(env)
        return episode


def learner_callables(model) -> tuple[Callable, Callable]:
    """(policy, values) for the Bootstrapper of a model that acts: a worker's
    :class:`~learner.acting.ActingNetworks` or an :class:`~learner.iql.IQLLearner` (both
    take their observation keys in ``obs_keys`` order, then the language)."""

    def policy(obs, language):
        return model.policy_outputs(*(obs[k] for k in model.obs_keys), language)

    def values(obs, language):
        return model.state_values(obs, language)

    return policy, values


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


class Learner(Protocol):
    """What :func:`practise` needs from the learner: ``learner.online.OnlineLearner`` in one
    process, ``actors.rollout.RayLearnerClient`` in front of the learner actor on Ray."""

    def ingest(self, episode: Episode) -> dict: ...

    def weights_if_newer(self, version: int) -> tuple[int, dict] | None: ...

    def add_skill(self, skill: LibrarySkill) -> tuple[bool, SkillLibrary]: ...

    def library_snapshot(self) -> SkillLibrary: ...

    def library_if_newer(self, version: int) -> SkillLibrary | None: ...


class Practice:
    """Algorithm 1's outer loop around one :class:`Bootstrapper`: every finished episode goes
    to ``on_episode`` (the episode log) and to the learner, which stores its relabelled
    trajectories and trains; newer weights (``load_weights(state)``) and the learner's library
    come back after every step that finished an episode. New composites go to the learner's
    library, the one authoritative copy."""

    def __init__(self, loop: Bootstrapper, learner: Learner, load_weights: Callable | None = None,
                 on_episode: Callable | None = None):
        self.loop, self.learner = loop, learner
        self.load_weights, self.on_episode = load_weights, on_episode
        loop.add_skill = self._add_skill
        self.env_steps = 0
        self.episodes = 0
        self.stopping = False  # set from another thread: stop after the current step

    def _add_skill(self, skill: LibrarySkill) -> bool:
        added, self.loop.library = self.learner.add_skill(skill)
        return added

    def _sync(self) -> None:
        newer = self.learner.weights_if_newer(self.loop.policy_version)
        if newer is not None:
            version, state = newer
            if self.load_weights is not None:
                self.load_weights(state)
            self.loop.policy_version = version
        library = self.learner.library_if_newer(self.loop.library.version)
        if library is not None:
            self.loop.library = library

    def run(self, num_env_steps: int) -> dict:
        """Collect until ``num_env_steps`` more steps were taken (or :attr:`stopping`);
        returns the counters."""
        self._sync()
        target = self.env_steps + num_env_steps
        while self.env_steps < target and not self.stopping:
            finished = self.loop.step()
            self.env_steps += self.loop.env.num_envs
            for episode in finished:
                if self.on_episode is not None:
                    self.on_episode(episode, self.episodes, self.env_steps)
                self.learner.ingest(episode)
                self.episodes += 1
            if finished:
                self._sync()
        return {"env_steps": self.env_steps, "episodes": self.episodes,
                "unfinished_episodes": self.loop.unfinished_episodes(),
                "library_size": len(self.loop.library.skills),
                "library_version": self.loop.library.version}


def practise(loop: Bootstrapper, learner: Learner, num_env_steps: int, **hooks) -> dict:
    """Run :class:`Practice` for ``num_env_steps`` environment steps."""
    return Practice(loop, learner, **hooks).run(num_env_steps)

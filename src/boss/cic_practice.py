"""CIC's practice (the paper's CIC baseline, appendix "CIC Implementation"), free of Ray.

Where BOSS chooses skills from a library and chains them with an LLM (``boss.bootstrap``), CIC
practises skills it samples itself: every episode draws one skill vector z from the prior
(:func:`sample_skills`), a point in the sentence-embedding space the pretrained policy is
conditioned on, and follows pi(a | s, z), epsilon-greedy, for ``CICConfig.skill_rollout_steps``
steps (the paper's 200) before the environment is reset. No library, no LLM, no detectors: the
scene rewards nothing, and the episode is stored whole with its z. The learner
(``learner/trainer.py`` with ``LearnerSettings.cic``) gives those rows CIC's intrinsic reward
and trains its discriminator (``learner/cic.py``).

:class:`CICPractice` has the face :class:`boss.bootstrap.Practice` drives (``step()`` returning
finished episodes, ``env``, ``library``, ``policy_version``, ``add_skill``), so CIC runs
through the same outer loop, workers, learner, logs and checkpoints as every other method.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from boss.config import BootstrapConfig
from boss.envs.skill_env import SkillEnv
from boss.episode import Episode, Label
from boss.library import SkillLibrary
from boss.trajectory import FrameHistory, LockstepEpisodes

SKILL_LABEL_KIND = "skill"  # the kind of a CIC episode's one label


def sample_skills(n: int, dim: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """The skill prior p(z): n skills [n, dim], each u / |u| with u ~ Uniform[0, 1]^dim.

    A departure from CIC, which samples z ~ Uniform[0, 1]^dim and feeds it unnormalised (the
    reference's ``init_meta``, the BOSS authors' ``sample_skill``): our policy and critics
    read unit-norm sentence embeddings (``normalize_embeddings=True``), so a skill is scaled
    onto the unit sphere to stay in the range of inputs the pretrained networks have seen.
    Its direction is the reference's; only its length changes.
    """
    if n < 0 or dim < 1:
        raise ValueError(f"need n >= 0 skills of dim >= 1, got n = {n}, dim = {dim}")
    return F.normalize(torch.rand(n, dim, generator=generator), dim=1)


def skill_label(episode: Episode) -> Label:
    """A CIC episode's one relabelling: all of it, under its own skill (the rows carry z, so
    the label has no text), with no reward steps (the learner computes the rewards) and not
    terminal (the episode ends because its time is up)."""
    return Label("", 0, episode.length, (), SKILL_LABEL_KIND, False)


class CICPractice(LockstepEpisodes):
    """Runs CIC episodes in every environment of ``env``, in lockstep.

    ``policy(obs, skills)`` takes observations with a history axis and skills [B, skill_dim]
    (where the language embedding goes) and returns what ``env.actions`` chooses from.
    ``library`` is only held for :class:`~boss.bootstrap.Practice`'s counters: CIC grows none.
    """

    def __init__(self, config: BootstrapConfig, env: SkillEnv, library: SkillLibrary,
                 policy: Callable, history: int = 1, frame_every: int = 0):
        config.validate()
        if config.next_skill != "cic":
            raise ValueError(f"CICPractice runs --next-skill cic, not {config.next_skill!r}")
        self.config, self.env, self.library, self.policy = config, env, library, policy
        self.history = history
        self.frame_every = frame_every  # render a picture every this many steps (0: never)
        self.add_skill = library.add  # never called: no chain is ever named
        self.policy_version = 0  # stamped on episodes; Practice keeps it current
        self.num_starts = len(env.tasks())  # episodes start where the evaluation tasks do
        self.rng = np.random.default_rng(config.seed)
        self.torch_rng = torch.Generator().manual_seed(config.seed)
        n = env.num_envs
        self._episodes: list[Episode | None] = [None] * n
        self._skills = torch.zeros(n, config.cic.skill_dim)  # z of each env's episode
        self._frames: FrameHistory | None = None

    def _reset(self, env: int) -> None:
        self.env.reset(env, int(self.rng.integers(self.num_starts)))  # an empty chain
        self._skills[env] = sample_skills(1, self.config.cic.skill_dim, self.torch_rng)[0]
        episode = Episode(self.config.floorplan, [], [], [self.env.observation(env)], [], [],
                          [], skill=self._skills[env].numpy().copy())
        episode.policy_version = self.policy_version
        episode.library_version = self.library.version
        episode.start_state = self.env.start_state(env)
        self._episodes[env] = episode

    def step(self) -> list[Episode]:
        """One action in every environment; returns the episodes that finished."""
        self._start_step()
        actions, mask = self._act(self._frames.stacked(), self._skills.clone())
        outcome = self.env.step(actions)
        self._frames.push(self.env.observations())
        finished = []
        for env in range(self.env.num_envs):
            episode = self._episodes[env]
            episode.actions.append(int(actions[env]) if mask is not None
                                   else actions[env].copy())
            episode.masks.append(mask[env].copy() if mask is not None else None)
            episode.rewards.append(float(outcome.reward[env]))  # 0: no skill is detected
            episode.frames.append(self.env.observation(env))
            if episode.length >= self.config.cic.skill_rollout_steps:
                episode.labels = [skill_label(episode)]
                self._episodes[env] = None
                finished.append(episode)
        return finished

    def _act(self, obs: dict, skills: torch.Tensor) -> tuple[np.ndarray, np.ndarray | None]:
        """pi(a | s, z), epsilon-greedy (the fine-tuning settings BOSS practises with)."""
        outputs = self.policy(obs, skills)
        mask = self.env.action_mask()
        explore = self.rng.random(self.env.num_envs) < self.config.epsilon
        actions = self.env.actions.choose(outputs, mask, greedy=False, generator=self.torch_rng)
        for env in np.flatnonzero(explore):
            actions[env] = self.env.actions.random(self.rng, None if mask is None else mask[env])
        return actions, mask

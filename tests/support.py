"""Helpers shared by several test modules, so that no test module imports another: the ``boss``
command in a subprocess (tests take it as conftest.py's ``boss`` fixture), a check on what Ray
prints, the scripted BOSS loop, a random household batch, a scripted LLM and its embedder, the
settings of a test's learner, and the flags of a fast fault-injection run."""

import dataclasses
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tiny import TINY_NETWORK

from boss.bootstrap import Bootstrapper
from boss.config import BootstrapConfig, LearnerSettings, NetworkConfig
from boss.envs.household.expert import Expert, SkillInfeasible
from boss.envs.household.state import HouseState
from boss.envs.household.world import NUM_ACTIONS, ROTATE_LEFT
from boss.envs.scene import scene_of
from boss.episode import Episode
from boss.library import SkillLibrary
from llm_service.backends import BackendError, Sample

# --- the `boss` command ---

BOSS = shutil.which("boss", path=str(Path(sys.executable).parent)) or "boss"


def boss(*args, cwd=None, timeout=600):
    """Runs ``boss *args`` (the virtualenv's entry point) and returns the finished process,
    its output captured as text."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    return subprocess.run([BOSS, *args], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=timeout)


# what Ray prints of its own: its Python logger's lines, its C++ core's, its workers' output
RAY_LOG_LINE = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}\s+(DEBUG|INFO|WARNING|ERROR)\s"
                          r"|\[\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} [DIWEF] \d+ \d+\]"
                          r"|\((raylet|pid=\d+|\w+ pid=\d+)\) )")


def assert_no_ray_log_line(result) -> None:
    """A run's terminal output (the progress bar's carriage returns split into lines) holds
    nothing Ray printed on its own."""
    lines = (result.stdout + result.stderr).replace("\r", "\n").splitlines()
    assert [line for line in lines if RAY_LOG_LINE.match(line.strip())] == []


# --- the BOSS loop on a scripted tiny run ---

PICK_MUG = "Pick up the mug on the counter next to the sink."
HEAT_MUG = "Microwave the mug and take it back out."


class OneHotEmbedder:
    """Each distinct text gets its own axis, so values can single out a text."""

    def __init__(self):
        self.axes: dict[str, int] = {}

    def __call__(self, texts):
        rows = torch.zeros(len(texts), 512)
        for i, t in enumerate(texts):
            rows[i, self.axes.setdefault(t, len(self.axes))] = 1.0
        return rows


class Scripted:
    """Expert actions for each household's current primitive; values prefer one text; the
    LLM proposes a fixed next skill and names chains from a table."""

    def __init__(self, first: str, proposals: dict, names: dict, act_expertly=True):
        self.embed = OneHotEmbedder()
        self.first, self.proposals, self.names = first, proposals, names
        # True, False, or the annotations the expert is allowed to carry out
        self.act_expertly = act_expertly
        self.boss: Bootstrapper | None = None
        self.propose_calls, self.summarize_calls = [], []

    def values(self, obs, language):
        target = self.embed([self.first])[0]
        return (language @ target).float() + 0.0

    def policy_logits(self, obs, language):
        world = self.boss.env.world
        logits = torch.full((world.num_envs, NUM_ACTIONS), -10.0)
        for env in range(world.num_envs):
            action = ROTATE_LEFT
            skill = self.boss._pending[env]
            index = int(self.boss._prims_done[env])
            allowed = (self.act_expertly if isinstance(self.act_expertly, bool)
                       else skill is not None and skill.annotations[index] in self.act_expertly)
            if allowed and skill is not None:
                primitive = skill.primitives[index]
                try:
                    action = Expert(world.plans[env]).act(HouseState.of(world, env), primitive)
                except SkillInfeasible:
                    pass
            logits[env, action] = 10.0
        return logits

    def propose(self, texts, chain):
        self.propose_calls.append(list(chain))
        probs = np.array([float(t == self.proposals[chain[-1]]) for t in texts])
        return probs, {"operation": "propose", "chain": list(chain)}

    def summarize(self, chain):
        self.summarize_calls.append(list(chain))
        return self.names[tuple(chain)], {"operation": "summarize", "chain": list(chain)}


def bootstrapper(script: Scripted, library=None, num_envs=1, **config):
    config = BootstrapConfig(**{"floorplan": "unseen-0", "epsilon": 0.0, **config})
    env = scene_of(config.floorplan).skill_env(config.floorplan, num_envs,
                                              config.max_steps_per_primitive)
    boss = Bootstrapper(config, env, library or SkillLibrary.initial(config.floorplan),
                        script.policy_logits, script.values, script.embed, script.propose,
                        script.summarize)
    script.boss = boss
    return boss


def run_episodes(boss: Bootstrapper, n: int, max_steps: int = 2000) -> list[Episode]:
    done = []
    for _ in range(max_steps):
        done += boss.step()
        if len(done) >= n:
            return done
    raise AssertionError("episodes did not finish")


# --- the IQL learner's inputs ---

TINY = NetworkConfig(**TINY_NETWORK)


def household_batch(n=16, history=1, seed=0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)

    def obs():
        view = torch.zeros(n, history, 7, 7, 10, dtype=torch.uint8)
        view[..., 0] = torch.randint(0, 8, (n, history, 7, 7), generator=g, dtype=torch.uint8)
        view[..., 2] = torch.randint(0, 5, (n, history, 7, 7), generator=g, dtype=torch.uint8)
        return {"view": view,
                "held": torch.randint(0, 5, (n, history, 2), generator=g, dtype=torch.uint8),
                "direction": torch.randint(0, 4, (n, history), generator=g),
                "language": torch.randn(n, 384, generator=g)}

    mask = torch.rand(n, NUM_ACTIONS, generator=g) < 0.05
    mask[:, :3] = True
    action = torch.multinomial(mask.float(), 1, generator=g).squeeze(-1)
    done = torch.rand(n, 1, generator=g) < 0.2
    return TensorDict({**obs(), "action_mask": mask, "action": action,
                       "next": {**obs(), "reward": done.float(), "done": done,
                                "terminated": done}}, batch_size=[n])


# --- a scripted language model ---

class ScriptedLLM:
    """Returns scripted samples in turn; scores by a fixed table."""

    name = "scripted"

    def __init__(self, samples=(), scores=None, fail=False):
        self.samples = list(samples)
        self.scores = scores or {}
        self.fail = fail
        self.sample_calls = 0
        self.score_calls = 0

    def sample(self, prompt, max_tokens, temperature, seed=0):
        if self.fail:
            raise BackendError("server down")
        self.sample_calls += 1
        text, p = self.samples[(self.sample_calls - 1) % len(self.samples)]
        return Sample(text, [__import__("math").log(p)] * 3)

    def score(self, prompt, continuations):
        self.score_calls += 1
        table = self.scores(prompt) if callable(self.scores) else self.scores
        return [(table.get(c.strip(), -10.0), 4) for c in continuations]


class ExactMatchEmbedder:
    """Embeds by word overlap (a hashed bag of words): enough to check matching without the
    sentence model."""

    def embed(self, texts):
        import zlib

        rows = []
        for t in texts:
            v = torch.full((512,), 1e-6)
            for w in t.lower().replace(".", "").split():
                if ":" not in w:
                    v[zlib.crc32(w.encode()) % 512] = 1.0
            rows.append(v / v.norm())
        return torch.stack(rows)


# --- a learner's settings ---

TEST_REPLAY_ROWS = 4096
"""The tests' replay capacity: every checkpoint's replay dump writes the whole capacity (272
MiB at the default 200,000 household rows), which would fill the disk over a test run."""

TEST_LEARNER = LearnerSettings(
    updates_per_episode=15, warmup_episodes=0, mode="sync", samples_per_insert=None,
    rate_tolerance_updates=30.0, imitate="all", advantage_steps=1, seed=0, num_threads=1,
    num_learners=1, device="cpu", replay_capacity_rows=TEST_REPLAY_ROWS)
"""A lone sync learner on one CPU thread that trains from its first episode."""


def learner_settings(**changes) -> LearnerSettings:
    """:data:`TEST_LEARNER` with ``changes`` (``updates_per_episode=3``, ...)."""
    return dataclasses.replace(TEST_LEARNER, **changes)


# --- fault-injection runs ---

def run_flags(checkpoint_every_s: int) -> list[str]:
    return ["--num-workers", "2", "--envs-per-worker", "2", "--updates-per-episode", "2",
            "--warmup-episodes", "0", "--max-steps-per-primitive", "20", "--frame-every", "0",
            "--next-skill", "random", "--no-llm", "--checkpoint-every-s",
            str(checkpoint_every_s), "--episodes-per-file", "4",
            "--replay-capacity-rows", str(TEST_REPLAY_ROWS)]


FAST_RUN = run_flags(checkpoint_every_s=3)

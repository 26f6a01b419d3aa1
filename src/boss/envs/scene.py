"""One interface per simulator: :class:`Scene`, and the registry that finds a scene.

Everything outside ``boss/envs`` that depends on a simulator (the BOSS loop, zero-shot and
skill evaluation, the episode logs, the planners, the CLI) asks a :class:`Scene` instead of
branching on a scene's name. A scene package implements the interface once, in its
``plugin.py``, and is listed in :data:`SCENES` by an import path, so that the registry imports
no simulator until one is used (a MuJoCo kitchen is not loaded to parse a household's command).

A *layout* is where a scene is practised and evaluated: a household floorplan id
(``unseen-0``), or the kitchen's one held-out table (``jaco``). :func:`scene_of` finds the
scene that owns a layout.

A third simulator adds ``boss/envs/<name>/plugin.py`` (a ``SCENE`` implementing
:class:`Scene`) and one line in :data:`SCENES`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib
import json
from collections.abc import Hashable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np
    import torch
    from torch import nn

    from boss.config import NetworkConfig, ObservationConfig
    from boss.envs.actions import ActionSpace
    from boss.envs.skill_env import SkillEnv

# scene name -> "module:attribute" of its Scene
SCENES: dict[str, str] = {
    "household": "boss.envs.household.plugin:SCENE",
    "jaco": "boss.envs.jaco.plugin:SCENE",
}


@dataclass(frozen=True)
class ObsField:
    """One observation key as the episode logs store it."""

    dtype: type  # the numpy dtype the simulator gives it
    description: str
    scalar: bool = False  # one number per step (else an array)


@dataclass(frozen=True)
class PromptExample:
    """A solved task of a training layout, for the LLM's prompts: its primitives' annotations
    in order, and the task's name."""

    steps: tuple[str, ...]
    task: str


@dataclass(frozen=True)
class PromptContext:
    """What a scene tells the LLM about itself (proposals, summaries, SayCan, ProgPrompt).

    ``robot`` completes "I am ..." and starts "... carries out tasks" ("a household robot");
    ``setting`` qualifies steps ("household steps"). ``examples`` are solved tasks of the
    scene's training layouts, never its evaluation tasks; ``summary_examples`` are the same
    with named prefixes added (what a summary of a partial chain looks like)."""

    robot: str
    setting: str
    examples: tuple[PromptExample, ...]
    summary_examples: tuple[PromptExample, ...]


class TaskBatch(Protocol):
    """A batch of a layout's evaluation tasks, one env each, with no per-primitive limit."""

    obs: dict[str, np.ndarray]  # [B, ...] per observation key
    action_mask: np.ndarray | None  # [B, A], None where actions are continuous
    chain_pos: Sequence[int]  # primitives of each env's task completed so far

    def step(self, actions: np.ndarray, active: np.ndarray):
        """Step the ``active`` envs; the outcome has [B] ``chain_completed`` (the task) and
        ``executing_completed`` (the skill of ``set_executing``)."""

    def set_executing(self, env: int, skill: Hashable | None) -> None:
        """Detect a planner's chosen primitive in ``env`` from now on, apart from the task's
        chain, so that a planner's call ends at its own skill's detector; None stops."""

    def write_films(self, completed, name_of) -> list[Path]: ...


class SkillEvalBatch(Protocol):
    """Primitive-skill evaluation episodes posed in one batch (``boss eval-skills``): the
    expert has played what comes before each episode's skill; ``languages`` are what the
    policy is told, ``kinds`` the skill type of each episode (the report's rows, in
    ``kind_order``), ``valid`` false where the set-up failed."""

    obs: dict[str, np.ndarray]
    action_mask: np.ndarray | None
    languages: list[str]
    kinds: list[str]
    kind_order: list[str]
    valid: list[bool]
    report_fields: dict[str, Any]  # what the scene adds to the report (arrangements, ...)

    def step(self, actions: np.ndarray, active: np.ndarray): ...

    def close(self) -> None: ...


class Scene(Protocol):
    """What boss needs to know about one simulator."""

    name: str  # the registry's key
    title: str  # how logs and tables name it
    obs_keys: tuple[str, ...]  # observation keys, in the order the policy takes them
    obs_fields: dict[str, ObsField]  # per observation key
    steps_per_skill: int  # T, the default step budget of one primitive
    actions: ActionSpace
    imitate: str  # which online rows practice imitates by default (config.IMITATE_ROWS)
    advantage_steps: int  # the return steps of the actor's advantage in practice, by default
    films_tasks: bool  # whether a task batch can film its episodes (``gif_dir``)
    practice_layout: str  # where ``boss bootstrap SCENE`` practises unless told otherwise
    dataset_config: type  # the dataset generator's settings (a frozen dataclass, validate())
    # the one-paragraph help of ``boss dataset|bootstrap|report SCENE``
    command_help: dict[str, str]
    # ``boss report SCENE``'s settings where they differ from ReportConfig's defaults
    report_defaults: dict[str, Any]

    def owns(self, layout: str) -> bool:
        """Whether ``layout`` is one of this scene's (checked without loading a simulator)."""

    def layouts(self) -> tuple[str, ...]:
        """The layouts that have evaluation tasks."""

    def skill_env(self, layout: str, num_envs: int, max_steps_per_primitive: int,
                  observation: dict | None = None, seed: int = 0) -> SkillEnv:
        """The BOSS loop's batch of environments in ``layout``."""

    def initial_library(self, layout: str) -> list[tuple[str, Hashable]]:
        """(annotation, primitive) of every primitive of ``layout``'s library (those its
        evaluation tasks use, as in the paper), without building a simulator."""

    def parse_primitive(self, saved) -> Hashable:
        """A library primitive as checkpoints and episode logs hold it."""

    def task_suite(self, layout: str):
        """``layout``'s evaluation tasks (``.tasks``: instruction, primitives, skills,
        length); raises ValueError for a layout without them."""

    def task_batch(self, layout: str, tasks: Sequence, observation: dict | None, seed: int,
                   gif_dir: Path | None = None) -> TaskBatch:
        """``tasks`` posed in ``layout``, one env each; ``gif_dir`` films each task's first
        episode where the scene can render."""

    def objects(self, layout: str) -> list[str]:
        """The things at hand in ``layout`` (what a ProgPrompt program is told about)."""

    def skill_eval_batch(self, config, rng: np.random.Generator,
                         observation: dict | None) -> SkillEvalBatch:
        """Primitive-skill evaluation episodes per ``config`` (a SkillEvalConfig)."""

    def policy_network(self, network: NetworkConfig) -> nn.Module:
        """π(a|s,z) per ``network``: takes the observation keys and the language (a
        :class:`~boss.envs.actions.DeltaGripper` policy also the critic's features, ignored)
        and returns what :attr:`actions` chooses from (logits, or loc, scale and gripper
        logits)."""

    def critic_trunk(self, network: NetworkConfig) -> nn.Module:
        """The critics' shared trunk: (observation keys, language) -> features
        [B, ``output_dim``]; the learner puts the Q and V heads on it."""

    def state_features(self, obs: dict) -> torch.Tensor:
        """A fixed encoding of observations that does not depend on the skill: obs [B, K,
        ...] per observation key (K: the history) -> [B, ``state_feature_dim``] float32.
        What CIC's discriminator reads (``learner/cic.py``); ValueError in a scene that has
        none."""

    def state_feature_dim(self, observation: ObservationConfig) -> int:
        """The width of :meth:`state_features` for a policy that observes per
        ``observation``."""

    def prompt_context(self) -> PromptContext:
        """The scene's robot, setting and in-context examples for the LLM (deterministic:
        the prompts' shared prefix stays cacheable)."""

    def generating_templates(self, sentence: str) -> list[str]:
        """The scene's templates of training or prompt text (dataset annotations, library
        texts, the LLM's in-context examples) that can write ``sentence``; empty for every
        evaluation instruction (tested per scene)."""

    def generate_dataset(self, out: Path, config, overwrite: bool = False) -> dict:
        """Write the scene's language-annotated primitive-skill dataset per ``config`` (a
        :attr:`dataset_config`) into ``out``; returns its manifest."""

    def dataset_rows(self, manifest: dict) -> list[str]:
        """The scene's own lines of a dataset summary (per skill type)."""

    def suite_text(self, layout: str | None) -> str:
        """The evaluation suite of ``layout`` (None: every layout) as text for ``boss tasks``."""

    def suite_dict(self, layout: str | None) -> dict:
        """The same as JSON: ``{"floorplans": [{id, rooms, skill_library, objects, tasks}]}``."""

    def layouts_text(self, show: str | None) -> str:
        """Every layout in a line each (``boss floorplans SCENE``), or ``show`` drawn."""

    def observation_config(self, manifest: dict, network: NetworkConfig) -> ObservationConfig:
        """How a policy pretrained on the dataset of ``manifest`` observes the scene (stored in
        its checkpoint); raises ValueError where ``network`` cannot read that dataset."""

    def replay(self, layout: str, start_state: dict, actions: Sequence, picture_every: int = 1
               ) -> Iterator[tuple[dict[str, np.ndarray], np.ndarray | None]]:
        """Play a logged episode again in a fresh env of ``layout``: from its ``start_state``
        (:meth:`SkillEnv.start_state`), one logged action after another. Yields (observation,
        RGB picture) before every action and once after the last; the picture is drawn every
        ``picture_every`` steps and None between (``boss episodes view`` re-renders the steps
        this way, and compares each observation with the logged one)."""

    def picture_of_step(self, step: dict) -> np.ndarray | None:
        """A picture (RGB) of a logged ``/step`` record from that record alone, or None where
        it cannot give one (for logs written before episodes logged their start state)."""


class PackagedScene:
    """The parts of a :class:`Scene` that live in modules of its package named by convention,
    loaded when first used (so that the registry stays cheap): ``dataset`` (``generate_dataset``,
    ``summary_rows``), ``prompt_examples`` (``prompt_context``), ``text_generators``
    (``generating_templates``) and :attr:`describe_module`
    (``suite_text``, ``suite_dict``, ``layouts_text``)."""

    package: str  # e.g. "boss.envs.household"
    describe_module = "describe"

    def _module(self, name: str):
        return importlib.import_module(f"{self.package}.{name}")

    def prompt_context(self) -> PromptContext:
        return self._module("prompt_examples").prompt_context()

    def generating_templates(self, sentence: str) -> list[str]:
        return self._module("text_generators").generating_templates(sentence)

    def generate_dataset(self, out: Path, config, overwrite: bool = False) -> dict:
        return self._module("dataset").generate_dataset(out, config, overwrite=overwrite)

    def dataset_rows(self, manifest: dict) -> list[str]:
        return self._module("dataset").summary_rows(manifest)

    def suite_text(self, layout: str | None) -> str:
        return self._module(self.describe_module).suite_text(layout)

    def suite_dict(self, layout: str | None) -> dict:
        return self._module(self.describe_module).suite_dict(layout)

    def layouts_text(self, show: str | None) -> str:
        return self._module(self.describe_module).layouts_text(show)

    def picture_of_step(self, step: dict) -> np.ndarray | None:
        return None  # a scene whose logged state pins its picture says how to draw it


@functools.cache
def get_scene(name: str) -> Scene:
    """The registered scene called ``name``."""
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r}; scenes: {', '.join(SCENES)}")
    module, attribute = SCENES[name].split(":")
    return getattr(importlib.import_module(module), attribute)


def scene_of(layout: str) -> Scene:
    """The scene that owns ``layout`` (a household floorplan id, ``jaco``)."""
    for name in SCENES:
        scene = get_scene(name)
        if scene.owns(layout):
            return scene
    valid = [name for scene in SCENES for name in get_scene(scene).layouts()]
    raise ValueError(f"no scene has a layout called {layout!r}; the layouts with evaluation "
                     f"tasks are {', '.join(valid)}")


def prompt_fingerprint(scene: Scene) -> str:
    """sha256 of what ``scene`` tells the LLM (robot, setting, examples): reports record it, so
    that cells prompted differently never merge into one table."""
    text = json.dumps(dataclasses.asdict(scene.prompt_context()), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def scene_names() -> tuple[str, ...]:
    return tuple(SCENES)

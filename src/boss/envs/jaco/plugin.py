"""The MuJoCo Jaco kitchen as a :class:`~boss.envs.scene.Scene`: two layouts, ``jaco`` (the
held-out table arrangement, where the paper practises and evaluates) and ``jaco-val`` (a second
held-out arrangement with the same tasks, where settings are chosen).

Nothing here imports MuJoCo at module level: the registry loads this module to ask whether a
layout is the kitchen's, and that must stay cheap.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from boss.config import PracticeBudget
from boss.envs.jaco.spec import (
    ACTIONS,
    ARRANGEMENT_OF,
    FILM_IMAGE_SIZE,
    LAYOUT,
    OBS_FIELDS,
    OBS_KEYS,
    SETUP_STEPS,
    STEPS_PER_SKILL,
    VALIDATION_LAYOUT,
    JacoDatasetConfig,
    check_layout,
)
from boss.envs.scene import PackagedScene

# CIC's discriminator needs a skill-independent encoding of the observation; the kitchen's
# has not been chosen (its camera features would want a frozen encoder)
NO_STATE_FEATURES = ("--next-skill cic is wired for the household only: the Jaco kitchen has "
                     "no skill-independent state features for CIC's discriminator")


class KitchenScene(PackagedScene):
    package = "boss.envs.jaco"
    describe_module = "suite"
    name = "jaco"
    title = "Jaco kitchen"
    obs_keys, obs_fields = OBS_KEYS, OBS_FIELDS
    steps_per_skill = STEPS_PER_SKILL
    actions = ACTIONS
    # At 10 Hz a step's advantage is ~0 for a failed grasp's actions as for a successful
    # one's (weights 0.98 vs 0.97), so imitating every online row teaches the policy its own
    # failed picks. Both rules were chosen on jaco-val (docs/results/jaco-val-*, README
    # "Choosing the practice rule"): imitate only the rows of labels that succeeded, weigh
    # them by a 15-step advantage (1.5 s, the paper's action-chunk span)
    imitate = "successful"
    advantage_steps = 15
    films_tasks = True
    practice_layout = LAYOUT
    dataset_config = JacoDatasetConfig
    command_help = {
        "dataset": "Generate the Jaco kitchen's primitive-skill dataset: the scripted expert "
                   "with teleoperation-like noise plays chains in the training table "
                   "arrangements.",
        "bootstrap": "Skill bootstrapping in the Jaco kitchen's held-out table arrangement (the "
                     "paper: 15,000 steps).",
        "report": "The paper's real-robot comparison in the Jaco kitchen: BOSS, BOSS-Rand, No "
                  "Bootstrap, ProgPrompt and the Oracle x seeds, 15,000 bootstrapping steps in "
                  "a held-out arrangement (jaco: the evaluation one; jaco-val: where settings "
                  "are chosen), the four tasks (success by task length beside the returns)."}
    report_defaults = {"out": Path("runs/report-jaco"),
                       "methods": ("no-bootstrap", "boss", "boss-rand", "progprompt", "oracle"),
                       "floorplans": (LAYOUT,),
                       "budget": PracticeBudget(num_env_steps=15_000), "episodes_per_task": 20}

    def owns(self, layout: str) -> bool:
        return layout in ARRANGEMENT_OF

    def layouts(self) -> tuple[str, ...]:
        return tuple(ARRANGEMENT_OF)

    def skill_env(self, layout: str, num_envs: int, max_steps_per_primitive: int,
                  observation: dict | None = None, seed: int = 0):
        from boss.envs.jaco.skill_env import JacoSkillEnv

        check_layout(layout)
        return JacoSkillEnv(num_envs, max_steps_per_primitive, seed, layout=layout)

    def replay(self, layout: str, start_state: dict, actions: Sequence, picture_every: int = 1):
        from boss.envs.jaco.batch import action_dict
        from boss.envs.jaco.env import JacoKitchenEnv
        from boss.envs.jaco.skill_env import camera_pair

        check_layout(layout)
        kitchen = JacoKitchenEnv(ARRANGEMENT_OF[layout])
        obs, _ = kitchen.reset(seed=start_state["seed"],
                               options={"skills": [], "arrangement": ARRANGEMENT_OF[layout]})
        try:
            for t, action in enumerate([*actions, None]):
                yield ({k: obs[k] for k in OBS_KEYS},
                       camera_pair(kitchen, start_state["image_size"])
                       if t % picture_every == 0 else None)
                if action is not None:
                    obs, _ = kitchen.move(action_dict(np.asarray(action, np.float32)))
        finally:
            kitchen.close()

    def initial_library(self, layout: str) -> list[tuple[str, Hashable]]:
        from boss.envs.jaco.tasks import skill_library

        check_layout(layout)
        return skill_library()

    def parse_primitive(self, saved) -> Hashable:
        from boss.envs.jaco.skills import JacoSkill

        return JacoSkill.parse(saved)

    def task_suite(self, layout: str):
        from boss.envs.jaco.tasks import JacoSuite

        check_layout(layout)
        return JacoSuite(layout)

    def task_batch(self, layout: str, tasks: Sequence, observation: dict | None, seed: int,
                   gif_dir: Path | None = None):
        check_layout(layout)
        return _KitchenTasks(tasks, seed, gif_dir, ARRANGEMENT_OF[layout])

    def objects(self, layout: str) -> list[str]:
        from boss.envs.jaco.suite import layout_description

        check_layout(layout)
        return [o["type"] for o in layout_description(layout)["objects"]]

    def skill_eval_batch(self, config, rng: np.random.Generator, observation: dict | None):
        return _SkillTests(config, rng)

    def policy_network(self, network):
        from boss.envs.jaco.networks import encoder
        from boss.models.networks import DeltaGripperPolicy

        if network.shared_trunk:  # its policy already reads the trunk's features beside its own
            raise ValueError("--shared-trunk is a household network; the kitchen's policy "
                             "has its own encoder")
        return DeltaGripperPolicy(encoder(network), len(self.actions.commands),
                                  len(self.obs_keys) + 1)

    def critic_trunk(self, network):
        from boss.envs.jaco.networks import encoder

        return encoder(network)

    def state_features(self, obs: dict):
        raise ValueError(NO_STATE_FEATURES)

    def state_feature_dim(self, observation) -> int:
        raise ValueError(NO_STATE_FEATURES)

    def observation_config(self, manifest: dict, network):
        from boss.config import ObservationConfig

        return ObservationConfig()  # the household's view settings; nothing to set here



class _KitchenTasks:
    """The kitchen's tasks in a held-out arrangement, one kitchen per episode; with
    ``gif_dir``, each task's first episode is filmed (front and wrist camera)."""

    action_mask = None
    FILM_EVERY = 3

    def __init__(self, tasks, seed: int, gif_dir: Path | None, arrangement: str):
        from boss.envs.jaco.batch import JacoBatch

        self.batch = JacoBatch(len(tasks), arrangement, max_steps_per_primitive=10**9)
        rng = np.random.default_rng(seed)
        for env, task in enumerate(tasks):
            self.batch.reset(env, task.skills, arrangement, seed=int(rng.integers(2**31)))
        self.obs = self.batch.obs
        self.gif_dir, self.tasks, self.t = gif_dir, tasks, 0
        firsts = {}
        for env, task in enumerate(tasks):
            firsts.setdefault(task.instruction, env)
        self.films = {env: [] for env in firsts.values()} if gif_dir else {}
        self._film(np.ones(len(tasks), bool))

    @property
    def chain_pos(self) -> list[int]:
        return [env.completed for env in self.batch.envs]

    def set_executing(self, env: int, skill) -> None:
        """Detect a planner's chosen ``skill`` in ``env`` apart from the task's chain."""
        self.batch.envs[env].set_executing(skill)

    def step(self, actions, active):
        outcome = self.batch.step(actions, active)
        self.t += 1
        if self.t % self.FILM_EVERY == 0:
            self._film(active)
        return outcome

    def _film(self, active) -> None:
        for env, frames in self.films.items():
            if active[env]:
                kitchen = self.batch.envs[env]
                frames.append(np.concatenate([kitchen.render_camera("front", FILM_IMAGE_SIZE),
                                              kitchen.render_camera("wrist", FILM_IMAGE_SIZE)],
                                             axis=1))

    def write_films(self, completed, name_of) -> list[Path]:
        """One GIF per task (its first episode), named ``name_of(instruction)`` and the
        primitives it completed."""
        from PIL import Image

        paths = []
        for env, frames in self.films.items():
            task = self.tasks[env]
            path = Path(self.gif_dir) / (f"{name_of(task.instruction)}-"
                                         f"{completed[env]}of{task.length}.gif")
            path.parent.mkdir(parents=True, exist_ok=True)
            images = [Image.fromarray(f) for f in frames]
            images[0].save(path, save_all=True, append_images=images[1:], duration=100, loop=0)
            paths.append(path)
        return paths


@dataclass
class _SkillTests:
    """Each episode poses one primitive the way the dataset does: in a training arrangement
    (``config.floorplans`` ``train``, jittered), the evaluation one (``unseen``: the layout
    ``jaco``'s) or the validation one (``validation``: ``jaco-val``'s); the expert
    first plays what comes before it (a put starts with the bowl picked up), then the policy
    gets the primitive's annotation."""

    config: object
    rng: np.random.Generator
    languages: list[str] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)
    kind_order: list[str] = field(default_factory=list)
    valid: list[bool] = field(default_factory=list)
    report_fields: dict = field(default_factory=dict)

    def __post_init__(self):
        from boss.envs.jaco import scene as S
        from boss.envs.jaco.batch import JacoBatch
        from boss.envs.jaco.skills import PRIMITIVES

        config, rng = self.config, self.rng
        held_out = {"unseen": LAYOUT, "validation": VALIDATION_LAYOUT}.get(config.floorplans)
        arrangements = ([ARRANGEMENT_OF[held_out]] if held_out
                        else [a.name for a in S.ARRANGEMENTS if not a.held_out])
        skills = [skill for skill in PRIMITIVES for _ in range(config.episodes)]
        self.batch = batch = JacoBatch(len(skills), max_steps_per_primitive=SETUP_STEPS)
        for env, skill in enumerate(skills):
            setup = [] if skill.verb == "pick" else [PRIMITIVES[0]]
            batch.reset(env, [*setup, skill], arrangements[int(rng.integers(len(arrangements)))],
                        seed=int(rng.integers(2**31)))
        self.valid = [True] * len(skills)
        self._play_setup(np.array([s.verb == "put" for s in skills]))
        max_steps = config.max_steps_per_skill or STEPS_PER_SKILL
        for env in range(len(skills)):
            batch.envs[env].max_steps_per_primitive = max_steps
            batch.envs[env].steps_on_skill = 0
        self.languages = [batch.info[env]["language"] for env in range(len(skills))]
        self.kinds = [str(s) for s in skills]
        self.kind_order = [str(s) for s in PRIMITIVES]
        self.report_fields = {"arrangements": arrangements}

    @property
    def obs(self) -> dict[str, np.ndarray]:
        return self.batch.obs

    action_mask = None

    def step(self, actions: np.ndarray, active: np.ndarray):
        return self.batch.step(actions, active)

    def close(self) -> None:
        self.batch.close()

    def _play_setup(self, setting_up: np.ndarray) -> None:
        """The expert plays each put's pick; an episode whose set-up fails is left out."""
        while setting_up.any():
            outcome = self.batch.step(self.batch.expert_actions(np.flatnonzero(setting_up)),
                                      setting_up)
            for env in np.flatnonzero(outcome.skill_completed | outcome.timed_out):
                self.valid[env] = bool(outcome.skill_completed[env])
                setting_up[env] = False


SCENE = KitchenScene()

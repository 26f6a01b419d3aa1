"""The grid household as a :class:`~boss.envs.scene.Scene`: layouts are floorplan ids
(practice and evaluation in ``unseen-*``, the dataset in ``train-*``)."""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from boss.envs.household import floorplan as F
from boss.envs.household.spec import (
    ACTIONS,
    OBS_FIELDS,
    OBS_KEYS,
    SETUP_STEPS_PER_SKILL,
    STEPS_PER_SKILL,
    DatasetConfig,
)
from boss.envs.household.tasks import library_of, suite_floorplan
from boss.envs.household.world import NUM_ACTIONS, HouseholdWorld
from boss.envs.scene import PackagedScene


class HouseholdScene(PackagedScene):
    package = "boss.envs.household"
    name = title = "household"
    obs_keys, obs_fields = OBS_KEYS, OBS_FIELDS
    steps_per_skill = STEPS_PER_SKILL
    actions = ACTIONS
    imitate = "all"  # the paper's: the household was measured with every online row
    advantage_steps = 1  # IQL's one-step advantage, the paper's
    films_tasks = False
    practice_layout = "unseen-0"
    dataset_config = DatasetConfig
    command_help = {
        "dataset": "Generate the household's language-annotated primitive-skill dataset from "
                   "the training floorplans.",
        "bootstrap": "Skill bootstrapping in an unseen household floorplan.",
        "report": "The household's methods x unseen floorplans x seeds."}
    report_defaults: dict = {}  # ReportConfig's are the household's

    def owns(self, layout: str) -> bool:
        return layout in F.floorplan_ids("all")

    def picture_of_step(self, step: dict) -> np.ndarray:
        """The step's egocentric view as the agent saw it (its logged symbolic cells and held
        object; the agent drawn on the bottom row, the default view): no map, which needs
        the episode's start (:meth:`replay`)."""
        from boss.envs.household.render import render_view

        return render_view(np.asarray(step["view"], np.uint8), np.asarray(step["held"], np.uint8),
                           tile=16)

    def replay(self, layout: str, start_state: dict, actions: Sequence, picture_every: int = 1):
        from boss.envs.household.render import render_world

        task = suite_floorplan(layout).tasks[start_state["start"]]
        world = HouseholdWorld(1, max_steps_per_skill=10**9,
                               **(start_state.get("observation") or {}))
        world.load(0, F.get_floorplan(layout), task.arrangement, task.start, skills=())
        for t, action in enumerate([*actions, None]):
            # the whole floorplan (with the agent, and what closed furniture holds) beside
            # the agent's view
            yield ({k: world.obs[k][0].copy() for k in OBS_KEYS},
                   render_world(world, 0) if t % picture_every == 0 else None)
            if action is not None:
                world.step(np.array([action]))

    def layouts(self) -> tuple[str, ...]:
        return (*F.UNSEEN_IDS, *F.VALIDATION_IDS)

    def skill_env(self, layout: str, num_envs: int, max_steps_per_primitive: int,
                  observation: dict | None = None, seed: int = 0):
        from boss.envs.household.skill_env import HouseholdSkillEnv

        return HouseholdSkillEnv(layout, num_envs, max_steps_per_primitive,
                                 **(observation or {}))

    def initial_library(self, layout: str) -> list[tuple[str, Hashable]]:
        return library_of(suite_floorplan(layout))

    def parse_primitive(self, saved) -> Hashable:
        from boss.envs.household.skills import Skill

        # checkpoints before primitives were saved as strings hold their fields
        return Skill.parse(saved) if isinstance(saved, str) else Skill(**saved)

    def task_suite(self, layout: str):
        return suite_floorplan(layout)

    def task_batch(self, layout: str, tasks: Sequence, observation: dict | None, seed: int,
                   gif_dir: Path | None = None):
        if gif_dir is not None:
            raise ValueError("--gif-dir records the Jaco kitchen's episodes only")
        plan = F.get_floorplan(layout)
        world = HouseholdWorld(len(tasks), max_steps_per_skill=10**9, **(observation or {}))
        for env, task in enumerate(tasks):
            world.load(env, plan, task.arrangement, task.start, skills=task.skills,
                       refresh=False)
        world.refresh(np.arange(len(tasks)))
        return world

    def objects(self, layout: str) -> list[str]:
        from boss.envs.household.catalog import TYPES

        plan = F.get_floorplan(layout)
        names = [r.type.name for r in plan.receptacles] + [TYPES[p.type_id].name
                                                            for p in plan.arrangement]
        return sorted(set(n.replace("_", " ").lower() for n in names))

    def skill_eval_batch(self, config, rng: np.random.Generator, observation: dict | None):
        return _SkillTests(config, rng, observation)

    def policy_network(self, network):
        from boss.envs.household.networks import HouseholdPolicy, network_kwargs

        if network.relative_positions:
            raise ValueError("--relative-positions is a kitchen network; the household's "
                             "egocentric view is already relative to the agent")
        return HouseholdPolicy(NUM_ACTIONS, own_encoder=not network.shared_trunk,
                               **network_kwargs(network))

    def critic_trunk(self, network):
        from boss.envs.household.networks import HouseholdEncoder, network_kwargs

        return HouseholdEncoder(**network_kwargs(network))

    def state_features(self, obs: dict):
        from boss.envs.household.features import state_features

        return state_features(obs)

    def state_feature_dim(self, observation) -> int:
        from boss.envs.household.features import state_feature_dim

        return state_feature_dim(observation.view_size)

    def observation_config(self, manifest: dict, network):
        from boss.config import ObservationConfig

        view_size = manifest["observation"]["view"]["shape"][0]
        if view_size != network.view_size:
            raise ValueError(f"the dataset's views are {view_size}x{view_size} but view_size "
                             f"is {network.view_size}")
        data = manifest["config"]
        # how the policy sees the world; evaluation and actors must match it
        return ObservationConfig(data["view_size"], data.get("view_centered", False),
                                 data.get("see_through_walls", False))


# --- primitive-skill evaluation --------------------------------------------------------------


@dataclass
class _Posed:
    plan: F.Floorplan
    expert: object
    chain: list
    target: int  # index in chain of the primitive under test
    valid: bool = True


class _SkillTests:
    """Each episode poses one primitive the way the dataset does: a task family is sampled in
    a floorplan of ``config.floorplans`` (a split), the scripted expert plays the primitives
    before the one under test (so a Heat starts with the object in hand, as in ALFRED), then
    the policy gets the primitive's annotation. Episodes are stratified over the seven skill
    types."""

    def __init__(self, config, rng: np.random.Generator, observation: dict | None):
        from boss.envs.household.expert import Expert
        from boss.envs.household.language import annotate
        from boss.envs.household.skills import ALFRED_NAMES, SkillKind
        from boss.envs.household.state import HouseState

        kinds = [k for k in SkillKind for _ in range(config.episodes)]
        n = len(kinds)
        # set-up may run several primitives of up to 60 expert steps each
        self.world = world = HouseholdWorld(n, max_steps_per_skill=SETUP_STEPS_PER_SKILL,
                                            **(observation or {}))
        experts: dict[str, Expert] = {}
        self.posed = [_pose(k, config.floorplans, rng, world, env, experts)
                      for env, k in enumerate(kinds)]
        world.refresh(np.arange(n))
        self._play_setup()
        self.languages = [""] * n
        for env, ep in enumerate(self.posed):
            if ep.valid:
                world.set_skills(env, [ep.chain[ep.target]])
                self.languages[env] = annotate(ep.chain[ep.target], HouseState.of(world, env),
                                               ep.expert, rng)
        world.max_steps_per_skill = config.max_steps_per_skill or STEPS_PER_SKILL
        self.kinds = [ALFRED_NAMES[k] for k in kinds]
        self.kind_order = [ALFRED_NAMES[k] for k in SkillKind]
        self.valid = [ep.valid for ep in self.posed]
        self.report_fields: dict = {}

    @property
    def obs(self) -> dict[str, np.ndarray]:
        return self.world.obs

    @property
    def action_mask(self) -> np.ndarray:
        return self.world.action_mask

    def step(self, actions: np.ndarray, active: np.ndarray):
        return self.world.step(actions, active)

    def close(self) -> None:
        pass

    def _play_setup(self) -> None:
        """The expert plays each episode's primitives before its target; a set-up that fails
        invalidates the episode."""
        from boss.envs.household.expert import SkillInfeasible
        from boss.envs.household.state import HouseState

        world, posed = self.world, self.posed
        for _ in range(SETUP_STEPS_PER_SKILL * 8):
            acting = np.array([world.chain_pos[e] < ep.target and ep.valid
                               for e, ep in enumerate(posed)])
            if not acting.any():
                return
            actions = np.zeros(len(posed), np.int64)
            for env in np.flatnonzero(acting):
                ep = posed[env]
                try:
                    actions[env] = ep.expert.act(HouseState.of(world, env),
                                                 ep.chain[world.chain_pos[env]])
                except SkillInfeasible:
                    ep.valid, acting[env] = False, False
            outcome = world.step(actions, acting)
            for env in np.flatnonzero(outcome.timed_out):
                posed[env].valid = False


def _pose(kind, split: str, rng: np.random.Generator, world, env: int, experts: dict) -> _Posed:
    from boss.envs.household.expert import Expert
    from boss.envs.household.skills import ALFRED_NAMES
    from boss.envs.household.state import HouseState
    from boss.envs.household.tasks import family_skills, random_start, sample_family_task

    plans = [F.get_floorplan(i) for i in F.floorplan_ids(split)]
    for _ in range(1000):
        plan = plans[rng.integers(len(plans))]
        arrangement = (F.sample_arrangement(plan, rng) if plan.randomize_objects
                       else plan.arrangement)
        world.load(env, plan, arrangement, random_start(plan, rng), refresh=False)
        task = sample_family_task(HouseState.of(world, env), rng)
        if task is None:
            continue
        chain = family_skills(*task)
        positions = [i for i, s in enumerate(chain) if s.kind == kind]
        if positions:
            target = positions[int(rng.integers(len(positions)))]
            world.set_skills(env, chain[:target + 1])
            return _Posed(plan, experts.setdefault(plan.id, Expert(plan)), chain, target)
    raise RuntimeError(f"could not pose a {ALFRED_NAMES[kind]} episode")  # pragma: no cover


SCENE = HouseholdScene()

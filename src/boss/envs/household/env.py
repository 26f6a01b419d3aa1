"""Gymnasium interfaces to the household: one env (``boss/Household-v0``) and a batch of them.

Observations are a dict: ``view`` (egocentric k×k×channels, uint8), ``held`` (type id + 1 and
state bits of the held object) and ``direction`` (0-3, N E S W). The skill to practise is never
in the observation: its language is in ``info["language"]``, because during bootstrapping the
agent decides which annotation to condition on. ``info["action_mask"]`` marks feasible actions.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from boss.envs.household import floorplan as F
from boss.envs.household.expert import Expert
from boss.envs.household.language import annotate
from boss.envs.household.render import render_world
from boss.envs.household.skills import Skill
from boss.envs.household.state import HouseState
from boss.envs.household.tasks import random_start, sample_primitive
from boss.envs.household.world import NUM_ACTIONS, NUM_CHANNELS, HouseholdWorld, action_name


def observation_space(view_size: int) -> spaces.Dict:
    return spaces.Dict({
        "view": spaces.Box(0, 255, (view_size, view_size, NUM_CHANNELS), np.uint8),
        "held": spaces.Box(0, 255, (2,), np.uint8),
        "direction": spaces.Discrete(4),
    })


def _as_skill(skill: Skill | str) -> Skill:
    return skill if isinstance(skill, Skill) else Skill.parse(skill)


def _check_action(action, limit: int = NUM_ACTIONS) -> int:
    if isinstance(action, np.ndarray) and action.shape == ():
        action = action.item()
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise ValueError(f"action must be an integer in [0, {limit}), got {action!r}")
    if not 0 <= action < limit:
        raise ValueError(f"action {action} is out of range [0, {limit})")
    return int(action)


def start_episode(world: HouseholdWorld, env: int, plan: F.Floorplan,
                  rng: np.random.Generator, randomize_objects: bool | None = None,
                  skills: Sequence[Skill] = (), agent: tuple[int, int, int] | None = None,
                  refresh: bool = True) -> list[Skill]:
    """Load a fresh episode into ``env``: arrangement, pose, and the chain of skills to reward
    (one random achievable primitive if none is given). Returns the chain."""
    randomize = plan.randomize_objects if randomize_objects is None else randomize_objects
    arrangement = F.sample_arrangement(plan, rng) if randomize else plan.arrangement
    world.load(env, plan, arrangement, agent or random_start(plan, rng), skills, refresh)
    if skills:
        return list(skills)
    skill = sample_primitive(HouseState.of(world, env), rng)
    if skill is None:  # pragma: no cover - every floorplan has something to pick up
        raise RuntimeError(f"{plan.id}: no skill can be practised here")
    world.set_skills(env, [skill])
    return [skill]


class HouseholdEnv(gym.Env):
    """One household. ``reset(options=...)`` takes ``skills`` (a chain of :class:`Skill` or
    their strings, default: one random primitive), ``agent`` ``(x, y, facing)`` and ``language``
    (what ``info["language"]`` reports, e.g. an evaluation instruction)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, floorplan: str = "train-0", view_size: int = 7,
                 max_steps_per_skill: int = 40, randomize_objects: bool | None = None,
                 terminate_on_chain_end: bool = True, render_mode: str | None = None,
                 view_centered: bool = False, see_through_walls: bool = False):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.plan = F.get_floorplan(floorplan)
        self.world = HouseholdWorld(1, view_size, max_steps_per_skill, view_centered,
                                    see_through_walls)
        self.observation_space = observation_space(view_size)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.render_mode = render_mode
        self.terminate_on_chain_end = terminate_on_chain_end
        self._randomize = randomize_objects
        self._expert = Expert(self.plan)
        self._chain: list[Skill] = []
        self._language = ""
        self._fixed_language = False
        self._started = False

    # --- gymnasium API ----------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"skills", "agent", "language"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; "
                             "expected skills, agent, language")
        agent = tuple(options["agent"]) if "agent" in options else None
        skills = [_as_skill(s) for s in options.get("skills") or []]
        self._chain = start_episode(self.world, 0, self.plan, self.np_random, self._randomize,
                                    skills, agent)
        self._fixed_language = "language" in options
        self._language = options["language"] if self._fixed_language else self._describe()
        self._started = True
        return self._obs(), self._info(skill_completed=False)

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        action = _check_action(action)
        outcome = self.world.step(np.array([action]))
        completed = bool(outcome.skill_completed[0])
        if completed and not self._fixed_language:
            self._language = self._describe()
        terminated = bool(outcome.chain_completed[0]) and self.terminate_on_chain_end
        truncated = bool(outcome.timed_out[0])
        info = self._info(completed, feasible=bool(outcome.action_feasible[0]))
        return self._obs(), float(outcome.reward[0]), terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return render_world(self.world, 0)
        return None

    # --- skills and masks -------------------------------------------------------------------

    def action_mask(self) -> np.ndarray:
        """[num_actions] bool: which actions would change the world right now."""
        return self.world.action_mask[0].copy()

    def append_skill(self, skill: Skill | str, language: str | None = None) -> None:
        """Extend the chain being rewarded (how bootstrapping chains an LLM's next skill)."""
        skill = _as_skill(skill)
        starts_now = self.world.chain_pos[0] == len(self._chain)
        self._chain.append(skill)
        self.world.append_skill(0, skill)
        if language is not None:
            self._language, self._fixed_language = language, True
        elif starts_now and not self._fixed_language:
            self._language = self._describe()

    @property
    def skills(self) -> list[Skill]:
        return list(self._chain)

    @property
    def skills_completed(self) -> int:
        return int(self.world.chain_pos[0])

    def expert_action(self) -> int:
        """What the scripted expert would do now (for tests and demonstrations only)."""
        if self.skills_completed >= len(self._chain):
            raise RuntimeError("the chain is complete; append a skill or reset")
        return self._expert.act(self._state(), self._chain[self.skills_completed])

    # --- helpers ----------------------------------------------------------------------------

    def _state(self) -> HouseState:
        return HouseState.of(self.world, 0)

    def _describe(self) -> str:
        done = self.skills_completed
        if done >= len(self._chain):
            return ""
        return annotate(self._chain[done], self._state(), self._expert, self.np_random)

    def _obs(self) -> dict[str, np.ndarray]:
        return {"view": self.world.obs["view"][0].copy(), "held": self.world.obs["held"][0].copy(),
                "direction": int(self.world.obs["direction"][0])}

    def _info(self, skill_completed: bool, feasible: bool = True) -> dict:
        done = self.skills_completed
        return {
            "language": self._language,
            "action_mask": self.action_mask(),
            "skill": str(self._chain[done]) if done < len(self._chain) else None,
            "skill_completed": skill_completed,
            "skills_completed": done,
            "chain_length": len(self._chain),
            "success": done >= len(self._chain),
            "action_feasible": feasible,
            "floorplan": self.plan.id,
        }

    @staticmethod
    def action_name(action: int) -> str:
        return action_name(action)


class HouseholdVectorEnv(gym.vector.VectorEnv):
    """Many households stepped together by one vectorised world (``gymnasium.make_vec``).

    Each sub-env practises random primitive skills in its floorplan (``floorplans`` are cycled
    over the sub-envs; ``floorplan`` names a single one, as for :class:`HouseholdEnv`; the
    default is all training floorplans). Finished sub-envs reset on the next step (gymnasium's
    NEXT_STEP autoreset): that step's action for them is ignored and they return a first
    observation. Sub-envs practise one primitive each, so a chain always ends the episode.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 8, floorplans: Sequence[str] | str | None = None,
                 view_size: int = 7, max_steps_per_skill: int = 40,
                 randomize_objects: bool | None = None, floorplan: str | None = None,
                 terminate_on_chain_end: bool = True, render_mode: str | None = None,
                 view_centered: bool = False, see_through_walls: bool = False):
        if not terminate_on_chain_end:
            raise ValueError("HouseholdVectorEnv always ends an episode with its skill; use "
                             "HouseholdEnv (or the world directly) to grow chains")
        if render_mode is not None:
            raise ValueError("HouseholdVectorEnv does not render; render a HouseholdEnv")
        if floorplan is not None and floorplans is not None:
            raise ValueError("pass floorplan or floorplans, not both")
        if floorplan is not None:
            floorplans = [floorplan]
        elif floorplans is None:
            floorplans = F.floorplan_ids("train")
        elif isinstance(floorplans, str):
            floorplans = [floorplans]
        self.num_envs = num_envs
        self.plans = [F.get_floorplan(floorplans[i % len(floorplans)]) for i in range(num_envs)]
        self.world = HouseholdWorld(num_envs, view_size, max_steps_per_skill, view_centered,
                                    see_through_walls)
        self._experts = {p.id: Expert(p) for p in self.plans}
        self._randomize = randomize_objects
        self.single_observation_space = observation_space(view_size)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space,
                                                              num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._rngs: list[np.random.Generator] = []
        self._chains: list[list[Skill]] = [[] for _ in range(num_envs)]
        self._language = np.array([""] * num_envs, dtype=object)
        self._needs_reset = np.zeros(num_envs, bool)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:
            raise ValueError("HouseholdVectorEnv.reset takes no options")
        seeds = np.random.SeedSequence(seed).spawn(self.num_envs)
        self._rngs = [np.random.default_rng(s) for s in seeds]
        for env in range(self.num_envs):
            self._start(env)
        self._needs_reset[:] = False
        return self._obs(), self._infos()

    def step(self, actions):
        if not self._rngs:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"expected {self.num_envs} integer actions, got {actions!r}")
        resetting = np.flatnonzero(self._needs_reset)
        for env in resetting:
            self._start(int(env), refresh=False)
        acting = ~self._needs_reset
        outcome = self.world.step(actions, acting)
        for env in np.flatnonzero(outcome.skill_completed & ~outcome.chain_completed):
            self._language[env] = self._describe(int(env))
        terminated, truncated = outcome.chain_completed, outcome.timed_out
        self._needs_reset = terminated | truncated
        return self._obs(), outcome.reward, terminated, truncated, self._infos()

    def _start(self, env: int, refresh: bool = True) -> None:
        # without refresh, the step that follows recomputes every env's observation anyway
        self._chains[env] = start_episode(self.world, env, self.plans[env], self._rngs[env],
                                          self._randomize, refresh=refresh)
        self._language[env] = self._describe(env)

    def _describe(self, env: int) -> str:
        skill = self._chains[env][self.world.chain_pos[env]]
        plan = self.plans[env]
        return annotate(skill, HouseState.of(self.world, env), self._experts[plan.id],
                        self._rngs[env])

    def _obs(self) -> dict[str, np.ndarray]:
        return {k: v.copy() for k, v in self.world.obs.items()}

    def _infos(self) -> dict:
        return {"action_mask": self.world.action_mask.copy(),
                "language": self._language.copy()}

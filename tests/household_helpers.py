"""Small scripted scenes in unseen-0's kitchen and bedroom, shared by the household tests.

Useful poses in unseen-0 (x, y, facing N=0 E=1 S=2 W=3):
(2, 2, N) faces the counter at (2, 1); (3, 2, N) the counter at (3, 1); (4, 2, N) the sink;
(2, 3, W) the microwave; (1, 2, N) the fridge; (2, 4, W) the cabinet; (2, 9, W) a lamp.
"""

from __future__ import annotations

import numpy as np

from boss.envs.household import floorplan as F
from boss.envs.household.skills import Skill
from boss.envs.household.world import NAV_ACTIONS, HouseholdWorld, action_id

PLAN_ID = "unseen-0"


def placements(plan: F.Floorplan, items: list[tuple[str, int, int]]) -> list[F.Placement]:
    at = {(r.x, r.y): i for i, r in enumerate(plan.receptacles)}
    from boss.envs.household.catalog import type_id
    return [F.Placement(type_id(name), at[(x, y)]) for name, x, y in items]


def scene(items, agent=(2, 2, 0), skills=(), num_envs=1) -> HouseholdWorld:
    plan = F.get_floorplan(PLAN_ID)
    world = HouseholdWorld(num_envs)
    for env in range(num_envs):
        world.load(env, plan, placements(plan, items), agent, list(skills))
    return world


def action(name: str) -> int:
    if name in NAV_ACTIONS:
        return NAV_ACTIONS.index(name)
    verb, _, target = name.partition(" ")
    return action_id(verb, target)


def act(world: HouseholdWorld, *names: str, feasible: bool = True) -> list[float]:
    """Take the named actions in env 0; returns the reward of each step."""
    rewards = []
    for name in names:
        a = action(name)
        assert bool(world.action_mask[0, a]) == feasible, f"{name!r} feasible != {feasible}"
        outcome = world.step(np.array([a]))
        rewards.append(float(outcome.reward[0]))
    return rewards


def skill(text: str) -> Skill:
    return Skill.parse(text)

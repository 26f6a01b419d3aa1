"""The grid household: BOSS's stand-in for ALFRED (see ``env.py`` for the gymnasium interface).

Layers, bottom up: ``catalog`` (types and properties), ``floorplan`` (layouts and arrangements),
``skills`` (primitive skills and their detectors), ``world`` (the vectorised dynamics),
``expert``/``language``/``tasks`` (demonstrations, annotations, evaluation suite), ``env``.
"""

from boss.envs.household.env import HouseholdEnv, HouseholdVectorEnv
from boss.envs.household.floorplan import Floorplan, floorplan_ids, get_floorplan
from boss.envs.household.skills import Skill, SkillKind
from boss.envs.household.tasks import evaluation_suite, suite_floorplan
from boss.envs.household.world import NUM_ACTIONS, HouseholdWorld, action_id, action_name

__all__ = [
    "NUM_ACTIONS", "Floorplan", "HouseholdEnv", "HouseholdVectorEnv", "HouseholdWorld", "Skill",
    "SkillKind", "action_id", "action_name", "evaluation_suite", "floorplan_ids",
    "get_floorplan", "suite_floorplan",
]

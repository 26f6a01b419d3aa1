"""Simulators boss practises in. Importing :mod:`boss` registers their gymnasium ids."""

import gymnasium as gym

HOUSEHOLD_ID = "boss/Household-v0"


def register_envs() -> None:
    if HOUSEHOLD_ID in gym.registry:
        return
    gym.register(
        id=HOUSEHOLD_ID,
        entry_point="boss.envs.household.env:HouseholdEnv",
        vector_entry_point="boss.envs.household.env:HouseholdVectorEnv",
        disable_env_checker=False,
    )

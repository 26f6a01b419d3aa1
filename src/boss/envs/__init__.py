"""Simulators boss practises in. Importing :mod:`boss` registers their gymnasium ids."""

import gymnasium as gym

HOUSEHOLD_ID = "boss/Household-v0"
JACO_KITCHEN_ID = "boss/JacoKitchen-v0"


def register_envs() -> None:
    if HOUSEHOLD_ID not in gym.registry:
        gym.register(
            id=HOUSEHOLD_ID,
            entry_point="boss.envs.household.env:HouseholdEnv",
            vector_entry_point="boss.envs.household.env:HouseholdVectorEnv",
            disable_env_checker=False,
        )
    if JACO_KITCHEN_ID not in gym.registry:
        gym.register(id=JACO_KITCHEN_ID, entry_point="boss.envs.jaco.env:JacoKitchenEnv",
                     disable_env_checker=False)

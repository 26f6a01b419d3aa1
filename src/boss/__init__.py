"""boss: BOSS (Bootstrap Your Own Skills) as a distributed actor-learner system."""

from boss.envs import register_envs

__version__ = "0.1.0"

register_envs()

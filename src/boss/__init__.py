"""boss: BOSS (Bootstrap Your Own Skills) as a distributed actor-learner system."""

import os

# MuJoCo picks its off-screen GL backend when it is first imported, and torchrl imports it:
# EGL (no display needed) must be chosen before anything imports torchrl
os.environ.setdefault("MUJOCO_GL", "egl")

from boss.envs import register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()

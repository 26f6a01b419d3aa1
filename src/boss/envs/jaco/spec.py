"""The Jaco kitchen's facts that need no simulator (nothing here imports MuJoCo): its one
layout, observation keys, action space and step budgets. The scene's modules import these from
here, and ``plugin.py`` (the top of the package) collects them into the
:class:`~boss.envs.scene.Scene`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from boss.envs.actions import DeltaGripper
from boss.envs.scene import ObsField

LAYOUT = "jaco"  # the scene id the loop, the report and the CLI use for the kitchen
# a second held-out arrangement with the same tasks, where settings are chosen, so that the
# evaluation arrangement is used only for the final report
VALIDATION_LAYOUT = "jaco-val"
ARRANGEMENT_OF = {LAYOUT: "eval", VALIDATION_LAYOUT: "val"}  # layout -> table arrangement
OBS_FIELDS = {
    "ee": ObsField(np.float32, "pinch point position (m), velocity (m/s), gripper command "
                   "one-hot (open, stay, close)"),
    "objects": ObsField(np.float32, "bowl position (m), uprightness, velocity (m/s); plate, "
                        "sink, rack positions (m)"),
    # what the hand's encoders sense, not whether it holds the bowl: a closing hand stops
    # short of fully closed where the bowl's rim is between its fingers (the success
    # detectors' contact test stays out of the observation)
    "fingers": ObsField(np.float32, "finger joint angles (rad) and velocities (rad/s)")}
OBS_KEYS = tuple(OBS_FIELDS)
ACTIONS = DeltaGripper("2 cm")
STEPS_PER_SKILL = 100  # the expert takes 35-45 steps at 10 Hz
SETUP_STEPS = 150  # the expert's budget for a put's pick before a skill test
FILM_IMAGE_SIZE = 112


def check_layout(layout: str | None) -> None:
    """Refuse a layout that is not one of the kitchen's (None: every layout)."""
    if layout is not None and layout not in ARRANGEMENT_OF:
        raise ValueError(f"the Jaco kitchen's layouts are {LAYOUT!r} (the evaluation "
                         f"arrangement) and {VALIDATION_LAYOUT!r} (the validation one); got "
                         f"{layout!r}")


@dataclass(frozen=True)
class JacoDatasetConfig:
    """How to generate the Jaco kitchen's dataset: play-style chains of primitive skills by the
    scripted expert with teleoperation-like noise, in the training table arrangements."""

    num_trajectories: int = 6_000
    """Primitive-skill trajectories to write (the paper collected 6k by teleoperation)."""
    seed: int = 0
    """Seed for arrangements, jitter, chains, annotations and noise."""
    noise_levels: tuple[float, ...] = (0.1, 0.2, 0.3)
    """Std of the Gaussian jitter on the expert's displacement (in units of the 2 cm step); each
    chain draws one."""
    pause_prob: float = 0.05
    """Chance that a step of the expert does not move (a teleoperator's hesitation)."""
    max_chain_skills: int = 6
    """Primitives per play chain (pick, put somewhere, pick, ...); a failure ends the chain."""
    max_steps_per_skill: int = 100
    """A primitive that takes longer is cut off and stored as a failure."""
    jitter_m: float = 0.02
    """Every object's and fixture's table position moves by up to this much in x and in y
    (uniform, drawn per chain, again while footprints overlap) from its training
    arrangement's."""

    def validate(self) -> None:
        if not 0.0 <= self.jitter_m <= 0.08:
            raise ValueError(f"jitter_m must be in [0, 0.08] (m), got {self.jitter_m}")
        if self.num_trajectories < 1:
            raise ValueError(f"num_trajectories must be at least 1, got {self.num_trajectories}")
        if not self.noise_levels or any(not 0.0 <= n <= 1.0 for n in self.noise_levels):
            raise ValueError(f"noise_levels must be in [0, 1], got {self.noise_levels}")
        if not 0.0 <= self.pause_prob < 1.0:
            raise ValueError(f"pause_prob must be in [0, 1), got {self.pause_prob}")
        if self.max_chain_skills < 1 or self.max_steps_per_skill < 1:
            raise ValueError("max_chain_skills and max_steps_per_skill must be positive")

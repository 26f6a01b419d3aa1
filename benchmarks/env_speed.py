"""Simulator speed: the household against MiniGrid, the Jaco kitchen against its raw physics;
measured in the same run on the same machine.

Prints one JSON object:
  household_steps_per_s          one boss/Household-v0 env through gymnasium.make
  household_batched_steps_per_s  HouseholdVectorEnv stepping NUM_ENVS households at once, one
                                 process (so: per core); includes its autoresets
  minigrid_steps_per_s           MiniGrid BabyAI-GoToObj-v0 through gymnasium.make
  jaco_steps_per_s               boss/JacoKitchen-v0 (low-dimensional observations): the
                                 end-effector controller, the detectors, the observation
  raw_mujoco_steps_per_s         the same model's physics alone: the 20 mj_step calls of one
                                 10 Hz control step, no controller (goal: jaco >= 50 % of it)
  jaco_image_steps_per_s         the kitchen with both 128x128 cameras rendered each step
  jaco_image_feature_steps_per_s the same, each frame also encoded by the frozen
                                 EfficientNet-lite0 (one torch thread; goal >= 25)
All take uniformly random actions and reset when an episode ends. The three are measured
in interleaved rounds and each figure is the median over rounds, so that a burst of load on the
machine hits all of them alike.
Usage: python benchmarks/env_speed.py [--rounds R] [--seconds-per-round S] [--num-envs N]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import gymnasium as gym
import numpy as np

import boss  # noqa: F401  (registers boss/Household-v0 and boss/JacoKitchen-v0)


def steps_per_second(step, seconds: float) -> float:
    done, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        done += step(20)
    return done / (time.perf_counter() - start)


def single_env_stepper(env_id: str, seed: int = 0, **kwargs):
    env = gym.make(env_id, **kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    n = env.action_space.n

    rng = np.random.default_rng(seed)

    def step(count: int) -> int:
        for a in rng.integers(n, size=count).tolist():
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return count

    return step


def jaco_stepper(seed: int = 0, **kwargs):
    env = gym.make("boss/JacoKitchen-v0", **kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(500)]

    def step(count: int) -> int:
        for i in range(count):
            _, _, terminated, truncated, _ = env.step(actions[i % len(actions)])
            if terminated or truncated:
                env.reset()
        return count

    return step


def raw_mujoco_stepper():
    import mujoco

    from boss.envs.jaco.scene import arrangement
    from boss.envs.jaco.world import SUBSTEPS, JacoWorld

    world = JacoWorld()
    kitchen = arrangement("train-0")
    world.reset(kitchen)
    steps = 0

    def step(count: int) -> int:  # reset as often as the env's episodes end (80 steps)
        nonlocal steps
        for _ in range(count):
            for _ in range(SUBSTEPS):
                mujoco.mj_step(world.model, world.data)
            steps += 1
            if steps % 80 == 0:
                world.reset(kitchen)
        return count

    return step


def batched_stepper(num_envs: int, seed: int = 0):
    envs = gym.make_vec("boss/Household-v0", num_envs=num_envs,
                        vectorization_mode="vector_entry_point")
    envs.reset(seed=seed)
    n = envs.single_action_space.n
    rng = np.random.default_rng(seed)

    def step(count: int) -> int:
        batches = max(1, count // num_envs)
        for _ in range(batches):
            envs.step(rng.integers(n, size=num_envs))
        return batches * num_envs

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds-per-round", type=float, default=1.6)
    parser.add_argument("--num-envs", type=int, default=1024)
    args = parser.parse_args()
    started = time.perf_counter()

    import minigrid  # noqa: F401  (registers the MiniGrid and BabyAI ids)
    import torch

    torch.set_num_threads(1)  # per core, like every other figure here

    steppers = {
        "household_steps_per_s": single_env_stepper("boss/Household-v0"),
        "household_batched_steps_per_s": batched_stepper(args.num_envs),
        "minigrid_steps_per_s": single_env_stepper("BabyAI-GoToObj-v0"),
        "jaco_steps_per_s": jaco_stepper(),
        "raw_mujoco_steps_per_s": raw_mujoco_stepper(),
        "jaco_image_steps_per_s": jaco_stepper(cameras=("front", "wrist"), image_size=128),
        "jaco_image_feature_steps_per_s": jaco_stepper(cameras=("front", "wrist"),
                                                       image_size=128, image_features=True),
    }
    for step in steppers.values():
        step(1)  # warm-up: first floorplans, caches
    rounds = {name: [] for name in steppers}
    for _ in range(args.rounds):
        for name, step in steppers.items():
            rounds[name].append(steps_per_second(step, args.seconds_per_round))
    result = {name: round(float(np.median(values)), 1) for name, values in rounds.items()}
    result["batched_num_envs"] = args.num_envs
    result["batched_over_minigrid"] = round(
        result["household_batched_steps_per_s"] / result["minigrid_steps_per_s"], 2)
    result["single_over_minigrid"] = round(
        result["household_steps_per_s"] / result["minigrid_steps_per_s"], 2)
    result["jaco_over_raw_mujoco"] = round(
        result["jaco_steps_per_s"] / result["raw_mujoco_steps_per_s"], 2)
    result["rounds"] = {name: [round(v) for v in values] for name, values in rounds.items()}
    result["machine"] = {"python": platform.python_version(), "cpus": os.cpu_count(),
                         "processor": platform.processor() or platform.machine()}
    result["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()

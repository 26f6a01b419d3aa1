"""The kitchen's scripted expert when a put loses the bowl: it picks the bowl up again and
finishes the put, instead of aiming with the offset of a bowl lying on the table (a target
that moves with the hand), which drove the empty hand into a corner of the workspace for the
rest of the episode and filled the dataset's failed puts with that."""

import numpy as np
import pytest

from boss.envs.jaco.env import JacoKitchenEnv
from boss.envs.jaco.expert import MAX_RECOVERIES, JacoExpert
from boss.envs.jaco.skills import JacoSkill
from boss.envs.jaco.world import GRIPPER_OPEN, WORKSPACE_HIGH_M, WORKSPACE_LOW_M

PUTS = ("put bowl in sink", "put bowl in rack", "put bowl on plate")


def _in_a_corner(pinch: np.ndarray) -> bool:
    """The pinch point at the workspace's x or y limit (where the runaway hand ended)."""
    return bool(np.any(np.isclose(pinch[:2], WORKSPACE_LOW_M[:2], atol=0.01))
                or np.any(np.isclose(pinch[:2], WORKSPACE_HIGH_M[:2], atol=0.01)))


def _finish(env: JacoKitchenEnv, steps: int) -> tuple[bool, bool]:
    """The expert until the chain ends or ``steps`` pass: (chain done, the hand went to a
    corner of the workspace)."""
    corner = False
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.expert_action())
        corner |= _in_a_corner(env.world.pinch_m)
        if terminated or truncated:
            return terminated, corner
    return False, corner


@pytest.mark.parametrize("put", PUTS)
def test_a_put_that_drops_the_bowl_on_the_way_picks_it_up_again(put):
    env = JacoKitchenEnv("train-0", jitter_m=0.0, max_steps_per_primitive=300)
    env.reset(seed=0, options={"skills": ["pick bowl", put]})
    while env.completed == 0:  # the pick
        env.step(env.expert_action())
    start = env.world.pinch_m.copy()
    for _ in range(100):  # up to carrying height, then 6 cm of the way to the region
        env.step(env.expert_action())
        if np.linalg.norm(env.world.pinch_m[:2] - start[:2]) > 0.06:
            break
    assert env._expert.phase == "over"
    env.step({"delta": np.zeros(3, np.float32), "gripper": GRIPPER_OPEN})  # latched: it drops
    done, corner = _finish(env, 300)
    assert done, (put, env._expert.phase if env._expert else None, env.world.bowl_pos_m)
    assert not corner
    env.close()


def test_a_put_begun_with_the_bowl_on_the_table_waits_and_fails():
    """Nothing in the hand to put down: the put is not the pick, so the expert neither picks
    the bowl up nor chases a target with the hand (the skill env's completability and an
    open-loop program's put after a failed pick rely on it failing)."""
    env = JacoKitchenEnv("val", max_steps_per_primitive=60)
    env.reset(seed=0, options={"skills": ["put bowl on plate"]})
    start = env.world.pinch_m.copy()
    done, corner = _finish(env, 60)
    assert not done and not corner
    assert np.linalg.norm(env.world.pinch_m - start) < 0.01
    env.close()


def test_a_bowl_let_go_outside_the_region_is_picked_up_again():
    env = JacoKitchenEnv("train-0", jitter_m=0.0)
    env.reset(seed=0, options={"skills": ["put bowl on plate"]})  # the bowl 24 cm off the plate
    expert = JacoExpert(JacoSkill.parse("put bowl on plate"))
    for recoveries in range(1, MAX_RECOVERIES + 2):
        # as if it had carried the bowl here and just let go
        expert.recovering, expert.phase, expert.held_bowl = False, "retreat", True
        action = expert.act(env.world, env.contacts)
        if recoveries <= MAX_RECOVERIES:
            assert expert.recovering and expert.phase == "above"  # back over the bowl's rim
            assert action["gripper"] == GRIPPER_OPEN
        else:  # it gives up: back up with the hand open
            assert not expert.recovering and expert.phase == "retreat"
        assert expert.recoveries == min(recoveries, MAX_RECOVERIES)
    env.close()

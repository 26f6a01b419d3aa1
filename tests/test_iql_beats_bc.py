"""IQL must beat behaviour cloning where it should: on data where most demonstrations are bad.

A one-room household with an apple at one end of the counter and a tomato at the other. Every
trajectory is labelled "Pick up the apple.", but only 40 % of them do so; the rest walk to the
tomato and pick that up (reward 0, episode over). Behaviour cloning copies the majority and
fetches tomatoes; IQL's advantage weighting prefers the actions that lead to reward.
"""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from boss.config import IQLConfig, NetworkConfig
from boss.envs.household import catalog as C
from boss.envs.household import floorplan as F
from boss.envs.household.expert import Expert
from boss.envs.household.skills import Skill, SkillKind
from boss.envs.household.state import HouseState
from boss.envs.household.tasks import random_start
from boss.envs.household.world import HouseholdWorld
from learner.iql import IQLLearner

ROOM = """
map:
#########
#C.....C#
#.......#
#.......#
#########
rooms:
kitchen 3 2
objects:
apple @ countertop 1 1
tomato @ countertop 7 1
"""
APPLE = Skill(SkillKind.PICKUP, "apple")
TOMATO = Skill(SkillKind.PICKUP, "tomato")
LANGUAGE = torch.ones(384) / 384 ** 0.5
NETWORK = NetworkConfig(hidden=64, channels=8, language_hidden=8, dropout=0.0, view_size=9)
# a centred 9x9 view sees the whole room, so the only thing that tells the data's good actions
# from its bad ones is the reward, not hidden state
VIEW = dict(view_size=9, view_centered=True)


def collect(plan, num_episodes, good_fraction, rng):
    expert = Expert(plan)
    rows = []
    for _ in range(num_episodes):
        world = HouseholdWorld(1, max_steps_per_skill=30, **VIEW)
        world.load(0, plan, plan.arrangement, random_start(plan, rng), [APPLE])
        demo = APPLE if rng.random() < good_fraction else TOMATO
        for _ in range(30):
            obs = {k: world.obs[k][0].copy() for k in ("view", "held", "direction")}
            mask = world.action_mask[0].copy()
            action = expert.act(HouseState.of(world, 0), demo)
            out = world.step(np.array([action]))
            got_tomato = world.obj_type[0, world.held[0]] == C.type_id("tomato")
            done = bool(out.skill_completed[0] or got_tomato)
            rows.append((obs, mask, action, float(out.reward[0]),
                         {k: world.obs[k][0].copy() for k in obs}, done))
            if done:
                break
    def stack(i, key):
        return torch.from_numpy(np.stack([r[i][key] for r in rows]))[:, None]
    n = len(rows)
    done = torch.tensor([r[5] for r in rows])[:, None]
    return TensorDict({
        "view": stack(0, "view"), "held": stack(0, "held"), "direction": stack(0, "direction"),
        "action_mask": torch.from_numpy(np.stack([r[1] for r in rows])),
        "action": torch.tensor([r[2] for r in rows]),
        "language": LANGUAGE.expand(n, 384).clone(),
        "next": {"view": stack(4, "view"), "held": stack(4, "held"),
                 "direction": stack(4, "direction"), "language": LANGUAGE.expand(n, 384).clone(),
                 "reward": torch.tensor([r[3] for r in rows])[:, None],
                 "done": done, "terminated": done},
    }, batch_size=[n])


def train(data, beta, updates=800, seed=0):
    torch.manual_seed(seed)
    learner = IQLLearner.of("household", NETWORK, IQLConfig(beta=beta, lr=3e-3, weight_decay=0.0,
                                                      polyak=0.1))
    g = torch.Generator().manual_seed(seed)
    for _ in range(updates):
        learner.update(data[torch.randint(len(data), (64,), generator=g)])
    return learner


def success_rate(learner, plan, rng, episodes=40):
    wins = 0
    for _ in range(episodes):
        world = HouseholdWorld(1, max_steps_per_skill=20, **VIEW)
        world.load(0, plan, plan.arrangement, random_start(plan, rng), [APPLE])
        for _ in range(20):
            obs = {k: torch.from_numpy(world.obs[k][:, None]) for k in ("view", "held",
                                                                          "direction")}
            logits = learner.policy_outputs(obs["view"], obs["held"], obs["direction"],
                                           LANGUAGE[None])
            logits[~torch.from_numpy(world.action_mask)] = -float("inf")
            out = world.step(logits.argmax(-1).numpy())
            if out.skill_completed[0] or world.held[0] != F.MAX_OBJECTS:
                wins += int(out.skill_completed[0])
                break
    return wins / episodes


@pytest.mark.slow  # ~2 min of training
def test_iql_beats_behaviour_cloning_on_mostly_bad_data():
    plan = F.parse_floorplan("one-room", ROOM)
    data = collect(plan, num_episodes=160, good_fraction=0.4, rng=np.random.default_rng(0))
    bc = train(data, beta=0.0)  # β = 0: every action weighted 1, i.e. behaviour cloning
    iql = train(data, beta=IQLConfig().beta)
    bc_rate = success_rate(bc, plan, np.random.default_rng(1))
    iql_rate = success_rate(iql, plan, np.random.default_rng(1))
    assert bc_rate <= 0.5, bc_rate  # cloning the majority fetches the tomato
    assert iql_rate >= bc_rate + 0.3, (iql_rate, bc_rate)

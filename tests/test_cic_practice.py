"""CIC wired into practice (boss/cic_practice.py, the learner's CIC batches, checkpoints,
`boss bootstrap --next-skill cic`, `boss report --methods cic`): one random skill vector per
episode followed for its rollout steps, batches of online rows rewarded with the intrinsic
reward of a discriminator that trains, and a resume that continues both."""

import json
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch
from support import learner_settings
from tiny import HOUSEHOLD_PRETRAIN_UPDATES

from boss.cic_practice import CICPractice
from boss.config import BootstrapConfig, CICConfig
from boss.envs.scene import get_scene, scene_of
from boss.library import SkillLibrary

HOUSEHOLD = get_scene("household")
SMALL_CIC = CICConfig(hidden=64, skill_rollout_steps=12)  # batches of 16 rows >= k = 12


class RecordingPolicy:
    """Uniform logits; remembers the skills it was conditioned on at every step."""

    def __init__(self, num_actions):
        self.num_actions, self.skills = num_actions, []

    def __call__(self, obs, skills):
        self.skills.append(skills.clone())
        return torch.zeros(len(skills), self.num_actions)


def _practice(policy=None, num_envs=2, **config):
    loop = BootstrapConfig(**{"floorplan": "unseen-0", "next_skill": "cic", "cic": SMALL_CIC,
                              **config})
    env = scene_of(loop.floorplan).skill_env(loop.floorplan, num_envs, 40)
    policy = policy or RecordingPolicy(env.action_mask().shape[1])
    return CICPractice(loop, env, SkillLibrary.initial(loop.floorplan), policy), policy


def _episodes(practice, n):
    done = []
    while len(done) < n:
        done += practice.step()
    return done


def test_each_episode_follows_one_random_unit_skill_for_its_rollout_steps():
    practice, policy = _practice(cic=replace(SMALL_CIC, skill_rollout_steps=7))
    episodes = _episodes(practice, 4)  # two per env, finishing together
    assert [e.length for e in episodes] == [7] * 4
    skills = torch.stack([torch.from_numpy(e.skill) for e in episodes])
    assert torch.allclose(skills.norm(dim=1), torch.ones(4), atol=1e-5) and (skills >= 0).all()
    assert len({tuple(e.skill.round(5)) for e in episodes}) == 4  # a fresh z per episode
    # the policy was given each episode's z at every one of its steps
    first, second = torch.stack(policy.skills[:7]), torch.stack(policy.skills[7:14])
    assert torch.equal(first, skills[:2].expand(7, 2, -1))
    assert torch.equal(second, skills[2:].expand(7, 2, -1))
    for episode in episodes:
        (label,) = episode.labels
        assert (label.language, label.start, label.end, label.kind, label.success,
                label.reward_steps) == ("", 0, 7, "skill", False, ())
        assert episode.rewards == [0.0] * 7 and episode.chain == [] and not episode.segments
        assert len(episode.frames) == 8 and episode.start_state["start"] in range(10)
    # the same seed draws the same skills; another seed others
    again = _episodes(_practice(cic=replace(SMALL_CIC, skill_rollout_steps=7))[0], 4)
    other = _episodes(_practice(cic=replace(SMALL_CIC, skill_rollout_steps=7), seed=1)[0], 4)
    assert all(np.array_equal(a.skill, e.skill) for a, e in zip(again, episodes, strict=True))
    assert not np.array_equal(other[0].skill, episodes[0].skill)


def test_cic_practice_refuses_another_mode_and_bad_settings():
    with pytest.raises(ValueError, match="CICPractice runs --next-skill cic, not 'random'"):
        _practice(next_skill="random")
    with pytest.raises(ValueError, match="skill_rollout_steps must be at least 1, got 0"):
        _practice(cic=replace(SMALL_CIC, skill_rollout_steps=0))


def test_the_state_features_are_the_observation_alone_and_sized_by_the_view():
    from boss.config import SKILL_DIM, ObservationConfig
    from boss.models.language import EMBEDDING_DIM

    assert SKILL_DIM == EMBEDDING_DIM == CICConfig().skill_dim
    env = scene_of("unseen-0").skill_env("unseen-0", 3, 40)
    for env_index, start in enumerate((0, 4, 7)):
        env.reset(env_index, start)
    obs = {k: torch.from_numpy(np.asarray(v)).unsqueeze(1) for k, v in
           env.observations().items()}  # history 1
    features = HOUSEHOLD.state_features(obs)
    width = HOUSEHOLD.state_feature_dim(ObservationConfig(view_size=7))
    assert features.shape == (3, width) == (3, 7 * 7 * obs["view"].shape[-1] + 2 + 4)
    assert features.dtype == torch.float32 and 0 <= features.min() and features.max() <= 1
    assert not torch.equal(features[0], features[1])  # different starts look different
    # the facing is one-hot in the last four columns; with a history, the latest frame counts
    assert torch.equal(features[:, -4:].argmax(1), obs["direction"][:, 0].long())
    stacked = {k: torch.cat([torch.zeros_like(v), v], dim=1) for k, v in obs.items()}
    assert torch.equal(HOUSEHOLD.state_features(stacked), features)
    with pytest.raises(ValueError, match="household only"):
        get_scene("jaco").state_feature_dim(ObservationConfig())


def _cic_learner(checkpoint, resume_from=None, **changes):
    from learner.online import OnlineLearner

    settings = learner_settings(cic=SMALL_CIC, **{"updates_per_episode": 3, **changes})
    return OnlineLearner(checkpoint, None, SkillLibrary.initial("unseen-0"), settings,
                         resume_from=resume_from)


def _collect(online, n):
    """``n`` CIC episodes collected with the learner's own policy, with their rows."""
    from boss.bootstrap import learner_callables
    from learner.rows import episode_rows

    policy, _ = learner_callables(online.trainer.learner)
    practice, _ = _practice(policy=policy)
    episodes = _episodes(practice, n)
    for i, episode in enumerate(episodes):
        episode.episode_id = f"w0-i0-{i:05d}"
        episode.rows = episode_rows(episode, 1)
    return episodes


def _parameters(module):
    return [p.detach().clone() for p in module.parameters()]


def test_a_cic_learner_trains_iql_on_intrinsic_rewards_and_its_discriminator(
        household_checkpoint):
    online = _cic_learner(household_checkpoint)
    trainer = online.trainer
    discriminator_before = _parameters(trainer.cic.discriminator)
    policy_before = _parameters(trainer.learner.policy)
    episodes = _collect(online, 4)
    skills = {tuple(e.skill) for e in episodes}
    seen = []
    iql_update = trainer.learner.update

    def update(batch, *args, **kwargs):  # what IQL is given, checked against the objective
        keys = HOUSEHOLD.obs_keys
        expected = trainer.cic.intrinsic_reward(
            HOUSEHOLD.state_features({k: batch[k] for k in keys}),
            HOUSEHOLD.state_features({k: batch["next", k] for k in keys}))
        seen.append((batch.clone(), expected))
        return iql_update(batch, *args, **kwargs)

    trainer.learner.update = update
    for episode in episodes:
        stats = online.ingest(episode)
    assert stats["updates"] == 3 * 4 == len(seen)
    assert trainer.learner.step == HOUSEHOLD_PRETRAIN_UPDATES + 12 and trainer.cic.step == 12
    for batch, expected in seen:
        reward = batch["next", "reward"].reshape(-1)
        # the rewards are the discriminator's particle entropy, not the scene's zeros
        assert torch.allclose(reward, expected) and (reward > 0).any()
        # online rows only, each conditioned on the z it was collected with
        assert len(batch) == 16 and torch.equal(batch["language"], batch["skill"])
        assert {tuple(z.tolist()) for z in batch["skill"]} <= skills
        assert not batch["next", "terminated"].any()
    assert {"loss/cic_loss", "loss/cic_accuracy", "loss/cic_reward_mean"} <= stats.keys()
    changed = lambda before, module: any(  # noqa: E731
        not torch.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))
    assert changed(discriminator_before, trainer.cic.discriminator)
    assert changed(policy_before, trainer.learner.policy)
    assert trainer.cic.discriminator.state_net[0].out_features == 64  # the settings reached it


def test_a_cic_learner_refuses_an_episode_without_a_skill(household_checkpoint):
    from boss.episode import Episode

    online = _cic_learner(household_checkpoint)
    episode = Episode("unseen-0", [], [], [], [], [], [], episode_id="w0-i0-00000")
    with pytest.raises(ValueError, match="has no skill vector; a CIC learner stores only CIC"):
        online.ingest(episode)


def test_a_resumed_cic_learner_continues_the_discriminator_and_its_optimiser(
        household_checkpoint, tmp_path):
    from boss.checkpoint import CheckpointError, load_checkpoint
    from learner.online import OnlineLearner

    online = _cic_learner(household_checkpoint)
    episodes = _collect(online, 4)
    for episode in episodes[:2]:
        online.ingest(episode)
    path = tmp_path / "latest.pt"
    online.save(path)
    saved = load_checkpoint(path)["cic"]
    assert saved["step"] == 6 and saved["config"] == asdict(SMALL_CIC)
    at_save = _parameters(online.trainer.cic.discriminator)
    # the further episodes train the learner that saved; then a learner resumed from its
    # checkpoint (torch's generator restored to the saved state) trains on them alike: Adam's
    # moments, the replay and the generator came along
    for episode in episodes[2:]:
        online.ingest(episode)
    resumed = _cic_learner(household_checkpoint, resume_from=path)
    assert resumed.trainer.cic.step == 6
    assert all(torch.equal(a, b) for a, b in zip(
        at_save, resumed.trainer.cic.discriminator.parameters(), strict=True))
    for episode in episodes[2:]:
        resumed.ingest(episode)
    assert resumed.trainer.cic.step == online.trainer.cic.step == 12
    for a, b in zip(online.trainer.cic.discriminator.parameters(),
                    resumed.trainer.cic.discriminator.parameters(), strict=True):
        assert torch.allclose(a, b, atol=1e-6)
    # a learner that does not practise CIC does not take the checkpoint, and vice versa
    with pytest.raises(CheckpointError, match="written by a CIC run"):
        OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                      learner_settings(), resume_from=path)
    plain = OnlineLearner(household_checkpoint, None, SkillLibrary.initial("unseen-0"),
                          learner_settings())
    plain.save(tmp_path / "plain.pt")
    with pytest.raises(CheckpointError, match="holds no CIC discriminator"):
        _cic_learner(household_checkpoint, resume_from=tmp_path / "plain.pt")


def _cic_run(checkpoint, out, num_env_steps, **run):
    from actors.launch import BootstrapRunConfig, bootstrap
    from boss.config import PracticeBudget

    return bootstrap(
        BootstrapRunConfig(checkpoint=checkpoint, out=out, transport="local", no_llm=True,
                           budget=PracticeBudget(num_env_steps=num_env_steps, num_workers=1,
                                                 envs_per_worker=2, warmup_episodes=0,
                                                 learner_mode="sync"),
                           updates_per_episode=2, frame_every=0, **run),
        BootstrapConfig(next_skill="cic", cic=SMALL_CIC), progress=False)


def test_boss_bootstrap_next_skill_cic_practises_checkpoints_and_resumes(
        household_checkpoint, tmp_path):
    from boss.checkpoint import load_checkpoint
    from boss.episode_log import read_episodes
    from boss.episode_verify import verify_run

    out = tmp_path / "run"
    summary = _cic_run(household_checkpoint, out, 48)  # 2 envs x 12 steps: 4 episodes
    assert summary["status"] == "complete" and summary["llm"] is None
    assert summary["next_skill"] == "cic" and summary["episodes"] == 4
    assert summary["updates"] == 2 * 4 and summary["library_size"] == 35  # no growth
    payload = load_checkpoint(out / "checkpoints" / "latest.pt")
    assert payload["cic"]["step"] == 8 and payload["cic"]["config"] == asdict(SMALL_CIC)
    assert payload["learner"]["step"] == HOUSEHOLD_PRETRAIN_UPDATES + 8
    logged = read_episodes(out)
    assert len(logged) == 4 and all(len(e["skill"]) == 384 and e["length"] == 12
                                    for e in logged)
    assert verify_run(out)["ok"]
    assert json.loads((out / "config.json").read_text())["loop"]["cic"] == asdict(SMALL_CIC)
    # resumed to a larger budget: the discriminator continues from its checkpoint
    again = _cic_run(household_checkpoint, out, 96, resume=True)
    assert again["status"] == "complete" and again["episodes"] == 8
    resumed = load_checkpoint(out / "checkpoints" / "latest.pt")
    assert resumed["cic"]["step"] == 16 and resumed["bootstrap"]["attempt"] == 1
    assert verify_run(out)["ok"]


@pytest.mark.parametrize("change, message", [
    ({"cic": replace(SMALL_CIC, skill_dim=8)}, "--cic-skill-dim must be the policy's language "
                                               "width 384"),
    ({"cic": replace(SMALL_CIC, knn_k=17)}, "needs batches of at least that many rows; the "
                                            "checkpoint's batch_size is 16"),
    ({"floorplan": "jaco"}, "holds a household policy"),
])
def test_a_cic_run_with_settings_it_cannot_honour_is_refused_before_it_starts(
        household_checkpoint, tmp_path, change, message):
    from actors.launch import BootstrapRunConfig, bootstrap

    run = BootstrapRunConfig(checkpoint=household_checkpoint, out=tmp_path / "run",
                             transport="local", no_llm=True)
    loop = BootstrapConfig(**{"next_skill": "cic", "cic": SMALL_CIC, **change})
    with pytest.raises(ValueError, match=message):
        bootstrap(run, loop, progress=False)
    with pytest.raises(ValueError, match="--imitate all"):
        bootstrap(replace(run, imitate="successful"),
                  BootstrapConfig(next_skill="cic", cic=SMALL_CIC), progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.slow  # ~1 min: Ray's start-up, 400 steps, the zero-shot evaluation
def test_boss_report_methods_cic_writes_a_zero_shot_cell(boss, household_checkpoint, tmp_path):
    from boss.checkpoint import load_checkpoint

    out = tmp_path / "report"
    result = boss("report", "household", "--out", str(out), "--checkpoint",
                  str(household_checkpoint), "--methods", "cic", "--seeds", "0",
                  "--num-env-steps", "400", "--warmup-episodes", "0", "--num-workers", "1",
                  "--envs-per-worker", "2", "--episodes-per-task", "1",
                  "--bootstrap-reps", "200", timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    cell = json.loads((out / "cells" / "cic" / "unseen-0" / "seed-0" / "eval.json").read_text())
    assert cell["method"] == "cic" and len(cell["tasks"]) == 10
    # zero-shot like every method: the policy on the instruction's embedding, no planner
    assert cell["episodes_per_task"] == 1 and cell["planner"]["name"] == "none"
    training = cell["training"]
    # two 200-step episodes (the paper's rollout length), 15 IQL updates each
    assert training["kind"] == "bootstrap" and training["episodes"] == 2
    assert training["updates"] == 30 and training["library_size"] == 35
    assert training["verify"] == {"ok": True, "failed": []}
    payload = load_checkpoint(out / "cells" / "cic" / "unseen-0" / "seed-0" / "train"
                              / "checkpoints" / "latest.pt")
    assert payload["cic"]["step"] == 30 and payload["cic"]["config"] == asdict(CICConfig())
    plan = json.loads((out / "plan.json").read_text())
    assert plan["method_settings"]["cic"]["loop"]["next_skill"] == "cic"
    assert plan["method_settings"]["cic"]["llm"] is None
    assert "| CIC |" in (out / "table.md").read_text()

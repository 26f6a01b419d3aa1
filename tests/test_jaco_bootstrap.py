"""The BOSS loop in the Jaco kitchen: its SkillEnv, a chain practised by the expert through the
loop, the episode logs (camera frames, arm state) round trip, the online learner's rows."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from support import TEST_REPLAY_ROWS, learner_settings

from boss.bootstrap import Bootstrapper, no_llm_callables
from boss.config import BootstrapConfig
from boss.envs.jaco.tasks import PICK, TASKS, TO_RACK, TO_SINK, library_text
from boss.envs.scene import get_scene
from boss.episode import labelled_transitions
from boss.library import SkillLibrary

KITCHEN = get_scene("jaco")


def test_the_kitchen_skill_env_has_the_papers_tasks_and_primitives():
    env = KITCHEN.skill_env("jaco", 2, 100)
    texts = [text for text, _ in env.initial_library()]
    assert texts == [library_text(s) for s in (PICK, TO_SINK, TO_RACK)] + [
        "put the black bowl on the gray plate"]
    tasks = env.tasks()
    assert [len(t.primitives) for t in tasks] == [2, 2, 4, 4]
    assert tasks[0].instruction == "clean the black bowl"
    assert env.action_mask() is None
    for task in TASKS:  # the noise-free expert solves every task from the start state
        assert env.completable(0, task.skills), task.instruction
    assert not env.completable(0, (TO_SINK,))  # nothing in the hand to put down
    assert KITCHEN.parse_primitive(str(TO_RACK)) == TO_RACK
    env.reset(0, 0)
    assert env.observation(0)["ee"].shape == (9,) and env.observations()["objects"].shape == (2, 13)
    picture = env.render(0)
    assert picture.shape == (96, 192, 3) and picture.std() > 10  # front | wrist


def _expert_policy(env):
    """The scripted expert as a (loc, scale, gripper logits) policy: it reads the kitchens'
    states through ``env`` instead of the observations it is given."""

    def policy(obs, language):
        actions = env.batch.expert_actions(range(env.num_envs))
        logits = torch.full((env.num_envs, 3), -30.0)
        logits[torch.arange(env.num_envs), torch.from_numpy(actions[:, 3]).long()] = 30.0
        loc = torch.from_numpy(actions[:, :3])
        return loc, torch.full_like(loc, 1e-4), logits

    return policy


def _expert_loop(env, frame_every=0):
    library = SkillLibrary.of(env)
    pick = library_text(PICK)

    def values(obs, language):  # V prefers the pick, the only skill possible at the start
        return torch.tensor([1.0 if t == pick else 0.0 for t in library.texts])

    from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir

    table = LanguageTable(LanguageEmbedder(default_cache_dir()))
    propose, summarize = no_llm_callables()
    config = BootstrapConfig(floorplan="jaco", next_skill="random", epsilon=0.0,
                             max_steps_per_primitive=100, seed=3)
    return Bootstrapper(config, env, library, _expert_policy(env), values, table.lookup,
                        propose, summarize, frame_every=frame_every)


def _episodes(loop, n):
    done = []
    while len(done) < n:
        done += loop.step()
    return done[:n]


def test_the_loop_practises_a_chain_in_the_kitchen_and_adds_it_to_the_library(tmp_path):
    from boss.episode_log import EpisodeLogWriter, iter_logged_episodes, read_episodes

    env = KITCHEN.skill_env("jaco", 2, 100)
    loop = _expert_loop(env, frame_every=10)
    episodes = _episodes(loop, 2)
    for episode in episodes:
        assert episode.outcome == "success" and episode.episode_return == 2.0
        assert episode.chain[0] == library_text(PICK) and len(episode.chain) == 2
        assert {label.kind for label in episode.labels} == {"primitive", "concatenation"}
        assert np.asarray(episode.actions).shape == (episode.length, 4)
        assert all(mask is None for mask in episode.masks)
        assert episode.first_skill.feasible_mass > 0.99  # all the mass on the pick
    added = [s for s in loop.library.skills if s.is_composite]
    assert added and all(s.primitives[0] == PICK for s in added)

    writer = EpisodeLogWriter(tmp_path / "episodes", 0, episodes_per_file=5)
    for i, episode in enumerate(episodes):
        episode.episode_id = f"w0-i0-{i:05d}"
        writer.write(episode, episode.episode_id, {"seed": 0})
    writer.close()
    (path,) = writer.files
    rebuilt = list(iter_logged_episodes(path))
    assert [e.episode_id for e in rebuilt] == [e.episode_id for e in episodes]
    for logged, original in zip(rebuilt, episodes, strict=True):
        assert logged.added_primitives == original.added_primitives
        for label in original.labels:
            a = labelled_transitions(original, label, 7)
            b = labelled_transitions(logged, label, 7)
            assert set(a) == set(b) and "action_mask" not in a
            for key in ("ee", "objects", "fingers", "action"):
                assert torch.equal(a[key], b[key]), key
                assert a[key].dtype == b[key].dtype, key
            for key in a["next"]:
                assert torch.equal(a["next"][key], b["next"][key]), key
    records = read_episodes(tmp_path)
    assert records[0]["floorplan"] == "jaco" and records[0]["outcome"] == "success"
    from boss.episode_log import iter_messages

    frames = [m for topic, m in iter_messages(path) if topic == "/frame"]
    steps = [m for topic, m in iter_messages(path) if topic == "/step"]
    assert frames and all(f["format"] == "png" for f in frames)
    assert len(steps[0]["ee"]) == 9 and "allowed_actions" not in steps[0]
    assert steps[0]["action_name"].startswith("move (")


def test_the_online_learner_stores_and_trains_on_kitchen_episodes(jaco_checkpoint, tmp_path):
    from learner.online import OnlineLearner

    env = KITCHEN.skill_env("jaco", 1, 100)
    (episode,) = _episodes(_expert_loop(env), 1)
    online = OnlineLearner(jaco_checkpoint, None, SkillLibrary.of(env),
                           learner_settings(updates_per_episode=3))
    stats = online.ingest(episode)
    assert stats["updates"] == 3 and stats["online_transitions"] == sum(
        label.end - label.start for label in episode.labels)
    batch = online.trainer.replay.sample()
    assert batch["action"].shape[1:] == (4,) and batch["ee"].shape[1:] == (1, 9)
    library = online.library_snapshot()
    assert library.skills[-1].is_composite
    online.save(tmp_path / "ckpt.pt")
    again = OnlineLearner(jaco_checkpoint, None, SkillLibrary.of(env), learner_settings(),
                          resume_from=tmp_path / "ckpt.pt")
    assert again.library_snapshot().skills[-1].primitives == library.skills[-1].primitives
    assert len(again.trainer.replay.online) == len(online.trainer.replay.online)


def test_imitating_successful_rows_leaves_failed_labels_out_of_the_actor_loss(jaco_checkpoint):
    from learner.online import OnlineLearner

    env = KITCHEN.skill_env("jaco", 1, 100)
    (episode,) = _episodes(_expert_loop(env), 1)
    online = OnlineLearner(jaco_checkpoint, None, SkillLibrary.of(env),
                           learner_settings(updates_per_episode=0, imitate="successful"))
    online.ingest(episode)
    batch = online.trainer.replay.sample()  # 8 offline rows (always imitated), then 8 online rows
    assert (batch["label_success"] == 1).all()
    batch["label_success"][-3:] = 0.0  # as if those rows belonged to a failed attempt
    learner = online.trainer.learner
    learner._mode(training=False)  # no dropout: the same loss twice
    filtered = learner.losses(batch)["loss_actor"]
    learner.iql = replace(learner.iql, imitate="all")
    kept = batch[batch["label_success"] > 0]
    assert torch.allclose(filtered, learner.losses(kept)["loss_actor"])
    assert not torch.allclose(filtered, learner.losses(batch)["loss_actor"])
    with pytest.raises(ValueError, match="imitate must be one of all, successful"):
        OnlineLearner(jaco_checkpoint, None, SkillLibrary.of(env), learner_settings(imitate="most"))


def test_practice_with_an_n_step_advantage_stores_the_fields_and_trains(jaco_checkpoint,
                                                                        tmp_path):
    from learner.online import OnlineLearner

    env = KITCHEN.skill_env("jaco", 1, 100)
    (episode,) = _episodes(_expert_loop(env), 1)
    online = OnlineLearner(jaco_checkpoint, None, SkillLibrary.of(env),
                           learner_settings(updates_per_episode=3, advantage_steps=15))
    assert online.trainer.learner.iql.advantage_steps == 15
    assert online.ingest(episode)["updates"] == 3
    stored = online.trainer.replay.online.storage[:len(online.trainer.replay.online)]
    # the expert's chain succeeded: every row's 15-step return is discounted reward to come
    assert (stored["nstep_return"] > 0).any() and (stored["nstep_discount"] <= 1).all()
    batch = online.trainer.replay.sample()  # half offline, half online: both carry them
    assert batch["nstep", "fingers"].shape == batch["fingers"].shape
    terms = online.trainer.learner.actor_row_terms(batch)
    assert torch.isfinite(terms["advantage"]).all()
    # a run stored with the one-step advantage cannot be resumed with the n-step one
    one_step = OnlineLearner(jaco_checkpoint, None, SkillLibrary.of(env),
                             learner_settings(updates_per_episode=0))
    one_step.ingest(episode)
    one_step.save(tmp_path / "ckpt.pt")
    with pytest.raises(ValueError, match="resume it with --advantage-steps 1"):
        OnlineLearner(jaco_checkpoint, None, SkillLibrary.of(env),
                      learner_settings(advantage_steps=15), resume_from=tmp_path / "ckpt.pt")
    online.save(tmp_path / "n-step.pt")  # and the other way round
    with pytest.raises(ValueError, match="resume it with the --advantage-steps it ran with"):
        OnlineLearner(jaco_checkpoint, None, SkillLibrary.of(env), learner_settings(),
                      resume_from=tmp_path / "n-step.pt")


def test_a_replay_saved_before_label_success_existed_still_samples_and_grows(jaco_checkpoint):
    from tensordict import TensorDict

    from learner.online import OnlineLearner

    env = KITCHEN.skill_env("jaco", 1, 100)
    (episode,) = _episodes(_expert_loop(env), 1)
    replay = OnlineLearner(jaco_checkpoint, None, SkillLibrary.of(env),
                           learner_settings()).trainer.replay
    label = episode.labels[0]
    rows = TensorDict(labelled_transitions(episode, label, 0), batch_size=[label.end - label.start])
    replay.online.extend(rows.exclude("label_success"))  # what an older run stored
    assert (replay.sample()["label_success"] == 1).all()
    replay.extend_online(rows)
    assert len(replay.online) == 2 * (label.end - label.start)


@pytest.mark.slow  # like the end-to-end test below: the kitchen on Ray runs with -m slow
def test_boss_bootstrap_jaco_runs_on_ray_and_its_logs_verify(boss, jaco_checkpoint, tmp_path):
    run = tmp_path / "run"
    result = boss("bootstrap", "jaco", "--checkpoint", str(jaco_checkpoint), "--out", str(run),
                  "--num-env-steps", "160", "--num-workers", "1", "--envs-per-worker", "2",
                  "--no-llm", "--next-skill", "random", "--warmup-episodes", "0",
                  "--updates-per-episode", "2", "--max-steps-per-primitive", "20",
                  "--frame-every", "10", "--replay-capacity-rows", str(TEST_REPLAY_ROWS),
                  timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["floorplan"] == "jaco" and summary["env_steps"] >= 160
    assert summary["episodes"] >= 4 and summary["updates"] > 0
    verify = boss("episodes", "verify", str(run))
    assert verify.returncode == 0, verify.stdout + verify.stderr
    wrong = boss("bootstrap", "household", "--checkpoint", str(jaco_checkpoint), "--out",
                 str(tmp_path / "wrong"), "--num-env-steps", "10", "--no-llm",
                 "--next-skill", "random")
    assert wrong.returncode == 1
    assert "holds a jaco policy; unseen-0 needs a household one" in wrong.stderr


@pytest.mark.slow  # ~3 min beside other jobs, a third of the default suite's end-to-end time
def test_pretrain_bootstrap_eval_end_to_end_through_the_cli(boss, tmp_path):
    """The issue's tiny pipeline: dataset -> pretrain -> bootstrap (BOSS with the packaged
    LLM) -> zero-shot eval on the four tasks, with and without ProgPrompt."""
    from support import assert_no_ray_log_line
    from viewer_check import (
        assert_logs_pass_the_checker,
        assert_replay_redraws_the_logged_frames,
        assert_viewer_shows_the_run,
    )

    data, pre, run = tmp_path / "ds", tmp_path / "pre", tmp_path / "run"
    steps = [("dataset", "jaco", "--out", str(data), "--num-trajectories", "10"),
             ("pretrain", "--dataset", str(data), "--out", str(pre), "--hidden", "32",
              "--language-hidden", "8", "--num-updates", "10", "--batch-size", "16"),
             ("bootstrap", "jaco", "--checkpoint", str(pre / "checkpoints" / "latest.pt"),
              "--out", str(run), "--num-env-steps", "120", "--num-workers", "1",
              "--envs-per-worker", "2", "--warmup-episodes", "0", "--updates-per-episode", "2",
              "--max-steps-per-primitive", "15", "--llm.num-samples", "2",
              "--replay-capacity-rows", str(TEST_REPLAY_ROWS))]
    for command in steps:
        result = boss(*command, timeout=900)
        assert result.returncode == 0, (command[0], result.stderr[-2000:])
    # what the user saw of the run on Ray with the LLM: no line Ray printed on its own
    # (its logger writes to the run's ray.log; the LLM replicas' arguments are small, so
    # Ray's core no longer warns that a restart could lose them)
    assert_no_ray_log_line(result)
    assert "this run's Ray: " in (run / "ray.log").read_text()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["llm"] is not None and summary["llm_failures"] == 0
    # the kitchen's default: the policy imitates only the rows of labels that succeeded
    assert json.loads((run / "config.json").read_text())["bootstrap"]["imitate"] == "successful"
    verify = boss("episodes", "verify", str(run))
    assert verify.returncode == 0, verify.stdout + verify.stderr
    # its logs pass a strict third-party checker, and a browser shows them (the kitchen's
    # two cameras logged as /frame pictures)
    assert_logs_pass_the_checker(run)
    assert_viewer_shows_the_run(run, tmp_path / "view", boss)
    # MuJoCo replays the logged actions to the logged cameras' pictures, byte for byte
    assert_replay_redraws_the_logged_frames(run)
    checkpoint = str(run / "checkpoints" / "latest.pt")
    for planner in ("none", "progprompt"):
        result = boss("eval", "--checkpoint", checkpoint, "--floorplan", "jaco", "--planner",
                      planner, "--episodes-per-task", "1", "--max-steps-per-primitive", "5",
                      "--json", timeout=600)
        assert result.returncode == 0, result.stderr[-2000:]
        report = json.loads(result.stdout)
        assert report["floorplan"] == "jaco" and len(report["tasks"]) == 4
        assert set(report["by_length"]) == {"2", "4"}
        assert report["planner"]["name"] == planner
    assert len(report["planner"]["programs"]) == 4


@pytest.mark.slow  # ~2 min
def test_boss_report_jaco_compares_methods_with_success_by_task_length(boss, jaco_checkpoint,
                                                                        tmp_path):
    """On the validation layout, where settings are chosen."""
    out = tmp_path / "report"
    methods = {"no-bootstrap", "boss-rand", "progprompt", "oracle"}
    result = boss("report", "jaco", "--out", str(out), "--checkpoint", str(jaco_checkpoint),
                  "--floorplans", "jaco-val", "--methods", ",".join(sorted(methods)),
                  "--seeds", "0",
                  # 2 kitchens x 200 steps: each finishes an episode of 100-step primitives
                  "--num-env-steps", "400", "--warmup-episodes", "0", "--episodes-per-task",
                  "1", "--num-workers", "1", "--envs-per-worker", "2", "--bootstrap-reps",
                  "100", timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    assert set(results["methods"]) == methods
    assert results["success_columns"] == ["success-2", "success-4"]
    for method in results["methods"]:
        cell = json.loads((out / "cells" / method / "jaco-val" / "seed-0" / "eval.json")
                          .read_text())
        assert cell["floorplan"] == "jaco-val" and len(cell["tasks"]) == 4
    rand = json.loads((out / "cells" / "boss-rand" / "jaco-val" / "seed-0" / "train" /
                       "config.json").read_text())
    assert rand["loop"]["floorplan"] == "jaco-val"
    assert rand["loop"]["max_steps_per_primitive"] == 100
    plan = json.loads((out / "plan.json").read_text())
    assert plan["method_settings"]["boss-rand"]["run"]["imitate"] == "successful"
    table = (out / "table.md").read_text()
    assert "Success len 2" in table and "| ProgPrompt |" in table
    wrong = boss("report", "jaco", "--out", str(tmp_path / "w"), "--checkpoint",
                 str(jaco_checkpoint), "--floorplans", "unseen-0")
    assert wrong.returncode == 1
    assert "--floorplans unseen-0 is a layout of the household: run `boss report household`" \
        in wrong.stderr


@pytest.mark.slow  # ~4 min idle: a policy that picks the bowl needs a real (if short) pretraining
def test_a_real_kitchen_run_s_pages_show_the_cameras_and_the_llm_at_its_steps(boss, tmp_path):
    """The tiny end-to-end run's 10-update policy completes no primitive, so its kitchen
    pages may hold no LLM call. A policy pretrained on 1,500 trajectories for 6,000 updates
    picks the bowl in the validation arrangement now and then (seed 0: 4 of 12 sampled
    episodes of `eval-skills --floorplans validation`), so in 6,000 steps of practice on
    jaco-val (~37 episodes that start with the pick) BOSS asks the packaged Gemma for a next
    skill and a name; a browser must show those transcripts, and the cameras of every step
    re-rendered from the logs alone (no /frame logged). The held-out `jaco` is not used."""
    from viewer_check import assert_logs_pass_the_checker, assert_viewer_shows_the_run

    data, pre, run = tmp_path / "ds", tmp_path / "pre", tmp_path / "run"
    steps = [("dataset", "jaco", "--out", str(data), "--num-trajectories", "1500"),
             ("pretrain", "--dataset", str(data), "--out", str(pre), "--num-updates", "6000",
              "--batch-size", "256", "--checkpoint-every", "6000"),
             # no updates (warm-up never ends) and no random actions; at 1 pick in 3, 37
             # tries that all fail happen less than once in a million runs
             ("bootstrap", "jaco", "--checkpoint", str(pre / "checkpoints" / "latest.pt"),
              "--out", str(run), "--floorplan", "jaco-val", "--num-env-steps", "6000",
              "--num-workers", "1",
              "--envs-per-worker", "4", "--warmup-episodes", "1000", "--epsilon", "0",
              "--first-skill-rule", "softmax", "--first-skill-temperature", "0.1",
              "--frame-every", "0")]
    for command in steps:
        result = boss(*command, timeout=900)
        assert result.returncode == 0, (command[0], result.stderr[-2000:])
    summary = json.loads((run / "summary.json").read_text())
    assert summary["llm"] is not None and summary["llm_failures"] == 0
    assert_logs_pass_the_checker(run)
    seen = assert_viewer_shows_the_run(run, tmp_path / "view", boss, expect_llm=True)
    assert seen["llm_shown"]

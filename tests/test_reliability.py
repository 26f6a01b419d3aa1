"""Nothing lost, nothing duplicated, without Ray: episode logs hold whole episodes (an episode
logged but never stored can be rebuilt exactly), log files are never reopened, the learner's
ledger stores an episode once, a checkpoint carries the replay, ledger and RNG and survives a
crash while it is written, and `boss episodes verify` catches what it should."""

import json
import shutil

import pytest
import torch
from support import (
    HEAT_MUG,
    PICK_MUG,
    TEST_REPLAY_ROWS,
    Scripted,
    bootstrapper,
    learner_settings,
    run_episodes,
)

from boss.checkpoint import CheckpointError
from boss.episode import labelled_transitions
from boss.episode_log import (
    EpisodeLogWriter,
    episode_id,
    iter_logged_episodes,
    log_files,
    next_incarnation,
    worker_of,
)
from boss.library import SkillLibrary


@pytest.fixture(scope="module")
def episodes():
    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, {(PICK_MUG, HEAT_MUG): "Heat the mug."})
    loop = bootstrapper(script, num_envs=2)
    found = run_episodes(loop, 4)
    for i, episode in enumerate(found):
        episode.episode_id = episode_id(3, 1, i)
    return found


def _write(directory, episodes, incarnation=1, per_file=2):
    writer = EpisodeLogWriter(directory, worker_id=3, episodes_per_file=per_file,
                              incarnation=incarnation)
    for episode in episodes:
        writer.write(episode, episode.episode_id, {"seed": 0,
                                                   "policy_version": episode.policy_version,
                                                   "library_version": episode.library_version})
    writer.close()
    return writer.files


def test_a_logged_episode_rebuilds_the_rows_the_learner_stored(episodes, tmp_path):
    files = _write(tmp_path, episodes)
    assert [f.name for f in files] == ["worker03-i01-00000.mcap", "worker03-i01-00001.mcap"]
    rebuilt = [e for path in files for e in iter_logged_episodes(path)]
    assert [e.episode_id for e in rebuilt] == [e.episode_id for e in episodes]
    assert any(e.added_skill for e in episodes)
    for original, again in zip(episodes, rebuilt, strict=True):
        assert again.labels == original.labels and again.chain == original.chain
        assert again.segments == original.segments and again.added_skill == original.added_skill
        assert again.added_primitives == original.added_primitives
        assert again.values == original.values  # V(s, z) per step, when logged
        assert [t["operation"] for t in again.llm_transcripts] == [
            t["operation"] for t in original.llm_transcripts]
        for label in original.labels:
            want = labelled_transitions(original, label, 7)
            got = labelled_transitions(again, label, 7)
            assert set(want.keys()) == set(got.keys())
            for key in ("action", "action_mask", "view", "held", "direction"):
                assert torch.equal(want[key], got[key]), key
                assert want[key].dtype == got[key].dtype, key
            for key in want["next"]:
                assert torch.equal(want["next"][key], got["next"][key]), key
    assert worker_of(rebuilt[0].episode_id) == 3 and worker_of("w12-00003") == 12


def test_log_files_are_created_never_reopened(episodes, tmp_path):
    _write(tmp_path, episodes[:1], incarnation=0)
    (tmp_path / "worker03-00007.mcap").write_bytes(b"")  # a name from before incarnations
    assert next_incarnation(tmp_path, 3) == 1 and next_incarnation(tmp_path, 4) == 0
    before = (tmp_path / "worker03-i00-00000.mcap").read_bytes()
    with pytest.raises(FileExistsError):
        _write(tmp_path, episodes[:1], incarnation=0)
    assert (tmp_path / "worker03-i00-00000.mcap").read_bytes() == before
    _write(tmp_path, episodes[:1], incarnation=next_incarnation(tmp_path, 3))
    assert next_incarnation(tmp_path, 3) == 2


def _learner(checkpoint, replay_capacity_rows=TEST_REPLAY_ROWS, **kwargs):
    from learner.online import OnlineLearner

    return OnlineLearner(checkpoint, None, SkillLibrary.initial("unseen-0"),
                         learner_settings(updates_per_episode=2,
                                          replay_capacity_rows=replay_capacity_rows), **kwargs)


def test_the_ledger_stores_an_episode_once_and_a_resume_restores_replay_ledger_and_rng(
        household_checkpoint, episodes, tmp_path):
    online = _learner(household_checkpoint)
    online.ingest(episodes[0])
    stats = online.ingest(episodes[0])  # sent again (a re-send after a restart)
    assert stats["episodes"] == 1 and stats["duplicates_skipped"] == 1
    assert stats["updates"] == 2
    online.ingest(episodes[1])
    path = tmp_path / "checkpoints" / "latest.pt"
    online.save(path)
    first_replay = sorted(p.name for p in path.parent.glob("latest-replay-*"))
    assert len(first_replay) == 1
    after_save = torch.rand(4)
    again = _learner(household_checkpoint, resume_from=path)
    assert torch.equal(torch.rand(4), after_save)  # the learner's RNG continues
    assert again.attempt == 1 and again.ledger.entries() == online.ledger.entries()
    assert len(again.trainer.replay.online) == len(online.trainer.replay.online) > 0
    rows = slice(0, len(online.trainer.replay.online))
    for key in ("action", "view", "language_id"):
        assert torch.equal(again.trainer.replay.online.storage[rows][key],
                           online.trainer.replay.online.storage[rows][key])
    assert again.trainer.table.texts == online.trainer.table.texts
    assert again.ingest(episodes[1])["duplicates_skipped"] == 1  # stored before the checkpoint
    again.ingest(episodes[2])
    again.save(path)
    assert sorted(p.name for p in path.parent.glob("latest-replay-*")) != first_replay
    assert len(list(path.parent.glob("latest-replay-*"))) == 1  # the older one is removed
    assert again.steps_by_worker() == {3: sum(e.length for e in episodes[:3])}
    shutil.rmtree(next(path.parent.glob("latest-replay-*")))
    with pytest.raises(CheckpointError, match="replay"):
        _learner(household_checkpoint, resume_from=path)


def test_a_checkpoint_write_that_fails_leaves_the_previous_one_valid(
        household_checkpoint, episodes, tmp_path, monkeypatch):
    import learner.checkpoint as checkpoint_module

    online = _learner(household_checkpoint)
    online.ingest(episodes[0])
    path = tmp_path / "latest.pt"
    online.save(path)
    online.ingest(episodes[1])

    def crash(payload, stream):
        stream.write(b"half a checkpoint")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(checkpoint_module.torch, "save", crash)
    with pytest.raises(OSError, match="No space left"):
        online.save(path)
    monkeypatch.undo()
    again = _learner(household_checkpoint, resume_from=path)
    assert [k for k, _ in again.ledger.entries()] == [episodes[0].episode_id]
    assert len(again.trainer.replay.online) == sum(lab.end - lab.start
                                                   for lab in episodes[0].labels)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_a_damaged_replay_or_checkpoint_is_refused_in_one_line(household_checkpoint,
                                                               episodes, tmp_path):
    """Resuming from a checkpoint whose replay dump was cut short, or from a checkpoint cut
    short itself, names the file and what is wrong (CheckpointError: one line on the CLI)."""
    online = _learner(household_checkpoint)
    for episode in episodes[:2]:
        online.ingest(episode)
    path = tmp_path / "latest.pt"
    online.save(path)
    replay = next(p for p in tmp_path.iterdir() if p.is_dir())
    stored = max((f for f in replay.rglob("*") if f.is_file()), key=lambda f: f.stat().st_size)
    stored.write_bytes(stored.read_bytes()[:7])
    with pytest.raises(CheckpointError, match="which is corrupt") as refused:
        _learner(household_checkpoint, resume_from=path)
    assert "\n" not in str(refused.value) and str(replay) in str(refused.value)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="is corrupt or not a checkpoint"):
        _learner(household_checkpoint, resume_from=path)


def test_a_replay_dump_that_would_fill_the_disk_is_refused_before_writing(
        household_checkpoint, episodes, tmp_path, monkeypatch):
    """The dump writes through memory maps, where running out of disk is a SIGBUS that kills
    the learner's process; it is refused up front instead (ENOSPC), nothing half-written
    stays, and the checkpoint before it is still the one that loads."""
    import errno
    from collections import namedtuple

    import learner.trainer as trainer_module

    online = _learner(household_checkpoint)
    online.ingest(episodes[0])
    path = tmp_path / "latest.pt"
    online.save(path)
    online.ingest(episodes[1])
    usage = namedtuple("usage", "total used free")
    needed = online.trainer.replay.dump_bytes()
    assert needed > 0
    monkeypatch.setattr(trainer_module.shutil, "disk_usage",
                        lambda folder: usage(10**9, 10**9 - needed, needed))
    with pytest.raises(OSError) as refused:
        online.save(path)
    assert refused.value.errno == errno.ENOSPC and "does not fit" in str(refused.value)
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
    again = _learner(household_checkpoint, resume_from=path)
    assert [k for k, _ in again.ledger.entries()] == [episodes[0].episode_id]
    # the check asks for what a dump writes: the whole capacity, not the rows stored so far
    online.save(path)
    replay = next(p for p in tmp_path.iterdir() if p.is_dir())
    written = sum(f.stat().st_size for f in replay.rglob("*.memmap"))
    assert needed == written > 100 * len(online.trainer.replay.online)


def test_a_resume_with_another_replay_capacity_is_refused_in_one_line(household_checkpoint,
                                                                      episodes, tmp_path):
    """A dump loads only into a storage of its own capacity: a resume asking for another is
    refused, naming the capacity to resume with."""
    online = _learner(household_checkpoint)
    online.ingest(episodes[0])
    path = tmp_path / "latest.pt"
    online.save(path)
    with pytest.raises(CheckpointError, match=f"--replay-capacity-rows {TEST_REPLAY_ROWS}"
                       ) as refused:
        _learner(household_checkpoint, replay_capacity_rows=TEST_REPLAY_ROWS // 2,
                 resume_from=path)
    assert "\n" not in str(refused.value)


@pytest.fixture()
def verified_run(household_checkpoint, episodes, tmp_path):
    """A run directory as `boss bootstrap` leaves it: logs, checkpoint, summary."""
    online = _learner(household_checkpoint)
    _write(tmp_path / "episodes", episodes)
    for episode in episodes:
        online.ingest(episode)
    online.save(tmp_path / "checkpoints" / "latest.pt")
    stats = online.stats()
    (tmp_path / "summary.json").write_text(json.dumps({
        "status": "complete", "episodes": stats["episodes"], "updates": stats["updates"],
        "env_steps_in_finished_episodes": stats["env_steps"]}))
    return tmp_path


def test_verify_passes_a_consistent_run_and_names_what_breaks(boss, verified_run):
    ok = boss("episodes", "verify", str(verified_run), "--json")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    result = json.loads(ok.stdout)
    assert result["ok"] and result["episodes_logged"] == result["episodes_stored"] == 4
    files = log_files(verified_run)
    shutil.copy(files[0], verified_run / "episodes" / "worker03-i09-00000.mcap")
    duplicated = boss("episodes", "verify", str(verified_run))
    assert duplicated.returncode == 1
    assert "FAIL ids_unique" in duplicated.stdout and "ledger_logged" in duplicated.stderr
    (verified_run / "episodes" / "worker03-i09-00000.mcap").unlink()
    files[1].unlink()  # stored episodes whose log is gone
    missing = boss("episodes", "verify", str(verified_run))
    assert missing.returncode == 1 and "logged 0 times" in missing.stdout


def test_a_run_that_finished_no_episode_verifies_and_a_folder_that_is_no_run_does_not(
        boss, household_checkpoint, tmp_path):
    """A budget too small for any episode to end leaves a checkpoint and no log file: a run
    with 0 episodes (`boss report` tables it so), not a broken one."""
    run = tmp_path / "run"
    online = _learner(household_checkpoint)
    online.save(run / "checkpoints" / "latest.pt")
    (run / "summary.json").write_text(json.dumps({
        "status": "complete", "episodes": 0, "updates": 0,
        "env_steps_in_finished_episodes": 0, "episodes_unfinished_at_end": 8}))
    ok = boss("episodes", "verify", str(run), "--json")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    result = json.loads(ok.stdout)
    assert result["ok"] and result["episodes_logged"] == result["episodes_stored"] == 0
    (tmp_path / "empty").mkdir()
    empty = boss("episodes", "verify", str(tmp_path / "empty"))
    assert empty.returncode == 1 and "has no episode logs" in empty.stderr
    assert len(empty.stderr.strip().splitlines()) == 1


def test_a_log_file_that_is_no_mcap_is_named_and_one_cut_at_its_start_is_not(boss, verified_run):
    junk = verified_run / "episodes" / "worker07-i01-00000.mcap"
    junk.write_bytes(b"garbage" * 50)
    failed = boss("episodes", "verify", str(verified_run), "--json")
    assert failed.returncode == 1
    check = {c["name"]: c for c in json.loads(failed.stdout)["checks"]}["logs_readable"]
    assert not check["ok"] and junk.name in check["detail"]
    listed = boss("episodes", "ls", str(verified_run))
    assert listed.returncode == 1
    assert listed.stderr.strip().splitlines() == [
        f"boss: error: {junk} is not an MCAP episode log (it does not begin with MCAP's "
        "magic bytes)"]
    junk.write_bytes(b"")  # a writer killed before its first bytes reached the disk
    ok = boss("episodes", "verify", str(verified_run), "--json")
    assert ok.returncode == 0, ok.stdout
    assert json.loads(ok.stdout)["files_cut_short"] == [junk.name]


def test_verify_counts_logged_but_unstored_episodes_only_for_unfinished_runs(boss, verified_run,
                                                                              episodes):
    extra = episodes[0]
    saved_id = extra.episode_id
    try:
        extra.episode_id = episode_id(3, 2, 0)
        _write(verified_run / "episodes", [extra], incarnation=2)
    finally:
        extra.episode_id = saved_id
    complete = boss("episodes", "verify", str(verified_run))
    assert complete.returncode == 1 and "never stored" in complete.stdout
    summary = json.loads((verified_run / "summary.json").read_text())
    (verified_run / "summary.json").write_text(json.dumps({**summary,
                                                           "status": "interrupted"}))
    interrupted = boss("episodes", "verify", str(verified_run))
    assert interrupted.returncode == 0 and "not stored yet" in interrupted.stdout


def test_a_first_signal_asks_to_stop_and_a_second_ctrl_c_interrupts_at_once():
    import os
    import signal

    from actors.launch import _StopOnSignal

    before = signal.getsignal(signal.SIGTERM)
    with _StopOnSignal() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.requested == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is before  # the handlers are put back
    with _StopOnSignal() as stop:
        os.kill(os.getpid(), signal.SIGINT)  # a first Ctrl-C: graceful, like SIGTERM
        assert stop.requested == "SIGINT"


def test_versions_are_compared_in_the_order_episodes_started(tmp_path):
    from boss.episode_verify import _versions_monotone

    (tmp_path / "config.json").write_text(json.dumps({"bootstrap": {"envs_per_worker": 2}}))

    def record(index, finished_step, length, version):
        return {"episode_id": episode_id(0, 0, index), "worker_id": 0, "incarnation": 0,
                "worker_env_steps": 2 * finished_step, "length": length,
                "policy_version": version, "library_version": 0}

    # a long episode began at step 20 with version 1 and finished after a short one that
    # began at step 50 with version 3: fine (versions are stamped at the start)
    overlapping = [record(0, 100, 50, 3), record(1, 120, 100, 1)]
    assert _versions_monotone(overlapping, tmp_path)["ok"]
    going_back = [record(0, 100, 50, 3), record(1, 120, 60, 1)]  # began at 60 with version 1
    check = _versions_monotone(going_back, tmp_path)
    assert not check["ok"] and "policy_version goes back" in check["detail"]


def _trained(tmp_path):
    from boss.config import (
        DatasetRef,
        IQLConfig,
        NetworkConfig,
        ObservationConfig,
        PretrainConfig,
        TrainedConfig,
    )

    return TrainedConfig(NetworkConfig(), IQLConfig(), PretrainConfig(),
                         DatasetRef(str(tmp_path)), ObservationConfig())


def test_a_runs_config_json_loads_back_into_its_dataclasses(tmp_path):
    from actors.launch import BootstrapRunConfig, _write_config, read_run_config
    from boss.config import BootstrapConfig, LLMConfig, PracticeBudget

    run = BootstrapRunConfig(checkpoint=tmp_path / "c.pt", out=tmp_path, imitate="successful",
                             budget=PracticeBudget(num_env_steps=123, learner_mode="sync"))
    loop, llm = BootstrapConfig(floorplan="unseen-2", epsilon=0.2), LLMConfig(num_samples=3)
    _write_config(tmp_path, run, loop, llm, _trained(tmp_path), attempt=0)
    assert read_run_config(tmp_path) == (run, loop, llm)
    # a config.json from before the budget was its own piece: its settings sat in the run
    data = json.loads((tmp_path / "config.json").read_text())
    data["bootstrap"].update(data["bootstrap"].pop("budget"))
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert read_run_config(tmp_path) == (run, loop, llm)
    data["bootstrap"]["num_cores"] = 4
    (tmp_path / "config.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="unknown setting num_cores"):
        read_run_config(tmp_path)


def test_a_resume_with_changed_loop_settings_is_refused_naming_them(tmp_path):
    from dataclasses import replace

    from actors.launch import BootstrapRunConfig, _write_config, check_same_loop
    from boss.config import BootstrapConfig, LLMConfig

    began = BootstrapConfig(floorplan="unseen-1", seed=3)
    _write_config(tmp_path, BootstrapRunConfig(tmp_path / "c.pt", tmp_path), began, LLMConfig(),
                  _trained(tmp_path), attempt=0)
    data = json.loads((tmp_path / "config.json").read_text())
    del data["loop"]["first_skill_temperature"]  # a setting added since: takes its default
    (tmp_path / "config.json").write_text(json.dumps(data))
    check_same_loop(tmp_path, began)  # the same settings resume
    with pytest.raises(ValueError) as err:
        check_same_loop(tmp_path, replace(began, seed=4, next_skill="random"))
    message = str(err.value)
    assert "\n" not in message and "--seed 4 (the run began with 3)" in message
    assert "--next-skill 'random' (the run began with 'llm')" in message
    assert "floorplan" not in message

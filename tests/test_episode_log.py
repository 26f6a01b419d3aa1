"""MCAP episode logs: written per worker in chunks of episodes, read back with the stock mcap
reader, a truncated file still readable, and the `boss episodes` commands."""

import json
import shutil

import pytest
from mcap.reader import make_reader
from test_bootstrap import HEAT_MUG, PICK_MUG, Scripted, bootstrapper, run_episodes
from test_cli import boss

from boss.episode_log import EpisodeLogWriter, iter_messages, read_episode, read_episodes


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, {(PICK_MUG, HEAT_MUG): "Heat the mug."})
    loop = bootstrapper(script)
    loop.frame_every = 4
    episodes = run_episodes(loop, 3)
    out = tmp_path_factory.mktemp("run")
    writer = EpisodeLogWriter(out / "episodes", worker_id=1, episodes_per_file=2)
    for i, episode in enumerate(episodes):
        writer.write(episode, f"w1-{i:05d}", {"seed": 0, "policy_version": 3 + i,
                                              "library_version": 1})
    writer.close()
    return out, episodes


def test_files_hold_chunks_of_episodes_readable_by_the_stock_reader(run_dir):
    out, episodes = run_dir
    files = sorted((out / "episodes").glob("*.mcap"))
    assert [f.name for f in files] == ["worker01-i00-00000.mcap", "worker01-i00-00001.mcap"]
    with open(files[0], "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/episode", "/step", "/skill", "/llm", "/frame"}
        schemas = {s.name for s in summary.schemas.values()}
        assert "foxglove.CompressedImage" in schemas
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        steps = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=["/step"])]
    assert len(steps) == episodes[0].length + episodes[1].length
    assert steps[0]["action"] == episodes[0].actions[0]
    assert len(steps[0]["view"]) == 7 and steps[0]["language"] == PICK_MUG


def test_episode_records_round_trip(run_dir):
    out, episodes = run_dir
    metas = read_episodes(out)
    assert [m["episode_id"] for m in metas] == ["w1-00000", "w1-00001", "w1-00002"]
    assert [m["policy_version"] for m in metas] == [3, 4, 5]
    first = read_episode(out, "w1-00000")
    assert first["meta"]["chain"] == [PICK_MUG, HEAT_MUG]
    assert first["meta"]["summary"] == "Heat the mug." and first["meta"]["return"] == 2.0
    assert [(e["event"], e["annotation"]) for e in first["skills"]] == [
        ("start", PICK_MUG), ("success", PICK_MUG), ("start", HEAT_MUG), ("success", HEAT_MUG)]
    assert [s["reward"] for s in first["steps"]] == episodes[0].rewards
    assert len(first["frames"]) == len(range(0, episodes[0].length, 4))
    assert [t["transcript"]["operation"] for t in first["llm"]] == ["propose", "summarize"]


def test_a_truncated_file_reads_up_to_its_last_complete_chunk(run_dir, tmp_path):
    out, _ = run_dir
    source = out / "episodes" / "worker01-i00-00000.mcap"
    full = list(iter_messages(source))
    cut = tmp_path / "cut.mcap"
    data = source.read_bytes()
    cut.write_bytes(data[:int(len(data) * 0.6)])
    partial = list(iter_messages(cut))
    assert 0 < len(partial) < len(full)
    assert partial == full[:len(partial)]


def test_episodes_commands(run_dir, tmp_path):
    out, _ = run_dir
    listing = boss("episodes", "ls", str(out))
    assert listing.returncode == 0, listing.stderr
    assert len(listing.stdout.strip().splitlines()) == 4 and "w1-00002" in listing.stdout
    show = boss("episodes", "show", str(out), "w1-00000")
    assert show.returncode == 0 and "success" in show.stdout and "Heat the mug." in show.stdout
    gif = tmp_path / "e.gif"
    export = boss("episodes", "export", str(out), "w1-00000", "--gif", str(gif))
    assert export.returncode == 0, export.stderr
    assert gif.read_bytes()[:6] == b"GIF89a"
    missing = boss("episodes", "show", str(out), "nope")
    assert missing.returncode == 1 and "no episode 'nope'" in missing.stderr
    empty = boss("episodes", "ls", str(tmp_path))
    assert empty.returncode == 1 and "no episode logs" in empty.stderr
    shutil.rmtree(tmp_path / "unused", ignore_errors=True)


def test_stats_count_the_next_skill_after_each_skill_and_the_composites_added(run_dir):
    from boss.episode_log import episode_stats

    out, episodes = run_dir
    stats = episode_stats(out)
    assert all(e.chain[:2] == [PICK_MUG, HEAT_MUG] for e in episodes)
    assert stats["next_skill_after"] == {PICK_MUG: {HEAT_MUG: len(episodes)}}
    added = [e for e in episodes if e.added_skill is not None]
    assert added  # the check has something to count
    assert stats["composites_added"] == {
        " -> ".join(map(str, added[0].added_primitives)): len(added)}

"""MCAP episode logs: written per worker in chunks of episodes, read back with the stock mcap
reader, a truncated file still readable, and the `boss episodes` commands."""

import json
import shutil
from pathlib import Path

from mcap.reader import make_reader
from support import HEAT_MUG, PICK_MUG
from viewer_check import assert_logs_pass_the_checker, doctor_findings

from boss.episode_log import iter_messages, read_episode, read_episodes

ROOT = Path(__file__).resolve().parents[1]


def test_files_hold_chunks_of_episodes_readable_by_the_stock_reader(run_dir):
    out, episodes = run_dir
    files = sorted((out / "episodes").glob("*.mcap"))
    assert [f.name for f in files] == ["worker01-i00-00000.mcap", "worker01-i00-00001.mcap"]
    with open(files[0], "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/episode", "/step", "/skill", "/llm", "/frame", "/log"}
        schemas = {s.name for s in summary.schemas.values()}
        assert {"foxglove.CompressedImage", "foxglove.Log"} <= schemas
        log = [json.loads(m.data)["message"] for _, _, m in reader.iter_messages(["/log"])]
    assert log[:2] == [f"step 0: start: {PICK_MUG}", f"step {episodes[0].segments[0].end - 1}: "
                       f"success: {PICK_MUG}"]
    # (the scripted LLM's transcripts hold only the operation and the chain)
    assert any(line.startswith("LLM propose: ") for line in log)
    assert any(line.startswith("LLM named the chain: ") for line in log)
    with open(files[0], "rb") as stream:
        reader = make_reader(stream)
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
    assert [s["value"] for s in first["steps"]] == episodes[0].values
    assert len(episodes[0].values) == episodes[0].length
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


def test_episodes_commands(boss, run_dir, tmp_path):
    out, episodes = run_dir
    listing = boss("episodes", "ls", str(out))
    assert listing.returncode == 0, listing.stderr
    assert len(listing.stdout.strip().splitlines()) == 4 and "w1-00002" in listing.stdout
    show = boss("episodes", "show", str(out), "w1-00000")
    assert show.returncode == 0 and "success" in show.stdout and "Heat the mug." in show.stdout
    gif = tmp_path / "e.gif"
    export = boss("episodes", "export", str(out), "w1-00000", "--gif", str(gif))
    assert export.returncode == 0, export.stderr
    assert gif.read_bytes()[:6] == b"GIF89a"
    # a picture per step (replayed from the logged start), not only the logged frames
    assert f"({episodes[0].length} frames)" in export.stdout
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


def test_a_strict_checker_finds_nothing_wrong_with_a_finished_file(run_dir):
    out, _ = run_dir
    assert_logs_pass_the_checker(out)
    for path in sorted((out / "episodes").glob("*.mcap")):
        _, report = doctor_findings(path)
        codes = {f.code.name for f in report.findings}  # not even as information
        assert "ZERO_MESSAGE_SEQUENCE" not in codes and "NON_MONOTONIC_LOG_TIME" not in codes


def _independent_messages(path) -> list[tuple[str, int, int, dict]]:
    """(topic, sequence, log time, payload) of every message small-mcap's stream reader (not
    the mcap package boss writes with) reads from ``path``, stopping where a file is cut."""
    from small_mcap.reader import stream_reader
    from small_mcap.records import Channel, Message

    topics, messages = {}, []
    with open(path, "rb") as stream:
        for record in stream_reader(stream, validate_crc=True, allow_incomplete=True):
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message):
                messages.append((topics[record.channel_id], record.sequence, record.log_time,
                                 json.loads(bytes(record.data))))
    return messages


def test_sequences_count_per_channel_and_log_times_grow(run_dir):
    out, episodes = run_dir
    messages = _independent_messages(out / "episodes" / "worker01-i00-00000.mcap")
    by_topic = {}
    for topic, sequence, _, _ in messages:
        by_topic.setdefault(topic, []).append(sequence)
    assert all(seqs == list(range(1, len(seqs) + 1)) for seqs in by_topic.values())
    times = [log_time for _, _, log_time, _ in messages]
    assert times == sorted(times)
    steps = [m for m in messages if m[0] == "/step"][:episodes[0].length]
    assert steps[1][2] - steps[0][2] == 100_000_000  # 10 steps/s when played back


_KILLED_WRITER = """
import pickle, sys, time
from pathlib import Path
from boss.episode_log import EpisodeLogWriter
episodes = pickle.loads(Path(sys.argv[1]).read_bytes())
writer = EpisodeLogWriter(Path(sys.argv[2]), worker_id=3, episodes_per_file=100)
for i, episode in enumerate(episodes):
    writer.write(episode, f"w3-{i:05d}", {"seed": 0})
    print(i + 1, flush=True)
time.sleep(600)  # killed here, the file never finished
"""


def test_a_file_whose_writer_was_killed_reads_up_to_its_last_chunk(run_dir, tmp_path):
    import pickle
    import subprocess
    import sys

    from pymcap_cli.doctor import Severity

    _, episodes = run_dir
    (tmp_path / "episodes.pkl").write_bytes(pickle.dumps(episodes[:2]))
    writer = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(tmp_path / "episodes.pkl"),
                               str(tmp_path / "logs")], stdout=subprocess.PIPE, text=True)
    try:
        assert [writer.stdout.readline().strip() for _ in range(2)] == ["1", "2"]
    finally:
        writer.kill()
        writer.wait(timeout=30)
    (path,) = (tmp_path / "logs").glob("*.mcap")
    independent = _independent_messages(path)
    ours = list(iter_messages(path))
    assert [(topic, payload) for topic, _, _, payload in independent] == ours
    logged = [payload["episode_id"] for topic, payload in ours if topic == "/episode"]
    assert logged == ["w3-00000", "w3-00001"]  # both flushed episodes, whole
    findings, _ = doctor_findings(path)
    assert findings[Severity.ERROR]  # unfinished (no footer): the checker says so


def test_the_shipped_foxglove_layout_shows_the_topics_the_logs_have(run_dir):
    """deploy/foxglove-layout.json: every panel in the layout tree is configured, and every
    topic a panel reads is one the files hold."""
    layout = json.loads((ROOT / "deploy" / "foxglove-layout.json").read_text())

    def panels(node):
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])

    assert sorted(panels(layout["layout"])) == sorted(layout["configById"])
    read = set()
    for config in layout["configById"].values():
        read |= {config.get("topicPath"), config.get("topicToRender"),
                 config.get("imageMode", {}).get("imageTopic")}
        read |= {p["value"].split(".")[0] for p in config.get("paths", [])}
    out, _ = run_dir
    with open(sorted((out / "episodes").glob("*.mcap"))[0], "rb") as stream:
        topics = {c.topic for c in make_reader(stream).get_summary().channels.values()}
    assert read - {None} == topics

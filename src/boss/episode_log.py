"""MCAP episode logs: one file per worker per chunk of episodes, readable by the stock reader.

Channels (JSON-encoded, JSON-schema described):

* ``/episode``: one message per episode with its metadata (floorplan, seed, policy version,
  worker, chain, return, length, outcome, summary, the skill added to the library);
* ``/step``: per step the observation (household: symbolic view, held object, facing; Jaco
  kitchen: the arm's end-effector state, the objects' poses, the grasp flag), action, reward;
* ``/skill``: skill events (start, success, timeout) with the skill's annotation;
* ``/llm``: the LLM transcripts (proposal distributions, summaries);
* ``/frame``: rendered pictures as ``foxglove.CompressedImage`` (PNG), every ``frame_every``
  steps, so Foxglove shows them as a video (the kitchen: front and wrist camera side by side);
* ``/log``: the skill events, LLM calls and outcome as ``foxglove.Log`` lines (Foxglove's Log
  panel).

Log times are synthetic: an episode plays at one step per ``STEP_NS`` (10 steps/s) from when it
was written, never before the file's previous message, and its messages are written in
log-time order; each channel's ``sequence`` counts its messages in the file from 1. Only chunk
and message indexes are written (the files hold no attachments or metadata, whose empty index
groups a strict checker refuses), so ``pymcap-cli doctor`` finds no errors.

Files are written with zstd chunks and finished when a chunk of episodes is complete; a file
cut short by a crash still reads up to its last complete chunk (:func:`read_episodes`). File
names carry the worker and its incarnation (``worker01-i02-00003.mcap``: worker 1's third
start, its fourth file) and a file is only ever created, never reopened, so a restarted worker
or a resumed run cannot overwrite what an earlier one wrote. The logs hold everything the
learner stored (observations, allowed actions, rewards, labels), so an episode that was logged
but never reached the learner can be rebuilt (:func:`iter_logged_episodes`) and stored later.
"""

from __future__ import annotations

import base64
import io
import json
import re
import time
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import MCAP0_MAGIC, CompressionType, IndexType, Writer

from boss.envs.scene import get_scene, scene_names, scene_of

STEP_NS = 100_000_000  # log-time spacing of an episode's steps: played back at 10 steps/s


def _step_fields() -> dict:
    """Every registered scene's observation fields and action, as /step schema properties
    (a field's description names its scene)."""
    fields: dict = {}
    actions = []
    for scene in map(get_scene, scene_names()):
        for key, field in scene.obs_fields.items():
            fields[key] = {"type": "integer" if field.scalar else "array",
                           "description": f"{scene.title}: {field.description}"}
        actions.append(f"{scene.title}: {scene.actions.describe}")
    return {**fields, "action": {"type": ["integer", "array"],
                                 "description": "; ".join(actions)}}

SCHEMAS = {
    "/episode": {"type": "object", "title": "boss.Episode", "properties": {
        "episode_id": {"type": "string"}, "floorplan": {"type": "string"},
        "seed": {"type": "integer"}, "policy_version": {"type": "integer"},
        "worker_id": {"type": "integer"}, "chain": {"type": "array", "items": {"type": "string"}},
        "return": {"type": "number"}, "length": {"type": "integer"},
        "outcome": {"type": "string"}, "summary": {"type": ["string", "null"]},
        "added_skill": {"type": ["string", "null"]}, "library_version": {"type": "integer"},
        "task": {"type": ["string", "null"], "description": "oracle episodes: the task"},
        "skill": {"type": "array", "items": {"type": "number"},
                  "description": "CIC episodes: the skill vector z the policy followed"},
        "worker_env_steps": {"type": "integer",
                             "description": "the worker's environment steps so far"},
        "labels": {"type": "array", "description": "the relabelled trajectories stored: "
                   "language, [start, end), reward steps, kind, success"},
        "segments": {"type": "array", "description": "primitives attempted: annotation, "
                     "[start, end), success"},
        "skill_starts": {"type": "array", "description": "step at which each chain skill "
                         "began"},
        "final_observation": {"type": "object", "description": "the observation after the "
                              "last step (the /step observation fields)"},
        "added_primitives": {"type": "array", "description": "the primitives of the skill "
                             "added to the library (hidden from the agent)"},
        "llm_ms": {"type": "number", "description": "time the episode waited for the LLM"},
        "incarnation": {"type": "integer", "description": "the worker's start (0: first)"},
        "first_skill": {"type": ["object", "null"], "description": "V(s1, z) per library "
                        "skill, which skills the scripted expert completes from the start "
                        "state, and the first-skill distribution's mass on those"}}},
    "/step": {"type": "object", "title": "boss.Step", "properties": {
        "episode_id": {"type": "string"}, "t": {"type": "integer"},
        **_step_fields(),
        "allowed_actions": {"type": "array", "description": "discrete actions: the action "
                            "mask's true indices"},
        "action_name": {"type": "string"},
        "reward": {"type": "number"}, "language": {"type": "string"},
        "value": {"type": "number", "description": "V(s, z) of the step for its language, "
                  "under the weights that acted (runs with --log-values)"}}},
    "/skill": {"type": "object", "title": "boss.SkillEvent", "properties": {
        "episode_id": {"type": "string"}, "t": {"type": "integer"},
        "event": {"type": "string", "enum": ["start", "success", "timeout"]},
        "annotation": {"type": "string"}}},
    "/llm": {"type": "object", "title": "boss.LLMTranscript", "properties": {
        "episode_id": {"type": "string"}, "transcript": {"type": "object"}}},
    "/frame": {"type": "object", "title": "foxglove.CompressedImage", "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                       "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"}}},
}
SCHEMAS["/log"] = {"type": "object", "title": "foxglove.Log", "properties": {
    "timestamp": SCHEMAS["/frame"]["properties"]["timestamp"],
    "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error"},
    "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"},
    "line": {"type": "integer"}}}
SCHEMA_NAMES = {"/frame": "foxglove.CompressedImage", "/log": "foxglove.Log"}
_INFO, _WARNING = 2, 3  # foxglove.Log levels


def _llm_line(transcript: dict) -> str:
    """One line for a transcript: the name the LLM gave, or its likeliest next skills."""
    if transcript.get("operation") == "summarize":
        return f"LLM named the chain: {transcript.get('summary')!r}"
    distribution = transcript.get("distribution") or {}
    top = sorted(distribution.items(), key=lambda kv: -kv[1])[:3]
    return (f"LLM {transcript.get('operation', 'call')}: "
            + (", ".join(f"{skill!r} {p:.2f}" for skill, p in top) or "no answer"))


def png_bytes(image: np.ndarray) -> bytes:
    """``image`` (RGB) as PNG bytes."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG", optimize=False)
    return buffer.getvalue()


_FILE_NAME = re.compile(r"worker(\d+)-(?:i(\d+)-)?\d+\.mcap")  # before incarnations: no i


def log_file_name(worker_id: int, incarnation: int, index: int) -> str:
    return f"worker{worker_id:02d}-i{incarnation:02d}-{index:05d}.mcap"


def episode_id(worker_id: int, incarnation: int, index: int) -> str:
    return f"w{worker_id}-i{incarnation}-{index:05d}"


def worker_of(episode_id: str) -> int:
    """The worker id in an episode id (``w3-i1-00012`` and the older ``w3-00012``)."""
    return int(episode_id.split("-", 1)[0][1:])


def worker_of_file(path: Path) -> int | None:
    match = _FILE_NAME.fullmatch(Path(path).name)
    return int(match.group(1)) if match else None


def next_incarnation(directory: Path, worker_id: int) -> int:
    """The first incarnation of ``worker_id`` with no log file in ``directory``."""
    used = [int(m.group(2) or 0) for p in Path(directory).glob("*.mcap")
            if (m := _FILE_NAME.fullmatch(p.name)) and int(m.group(1)) == worker_id]
    return max(used) + 1 if used else 0


class EpisodeLogWriter:
    """Writes finished episodes of one worker incarnation, ``episodes_per_file`` per MCAP
    file; refuses to touch a file that exists."""

    def __init__(self, directory: Path, worker_id: int, episodes_per_file: int = 25,
                 incarnation: int = 0):
        if episodes_per_file < 1:
            raise ValueError("episodes_per_file must be positive")
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.worker_id = worker_id
        self.incarnation = incarnation
        self.episodes_per_file = episodes_per_file
        self._file_index = 0
        self._in_file = 0
        self._writer: Writer | None = None
        self._stream = None
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._last_log_time_ns = 0
        self.files: list[Path] = []

    def _open(self) -> None:
        path = self.directory / log_file_name(self.worker_id, self.incarnation,
                                              self._file_index)
        self._stream = open(path, "xb")  # noqa: SIM115 (closed in close); never overwrites
        # small chunks: each episode ends up in complete chunks soon after it is written.
        # Chunk and message indexes only: the files hold no attachments or metadata, and an
        # index group with no records would get a summary offset of its own, which strict
        # checkers (pymcap-cli doctor) refuse.
        self._writer = Writer(self._stream, chunk_size=256 * 1024,
                              compression=CompressionType.ZSTD,
                              index_types=IndexType.CHUNK | IndexType.MESSAGE)
        self._writer.start(profile="boss", library="boss")
        self._channels, self._sequence = {}, {}
        for topic, schema in SCHEMAS.items():
            schema_id = self._writer.register_schema(
                name=SCHEMA_NAMES.get(topic, schema["title"]), encoding="jsonschema",
                data=json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id)
        self.files.append(path)

    def _put(self, topic: str, payload: dict, log_time_ns: int) -> None:
        """One message; ``sequence`` counts the channel's messages in this file from 1."""
        self._sequence[topic] = self._sequence.get(topic, 0) + 1
        self._writer.add_message(self._channels[topic], log_time=log_time_ns,
                                 data=json.dumps(payload).encode(), publish_time=log_time_ns,
                                 sequence=self._sequence[topic])

    def write(self, episode, episode_id: str, meta: dict) -> None:
        """Log one finished :class:`~boss.episode.Episode` with its ``meta`` (seed, policy
        version, library version, ...)."""
        if self._writer is None:
            self._open()
        # log times: the episode as if it had been played at one step per STEP_NS from when
        # it was written (no earlier than the file's last message, so a file's times only
        # grow); the messages are written in log-time order
        base = max(time.time_ns(), self._last_log_time_ns + STEP_NS)
        messages: list[tuple[int, str, dict]] = []

        def at(t: int) -> int:
            return base + t * STEP_NS

        starts = {}
        for segment in episode.segments:
            starts.setdefault(segment.start, segment.annotation)
        language = self._language_per_step(episode)
        actions = scene_of(episode.floorplan).actions
        for t in range(episode.length):
            frame = episode.frames[t]
            if t in starts:
                messages.append((at(t), "/skill", {"episode_id": episode_id, "t": t,
                                                   "event": "start", "annotation": starts[t]}))
            step = {"episode_id": episode_id, "t": t, **_observation_json(frame),
                    "action": _action_json(episode.actions[t]),
                    "action_name": actions.name(episode.actions[t]),
                    "reward": episode.rewards[t], "language": language[t]}
            if episode.masks[t] is not None:
                step["allowed_actions"] = np.flatnonzero(episode.masks[t]).tolist()
            if episode.values:
                step["value"] = episode.values[t]
            messages.append((at(t), "/step", step))
        for segment in episode.segments:
            messages.append((at(segment.end - 1), "/skill", {
                "episode_id": episode_id, "t": segment.end - 1,
                "event": "success" if segment.success else "timeout",
                "annotation": segment.annotation}))
        for t, image in episode.images:
            messages.append((at(t), "/frame", {
                "timestamp": {"sec": at(t) // 10**9, "nsec": at(t) % 10**9},
                "frame_id": f"{episode_id}/{t}", "format": "png",
                "data": base64.b64encode(png_bytes(image)).decode()}))
        for transcript in episode.llm_transcripts:
            messages.append((at(transcript.get("t", episode.length)), "/llm",
                             {"episode_id": episode_id, "transcript": transcript}))
        last = episode.frames[episode.length]
        messages.append((at(episode.length), "/episode", {
            "episode_id": episode_id, "worker_id": self.worker_id,
            "incarnation": self.incarnation,
            "floorplan": episode.floorplan, "chain": episode.chain,
            "return": episode.episode_return, "length": episode.length,
            "outcome": episode.outcome, "summary": episode.summary,
            "added_skill": episode.added_skill, "task": episode.task,
            "labels": [asdict(label) for label in episode.labels],
            "first_skill": asdict(episode.first_skill) if episode.first_skill else None,
            "segments": [asdict(s) for s in episode.segments],
            "skill_starts": list(episode.skill_starts),
            "final_observation": _observation_json(last),
            "added_primitives": [str(p) for p in episode.added_primitives],
            "start_state": episode.start_state,
            **({"skill": episode.skill.tolist()} if episode.skill is not None else {}),
            "llm_ms": round(episode.llm_ms, 1), **meta}))
        messages += self._log_lines(messages, episode_id)
        for log_time_ns, topic, payload in sorted(messages, key=lambda m: m[0]):  # stable
            self._put(topic, payload, log_time_ns)
        self._last_log_time_ns = max(m[0] for m in messages)
        self._writer.flush()  # the episode's chunk reaches the disk: a crash loses no episode
        self._in_file += 1
        if self._in_file >= self.episodes_per_file:
            self.close()

    @staticmethod
    def _log_lines(messages: list[tuple[int, str, dict]], episode_id: str) -> list:
        """The episode's skill events, LLM calls and outcome as ``foxglove.Log`` lines (what
        Foxglove's Log panel lists, at the time each happened)."""
        lines = []
        for log_time_ns, topic, payload in messages:
            if topic == "/skill":
                level = _WARNING if payload["event"] == "timeout" else _INFO
                text = f"step {payload['t']}: {payload['event']}: {payload['annotation']}"
            elif topic == "/llm":
                level, text = _INFO, _llm_line(payload["transcript"])
            elif topic == "/episode":
                level = _INFO if payload["outcome"] == "success" else _WARNING
                text = (f"episode {payload['outcome']}: return {payload['return']} in "
                        f"{payload['length']} steps, chain {' -> '.join(payload['chain'])}")
            else:
                continue
            lines.append((log_time_ns, "/log", {
                "timestamp": {"sec": log_time_ns // 10**9, "nsec": log_time_ns % 10**9},
                "level": level, "message": text, "name": episode_id, "file": "", "line": 0}))
        return lines

    @staticmethod
    def _language_per_step(episode) -> list[str]:
        language = [""] * episode.length
        for segment_language, start, end in episode.language_spans:
            for t in range(start, min(end, episode.length)):
                language[t] = segment_language
        return language

    def close(self) -> None:
        if self._writer is not None:
            self._writer.finish()
            self._stream.close()
            self._writer = None
            self._file_index += 1
            self._in_file = 0


# --- reading -----------------------------------------------------------------------------------


def iter_messages(path: Path, topics: frozenset[str] | None = None
                  ) -> Iterator[tuple[str, dict]]:
    """(topic, decoded JSON) of every message in ``path`` (of ``topics`` only, if given), in
    file order. A file cut short yields everything up to its last complete chunk; a file that
    does not begin as an MCAP file is refused (ValueError)."""
    with open(path, "rb") as stream:
        start = stream.read(len(MCAP0_MAGIC))
        if start != MCAP0_MAGIC[:len(start)]:  # shorter: a writer killed as it began
            raise ValueError(f"{path} is not an MCAP episode log (it does not begin with "
                             "MCAP's magic bytes)")
        stream.seek(0)
        reader = NonSeekingReader(stream)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                if topics is None or channel.topic in topics:
                    yield channel.topic, json.loads(message.data)
        except (McapError, EOFError, ValueError, KeyError):
            return  # truncated: the complete chunks were read


def iter_logged_episodes(path: Path) -> Iterator:
    """The :class:`~boss.episode.Episode` of every complete episode record in ``path``, as
    the learner stored it (frames, allowed actions, rewards, labels, transcripts, versions);
    pictures are not rebuilt."""
    from boss.episode import Episode, FirstSkillDiagnostics, Label, Segment

    steps: dict[str, list[dict]] = {}
    transcripts: dict[str, list[dict]] = {}
    for topic, payload in iter_messages(path, frozenset({"/step", "/llm", "/episode"})):
        owner = payload["episode_id"]
        if topic == "/step":
            steps.setdefault(owner, []).append(payload)
            continue
        if topic == "/llm":
            transcripts.setdefault(owner, []).append(payload["transcript"])
            continue
        rows = sorted(steps.pop(owner, []), key=lambda r: r["t"])
        if len(rows) != payload["length"] or "final_observation" not in payload:
            continue  # written before logs held whole episodes, or cut
        scene = scene_of(payload["floorplan"])
        frames = [observation_of(r, scene) for r in rows] + [
            observation_of(payload["final_observation"], scene)]
        masks = [scene.actions.mask_of(r["allowed_actions"]) if "allowed_actions" in r
                 else None for r in rows]
        first = payload.get("first_skill")
        yield Episode(
            payload["floorplan"], list(payload["chain"]),
            [Segment(**s) for s in payload["segments"]], frames,
            [_action(r["action"]) for r in rows], masks, [float(r["reward"]) for r in rows],
            labels=[Label(**{**label, "reward_steps": tuple(label["reward_steps"])})
                    for label in payload["labels"]],
            summary=payload["summary"], added_skill=payload["added_skill"],
            llm_transcripts=transcripts.pop(owner, []),
            first_skill=FirstSkillDiagnostics(**first) if first else None,
            skill_starts=list(payload["skill_starts"]),
            policy_version=payload.get("policy_version", 0),
            library_version=payload.get("library_version", 0),
            llm_ms=payload.get("llm_ms", 0.0), task=payload.get("task"), episode_id=owner,
            values=[r["value"] for r in rows] if all("value" in r for r in rows) else [],
            added_primitives=tuple(scene.parse_primitive(p)
                                   for p in payload["added_primitives"]),
            start_state=payload.get("start_state", {}),
            skill=np.asarray(payload["skill"], np.float32) if "skill" in payload else None)


def _observation_json(frame: dict[str, np.ndarray]) -> dict:
    """An observation as JSON values; float32 survives the round trip through JSON exactly."""
    return {k: np.asarray(v).tolist() for k, v in frame.items()}


def observation_of(record: dict, scene) -> dict[str, np.ndarray]:
    """The scene's observation keys of a logged record, with the dtypes its simulator
    gives them."""
    obs = {}
    for key, field in scene.obs_fields.items():
        if key in record:
            value = record[key]
            obs[key] = (np.asarray(value, field.dtype) if isinstance(value, list)
                        else field.dtype(value))
    return obs


def _action_json(action) -> int | list[float]:
    return int(action) if np.ndim(action) == 0 else np.asarray(action).tolist()


def _action(value) -> int | np.ndarray:
    return np.asarray(value, np.float32) if isinstance(value, list) else int(value)


def log_files(run_dir: Path) -> list[Path]:
    return sorted((Path(run_dir) / "episodes").glob("*.mcap"))


def read_episodes(run_dir: Path) -> list[dict]:
    """The ``/episode`` records of every log file of a run, with the file they are in."""
    return [{**payload, "file": str(path)} for path in log_files(run_dir)
            for _, payload in iter_messages(path, frozenset({"/episode"}))]


def episode_stats(run_dir: Path) -> dict:
    """What a run's logs say about its practice: how far chains got, how the first skill was
    chosen, what the LLM answered and what the library gained."""
    episodes, transcripts = [], []
    for path in log_files(run_dir):
        for topic, payload in iter_messages(path, frozenset({"/episode", "/llm"})):
            if topic == "/episode":
                episodes.append(payload)
            else:
                transcripts.append(payload["transcript"])
    reached = [e for e in episodes if len(e["chain"]) >= 2]  # the first skill succeeded
    first = [e["first_skill"] for e in episodes if e.get("first_skill")]
    proposals = [t for t in transcripts if t.get("operation") == "propose"]
    # fresh LLM draws: neither a cached answer nor the pool's fallback for a failed request
    fresh = [t for t in proposals if not t.get("cache_hit") and "error" not in t]
    samples = [s for t in fresh for s in t.get("samples", [])]
    summaries = [t for t in transcripts if t.get("operation") == "summarize"]
    return {
        "episodes": len(episodes),
        "env_steps": sum(e["length"] for e in episodes),
        "return_mean": _mean(e["return"] for e in episodes),
        "success_share": _mean(e["outcome"] == "success" for e in episodes),
        "skills_chosen_per_episode": _counts(len(e["chain"]) for e in episodes),
        "return_per_episode": _counts(int(e["return"]) for e in episodes),
        "chains_reached": len(reached),
        "chains_completed": sum(e["outcome"] == "success" for e in reached),
        "first_skill_feasible_mass_mean": _mean(f["feasible_mass"] for f in first),
        "skills_added": sum(e["added_skill"] is not None for e in episodes),
        # what the chain went on with after each skill (BOSS: the LLM's sampled proposal)
        "next_skill_after": _transitions(e["chain"] for e in episodes),
        # the composites the library gained, by the primitives they chain
        "composites_added": _counts(" -> ".join(e["added_primitives"]) for e in episodes
                                    if e["added_skill"] is not None),
        "proposals": {"calls": len(proposals), "fresh": len(fresh),
                      "samples": len(samples),
                      "samples_dropped": sum(s.get("dropped") is not None for s in samples),
                      "uniform_fallbacks": sum(t.get("fallback") == "uniform" for t in fresh),
                      "failed_requests": sum("error" in t for t in proposals),
                      "mean_latency_ms": _mean(t.get("latency_ms", 0.0) for t in fresh),
                      "sample_vocabulary": _counts(t.get("sample_vocabulary") for t in fresh)},
        "summaries": {"calls": len(summaries),
                      "source": _counts(t.get("source") for t in summaries)},
        # time the LLM service spent answering (waits for a busy or starting replica are not
        # in it; the workers' llm_ms_per_episode includes them)
        "llm_service_ms_total": round(sum(t.get("latency_ms", 0.0) for t in transcripts), 1),
    }


def _mean(values) -> float | None:
    values = [float(v) for v in values]
    return round(sum(values) / len(values), 4) if values else None


def _transitions(chains) -> dict[str, dict[str, int]]:
    """{skill: {the skill chosen right after it: count}} over consecutive pairs of chains."""
    pairs: dict[str, list[str]] = {}
    for chain in chains:
        for before, after in zip(chain, chain[1:], strict=False):
            pairs.setdefault(before, []).append(after)
    return {before: _counts(after) for before, after in sorted(pairs.items())}


def _counts(values) -> dict[str, int]:
    counts: dict[str, int] = {}
    for value in values:
        counts[str(value)] = counts.get(str(value), 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (len(kv[0]), kv[0])))


def read_file_episodes(path: Path) -> dict[str, dict]:
    """Everything logged in one file, per episode id: ``meta`` (its ``/episode`` record, with
    the file), ``steps``, ``skills`` (by step), ``llm`` and ``frames``; episodes the file
    does not hold whole (cut short) are left out."""
    topics = {"/step": "steps", "/skill": "skills", "/llm": "llm", "/frame": "frames"}
    parts: dict[str, dict] = {}
    metas: dict[str, dict] = {}
    for topic, payload in iter_messages(Path(path)):
        if topic == "/episode":
            metas[payload["episode_id"]] = {**payload, "file": str(path)}
            continue
        owner = payload.get("episode_id") or payload.get("frame_id", "").split("/")[0]
        if topic in topics:
            episode = parts.setdefault(owner, {key: [] for key in topics.values()})
            episode[topics[topic]].append(payload)
    out = {}
    for owner, meta in metas.items():
        episode = parts.get(owner, {key: [] for key in topics.values()})
        episode["skills"].sort(key=lambda e: e["t"])
        out[owner] = {"meta": meta, **episode}
    return out


def read_episode(run_dir: Path, episode_id: str) -> dict:
    """Everything logged for one episode: metadata, steps, skill events, LLM, frames."""
    for meta in read_episodes(run_dir):
        if meta["episode_id"] == episode_id:
            return read_file_episodes(Path(meta["file"]))[episode_id]
    raise KeyError(f"no episode {episode_id!r} in {run_dir}")

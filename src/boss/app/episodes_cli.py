"""`boss episodes ...`: look at a run's MCAP episode logs (list, show, statistics, verify,
export a GIF, static HTML pages)."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from boss.app.errors import UserError


@dataclass(frozen=True)
class EpisodesLsCommand:
    """One line per logged episode: id, worker, chain, return, length, outcome."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory (its episodes/ holds the MCAP logs)."""

    def run_command(self) -> int:
        from boss.episode_log import log_files, read_episodes

        if not log_files(self.run_dir):
            raise UserError(f"{self.run_dir} has no episode logs (episodes/*.mcap)")
        print(f"{'episode':<16}{'worker':>7}{'return':>8}{'length':>8}  {'outcome':<8} chain")
        for e in read_episodes(self.run_dir):
            print(f"{e['episode_id']:<16}{e['worker_id']:>7}{e['return']:>8.0f}{e['length']:>8}"
                  f"  {e['outcome']:<8} {' -> '.join(e['chain'])}")
        return 0


@dataclass(frozen=True)
class EpisodesStatsCommand:
    """What a run's logs say about its practice: chains reached and completed, the first
    skill's feasible mass, proposals (fresh, dropped samples, fallbacks), summaries, skills
    added."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory."""
    json: bool = False
    """Print the statistics as one JSON object."""

    def run_command(self) -> int:
        from boss.episode_log import episode_stats, log_files

        if not log_files(self.run_dir):
            raise UserError(f"{self.run_dir} has no episode logs (episodes/*.mcap)")
        stats = episode_stats(self.run_dir)
        if self.json:
            print(json.dumps(stats))
            return 0
        for key, value in stats.items():
            if value and isinstance(value, dict) and all(isinstance(v, dict)
                                                         for v in value.values()):
                print(f"{key}:")  # per skill: one line each
                for inner, counts in value.items():
                    print(f"  {inner}: {counts}")
            else:
                print(f"{key}: {value}")
        return 0


@dataclass(frozen=True)
class EpisodesVerifyCommand:
    """Check that a run's logs, checkpoint and summary agree: ids unique, every stored episode
    logged once, counters consistent, nothing lost that was not counted, versions monotone.
    Exit status 1 when a check fails."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory."""
    json: bool = False
    """Print the checks as one JSON object."""

    def run_command(self) -> int:
        from boss.episode_verify import verify_run

        result = verify_run(self.run_dir)
        if self.json:
            print(json.dumps(result))
        else:
            for check in result["checks"]:
                print(f"{'ok  ' if check['ok'] else 'FAIL'} {check['name']:<24} {check['detail']}")
            cut = result["files_cut_short"]
            print(f"{result['files']} log files ({len(cut)} cut short by a crash"
                  + (f": {', '.join(cut)}" if cut else "") + f"); run status: {result['status']}")
        if not result["ok"]:
            failed = [c["name"] for c in result["checks"] if not c["ok"]]
            print(f"boss: error: {self.run_dir} fails {', '.join(failed)}", file=sys.stderr)
            return 1
        return 0


@dataclass(frozen=True)
class EpisodesShowCommand:
    """An episode's metadata, skill events, LLM transcripts and step table."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory."""
    episode_id: Annotated[str, tyro.conf.Positional]
    """An id from `boss episodes ls`."""
    json: bool = False
    """Print everything logged for the episode as JSON (frames left out)."""

    def run_command(self) -> int:
        episode = _read_episode(self.run_dir, self.episode_id)
        if self.json:
            print(json.dumps({k: v for k, v in episode.items() if k != "frames"}, indent=2))
            return 0
        print(episode_text(episode))
        return 0


@dataclass(frozen=True)
class EpisodesExportCommand:
    """Write an episode's rendered frames as an animated GIF."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory."""
    episode_id: Annotated[str, tyro.conf.Positional]
    """An id from `boss episodes ls`."""
    gif: Path
    """Where to write the GIF."""
    frame_ms: int = 120
    """Milliseconds per frame."""

    def run_command(self) -> int:
        from boss.episode_view import export_gif

        episode = _read_episode(self.run_dir, self.episode_id)
        try:
            n = export_gif(episode, self.gif, self.frame_ms)
        except ValueError as err:
            raise UserError(str(err)) from None
        print(f"wrote {self.gif} ({n} frames)")
        return 0


@dataclass(frozen=True)
class EpisodesViewCommand:
    """Write a run's episodes as static HTML pages (an index, a page per episode with a
    timeline over its steps, the picture, the skill lane and the LLM's transcripts) and
    optionally serve them on 127.0.0.1."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory."""
    episode: str | None = None
    """Only this episode's page (an id from `boss episodes ls`), beside the index."""
    out: Path | None = None
    """Where to write the pages (default RUN_DIR/view)."""
    serve: bool = False
    """Serve the pages on 127.0.0.1 after writing them, until Ctrl-C (port 8000, or a free
    one if 8000 is taken; the address is printed)."""
    picture_every: int = 1
    """Re-render a picture every this many steps; between them a page shows the last one.
    Every step is still replayed and checked. A household picture is ~2 KB, a kitchen one
    ~6 KB and ~20 ms to render, so a long kitchen run's pages are smaller and quicker with
    a few steps between pictures."""

    def run_command(self) -> int:
        from boss.episode_log import log_files
        from boss.episode_view import INDEX, episode_page, serve, write_view

        if self.picture_every < 1:
            raise UserError(f"--picture-every must be at least 1, got {self.picture_every}")
        if not log_files(self.run_dir):
            raise UserError(f"{self.run_dir} has no episode logs (episodes/*.mcap)")
        out = self.out or self.run_dir / "view"
        try:
            pages = write_view(self.run_dir, out, self.episode, self.picture_every)
        except KeyError as err:
            raise UserError(err.args[0]) from None
        first = out / (episode_page(self.episode) if self.episode else INDEX)
        print(f"wrote {len(pages)} pages into {out}; open {first}")
        if self.serve:
            serve(out)
        return 0


def _read_episode(run_dir: Path, episode_id: str) -> dict:
    from boss.episode_log import log_files, read_episode

    if not log_files(run_dir):
        raise UserError(f"{run_dir} has no episode logs (episodes/*.mcap)")
    try:
        return read_episode(run_dir, episode_id)
    except KeyError as err:
        raise UserError(err.args[0]) from None


@dataclass(frozen=True)
class EpisodesCommand:
    """Inspect the MCAP episode logs of a run."""

    command: (Annotated[EpisodesLsCommand, tyro.conf.subcommand("ls")]
              | Annotated[EpisodesShowCommand, tyro.conf.subcommand("show")]
              | Annotated[EpisodesStatsCommand, tyro.conf.subcommand("stats")]
              | Annotated[EpisodesVerifyCommand, tyro.conf.subcommand("verify")]
              | Annotated[EpisodesExportCommand, tyro.conf.subcommand("export")]
              | Annotated[EpisodesViewCommand, tyro.conf.subcommand("view")])

    def run_command(self) -> int:
        return self.command.run_command()


def episode_text(episode: dict) -> str:
    meta = episode["meta"]
    lines = [f"episode {meta['episode_id']}: worker {meta['worker_id']}, {meta['floorplan']}, "
             f"policy version {meta.get('policy_version')}, {meta['outcome']}, return "
             f"{meta['return']:.0f} in {meta['length']} steps",
             f"chain: {' -> '.join(meta['chain'])}",
             f"summary: {meta['summary']}   added to the library: {meta['added_skill']}",
             "skill events:"]
    lines += [f"  t={e['t']:<4} {e['event']:<8} {e['annotation']}" for e in episode["skills"]]
    for transcript in (t["transcript"] for t in episode["llm"]):
        if transcript.get("operation") == "propose":
            top = sorted(transcript.get("distribution", {}).items(), key=lambda kv: -kv[1])[:3]
            lines.append(f"LLM proposal after {transcript.get('chain')}: "
                         + "; ".join(f"{p:.2f} {s}" for s, p in top))
        elif transcript.get("operation") == "summarize":
            lines.append(f"LLM summary ({transcript.get('source')}): {transcript.get('summary')}")
    width = max([28, *(len(s["action_name"]) + 2 for s in episode["steps"])])
    lines.append(f"{'t':>4}  {'action':<{width}}{'reward':>7}  language")
    lines += [f"{s['t']:>4}  {s['action_name']:<{width}}{s['reward']:>7.0f}  {s['language']}"
              for s in episode["steps"]]
    return "\n".join(lines)

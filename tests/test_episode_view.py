"""`boss episodes view`: the pages' content (index rows, an episode's steps, pictures, skill
segments and LLM calls at their steps), what a browser draws of them, and bad input. Real runs
of both scenes are viewed in their end-to-end tests (test_cli.py, test_jaco_bootstrap.py)."""

import json
import re
import urllib.request
from pathlib import Path

import pytest
from viewer_check import assert_viewer_shows_the_run

from boss.episode_log import png_bytes, read_episode
from boss.episode_view import episode_data, logged_pictures, replay_of, write_view


def test_an_episode_page_holds_every_step_a_picture_each_and_the_llm_calls_at_their_steps(
        run_dir):
    out, episodes = run_dir
    data = episode_data(read_episode(out, "w1-00000"))
    episode = episodes[0]
    assert [s["t"] for s in data["steps"]] == list(range(episode.length))
    assert [s["reward"] for s in data["steps"]] == episode.rewards
    assert [s["value"] for s in data["steps"]] == episode.values  # V(s, z) per step
    # frames were logged every 4 steps; the others are re-rendered by replaying the episode
    # from its logged start, and every replayed observation equals the logged one
    assert sorted(map(int, data["pictures"])) == list(range(episode.length))
    assert data["replay"] == {"replayed": True, "diverged_at": None}
    assert all(uri.startswith("data:image/png;base64,") for uri in data["pictures"].values())
    assert [(s["annotation"], s["success"]) for s in data["segments"]] == [
        (s.annotation, s.success) for s in episode.segments]
    # the proposal at the step its skill started, the summary at the end
    assert [(x["operation"], x["t"]) for x in data["llm"]] == [
        ("propose", episode.segments[1].start), ("summarize", episode.length)]
    assert data["llm"][0]["chosen"] == episode.chain[1]  # what the loop drew from it


def test_a_replay_redraws_the_logged_frames_exactly_and_says_where_a_log_leaves_it(
        run_dir):
    """The replayed pictures at the logged frames' steps are those frames, byte for byte
    (the map beside the agent's view); an episode whose actions no longer lead to its logged
    observations keeps its pictures up to there and says where it diverged."""
    import copy

    from boss.envs.scene import scene_of

    out, episodes = run_dir
    logged = read_episode(out, "w1-00000")
    meta, steps = logged["meta"], sorted(logged["steps"], key=lambda s: s["t"])
    assert meta["start_state"] == episodes[0].start_state and "start" in meta["start_state"]
    scene = scene_of(meta["floorplan"])
    replayed = [picture for _, picture in replay_of(logged)]
    assert len(replayed) == len(steps) + 1  # before every action, and after the last
    frames = logged_pictures(logged)
    assert len(frames) >= 2
    for t, png in frames.items():
        assert png_bytes(replayed[t]) == png
    view = scene.picture_of_step(steps[0])  # the agent's view alone
    assert replayed[0].shape[1] > view.shape[1]  # the map beside it
    sparse = episode_data(logged, picture_every=3)  # every step replayed, every 3rd drawn
    assert set(map(int, sparse["pictures"])) == {t for t in range(len(steps))
                                                  if t % 3 == 0 or t in frames}

    bent = copy.deepcopy(logged)
    moved = next(t for t in range(len(steps) - 1)
                 if steps[t]["action_name"] in ("move_ahead", "rotate_left", "rotate_right"))
    turn = {"rotate_left": "rotate_right"}.get(steps[moved]["action_name"], "rotate_left")
    bent_steps = sorted(bent["steps"], key=lambda s: s["t"])
    bent_steps[moved]["action"] = next(a for a in range(scene.actions.num_actions)
                                       if scene.actions.name(a) == turn)
    data = episode_data(bent)
    assert data["replay"] == {"replayed": True, "diverged_at": moved + 1}
    shown = set(map(int, data["pictures"]))
    assert shown == set(range(moved + 1)) | set(frames)


def test_the_viewer_is_self_contained_and_filters_by_worker_outcome_library(run_dir,
                                                                            tmp_path):
    out, _ = run_dir
    pages = write_view(out, tmp_path / "view")
    assert [p.name for p in pages] == ["index.html", "w1-00000.html", "w1-00001.html",
                                       "w1-00002.html"]
    for page in pages:  # nothing fetched at view time
        text = page.read_text()
        assert not re.search(r'(src|href)="(https?:)?//', text)
    index = pages[0].read_text()
    rows = json.loads(re.search(r"const EPISODES = (.*?);\n", index).group(1))
    assert [r["id"] for r in rows] == ["w1-00000", "w1-00001", "w1-00002"]
    assert all(f'id="f-{key}"' in index for key in ("worker", "outcome", "library", "chain"))
    only = write_view(out, tmp_path / "one", "w1-00001")
    assert [p.name for p in only] == ["index.html", "w1-00001.html"]


def test_a_browser_draws_the_index_and_an_episode_at_a_step(boss, run_dir, tmp_path):
    out, _ = run_dir
    seen = assert_viewer_shows_the_run(out, tmp_path / "view", boss, expect_llm=True)
    assert seen["index"].stat().st_size > 0 and seen["episode"].stat().st_size > 0


def test_view_refuses_bad_input_in_one_line(boss, run_dir, tmp_path):
    out, _ = run_dir
    empty = boss("episodes", "view", str(tmp_path))
    assert empty.returncode == 1 and "has no episode logs" in empty.stderr
    missing = boss("episodes", "view", str(out), "--episode", "nope", "--out",
                   str(tmp_path / "v"))
    assert missing.returncode == 1 and "no episode 'nope'" in missing.stderr
    wrong = boss("episodes", "view", str(out), "--serve", "yes")
    assert wrong.returncode != 0 and wrong.stdout == ""


def test_serve_answers_on_loopback(run_dir, tmp_path):
    import threading
    from http.server import ThreadingHTTPServer

    from boss import episode_view

    out, _ = run_dir
    write_view(out, tmp_path / "view")
    servers = []
    original = ThreadingHTTPServer.__init__

    def remember(self, *args, **kwargs):  # the server serve() starts, to stop it afterwards
        original(self, *args, **kwargs)
        servers.append(self)

    ThreadingHTTPServer.__init__ = remember
    try:
        taken = ThreadingHTTPServer(("127.0.0.1", 0), None)  # serve() must move aside
        servers.clear()
        thread = threading.Thread(target=episode_view.serve,
                                  args=(tmp_path / "view", taken.server_address[1]),
                                  daemon=True)
        thread.start()
        for _ in range(100):
            if servers:
                break
            threading.Event().wait(0.05)
        host, port = servers[0].server_address[:2]
        assert host == "127.0.0.1" and port != taken.server_address[1]
        taken.server_close()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/index.html", timeout=10) as page:
            assert b"const EPISODES" in page.read()
    finally:
        ThreadingHTTPServer.__init__ = original
        for server in servers:
            server.shutdown()


@pytest.mark.slow  # ~3 min: a real run long enough for the shipped policy to chain skills
def test_a_real_boss_run_s_pages_show_the_llm_at_the_steps_it_was_asked(boss, household_dataset,
                                                                          tmp_path):
    """The shipped policy practising with the packaged Gemma for 800 steps completes
    primitives, so the LLM is asked for next skills and names: the browser must show those
    transcripts on a page of that real run (the tiny end-to-end runs may make no LLM call)."""
    shipped = Path(__file__).resolve().parents[1] / "src/boss/pretrained/household-60k.pt"
    run = tmp_path / "run"
    result = boss("bootstrap", "household", "--checkpoint", str(shipped), "--dataset",
                  str(household_dataset), "--out", str(run), "--num-env-steps", "800",
                  "--num-workers", "1", "--warmup-episodes", "5", "--frame-every", "0",
                  timeout=900)
    assert result.returncode == 0, result.stderr[-2000:]
    seen = assert_viewer_shows_the_run(run, tmp_path / "view", boss, expect_llm=True)
    assert seen["llm_shown"]

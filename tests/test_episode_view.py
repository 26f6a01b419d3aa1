"""`boss episodes view`: the pages' content (index rows, an episode's steps, pictures, skill
segments and LLM calls at their steps), what a browser draws of them, and bad input. Real runs
of both scenes are viewed in their end-to-end tests (test_cli.py, test_jaco_bootstrap.py)."""

import json
import re
import urllib.request
from pathlib import Path

import pytest
from test_cli import boss
from test_episode_log import run_dir  # noqa: F401 (the fixture: 3 logged household episodes)
from viewer_check import assert_viewer_shows_the_run

from boss.episode_log import read_episode
from boss.episode_view import episode_data, write_view


def test_an_episode_page_holds_every_step_a_picture_each_and_the_llm_calls_at_their_steps(
        run_dir):  # noqa: F811
    out, episodes = run_dir
    data = episode_data(read_episode(out, "w1-00000"))
    episode = episodes[0]
    assert [s["t"] for s in data["steps"]] == list(range(episode.length))
    assert [s["reward"] for s in data["steps"]] == episode.rewards
    assert [s["value"] for s in data["steps"]] == episode.values  # V(s, z) per step
    # frames were logged every 4 steps; the household re-renders the others from their state
    assert sorted(map(int, data["pictures"])) == list(range(episode.length))
    assert all(uri.startswith("data:image/png;base64,") for uri in data["pictures"].values())
    assert [(s["annotation"], s["success"]) for s in data["segments"]] == [
        (s.annotation, s.success) for s in episode.segments]
    # the proposal at the step its skill started, the summary at the end
    assert [(x["operation"], x["t"]) for x in data["llm"]] == [
        ("propose", episode.segments[1].start), ("summarize", episode.length)]


def test_the_viewer_is_self_contained_and_filters_by_worker_outcome_library(run_dir,  # noqa: F811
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


def test_a_browser_draws_the_index_and_an_episode_at_a_step(run_dir, tmp_path):  # noqa: F811
    out, _ = run_dir
    seen = assert_viewer_shows_the_run(out, tmp_path / "view", boss, expect_llm=True)
    assert seen["index"].stat().st_size > 0 and seen["episode"].stat().st_size > 0


def test_view_refuses_bad_input_in_one_line(run_dir, tmp_path):  # noqa: F811
    out, _ = run_dir
    empty = boss("episodes", "view", str(tmp_path))
    assert empty.returncode == 1 and "has no episode logs" in empty.stderr
    missing = boss("episodes", "view", str(out), "--episode", "nope", "--out",
                   str(tmp_path / "v"))
    assert missing.returncode == 1 and "no episode 'nope'" in missing.stderr
    wrong = boss("episodes", "view", str(out), "--serve", "yes")
    assert wrong.returncode != 0 and wrong.stdout == ""


def test_serve_answers_on_loopback(run_dir, tmp_path):  # noqa: F811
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
def test_a_real_boss_run_s_pages_show_the_llm_at_the_steps_it_was_asked(household_dataset,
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

"""What a run's episode logs must give a user who looks inside them: files a strict
third-party MCAP checker passes, and `boss episodes view` pages that a real browser (headless
Chromium) draws with the picture, the skill lane and the LLM's transcripts. Shared by the
end-to-end tests of both scenes (a real run each) and tests/test_episode_view.py."""

from __future__ import annotations

import io
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def doctor_findings(path: Path) -> tuple[dict, object]:
    """pymcap-cli's ``doctor`` (an independent, strict MCAP checker) on ``path``: findings
    by severity, and its report."""
    from pymcap_cli.doctor import McapDoctor, Severity

    with open(path, "rb") as stream:
        report = McapDoctor().examine(stream, path.stat().st_size, str(path))
    return {severity: [f"{f.code.name}: {f.message}" for f in report.findings
                       if f.severity == severity] for severity in Severity}, report


def assert_logs_pass_the_checker(run_dir: Path) -> None:
    from pymcap_cli.doctor import Severity

    files = sorted((run_dir / "episodes").glob("*.mcap"))
    assert files
    for path in files:
        findings, report = doctor_findings(path)
        assert findings[Severity.ERROR] == [] and findings[Severity.WARNING] == [], path.name
        assert report.message_count > 0


def browser(url: str, out: Path, size: tuple[int, int] = (1280, 900)) -> tuple[str, np.ndarray]:
    """The DOM after the page's scripts ran, and a screenshot, from headless Chromium."""
    from PIL import Image

    if CHROMIUM is None:
        raise RuntimeError("no chromium on this machine: ./install.sh installs Debian's")
    flags = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             "--allow-file-access-from-files", f"--window-size={size[0]},{size[1]}"]
    dom = subprocess.run([*flags, "--virtual-time-budget=3000", "--dump-dom", url],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    subprocess.run([*flags, f"--screenshot={out}", url], capture_output=True, timeout=120,
                   check=True)
    return dom, np.asarray(Image.open(io.BytesIO(out.read_bytes())).convert("RGB"))


def assert_viewer_shows_the_run(run_dir: Path, out: Path, boss, expect_llm: bool | None = None
                                ) -> dict:
    """`boss episodes view` of ``run_dir`` opened in headless Chromium: the index lists every
    episode; an episode page at a chosen step shows a picture, the skill lane and an LLM
    transcript (``expect_llm``: one must exist; None: if the run's logs hold any); neither
    screenshot is blank. Returns what it saw."""
    import json

    result = boss("episodes", "view", str(run_dir), "--out", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    listing = boss("episodes", "ls", str(run_dir)).stdout.strip().splitlines()[1:]
    dom, shot = browser((out / "index.html").as_uri(), out / "index.png")
    assert f"{len(listing)} of {len(listing)} episodes" in dom
    assert dom.count('<a href="episodes/') == len(listing)
    assert shot.std() > 10  # not a blank page
    pages = sorted((out / "episodes").glob("*.html"))
    assert len(pages) == len(listing)

    def data(page: Path) -> dict:  # the page's embedded episode
        text = page.read_text()
        return json.loads(re.search(r"const EPISODE = (.*?);\n", text).group(1))

    # the longest episode with an LLM transcript (if there are any), at its middle step
    with_llm = [p for p in pages if data(p)["llm"]]
    if expect_llm is None:
        expect_llm = bool(with_llm)
    assert with_llm or not expect_llm, "no episode page holds an LLM transcript"
    candidates = with_llm or pages
    page = max(candidates, key=lambda p: len(data(p)["steps"]))
    episode = data(page)
    t = len(episode["steps"]) // 2
    # every step has a picture of its own: logged, or re-rendered by replaying the episode
    # from its logged start, whose observations all equal the logged ones
    assert episode["replay"] == {"replayed": True, "diverged_at": None}
    assert sorted(map(int, episode["pictures"])) == list(range(len(episode["steps"])))
    dom, shot = browser(page.as_uri() + f"#t={t}", out / "episode.png")
    assert f"step {t} of {len(episode['steps'])}" in dom
    assert re.search(r'<img id="picture"[^>]* src="data:image/png;base64,', dom)
    assert f'<p id="picture-note">step {t}</p>' in dom
    assert len(re.findall(r'<div class="segment (success|failure)"', dom)) == len(
        episode["segments"]) > 0
    if expect_llm:
        shown = re.findall(r'<details class="llm[^"]*" id="llm-\d+"', dom)  # not the script's
        assert len(shown) == len(episode["llm"]) > 0
        if any("chosen" in x for x in episode["llm"]):  # the skill drawn from a proposal
            assert "; drew <b>" in dom
    if any(s["value"] is not None for s in episode["steps"]):  # V(s, z) logged: its line
        assert re.search(r'<svg id="values"[^>]*>\s*<polyline', dom)
        assert f'<td id="value">{episode["steps"][t]["value"]:.4f}</td>' in dom
    assert shot.std() > 10
    return {"index": out / "index.png", "episode": out / "episode.png", "page": page,
            "llm_shown": expect_llm}


def assert_replay_redraws_the_logged_frames(run_dir: Path) -> int:
    """Replaying a real run's episodes from their logged start states gives the logged
    ``/frame`` pictures byte for byte (so the re-rendered steps between them show what the
    run saw). Returns how many frames were compared."""
    from boss.episode_log import png_bytes, read_episodes, read_file_episodes
    from boss.episode_view import logged_pictures, replay_of

    compared = 0
    for file in dict.fromkeys(m["file"] for m in read_episodes(run_dir)):
        for episode in read_file_episodes(Path(file)).values():
            replay = list(replay_of(episode))
            for t, png in logged_pictures(episode).items():
                assert png_bytes(replay[t][1]) == png, (episode["meta"]["episode_id"], t)
                compared += 1
    assert compared > 0
    return compared

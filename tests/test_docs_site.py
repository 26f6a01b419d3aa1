"""The docs site: the README stays short, `mkdocs build --strict` passes, and the built home
page and a results page open in headless Chromium with what they should show."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from viewer_check import CHROMIUM, browser

from boss.app.cli_reference import command_paths

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_is_short():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 300


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "DISABLE_MKDOCS_2_WARNING": "true"}
    built = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                            "--site-dir", str(out)], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=600)
    assert built.returncode == 0, built.stderr[-3000:]
    assert "WARNING" not in built.stderr, built.stderr[-3000:]
    return out


def test_the_site_has_a_page_per_results_folder_and_the_cli_reference(site):
    folders = [p.name for p in (ROOT / "docs" / "results").iterdir() if p.is_dir()]
    assert folders
    for name in folders:
        assert (site / "results" / name / "index.html").is_file(), name
    reference = (site / "reference" / "cli" / "index.html").read_text()
    for path in command_paths():
        words = path[:-1] if path[0] in ("tasks", "floorplans") else path
        assert f"usage: boss {' '.join(words)}" in reference, path


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (./install.sh installs Debian's)")
def test_the_home_page_and_a_results_page_open_in_a_browser(site, tmp_path):
    dom, shot = browser((site / "index.html").as_uri(), tmp_path / "home.png")
    assert "What the main job prints" in dom and "No Bootstrap (matched)" in dom
    assert 'src="viewer/episode.png"' in dom and shot.std() > 10
    dom, shot = browser((site / "results" / "quickstart" / "index.html").as_uri(),
                        tmp_path / "quickstart.png")
    assert "Protocol" in dom and "BOSS-Rand" in dom and "unseen-0" in dom
    assert shot.std() > 10

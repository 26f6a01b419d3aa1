"""What a user's terminal shows: a first run on a fresh machine prints nothing of Ray's (its
token is written quietly), and the commands that load the LLM print none of llama.cpp's log
lines and no traceback at exit."""

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

from support import TEST_REPLAY_ROWS, assert_no_ray_log_line

BOSS = str(Path(sys.executable).parent / "boss")


def run(*args, home: Path | None = None, timeout: int = 600):
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    if home is not None:
        env["HOME"] = str(home)
        env.pop("RAY_AUTH_TOKEN", None)
        env.pop("RAY_AUTH_TOKEN_PATH", None)
    return subprocess.run([BOSS, *args], capture_output=True, text=True, env=env,
                          timeout=timeout)


def test_a_first_run_on_a_machine_without_a_ray_token_prints_nothing_of_rays(
        household_checkpoint, tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    result = run("bootstrap", "household", "--checkpoint", str(household_checkpoint),
                 "--out", str(tmp_path / "run"), "--num-env-steps", "60", "--no-llm",
                 "--next-skill", "random", "--num-workers", "1", "--envs-per-worker", "2",
                 "--warmup-episodes", "0", "--updates-per-episode", "1",
                 "--max-steps-per-primitive", "20",
                 "--replay-capacity-rows", str(TEST_REPLAY_ROWS), home=home)
    assert result.returncode == 0, result.stderr[-2000:]
    token = home / ".ray" / "auth_token"
    assert token.is_file() and len(token.read_text()) == 64
    assert stat.S_IMODE(token.stat().st_mode) == 0o600
    assert "authentication" not in (result.stdout + result.stderr).lower()
    assert_no_ray_log_line(result)


def test_the_llm_commands_print_no_llama_cpp_line_and_no_traceback_at_exit(tmp_path):
    skills = tmp_path / "skills.txt"
    skills.write_text("Pick up the mug.\nHeat the mug.\nPut the mug on the table.\n")
    propose = run("llm", "propose", "--skills", str(skills), "--chain", "Pick up the mug.",
                  "--json")
    assert propose.returncode == 0, propose.stderr[-2000:]
    assert json.loads(propose.stdout)["distribution"]
    summary = run("llm", "summarize", "--steps", "Pick up the mug.", "Heat the mug.")
    assert summary.returncode == 0, summary.stderr[-2000:]
    for result in (propose, summary):
        assert result.stderr.strip() == "", result.stderr[-2000:]
        assert "llama_" not in result.stdout

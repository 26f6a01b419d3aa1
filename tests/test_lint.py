"""The code base stays lint-clean (ruff, configured in pyproject.toml)."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_is_clean():
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or "ruff"
    result = subprocess.run([ruff, "check", "src", "tests", "benchmarks", "learner", "actors",
                             "llm_service"], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_import_layers_hold():
    """The contracts in pyproject.toml: the core imports no learner, actors, LLM service or
    Ray; learner and LLM service are independent layers below the actors."""
    lint = Path(sys.executable).parent / "lint-imports"
    result = subprocess.run([str(lint)], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0 and "0 broken" in result.stdout, result.stdout[-3000:]


def test_help_and_tasks_load_neither_torch_nor_ray():
    probe = ("import sys; from boss.cli import main\n"
             "for argv in (['--help'], ['tasks', 'household'], ['tasks', 'jaco']):\n"
             "    sys.argv = ['boss', *argv]\n"
             "    try: main()\n"
             "    except SystemExit: pass\n"
             "heavy = ('torch', 'ray', 'tensordict')\n"
             "print('HEAVY', sorted(m for m in heavy if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "HEAVY []" in result.stdout and "unseen-0" in result.stdout, result.stdout[-500:]
    assert "clean the black bowl" in result.stdout

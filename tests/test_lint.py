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


def test_the_core_layer_lists_every_core_module():
    """The layers contract names the core's modules one by one (import-linter has no "all but
    boss.app"): a new module under src/boss must join that list, or its imports go unchecked."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = next(c for c in config["contracts"] if c["type"] == "layers")["layers"]
    assert layers[0] == "boss.app"
    core = {name.strip() for name in layers[-1].split(":")}
    on_disk = {f"boss.{p.stem}" for p in (ROOT / "src" / "boss").iterdir()
               if p.name != "__init__.py" and not p.name.startswith((".", "_"))
               and (p.suffix == ".py" or (p / "__init__.py").exists())}
    assert on_disk - {"boss.app"} == core


def test_help_and_tasks_load_neither_torch_nor_ray():
    probe = ("import sys; from boss.app.cli import main\n"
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

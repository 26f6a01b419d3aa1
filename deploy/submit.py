"""Entry script for `ray submit deploy/cluster.yaml deploy/submit.py -- <boss bootstrap args>`.

`ray submit` copies this file to the head node and runs it there with `python` (the system's,
not ours) and the arguments after `--`. Where that Python cannot import boss, the script runs
itself again with the Python of the repository's virtual environment on the head
(`$BOSS_HOME/.venv`, default `~/boss`, where `deploy/cluster.yaml` puts it). It joins the
running cluster and starts `boss bootstrap SCENE <args>`, whose actors Ray spreads over the
nodes. SCENE is the first argument where it names a scene (`jaco`), else the household;
`--ray-address auto` is added unless given.
"""

import os
import sys
from pathlib import Path


def venv_python() -> Path:
    return Path(os.environ.get("BOSS_HOME", "~/boss")).expanduser() / ".venv" / "bin" / "python"


def main(argv: list[str]) -> int:
    try:
        from boss.app.cli import main as boss
    except ImportError:  # the system's Python: run again with the venv's
        python = venv_python()
        if not python.exists() or Path(sys.executable).resolve() == python.resolve():
            print(f"boss: error: {python} cannot run boss; run ./install.sh in "
                  f"{python.parent.parent.parent} on the head node (ray up does)", file=sys.stderr)
            return 1
        os.execv(python, [str(python), str(Path(__file__).resolve()), *argv])

    from boss.envs.scene import scene_names

    args = list(argv)
    scene = args.pop(0) if args[:1] and args[0] in scene_names() else "household"
    if "--ray-address" not in args:
        args += ["--ray-address", "auto"]
    return boss(["bootstrap", scene, *args])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

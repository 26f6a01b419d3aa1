"""The CLI reference, generated from the commands' settings: every runnable ``boss`` command
with the help tyro builds from its dataclasses (the docs site's reference page)."""

from __future__ import annotations

import contextlib
import io
import os
import typing

from boss.app import cli

# the commands that take the scene as a positional argument
_BY_SCENE = ("tasks", "floorplans")
_SCENES = ("household", "jaco")


def _subcommands(union) -> dict[str, type]:
    out = {}
    for member in typing.get_args(union):
        cls, *meta = typing.get_args(member)
        out[meta[0].name] = cls
    return out


def command_classes() -> dict[tuple[str, ...], type]:
    """Every runnable command's class by its words (``("report", "jaco")``), as tyro builds
    them; a command that takes the scene as its argument once per scene."""
    found: dict[tuple[str, ...], type] = {}

    def walk(path: tuple[str, ...], cls) -> None:
        hints = typing.get_type_hints(cls, include_extras=True)
        if "command" in hints:
            for name, sub in _subcommands(hints["command"]).items():
                walk((*path, name), sub)
        elif path[0] in _BY_SCENE:
            found.update({(*path, scene): cls for scene in _SCENES})
        else:
            found[path] = cls

    for name, cls in _subcommands(cli.Command).items():
        walk((name,), cls)
    return found


def command_paths() -> list[tuple[str, ...]]:
    """Every runnable command by its words."""
    return list(command_classes())


def _words(path: tuple[str, ...]) -> tuple[str, ...]:
    """The command's words without the scene a by-scene command takes as its argument."""
    return path[:-1] if path[0] in _BY_SCENE else path


def help_text(path: tuple[str, ...], width: int = 100) -> str:
    """What ``boss PATH --help`` prints."""
    out = io.StringIO()
    previous = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width)
    try:
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            cli.parse([*_words(path), "--help"])
    finally:
        if previous is None:
            os.environ.pop("COLUMNS")
        else:
            os.environ["COLUMNS"] = previous
    return out.getvalue().rstrip()


def reference_markdown() -> str:
    parts = ["# CLI reference", "",
             "Generated from the commands' settings when the site is built: each block is what "
             "`boss COMMAND --help` prints.", ""]
    for path in command_paths():
        if path[0] in _BY_SCENE and path[-1] != _SCENES[0]:
            continue  # one block for both scenes: the scene is its positional argument
        parts += [f"## boss {' '.join(_words(path))}", "", "```text", help_text(path), "```", ""]
    return "\n".join(parts)

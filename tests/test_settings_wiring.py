"""Every setting of every `boss` command reaches the component that uses it.

The commands are walked the way tyro builds them (subcommands, nested configs, prefixes), so
a setting added to any config is tested without a line here. For each non-positional setting
the command runs twice in-process with its components replaced by recorders: once with the
defaults, once with that setting at another value. The two runs must differ in what the
components were given (or printed), and where the setting belongs to a config dataclass, the
component must have received a config holding the new value. The components' own behaviour
under each setting is other tests' business (e.g. test_bootstrap.py for the loop's)."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import typing
from pathlib import Path

import pytest
import tyro

from boss.app.cli_reference import command_classes
from boss.envs.scene import get_scene


class Stop(Exception):
    """Raised by the last component a command calls: what it was given is recorded."""


STOP = Stop
OUT = "/tmp/boss-wiring/out"


class _Answer:
    def __init__(self, value, transcript):
        self.value, self.transcript = value, transcript


class FakeLLMService:
    """What `boss llm` prints from, without a model."""

    def __init__(self, config, prompts):
        self.config, self.prompts = config, prompts

    def propose(self, library, chain):
        return _Answer([1 / len(library)] * len(library),
                       {"mode": self.config.mode, "latency_ms": 1.0, "model": "m"})

    def summarize(self, steps):
        return _Answer("A named chain.", {"source": "llm", "latency_ms": 1.0, "attempts": []})


def _fake_episode_run():
    return {"ok": True, "checks": [], "files": 0, "files_cut_short": [], "status": "complete"}


# command path -> (arguments every run needs, components replaced: "module:attr" -> what the
# recorder returns (a class: what it builds), or STOP to end the command there)
COMMANDS = {
    ("quickstart",): ([], {"boss.app.main_job:run_main_job": STOP}),
    ("soak",): ([], {"boss.app.soak:run_soak": STOP}),
    ("pretrain",): (["--dataset", "d", "--out", OUT], {"learner.pretrain:pretrain": STOP}),
    ("eval-skills",): (["--checkpoint", "c.pt"],
                       {"learner.checkpoint:evaluate_checkpoint": {"report": 1},
                        "boss.app.cli:skills_table": "table"}),
    ("eval",): (["--checkpoint", "c.pt", "--planner", "saycan-p"],
                {"boss.zero_shot:check_evaluation": None, "llm_service.planner:make_planner": None,
                 "learner.checkpoint:evaluate_checkpoint": {"report": 1},
                 "boss.zero_shot:tasks_table": "table"}),
    ("report", "publish"): (["r", "d"], {"boss.app.report:publish_report": STOP}),
    ("report", "curve"): (["r", "--out", "o"], {"boss.app.curve:budget_curve": STOP}),
    ("llm", "propose"): (["--skills", "SKILLS", "--chain", "Pick up the mug."],
                         {"llm_service.service:LLMService": FakeLLMService}),
    ("llm", "summarize"): (["--steps", "Pick up the mug.", "Heat the mug."],
                           {"llm_service.service:LLMService": FakeLLMService}),
    ("episodes", "stats"): (["run"], {"boss.episode_log:log_files": ["f"],
                                      "boss.episode_log:episode_stats": {"episodes": 1}}),
    ("episodes", "verify"): (["run"], {"boss.episode_verify:verify_run": _fake_episode_run()}),
    ("episodes", "show"): (["run", "e1"], {"boss.app.episodes_cli:_read_episode": {"meta": {}},
                                           "boss.app.episodes_cli:episode_text": "text"}),
    ("episodes", "export"): (["run", "e1", "--gif", "a.gif"],
                             {"boss.app.episodes_cli:_read_episode": {},
                              "boss.episode_view:export_gif": 3}),
    ("episodes", "view"): (["run"], {"boss.episode_log:log_files": ["f"],
                                     "boss.episode_view:write_view": ["p"],
                                     "boss.episode_view:serve": None}),
}
for _scene in ("household", "jaco"):
    COMMANDS[("dataset", _scene)] = (["--out", OUT], {f"scene:{_scene}:generate_dataset": STOP})
    COMMANDS[("bootstrap", _scene)] = (["--checkpoint", "c.pt", "--out", OUT],
                                       {"actors.launch:bootstrap": STOP})
    COMMANDS[("report", _scene)] = ([], {"boss.app.report:run_report": STOP})
    COMMANDS[("tasks", _scene)] = ([], {f"scene:{_scene}:suite_text": "t",
                                        f"scene:{_scene}:suite_dict": {}})
    COMMANDS[("floorplans", _scene)] = ([], {f"scene:{_scene}:layouts_text": "l"})
# commands without settings of their own (only positional inputs)
NO_SETTINGS = {("checkpoint", "info"), ("checkpoint", "slim"), ("episodes", "ls")}
# a layout another scene owns is refused before any component runs: each scene's other layout
LAYOUT_VALUE = {"household": "unseen-1", "jaco": "jaco-val"}


def _command_classes() -> dict[tuple[str, ...], type]:
    """Every runnable command class by its path (``("report", "jaco")``; tasks and floorplans
    take the scene as a positional: one path per scene)."""
    return command_classes()


def _markers(hint) -> tuple:
    return typing.get_args(hint)[1:] if typing.get_origin(hint) is typing.Annotated else ()


def _bare(hint):
    return typing.get_args(hint)[0] if typing.get_origin(hint) is typing.Annotated else hint


@dataclasses.dataclass(frozen=True)
class Setting:
    flag: str  # "--llm.num-samples"
    path: tuple[str, ...]  # dataclass field names from the command down ("llm", "num_samples")
    hint: object
    default: object
    in_config: bool  # a field of a config dataclass (not of the command itself)


def _settings(cls, prefix: str = "", path=(), omit: bool = False, in_config=False,
              instance=None):
    """``instance``: the nested config's default as its command holds it (its values are the
    defaults, e.g. the shipped policy's network sizes for the main job)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        markers = _markers(hint)
        if tyro.conf.Positional in markers or tyro.conf.Suppress in markers or (
                f.name == "command"):
            continue
        omitted = omit or tyro.conf.OmitArgPrefixes in markers
        bare = _bare(hint)
        default = (getattr(instance, f.name) if instance is not None else
                   f.default if f.default is not dataclasses.MISSING else
                   f.default_factory() if f.default_factory is not dataclasses.MISSING
                   else dataclasses.MISSING)
        if dataclasses.is_dataclass(bare):
            yield from _settings(bare, prefix if omitted else f"{prefix}{f.name}.",
                                 (*path, f.name), omitted, in_config=True,
                                 instance=default if dataclasses.is_dataclass(default) else None)
        elif default is not dataclasses.MISSING:  # a required input is in every run's args
            # a name of its own (tyro.conf.arg(name=...): CIC's --cic-* flags), else the field's
            named = next((m.name for m in markers if getattr(m, "name", None)), None)
            yield Setting(f"--{prefix}{named or f.name.replace('_', '-')}", (*path, f.name),
                          hint, default, in_config)


def _other_value(setting: Setting, scene: str = "household") -> tuple[list[str], object]:
    """Arguments setting ``setting`` to a value other than its default, and that value."""
    hint, default = _bare(setting.hint), setting.default
    options = ([] if typing.get_origin(hint) is tuple
               else [a for a in typing.get_args(hint) if a is not type(None)])
    if hint is bool:
        if not default:
            return [setting.flag], True
        head, _, name = setting.flag[2:].rpartition(".")
        return [f"--{head + '.' if head else ''}no-{name}"], False
    literal = next((o for o in [hint, *options] if typing.get_origin(o) is typing.Literal), None)
    if literal is not None:
        value = next(a for a in typing.get_args(literal) if a != default)
        return [setting.flag, str(value)], value
    if setting.path[-1] == "scene":
        return [setting.flag, "jaco"], "jaco"
    if setting.path[-1] in ("floorplan", "floorplans"):
        layout = LAYOUT_VALUE[scene]
        value = layout if setting.path[-1] == "floorplan" else (layout,)
        return [setting.flag, layout], value
    kind = options[0] if options else hint
    if typing.get_origin(kind) is tuple:
        item = typing.get_args(kind)[0]
        value = (item(7) if item in (int, float) else "x",)
        return [setting.flag, str(value[0])], value
    if kind is int:
        value = (default or 0) + 1
    elif kind is float:
        value = (default or 0.25) * 2
    elif kind is Path:
        value = Path("/tmp/boss-wiring/other")
    else:
        value = "other"
    return [setting.flag, str(value)], value


def _run(path, args, patches, monkeypatch, skills: Path):
    """Run ``boss PATH ARGS`` with ``patches`` recording; returns (calls, stdout). The command
    class is parsed on its own, as `boss` parses it below the subcommand names (building the
    whole parser for every run would take most of this module's time)."""
    calls = []

    def recorder(name, result):
        def record(*a, **kw):
            calls.append((name, a, kw))
            if result is STOP:
                raise Stop
            return result(*a, **kw) if isinstance(result, type) else result
        return record

    with monkeypatch.context() as m:
        for target, result in patches.items():
            if target.startswith("scene:"):
                _, scene, attribute = target.split(":")
                m.setattr(get_scene(scene), attribute, recorder(target, result))
            else:
                module, attribute = target.split(":")
                m.setattr(f"{module}.{attribute}", recorder(target, result))
        argv = list(path[1:]) if path[0] in ("tasks", "floorplans") else []
        argv += [str(skills) if a == "SKILLS" else a for a in args]
        stdout = io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.suppress(Stop):
            command = tyro.cli(COMMAND_CLASSES[path], args=argv,
                               config=(tyro.conf.OmitSubcommandPrefixes,))
            assert command.run_command() == 0, argv
    return calls, stdout.getvalue()


def _holds(calls, path: tuple[str, ...], value) -> bool:
    """Whether some dataclass given to a component has ``value`` at ``path`` (the leading
    field names may be a command's, absent from the component's config)."""
    def configs(obj):
        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            yield obj
            for f in dataclasses.fields(obj):
                yield from configs(getattr(obj, f.name))

    for _, args, kwargs in calls:
        for arg in [*args, *kwargs.values()]:
            for config in configs(arg):
                names = {f.name for f in dataclasses.fields(config)}
                if path[-1] in names and getattr(config, path[-1]) == value:
                    return True
    return False


COMMAND_CLASSES = _command_classes()
CASES = [(path, setting) for path, cls in sorted(COMMAND_CLASSES.items())
         for setting in _settings(cls)]
_DEFAULT_RUNS: dict[tuple[str, ...], tuple] = {}


@pytest.fixture(scope="module")
def skills(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("wiring") / "skills.txt"
    path.write_text("Pick up the mug.\nHeat the mug.\n")
    # the inputs the commands' args name, there for the commands' own checks of them (the
    # components that would read them are replaced)
    (path.parent / "c.pt").write_bytes(b"")
    (path.parent / "d").mkdir()
    (path.parent / "d" / "manifest.json").write_text("{}")
    return path


def test_every_command_is_covered():
    commands = set(COMMAND_CLASSES)
    assert commands - NO_SETTINGS == set(COMMANDS)
    assert len(CASES) > 150  # every setting of every command, not a sample


@pytest.mark.parametrize("path, setting", CASES, ids=[f"{' '.join(p)} {s.flag}" for p, s in CASES])
def test_a_non_default_setting_reaches_its_component(path, setting, monkeypatch, skills):
    args, patches = COMMANDS[path]
    monkeypatch.chdir(skills.parent)
    if path not in _DEFAULT_RUNS:
        _DEFAULT_RUNS[path] = _run(path, args, patches, monkeypatch, skills)
    default = _DEFAULT_RUNS[path]
    extra, value = _other_value(setting, "jaco" if "jaco" in path else "household")
    changed = _run(path, [*args, *extra], patches, monkeypatch, skills)
    assert changed != default, f"{setting.flag} {extra[1:]} changed nothing the components see"
    if setting.in_config:
        assert _holds(changed[0], setting.path, value), (
            f"no component received {'.'.join(setting.path)} = {value!r}")

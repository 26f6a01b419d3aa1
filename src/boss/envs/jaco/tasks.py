"""The Jaco kitchen's evaluation suite: the paper's four real-robot tasks, posed in the held-out
table arrangement, and the primitive skill library BOSS starts from there."""

from __future__ import annotations

from dataclasses import dataclass

from boss.envs.jaco.language import PHRASES
from boss.envs.jaco.skills import JacoSkill
from boss.envs.jaco.spec import LAYOUT

ARRANGEMENT = "eval"

PICK = JacoSkill("pick")
TO_SINK, TO_RACK, TO_PLATE = (JacoSkill("put", target=t) for t in ("sink", "rack", "plate"))


@dataclass(frozen=True)
class JacoTask:
    instruction: str
    skills: tuple[JacoSkill, ...]

    @property
    def primitives(self) -> tuple[str, ...]:
        """The library annotation of each primitive, in order."""
        return tuple(library_text(s) for s in self.skills)

    @property
    def length(self) -> int:
        return len(self.skills)

    @property
    def floorplan(self) -> str:
        """The scene the task is posed in (household tasks name their floorplan)."""
        return LAYOUT


TASKS = (
    JacoTask("clean the black bowl", (PICK, TO_SINK)),
    JacoTask("put the black bowl in the dish rack", (PICK, TO_RACK)),
    JacoTask("clean the black bowl and put it in the dish rack", (PICK, TO_SINK, PICK, TO_RACK)),
    JacoTask("clean the black bowl and put it on the gray plate",
             (PICK, TO_SINK, PICK, TO_PLATE)),
)


def library_text(skill: JacoSkill) -> str:
    """The annotation a primitive has in the library: its first phrasing."""
    return PHRASES[str(skill)][0]


def skill_library() -> list[tuple[str, JacoSkill]]:
    """(annotation, primitive) of the kitchen's primitives, those the tasks use."""
    seen: dict[str, JacoSkill] = {}
    for task in TASKS:
        for skill in task.skills:
            seen.setdefault(library_text(skill), skill)
    return list(seen.items())


@dataclass(frozen=True)
class JacoSuite:
    """The kitchen's evaluation suite, shaped like a household floorplan's entry."""

    floorplan: str = LAYOUT
    tasks: tuple[JacoTask, ...] = TASKS

    @property
    def skill_library(self) -> list[str]:
        return [text for text, _ in skill_library()]

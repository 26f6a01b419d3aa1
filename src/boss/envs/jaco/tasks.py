"""The Jaco kitchen's evaluation suite: the paper's four real-robot tasks, posed in a held-out
table arrangement (``eval`` for the layout ``jaco``, ``val`` for ``jaco-val``), and the
primitive skill library BOSS starts from there."""

from __future__ import annotations

from dataclasses import dataclass, replace

from boss.envs.jaco.language import PHRASES
from boss.envs.jaco.skills import JacoSkill
from boss.envs.jaco.spec import ARRANGEMENT_OF, LAYOUT, check_layout

PICK = JacoSkill("pick")
TO_SINK, TO_RACK, TO_PLATE = (JacoSkill("put", target=t) for t in ("sink", "rack", "plate"))


@dataclass(frozen=True)
class JacoTask:
    instruction: str
    skills: tuple[JacoSkill, ...]
    layout: str = LAYOUT

    @property
    def primitives(self) -> tuple[str, ...]:
        """The library annotation of each primitive, in order."""
        return tuple(library_text(s) for s in self.skills)

    @property
    def length(self) -> int:
        return len(self.skills)

    @property
    def floorplan(self) -> str:
        """The layout the task is posed in (household tasks name their floorplan)."""
        return self.layout

    @property
    def arrangement(self) -> str:
        return ARRANGEMENT_OF[self.layout]


TASKS = (
    JacoTask("clean the black bowl", (PICK, TO_SINK)),
    # the paper says "put the black bowl in the dish rack", word for word the first phrasing
    # of the put-in-rack primitive (its library text): a policy conditioned on it puts without
    # picking, so the task is reworded (text_generators.py keeps it out of any training text)
    JacoTask("get the black bowl from the table into the dish rack", (PICK, TO_RACK)),
    JacoTask("clean the black bowl and put it in the dish rack", (PICK, TO_SINK, PICK, TO_RACK)),
    JacoTask("clean the black bowl and put it on the gray plate",
             (PICK, TO_SINK, PICK, TO_PLATE)),
)


def arrangement_of(layout: str) -> str:
    check_layout(layout)
    return ARRANGEMENT_OF[layout]


def tasks_in(layout: str) -> tuple[JacoTask, ...]:
    """The four tasks posed in ``layout``."""
    check_layout(layout)
    return tuple(replace(task, layout=layout) for task in TASKS)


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
    """A kitchen layout's evaluation suite, shaped like a household floorplan's entry."""

    floorplan: str = LAYOUT

    @property
    def tasks(self) -> tuple[JacoTask, ...]:
        return tasks_in(self.floorplan)

    @property
    def skill_library(self) -> list[str]:
        return [text for text, _ in skill_library()]

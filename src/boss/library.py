"""The skill library: the skills an agent can be asked to do, each a language text over a chain
of the scene's primitives, versioned so that workers and the learner can tell a newer copy."""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

from boss.envs.scene import scene_of
from boss.envs.skill_env import SkillEnv


@dataclass(frozen=True)
class LibrarySkill:
    text: str
    primitives: tuple[Hashable, ...]  # hidden from the agent; the scene rewards these
    annotations: tuple[str, ...]  # the primitives' own language

    @property
    def is_composite(self) -> bool:
        return len(self.primitives) > 1


@dataclass
class SkillLibrary:
    """The scene's skills, versioned: every addition bumps ``version``."""

    skills: list[LibrarySkill] = field(default_factory=list)
    version: int = 0

    @classmethod
    def of(cls, env: SkillEnv) -> SkillLibrary:
        """The scene's primitive skills (those its evaluation tasks use, as in the paper)."""
        return cls([LibrarySkill(text, (p,), (text,)) for text, p in env.initial_library()])

    @classmethod
    def initial(cls, layout: str) -> SkillLibrary:
        """The primitive skills of ``layout`` (no simulator is built)."""
        return cls([LibrarySkill(text, (p,), (text,))
                    for text, p in scene_of(layout).initial_library(layout)])

    @property
    def texts(self) -> list[str]:
        return [s.text for s in self.skills]

    def primitive_indices(self) -> list[int]:
        return [i for i, s in enumerate(self.skills) if not s.is_composite]

    def get(self, text: str) -> LibrarySkill:
        return next(s for s in self.skills if s.text == text)

    def add(self, skill: LibrarySkill) -> bool:
        """Add a composite unless its name or its primitive chain is already known."""
        if any(s.text == skill.text or s.annotations == skill.annotations for s in self.skills):
            return False
        self.skills.append(skill)
        self.version += 1
        return True

    def to_json(self) -> dict:
        return {"version": self.version,
                "skills": [{"text": s.text, "annotations": list(s.annotations),
                            "num_primitives": len(s.primitives)} for s in self.skills]}

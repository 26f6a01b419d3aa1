"""The run's skill library: the one authoritative, versioned copy, kept by the learner.

Workers add the composites they named and act on the snapshot they get back; a worker asks
for the library only when its version grew. A learner restarted from its checkpoint may be
behind its workers, so "newer" means strictly newer, never "different".
"""

from __future__ import annotations

import threading

from boss.envs.scene import get_scene
from boss.library import LibrarySkill, SkillLibrary


class LibraryStore:
    def __init__(self, library: SkillLibrary):
        self._library = library
        self._lock = threading.Lock()

    def add(self, skill: LibrarySkill) -> tuple[bool, SkillLibrary]:
        """Add ``skill`` unless the library holds it; returns (added, the library now)."""
        with self._lock:
            added = self._library.add(skill)
            return added, self._library

    def snapshot(self) -> SkillLibrary:
        with self._lock:
            return self._library

    def if_newer(self, version: int) -> SkillLibrary | None:
        with self._lock:
            return self._library if self._library.version > version else None

    def state(self) -> dict:
        """Plain lists (``torch.load(weights_only=True)`` reads them back)."""
        with self._lock:
            return {"version": self._library.version,
                    "skills": [{"text": s.text, "annotations": list(s.annotations),
                                "primitives": [str(p) for p in s.primitives]}
                               for s in self._library.skills]}

    @classmethod
    def from_state(cls, state: dict, scene: str) -> LibraryStore:
        parse = get_scene(scene).parse_primitive
        return cls(SkillLibrary(
            [LibrarySkill(s["text"], tuple(parse(p) for p in s["primitives"]),
                          tuple(s["annotations"])) for s in state["skills"]],
            state["version"]))

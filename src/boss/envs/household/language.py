"""Natural-language annotations of primitive skills, with referring expressions.

An annotation is generated from the state in which the skill starts: it names the instance the
skill will use by where it is ("the mug on the counter next to the sink", "the lamp in the
bedroom"). Each skill kind has at least five phrasings. With an ``rng`` the phrasing and the
amount of detail are sampled (dataset diversity); without one they are a fixed function of the
skill and floorplan, so a floorplan's skill library reads the same in every run.
"""

from __future__ import annotations

import functools
import zlib

import numpy as np

from boss.envs.household import catalog as C
from boss.envs.household.expert import Expert
from boss.envs.household.floorplan import Floorplan
from boss.envs.household.skills import Skill, SkillKind
from boss.envs.household.state import HouseState

TEMPLATES: dict[SkillKind, tuple[str, ...]] = {
    SkillKind.PICKUP: (
        "Pick up {the_obj}.",
        "Grab {the_obj}.",
        "Take {the_obj}.",
        "Get the {obj} {from_where}.",
        "Walk to {the_container} and pick up the {obj}.",
        "Go over to {the_container} and take the {obj}.",
    ),
    SkillKind.PUT: (
        "Put the {obj} {prep} {the_rec}.",
        "Place the {obj} {prep} {the_rec}.",
        "Set the {obj} down {prep} the {rec}.",
        "Leave the {obj} {prep} the {rec}.",
        "Carry the {obj} to {the_rec} and put it there.",
        "Bring the {obj} over to the {rec} and drop it off.",
    ),
    SkillKind.HEAT: (
        "Heat the {obj} in the microwave.",
        "Warm up the {obj} in the microwave.",
        "Microwave the {obj} and take it back out.",
        "Put the {obj} in the microwave, run it, and take the {obj} out again.",
        "Cook the {obj} in the microwave.",
    ),
    SkillKind.COOL: (
        "Chill the {obj} in the fridge.",
        "Cool the {obj} in the refrigerator.",
        "Put the {obj} in the fridge for a moment, then take it out.",
        "Cool down the {obj} using the fridge.",
        "Make the {obj} cold in the refrigerator and take it out.",
    ),
    SkillKind.CLEAN: (
        "Rinse the {obj} in the sink.",
        "Wash the {obj} under the faucet.",
        "Clean the {obj} in the sink basin.",
        "Put the {obj} in the sink, run the water, and take it out.",
        "Rinse off the {obj} and pick it back up.",
    ),
    SkillKind.TOGGLE: (
        "Turn on {the_rec}.",
        "Switch on the {obj}.",
        "Turn the {obj} on.",
        "Go to {the_rec} and switch it on.",
        "Flip on the {obj}.",
    ),
    SkillKind.SLICE: (
        "Slice {the_obj}.",
        "Cut {the_obj} with the {knife}.",
        "Cut up the {obj}.",
        "Use the {knife} to slice the {obj}.",
        "Chop the {obj} {where}.",
    ),
}

ROOM_NAMES = {"living_room": "living room", "dining_room": "dining room"}


def room_name(room: str) -> str:
    return ROOM_NAMES.get(room, room)


@functools.cache
def _landmark(plan: Floorplan, rec: int) -> str | None:
    """A nearby piece of furniture of another type, to tell this receptacle from its twins."""
    here = plan.receptacles[rec]
    best = None
    for i, other in enumerate(plan.receptacles):
        if other.type_id == here.type_id or other.room != here.room:
            continue
        gap = max(abs(other.x - here.x), abs(other.y - here.y))
        if gap <= 2 and (best is None or (gap, i) < best[:2]):
            best = (gap, i, other.type.noun)
    return best[2] if best else None


def describe_receptacle(s: HouseState, rec: int, detail: int) -> str:
    """``detail``: 0 bare ("the counter"), 1 with room, 2 with a landmark if there is one."""
    r = s.plan.receptacles[rec]
    text = f"the {r.type.noun}"
    same_type = sum(o.type_id == r.type_id for o in s.plan.receptacles)
    if detail == 0 or (detail == 1 and same_type == 1):
        return text
    landmark = _landmark(s.plan, rec) if detail >= 2 else None
    if landmark:
        return f"{text} next to the {landmark}"
    return f"{text} in the {room_name(r.room)}"


def _where(s: HouseState, obj: int, detail: int) -> str:
    rec = s.obj_rec[obj]
    if rec is None:
        return "in your hand"
    prep = s.plan.receptacles[rec].type.preposition
    return f"{prep} {describe_receptacle(s, rec, detail)}"


def describe_object(s: HouseState, obj: int, detail: int) -> str:
    noun = C.TYPES[s.obj_type[obj]].noun
    if detail == 0 or s.obj_rec[obj] is None:
        return f"the {noun}"
    return f"the {noun} {_where(s, obj, detail)}"


def annotate(skill: Skill, s: HouseState, expert: Expert,
             rng: np.random.Generator | None = None) -> str:
    """One natural-language annotation of ``skill`` starting from state ``s``."""
    templates = TEMPLATES[skill.kind]
    if rng is None:
        key = f"{s.plan.id}|{skill}".encode()
        template = templates[zlib.crc32(key) % len(templates)]
        detail = 2
    else:
        template = templates[rng.integers(len(templates))]
        detail = int(rng.choice(3, p=[0.2, 0.3, 0.5]))
    obj = expert.target_object(s, skill)
    rec = expert.target_receptacle(s, skill)
    container = s.obj_rec[obj] if obj is not None else None
    fields = {
        "obj": C.TYPES[C.type_id(skill.object)].noun,
        "the_obj": describe_object(s, obj, max(detail, 1)) if obj is not None
        else f"the {C.TYPES[C.type_id(skill.object)].noun}",
        "where": _where(s, obj, max(detail, 1)) if obj is not None else "",
        "from_where": ("from " + describe_receptacle(s, container, max(detail, 1))
                       if container is not None else ""),
        "the_container": (describe_receptacle(s, container, max(detail, 1))
                          if container is not None else "it"),
        "rec": C.TYPES[C.type_id(skill.receptacle)].noun if skill.receptacle else "",
        "prep": C.TYPES[C.type_id(skill.receptacle)].preposition if skill.receptacle else "",
        "the_rec": describe_receptacle(s, rec, detail) if rec is not None else "it",
        "knife": C.TYPES[s.held_type].noun if C.IS_KNIFE[s.held_type] else "knife",
    }
    text = template.format(**fields)
    return " ".join(text.split()).replace(" .", ".")

"""Composite task families (ALFRED's), task sampling for the dataset, and the evaluation suite.

A family turns a few parameters into a chain of primitive skills, e.g. ``pick_heat_place(mug,
dining_table)`` is pick up a mug, heat it, put it on the dining table. The dataset samples
families in training floorplans and keeps each primitive segment as a trajectory; the
evaluation suite is the fixed list of tasks written in the unseen floorplans' files.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field

import numpy as np

from boss.envs.household import catalog as C
from boss.envs.household import floorplan as F
from boss.envs.household.expert import Expert, SkillInfeasible
from boss.envs.household.language import annotate
from boss.envs.household.skills import Skill, SkillKind
from boss.envs.household.state import HouseState

K = SkillKind


def _pick_x_place(kind: SkillKind):
    return lambda obj, rec: [Skill(K.PICKUP, obj), Skill(kind, obj), Skill(K.PUT, obj, rec)]


def _slice_then(tail: Callable[[str], list[Skill]]):
    def build(knife, obj, knife_rec, *rest):
        piece = f"{obj}_slice"
        return [Skill(K.PICKUP, knife), Skill(K.SLICE, obj), Skill(K.PUT, knife, knife_rec),
                Skill(K.PICKUP, piece), *tail(piece, *rest)]
    return build


@dataclass(frozen=True)
class Family:
    name: str
    params: tuple[str, ...]
    build: Callable[..., list[Skill]]
    instructions: tuple[str, ...]  # templates for generated instances of the family


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("pick_place", ("object", "receptacle"),
           lambda o, r: [Skill(K.PICKUP, o), Skill(K.PUT, o, r)],
           ("Put a {obj} {prep} the {rec}.", "Move a {obj} to the {rec}.",
            "Place the {obj} {prep} a {rec}.")),
    Family("look_in_light", ("object",),
           lambda o: [Skill(K.PICKUP, o), Skill(K.TOGGLE, "lamp")],
           ("Examine the {obj} under the lamp light.", "Look at a {obj} in the light of a lamp.",
            "Hold the {obj} under a lit lamp.")),
    Family("pick_clean_place", ("object", "receptacle"), _pick_x_place(K.CLEAN),
           ("Put a clean {obj} {prep} the {rec}.", "Rinse a {obj} and put it {prep} the {rec}.",
            "Wash the {obj}, then place it {prep} the {rec}.")),
    Family("pick_heat_place", ("object", "receptacle"), _pick_x_place(K.HEAT),
           ("Put a heated {obj} {prep} the {rec}.",
            "Warm up a {obj} and put it {prep} the {rec}.",
            "Microwave a {obj} and set it {prep} the {rec}.")),
    Family("pick_cool_place", ("object", "receptacle"), _pick_x_place(K.COOL),
           ("Put a chilled {obj} {prep} the {rec}.", "Cool a {obj} and put it {prep} the {rec}.",
            "Place a cold {obj} {prep} the {rec}.")),
    Family("pick_two_place", ("object", "receptacle"),
           lambda o, r: [Skill(K.PICKUP, o), Skill(K.PUT, o, r),
                         Skill(K.PICKUP, o, not_from=r), Skill(K.PUT, o, r)],
           ("Put two {objs} {prep} the {rec}.", "Move both {objs} to the {rec}.",
            "Place a pair of {objs} {prep} the {rec}.")),
    Family("slice_place", ("knife", "object", "knife_receptacle", "receptacle"),
           _slice_then(lambda p, r: [Skill(K.PUT, p, r)]),
           ("Put a slice of {whole} {prep} the {rec}.",
            "Slice a {whole} and put a piece {prep} the {rec}.",
            "Cut the {whole} and place a slice {prep} the {rec}.")),
    Family("slice_heat_place", ("knife", "object", "knife_receptacle", "receptacle"),
           _slice_then(lambda p, r: [Skill(K.HEAT, p), Skill(K.PUT, p, r)]),
           ("Put a heated slice of {whole} {prep} the {rec}.",
            "Cut a {whole}, warm a slice, and put it {prep} the {rec}.",)),
    Family("slice_cool_place", ("knife", "object", "knife_receptacle", "receptacle"),
           _slice_then(lambda p, r: [Skill(K.COOL, p), Skill(K.PUT, p, r)]),
           ("Put a chilled slice of {whole} {prep} the {rec}.",
            "Cut a {whole}, cool a slice, and put it {prep} the {rec}.",)),
    Family("slice_clean_place", ("knife", "object", "knife_receptacle", "receptacle"),
           _slice_then(lambda p, r: [Skill(K.CLEAN, p), Skill(K.PUT, p, r)]),
           ("Put a rinsed slice of {whole} {prep} the {rec}.",
            "Cut a {whole}, wash a slice, and put it {prep} the {rec}.",)),
    Family("slice_look", ("knife", "object", "knife_receptacle"),
           _slice_then(lambda p: [Skill(K.TOGGLE, "lamp")]),
           ("Examine a slice of {whole} under the lamp light.",
            "Cut a {whole} and look at a slice under the lamp.",)),
)}


# Bootstrapping mostly names 2-step chains (pick something up, then change it), which no
# family's goal describes; these name the first two steps of the families that have such a pair.
PREFIX_SUMMARIES = {
    "pick_heat_place": "Pick up the {obj} and heat it.",
    "pick_cool_place": "Chill the {obj} in the fridge.",
    "pick_clean_place": "Get the {obj} and rinse it clean.",
    "slice_place": "Take the knife and slice the {obj}.",
}


def family_skills(family: str, args: tuple[str, ...]) -> list[Skill]:
    if family not in FAMILIES:
        raise ValueError(f"unknown task family {family!r}; expected one of "
                         f"{', '.join(FAMILIES)}")
    fam = FAMILIES[family]
    if len(args) != len(fam.params):
        raise ValueError(f"{family} takes {', '.join(fam.params)}; got {args}")
    return fam.build(*args)


def family_instruction(family: str, args: tuple[str, ...], template: int) -> str:
    fam = FAMILIES[family]
    named = dict(zip(fam.params, args, strict=True))
    obj = C.TYPES[C.type_id(named["object"])]
    rec = C.TYPES[C.type_id(named["receptacle"])] if "receptacle" in named else None
    return fam.instructions[template % len(fam.instructions)].format(
        obj=obj.noun, objs=obj.plural, whole=obj.noun,
        rec=rec.noun if rec else "", prep=rec.preposition if rec else "")


# ----------------------------------------------------------------------------------------------
# tasks


@dataclass(frozen=True)
class Task:
    floorplan: str
    instruction: str
    skills: tuple[Skill, ...]
    primitives: tuple[str, ...]  # one annotation per skill (for metrics, oracles, libraries)
    arrangement: tuple[F.Placement, ...]
    start: tuple[int, int, int]
    segments: tuple[tuple[str, tuple[str, ...]], ...] = field(default=())
    expert_steps: tuple[int, ...] = ()  # steps the expert needed per primitive

    @property
    def length(self) -> int:
        return len(self.skills)


@dataclass(frozen=True)
class SuiteFloorplan:
    id: str
    tasks: tuple[Task, ...]
    skill_library: tuple[str, ...]


EXPERT_STEPS_PER_SKILL = 40
"""The step budget per skill a task's expert run has (an evaluation task's check)."""


def run_expert(plan: F.Floorplan, arrangement, start, skills,
               max_steps_per_skill: int = EXPERT_STEPS_PER_SKILL, world=None):
    """Roll the expert through a chain from a start state (in env 0 of ``world``, a
    one-household world reused between calls, if given).

    Returns (annotations per skill from the state where each starts, steps per skill, success).
    """
    from boss.envs.household.world import HouseholdWorld

    if world is None:
        world = HouseholdWorld(1, max_steps_per_skill=max_steps_per_skill)
    elif world.max_steps_per_skill != max_steps_per_skill:
        raise ValueError("the reused world has another step budget per skill")
    world.load(0, plan, arrangement, start, skills)
    expert = Expert(plan)
    annotations, steps = [], []
    for skill in skills:
        annotations.append(annotate(skill, HouseState.of(world, 0), expert))
        n = expert_completes_current(world, expert, skill)
        if n is None:
            return annotations, steps, False
        steps.append(n)
    return annotations, steps, True


def expert_completes_current(world, expert: Expert, skill: Skill) -> int | None:
    """Step env 0 of ``world`` with ``expert`` until ``skill``, the chain's current one, is
    complete: the steps it took, or None when it is infeasible or out of steps."""
    position, n = int(world.chain_pos[0]), 0
    while world.chain_pos[0] == position:
        try:
            action = expert.act(HouseState.of(world, 0), skill)
        except SkillInfeasible:
            return None
        n += 1
        if world.step(np.array([action])).timed_out[0]:
            return None
    return n


def _task_from_spec(plan: F.Floorplan, spec: F.TaskSpec, world=None) -> Task:
    skills = [s for family, args in spec.segments for s in family_skills(family, args)]
    annotations, steps, ok = run_expert(plan, plan.arrangement, spec.start, skills, world=world)
    if not ok:
        raise RuntimeError(f"{plan.id}: the expert cannot solve {spec.instruction!r}")
    return Task(plan.id, spec.instruction, tuple(skills), tuple(annotations), plan.arrangement,
                spec.start, spec.segments, tuple(steps))


@functools.cache
def _suite_floorplan(floorplan_id: str) -> SuiteFloorplan:
    """One floorplan's tasks, each checked by the expert: built once per process and only for
    the floorplan asked for (a rollout worker needs one of the five), in one reused world (a
    world computes its floorplan's line of sight once, which is most of loading one)."""
    from boss.envs.household.world import HouseholdWorld

    plan = F.get_floorplan(floorplan_id)
    world = HouseholdWorld(1, max_steps_per_skill=EXPERT_STEPS_PER_SKILL)
    tasks = tuple(_task_from_spec(plan, spec, world) for spec in plan.tasks)
    library = tuple(dict.fromkeys(a for t in tasks for a in t.primitives))
    return SuiteFloorplan(floorplan_id, tasks, library)


def evaluation_suite() -> tuple[SuiteFloorplan, ...]:
    """The held-out evaluation tasks: 10 per unseen floorplan, with their skill libraries."""
    return tuple(_suite_floorplan(i) for i in F.UNSEEN_IDS)


def validation_suite() -> tuple[SuiteFloorplan, ...]:
    """The validation floorplans' tasks (``val-0``), made like the evaluation suite's: where
    settings are chosen, never reported."""
    return tuple(_suite_floorplan(i) for i in F.VALIDATION_IDS)


def suite_floorplan(floorplan_id: str) -> SuiteFloorplan:
    """The tasks of an unseen (evaluation) or validation floorplan."""
    if floorplan_id not in (*F.UNSEEN_IDS, *F.VALIDATION_IDS):
        raise ValueError(f"{floorplan_id!r} has no tasks; expected one of "
                         f"{', '.join((*F.UNSEEN_IDS, *F.VALIDATION_IDS))}")
    return _suite_floorplan(floorplan_id)


# ----------------------------------------------------------------------------------------------
# sampling, for the dataset and for practising single skills


def _present(s: HouseState, prop=None) -> list[int]:
    types = {t for o, t in enumerate(s.obj_type) if t >= 0 and s.obj_rec[o] is not None}
    return sorted(t for t in types if prop is None or prop[t])


def _receptacle_types_with_room(s: HouseState, obj: int, room: int = 1,
                                exclude: set[int] = frozenset()) -> list[int]:
    free: dict[int, int] = {}
    for r, rec in enumerate(s.plan.receptacles):
        if C.ACCEPTS[rec.type_id, obj] and rec.type_id not in exclude:
            free[rec.type_id] = free.get(rec.type_id, 0) + (
                C.CAPACITY[rec.type_id] - len(s.contents[r]))
    return sorted(t for t, n in free.items() if n >= room)


_APPLIANCE = {"pick_heat_place": (C.MICROWAVE, C.IS_HEATABLE),
              "pick_cool_place": (C.FRIDGE, C.IS_COOLABLE),
              "pick_clean_place": (C.SINK, C.IS_CLEANABLE),
              "slice_heat_place": (C.MICROWAVE, C.IS_HEATABLE),
              "slice_cool_place": (C.FRIDGE, C.IS_COOLABLE),
              "slice_clean_place": (C.SINK, C.IS_CLEANABLE)}
_LOOKABLE = {"small", "booklike", "ornament", "dish"}
# receptacles that make poor destinations for a finished task
_NOT_A_DESTINATION = {C.MICROWAVE, C.SINK, C.type_id("garbage_can")}


def sample_family_task(s: HouseState, rng: np.random.Generator):
    """A random family instance that can be posed in this state: (family, args) or None."""
    plan_types = {r.type_id for r in s.plan.receptacles}
    names = list(FAMILIES)
    for name in rng.permutation(names):
        args = _sample_args(str(name), s, plan_types, rng)
        if args is not None:
            return str(name), args
    return None


def _choice(rng, items):
    return items[rng.integers(len(items))] if items else None


def _appliance_has_room(s: HouseState, appliance: int) -> bool:
    return any(rec.type_id == appliance and s.has_room(r)
               for r, rec in enumerate(s.plan.receptacles))


def _holding_types(s: HouseState, obj: int) -> set[int]:
    """Receptacle types that already hold an object of type ``obj``."""
    return {s.plan.receptacles[s.obj_rec[o]].type_id for o in s.instances(obj)}


def _sample_args(name, s, plan_types, rng):
    tname = lambda t: C.TYPES[t].name  # noqa: E731
    prop = None
    if name in _APPLIANCE:
        appliance, prop = _APPLIANCE[name]
        if appliance not in plan_types or not _appliance_has_room(s, appliance):
            return None
    if name.startswith("slice"):
        knives = _present(s, C.IS_KNIFE)
        foods = _present(s, C.IS_SLICEABLE)
        if prop is not None:
            foods = [t for t in foods if prop[C.SLICED_FORM[t]]]
        if name == "slice_look" and C.LAMP not in plan_types:
            return None
        knife, food = _choice(rng, knives), _choice(rng, foods)
        if knife is None or food is None:
            return None
        knife_recs = _receptacle_types_with_room(s, knife, exclude=_NOT_A_DESTINATION)
        if name == "slice_look":
            knife_rec = _choice(rng, knife_recs)
            return None if knife_rec is None else (tname(knife), tname(food), tname(knife_rec))
        dest = _choice(rng, _receptacle_types_with_room(s, C.SLICED_FORM[food],
                                                        exclude=_NOT_A_DESTINATION))
        if dest is None:
            return None
        # the knife and the slice may share a destination only if both fit
        roomy = set(_receptacle_types_with_room(s, knife, 2, exclude=_NOT_A_DESTINATION))
        knife_rec = _choice(rng, [t for t in knife_recs if t != dest or t in roomy])
        if knife_rec is None:
            return None
        return tname(knife), tname(food), tname(knife_rec), tname(dest)
    if name == "look_in_light":
        if C.LAMP not in plan_types:
            return None
        obj = _choice(rng, [t for t in _present(s) if C.TYPES[t].category in _LOOKABLE])
        return None if obj is None else (tname(obj),)
    objs = _present(s, prop)
    need = 2 if name == "pick_two_place" else 1
    if need == 2:
        objs = [t for t in objs if len(s.instances(t)) >= 2]
    obj = _choice(rng, objs)
    if obj is None:
        return None
    # a destination that none of them is in yet, so the task really moves something
    dest = _choice(rng, _receptacle_types_with_room(
        s, obj, need, exclude=_NOT_A_DESTINATION | _holding_types(s, obj)))
    return None if dest is None else (tname(obj), tname(dest))


def sample_primitive(s: HouseState, rng: np.random.Generator) -> Skill | None:
    """A random primitive skill that is achievable from state ``s``."""
    plan_types = {r.type_id for r in s.plan.receptacles}
    appliance = {K.HEAT: (C.MICROWAVE, C.IS_HEATABLE, C.HEATED),
                 K.COOL: (C.FRIDGE, C.IS_COOLABLE, C.COOLED),
                 K.CLEAN: (C.SINK, C.IS_CLEANABLE, C.CLEANED)}
    for kind in rng.permutation(len(SkillKind)):
        kind = SkillKind(int(kind))
        if kind == K.PICKUP:
            obj = _choice(rng, _present(s))
            if obj is not None:
                return Skill(kind, C.TYPES[obj].name)
        elif kind == K.PUT:
            obj = _choice(rng, _present(s))
            if obj is not None:
                dest = _choice(rng, _receptacle_types_with_room(s, obj))
                if dest is not None:
                    return Skill(kind, C.TYPES[obj].name, C.TYPES[dest].name)
        elif kind in appliance:
            rec, prop, flag = appliance[kind]
            objs = [t for t in _present(s, prop)
                    if any(not s.has_flag(o, flag) for o in s.instances(t))]
            obj = _choice(rng, objs)
            if rec in plan_types and obj is not None:
                return Skill(kind, C.TYPES[obj].name)
        elif kind == K.TOGGLE:
            if C.LAMP in plan_types:
                return Skill(kind, "lamp")
        elif kind == K.SLICE:
            obj = _choice(rng, _present(s, C.IS_SLICEABLE))
            if obj is not None and _present(s, C.IS_KNIFE):
                return Skill(kind, C.TYPES[obj].name)
    return None


def random_start(plan: F.Floorplan, rng: np.random.Generator) -> tuple[int, int, int]:
    ys, xs = np.nonzero(plan.cells == F.FLOOR)
    i = int(rng.integers(len(xs)))
    return int(xs[i]), int(ys[i]), int(rng.integers(4))


def library_of(entry) -> list[tuple[str, Hashable]]:
    """(annotation, skill) of a suite floorplan's primitives, in its library's order."""
    by_text: dict[str, Hashable] = {}
    for task in entry.tasks:
        by_text.update(zip(task.primitives, task.skills, strict=True))
    return [(text, by_text[text]) for text in entry.skill_library]

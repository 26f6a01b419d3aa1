"""The scripted expert: solves any primitive skill from any reachable state.

It generates the primitive-skill dataset and proves evaluation tasks solvable; agents never see
it. The expert is closed-loop and keeps no memory: every step it re-reads the state and picks
the next action of a shortest plan (breadth-first navigation distances, then the interactions
the skill needs). That makes it recover from the random actions of noisy demonstrations.
"""

from __future__ import annotations

import functools

import numpy as np

from boss.envs.household import catalog as C
from boss.envs.household import floorplan as F
from boss.envs.household.skills import Skill, SkillKind
from boss.envs.household.state import HouseState
from boss.envs.household.world import (
    MOVE_AHEAD,
    ROTATE_LEFT,
    ROTATE_RIGHT,
    action_id,
)

UNREACHABLE = 10_000
# receptacles the expert will not use to put down something it has to get out of the way
_NOT_FOR_STASHING = {C.MICROWAVE, C.FRIDGE, C.SINK, C.type_id("garbage_can"),
                     C.type_id("stove_burner")}


_APPLIANCE = {SkillKind.HEAT: (C.MICROWAVE, C.HEATED), SkillKind.COOL: (C.FRIDGE, C.COOLED),
              SkillKind.CLEAN: (C.SINK, C.CLEANED)}


class SkillInfeasible(RuntimeError):
    """The skill cannot be achieved from this state (e.g. no object of the type exists)."""


@functools.cache
def navigation_distances(plan: F.Floorplan) -> np.ndarray:
    """dist[r, y, x, d]: fewest actions from pose (x, y, d) to facing receptacle r."""
    h, w = plan.height, plan.width
    walkable = plan.walkable
    n = len(plan.receptacles)
    dist = np.full((n, h, w, 4), UNREACHABLE, np.int64)
    for r, rec in enumerate(plan.receptacles):
        for d, (dx, dy) in enumerate(F.DIR_VECTORS):
            x, y = rec.x - dx, rec.y - dy  # stand here facing d to face the receptacle
            if 0 <= x < w and 0 <= y < h and walkable[y, x]:
                dist[r, y, x, d] = 0
    blocked = ~walkable
    while True:
        best = np.minimum(np.roll(dist, 1, axis=3), np.roll(dist, -1, axis=3)) + 1
        for d, (dx, dy) in enumerate(F.DIR_VECTORS):
            ahead = np.full((n, h, w), UNREACHABLE, np.int64)
            # ahead[y, x] = dist of the cell one step forward, if it can be walked into
            ys, yd = slice(max(0, -dy), h - max(0, dy)), slice(max(0, dy), h - max(0, -dy))
            xs, xd = slice(max(0, -dx), w - max(0, dx)), slice(max(0, dx), w - max(0, -dx))
            ahead[:, ys, xs] = np.where(walkable[yd, xd], dist[:, yd, xd, d], UNREACHABLE)
            best[..., d] = np.minimum(best[..., d], ahead + 1)
        best[:, blocked] = UNREACHABLE
        new = np.minimum(dist, best)
        if np.array_equal(new, dist):
            return dist
        dist = new


class Expert:
    """Chooses expert actions for one household at a time."""

    def __init__(self, plan: F.Floorplan):
        self.plan = plan
        self.dist = navigation_distances(plan)
        self.rec_type = [r.type_id for r in plan.receptacles]

    # --- navigation -------------------------------------------------------------------------

    def distance(self, s: HouseState, rec: int) -> int:
        return int(self.dist[rec, s.y, s.x, s.facing])

    def nearest(self, s: HouseState, recs) -> int | None:
        recs = [r for r in recs if self.distance(s, r) < UNREACHABLE]
        return min(recs, key=lambda r: (self.distance(s, r), r)) if recs else None

    def _step_towards(self, s: HouseState, rec: int) -> int:
        d = self.dist[rec]
        dx, dy = F.DIR_VECTORS[s.facing]
        fx, fy = s.x + dx, s.y + dy
        options = [(d[s.y, s.x, (s.facing - 1) % 4] + 1, ROTATE_LEFT),
                   (d[s.y, s.x, (s.facing + 1) % 4] + 1, ROTATE_RIGHT)]
        if self.plan.walkable[fy, fx]:
            options.insert(0, (d[fy, fx, s.facing] + 1, MOVE_AHEAD))
        return min(options)[1]

    def _go_and(self, s: HouseState, rec: int, action: int) -> int:
        """Walk to face ``rec``, then take ``action``."""
        if self.distance(s, rec) >= UNREACHABLE:
            raise SkillInfeasible(f"the {self.plan.receptacles[rec].type.name} is unreachable")
        return action if self.distance(s, rec) == 0 else self._step_towards(s, rec)

    def _access_then(self, s: HouseState, rec: int, action: int) -> int:
        """Walk to ``rec``, switch it off / open it if it must be, then take ``action``."""
        rtype = self.rec_type[rec]
        name = C.TYPES[rtype].name
        if C.IS_OPENABLE[rtype] and not s.rec_open[rec]:
            if s.rec_on[rec]:
                return self._go_and(s, rec, action_id("toggle_off", name))
            return self._go_and(s, rec, action_id("open", name))
        return self._go_and(s, rec, action)

    # --- object handling --------------------------------------------------------------------

    def destinations(self, s: HouseState, rec_type: int, obj_type: int) -> list[int]:
        """Receptacles of ``rec_type`` that can take an object of ``obj_type`` right now."""
        return [r for r, t in enumerate(self.rec_type)
                if t == rec_type and s.has_room(r) and C.ACCEPTS[t, obj_type]]

    def _stash(self, s: HouseState) -> int:
        """Put the held object down somewhere harmless to free the hands."""
        held_type = s.held_type
        recs = [r for r, t in enumerate(self.rec_type)
                if C.ACCEPTS[t, held_type] and s.has_room(r) and t not in _NOT_FOR_STASHING]
        if not recs:
            recs = [r for r, t in enumerate(self.rec_type)
                    if C.ACCEPTS[t, held_type] and s.has_room(r)]
        rec = self.nearest(s, recs)
        if rec is None:
            raise SkillInfeasible("nowhere to put down the held object")
        return self._access_then(s, rec, action_id("put", C.TYPES[self.rec_type[rec]].name))

    def choose_object(self, s: HouseState, skill: Skill) -> int | None:
        """The object instance the expert works on for ``skill`` (None: toggles, or none left).

        Acting and language both use this, so an annotation names the object the
        demonstration really handles.
        """
        obj = C.type_id(skill.object)
        if skill.kind == SkillKind.TOGGLE:
            return None
        if skill.kind == SkillKind.SLICE:
            candidates = s.instances(obj)
        else:
            if s.held_type == obj and skill.kind != SkillKind.PICKUP:
                return s.held
            if skill.kind in _APPLIANCE:
                appliance, flag = _APPLIANCE[skill.kind]
                inside = [o for r, t in enumerate(self.rec_type) if t == appliance
                          for o in s.contents[r] if s.obj_type[o] == obj]
                if inside:
                    return min(inside, key=lambda o: (self.distance(s, s.obj_rec[o]), o))
                fresh = [o for o in s.instances(obj) if not s.has_flag(o, flag)]
                candidates = fresh or s.instances(obj)
            else:
                not_from = C.type_id(skill.not_from) if skill.not_from else -1
                candidates = [o for o in s.instances(obj)
                              if self.rec_type[s.obj_rec[o]] != not_from]
        reachable = [o for o in candidates if self.distance(s, s.obj_rec[o]) < UNREACHABLE]
        return min(reachable, key=lambda o: (self.distance(s, s.obj_rec[o]), o)) if reachable \
            else None

    def _pick_up(self, s: HouseState, skill: Skill) -> int:
        """Next action towards holding the object :meth:`choose_object` names."""
        if s.held is not None:
            return self._stash(s)
        obj = self.choose_object(s, skill)
        if obj is None:
            raise SkillInfeasible(f"there is no {skill.object} to pick up")
        return self._access_then(s, s.obj_rec[obj], action_id("pickup",
                                                                C.TYPES[s.obj_type[obj]].name))

    # --- skills -----------------------------------------------------------------------------

    def act(self, s: HouseState, skill: Skill) -> int:
        """The expert's next action for ``skill`` in state ``s``."""
        obj = C.type_id(skill.object)
        kind = skill.kind
        if kind == SkillKind.PICKUP:
            return self._pick_up(s, skill)  # holding one already: put it down and pick again
        if kind == SkillKind.PUT:
            if s.held_type != obj:
                return self._pick_up(s, skill)
            rtype = C.type_id(skill.receptacle)
            rec = self.nearest(s, self.destinations(s, rtype, obj))
            if rec is None:
                raise SkillInfeasible(f"no {skill.receptacle} with room")
            return self._access_then(s, rec, action_id("put", skill.receptacle))
        if kind in _APPLIANCE:
            return self._process(s, skill)
        if kind == SkillKind.TOGGLE:
            rec = self.target_receptacle(s, skill)
            if rec is None:
                raise SkillInfeasible(f"there is no {skill.object} here")
            name = C.TYPES[self.rec_type[rec]].name
            if s.rec_on[rec]:  # switch it off first, so that switching on completes the skill
                return self._go_and(s, rec, action_id("toggle_off", skill.object))
            if C.IS_OPENABLE[self.rec_type[rec]] and s.rec_open[rec]:
                return self._go_and(s, rec, action_id("close", name))
            return self._go_and(s, rec, action_id("toggle_on", skill.object))
        if kind == SkillKind.SLICE:
            knives = [t for t in range(C.NUM_TYPES) if C.IS_KNIFE[t]]
            if s.held_type not in knives:
                if s.held is not None:
                    return self._stash(s)
                knife = self.nearest(s, {s.obj_rec[o] for t in knives for o in s.instances(t)})
                if knife is None:
                    raise SkillInfeasible("there is no knife to slice with")
                name = next(C.TYPES[s.obj_type[o]].name for o in s.contents[knife]
                            if C.IS_KNIFE[s.obj_type[o]])
                return self._access_then(s, knife, action_id("pickup", name))
            target = self.choose_object(s, skill)
            if target is None:
                raise SkillInfeasible(f"there is no {skill.object} to slice")
            return self._access_then(s, s.obj_rec[target], action_id("slice", skill.object))
        raise ValueError(f"unknown skill kind {kind}")  # pragma: no cover

    def _process(self, s: HouseState, skill: Skill) -> int:
        """Heat / cool / clean: get the object into the appliance, run it, and hold it again."""
        appliance, flag = _APPLIANCE[skill.kind]
        obj = C.type_id(skill.object)
        appliances = [r for r, t in enumerate(self.rec_type) if t == appliance]
        if not appliances:
            raise SkillInfeasible(f"there is no {C.TYPES[appliance].name} here")
        target = self.choose_object(s, skill)
        if target is None:
            raise SkillInfeasible(f"there is no {skill.object} here")
        if target == s.held:
            if s.has_flag(target, flag):
                return self._finish(s, appliances, appliance)
            rec = self.nearest(s, self.destinations(s, appliance, obj))
            if rec is None:
                return self._make_room(s, appliances, obj)
            return self._access_then(s, rec, action_id("put", C.TYPES[appliance].name))
        rec = s.obj_rec[target]
        if self.rec_type[rec] == appliance:
            return {C.MICROWAVE: self._heat_inside, C.FRIDGE: self._cool_inside,
                    C.SINK: self._clean_inside}[appliance](s, target, rec)
        if not self.destinations(s, appliance, obj):
            return self._make_room(s, appliances, obj)
        return self._pick_up(s, skill)

    def _make_room(self, s: HouseState, appliances, obj: int) -> int:
        """Every appliance is full: put down what is held, then take something else out."""
        if s.held is not None:
            return self._stash(s)
        blockers = [(r, o) for r in appliances for o in s.contents[r] if s.obj_type[o] != obj]
        if not blockers:
            raise SkillInfeasible("the appliance is full of the object itself")
        rec, o = min(blockers, key=lambda p: (self.distance(s, p[0]), p))
        return self._access_then(s, rec, action_id("pickup", C.TYPES[s.obj_type[o]].name))

    def _finish(self, s: HouseState, appliances, appliance) -> int:
        """Holding a processed object: close / switch off whatever the detector checks. If all
        is closed already, the condition held before the skill began and went unrewarded, so
        undo it once (open a door, run the water) to complete it afresh."""
        name = C.TYPES[appliance].name
        if appliance == C.SINK:
            running = [r for r in appliances if s.rec_on[r]]
            if running:
                return self._go_and(s, self.nearest(s, running), action_id("toggle_off",
                                                                           "faucet"))
            return self._go_and(s, self.nearest(s, appliances), action_id("toggle_on", "faucet"))
        opened = [r for r in appliances if s.rec_open[r]]
        if opened:
            return self._go_and(s, self.nearest(s, opened), action_id("close", name))
        return self._access_then(s, self.nearest(s, appliances), action_id("close", name))

    def _take_out(self, s: HouseState, obj: int, rec: int) -> int:
        if s.held is not None:
            return self._stash(s)
        return self._access_then(s, rec, action_id("pickup", C.TYPES[s.obj_type[obj]].name))

    def _heat_inside(self, s: HouseState, obj: int, rec: int) -> int:
        if not s.has_flag(obj, C.HEATED):
            if s.rec_open[rec]:
                return self._go_and(s, rec, action_id("close", "microwave"))
            return self._go_and(s, rec, action_id("toggle_on", "microwave"))
        if s.rec_on[rec]:
            return self._go_and(s, rec, action_id("toggle_off", "microwave"))
        return self._take_out(s, obj, rec)

    def _cool_inside(self, s: HouseState, obj: int, rec: int) -> int:
        if not s.has_flag(obj, C.COOLED):  # only an open fridge holds warm things
            return self._go_and(s, rec, action_id("close", "fridge"))  # closing cools
        return self._take_out(s, obj, rec)

    def _clean_inside(self, s: HouseState, obj: int, rec: int) -> int:
        if not s.has_flag(obj, C.CLEANED):
            verb = "toggle_off" if s.rec_on[rec] else "toggle_on"  # turning the water on cleans
            return self._go_and(s, rec, action_id(verb, "faucet"))
        if s.rec_on[rec]:
            return self._go_and(s, rec, action_id("toggle_off", "faucet"))
        return self._take_out(s, obj, rec)

    def target_object(self, s: HouseState, skill: Skill) -> int | None:
        """The object instance an annotation of ``skill`` should refer to."""
        return self.choose_object(s, skill)

    def target_receptacle(self, s: HouseState, skill: Skill) -> int | None:
        """The receptacle instance a Put or Toggle skill would use."""
        obj = C.type_id(skill.object)
        if skill.kind == SkillKind.PUT:
            return self.nearest(s, self.destinations(s, C.type_id(skill.receptacle), obj))
        if skill.kind == SkillKind.TOGGLE:
            return self.nearest(s, [r for r, t in enumerate(self.rec_type)
                                    if C.TOGGLE_AS[t] == obj])
        return None

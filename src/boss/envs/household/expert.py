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

    def _acquire(self, s: HouseState, type_ids, avoid_flag: int = 0,
                 not_from: int = -1) -> int | None:
        """Next action towards holding an object of one of ``type_ids`` (None: holding one)."""
        if s.held_type in type_ids:
            return None
        if s.held is not None:
            return self._stash(s)
        candidates = [o for t in type_ids for o in s.instances(t)
                      if self.rec_type[s.obj_rec[o]] != not_from]
        if not candidates:
            names = "/".join(C.TYPES[t].name for t in type_ids)
            raise SkillInfeasible(f"there is no {names} to pick up")
        fresh = [o for o in candidates if not s.has_flag(o, avoid_flag)] if avoid_flag else []
        pool = fresh or candidates
        obj = min(pool, key=lambda o: (self.distance(s, s.obj_rec[o]), o))
        return self._access_then(s, s.obj_rec[obj],
                                 action_id("pickup", C.TYPES[s.obj_type[obj]].name))

    def _deliver(self, s: HouseState, rec_type: int) -> int:
        recs = [r for r, t in enumerate(self.rec_type)
                if t == rec_type and s.has_room(r) and C.ACCEPTS[t, s.held_type]]
        rec = self.nearest(s, recs)
        if rec is None:
            raise SkillInfeasible(f"no {C.TYPES[rec_type].name} with room")
        return self._access_then(s, rec, action_id("put", C.TYPES[rec_type].name))

    # --- skills -----------------------------------------------------------------------------

    def act(self, s: HouseState, skill: Skill) -> int:
        """The expert's next action for ``skill`` in state ``s``."""
        obj = C.type_id(skill.object)
        kind = skill.kind
        if kind == SkillKind.PICKUP:
            if s.held_type == obj:
                return self._stash(s)  # the skill asks for picking one up, so put this down
            not_from = C.type_id(skill.not_from) if skill.not_from else -1
            return self._acquire(s, [obj], not_from=not_from)
        if kind == SkillKind.PUT:
            if s.held_type != obj:
                return self._acquire(s, [obj])
            return self._deliver(s, C.type_id(skill.receptacle))
        if kind == SkillKind.HEAT:
            return self._process(s, obj, C.MICROWAVE, C.HEATED, self._heat_inside)
        if kind == SkillKind.COOL:
            return self._process(s, obj, C.FRIDGE, C.COOLED, self._cool_inside)
        if kind == SkillKind.CLEAN:
            return self._process(s, obj, C.SINK, C.CLEANED, self._clean_inside)
        if kind == SkillKind.TOGGLE:
            recs = [r for r, t in enumerate(self.rec_type) if C.TOGGLE_AS[t] == obj]
            rec = self.nearest(s, recs)
            if rec is None:
                raise SkillInfeasible(f"there is no {skill.object} here")
            verb = "toggle_off" if s.rec_on[rec] else "toggle_on"
            return self._go_and(s, rec, action_id(verb, skill.object))
        if kind == SkillKind.SLICE:
            knives = [t for t in range(C.NUM_TYPES) if C.IS_KNIFE[t]]
            if s.held_type not in knives:
                return self._acquire(s, knives)
            targets = s.instances(obj)
            if not targets:
                raise SkillInfeasible(f"there is no {skill.object} to slice")
            rec = self.nearest(s, {s.obj_rec[o] for o in targets})
            if rec is None:
                raise SkillInfeasible(f"the {skill.object} is unreachable")
            return self._access_then(s, rec, action_id("slice", skill.object))
        raise ValueError(f"unknown skill kind {kind}")  # pragma: no cover

    def _process(self, s: HouseState, obj: int, appliance: int, flag: int, inside_step) -> int:
        """Heat / cool / clean: get the object into the appliance, run it, and hold it again."""
        appliances = [r for r, t in enumerate(self.rec_type) if t == appliance]
        if not appliances:
            raise SkillInfeasible(f"there is no {C.TYPES[appliance].name} here")
        if s.held_type == obj:
            if s.has_flag(s.held, flag):
                return self._finish(s, appliances, appliance)
            rec = self.nearest(s, [r for r in appliances if s.has_room(r)])
            if rec is None:
                raise SkillInfeasible(f"no {C.TYPES[appliance].name} with room")
            return self._access_then(s, rec, action_id("put", C.TYPES[appliance].name))
        inside = [(o, r) for r in appliances for o in s.contents[r] if s.obj_type[o] == obj]
        if inside:
            o, rec = min(inside, key=lambda p: (self.distance(s, p[1]), p))
            return inside_step(s, o, rec)
        return self._acquire(s, [obj], avoid_flag=flag)

    def _finish(self, s: HouseState, appliances, appliance) -> int:
        """Holding a processed object: close / switch off whatever the detector checks."""
        if appliance == C.SINK:
            running = [r for r in appliances if s.rec_on[r]]
            if running:
                return self._go_and(s, self.nearest(s, running), action_id("toggle_off",
                                                                           "faucet"))
        else:
            name = C.TYPES[appliance].name
            opened = [r for r in appliances if s.rec_open[r]]
            if opened:
                return self._go_and(s, self.nearest(s, opened), action_id("close", name))
        raise SkillInfeasible("nothing left to do; the skill should already be complete")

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
        if not s.has_flag(obj, C.COOLED):
            verb = "close" if s.rec_open[rec] else "open"  # closing the door cools the contents
            return self._go_and(s, rec, action_id(verb, "fridge"))
        return self._take_out(s, obj, rec)

    def _clean_inside(self, s: HouseState, obj: int, rec: int) -> int:
        if not s.has_flag(obj, C.CLEANED):
            verb = "toggle_off" if s.rec_on[rec] else "toggle_on"  # turning the water on cleans
            return self._go_and(s, rec, action_id(verb, "faucet"))
        if s.rec_on[rec]:
            return self._go_and(s, rec, action_id("toggle_off", "faucet"))
        return self._take_out(s, obj, rec)

    def target_object(self, s: HouseState, skill: Skill) -> int | None:
        """The object instance the expert would work on (for referring expressions)."""
        obj = C.type_id(skill.object)
        if skill.kind == SkillKind.TOGGLE:
            return None
        if s.held_type == obj and skill.kind != SkillKind.PICKUP:
            return s.held
        not_from = C.type_id(skill.not_from) if skill.not_from else -1
        candidates = [o for o in s.instances(obj) if self.rec_type[s.obj_rec[o]] != not_from]
        if not candidates:
            return None
        return min(candidates, key=lambda o: (self.distance(s, s.obj_rec[o]), o))

    def target_receptacle(self, s: HouseState, skill: Skill) -> int | None:
        """The receptacle instance a Put or Toggle skill would use."""
        if skill.kind == SkillKind.PUT:
            rtype = C.type_id(skill.receptacle)
            return self.nearest(s, [r for r, t in enumerate(self.rec_type)
                                    if t == rtype and s.has_room(r)])
        if skill.kind == SkillKind.TOGGLE:
            obj = C.type_id(skill.object)
            return self.nearest(s, [r for r, t in enumerate(self.rec_type)
                                    if C.TOGGLE_AS[t] == obj])
        return None

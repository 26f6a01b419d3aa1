"""A plain-Python view of one household of a batch, for code that reasons per household.

The scripted expert, the language generator and the renderer read a :class:`HouseState`
instead of the batch arrays: lists are quicker to walk one element at a time than numpy rows.
"""

from __future__ import annotations

from dataclasses import dataclass

from boss.envs.household import catalog as C
from boss.envs.household.floorplan import Floorplan
from boss.envs.household.world import NO_OBJ, NO_REC, HouseholdWorld


@dataclass
class HouseState:
    plan: Floorplan
    x: int
    y: int
    facing: int
    held: int | None  # object index
    obj_type: list[int]  # per object index; -1 for unused rows
    obj_rec: list[int | None]  # receptacle index, None while held
    obj_flags: list[int]
    rec_open: list[bool]
    rec_on: list[bool]
    contents: list[list[int]]  # object indices per receptacle

    @classmethod
    def of(cls, world: HouseholdWorld, env: int) -> HouseState:
        plan = world.plans[env]
        n_rec = len(plan.receptacles)
        obj_type = world.obj_type[env, :NO_OBJ].tolist()
        obj_rec = [None if r == NO_REC else r for r in world.obj_rec[env, :NO_OBJ].tolist()]
        held = int(world.held[env])
        contents = [[o for o in row if o != NO_OBJ]
                    for row in world.rec_contents[env, :n_rec].tolist()]
        x, y = world.agent_xy[env].tolist()
        return cls(plan, x, y, int(world.agent_dir[env]), None if held == NO_OBJ else held,
                   obj_type, obj_rec, world.obj_flags[env, :NO_OBJ].tolist(),
                   world.rec_open[env, :n_rec].tolist(), world.rec_on[env, :n_rec].tolist(),
                   contents)

    @property
    def held_type(self) -> int:
        return -1 if self.held is None else self.obj_type[self.held]

    def instances(self, type_id: int) -> list[int]:
        """Objects of this type lying in a receptacle (not the held one)."""
        return [o for o, t in enumerate(self.obj_type)
                if t == type_id and self.obj_rec[o] is not None]

    def has_flag(self, obj: int, flag: int) -> bool:
        return bool(self.obj_flags[obj] & flag)

    def accessible(self, rec: int) -> bool:
        return not C.IS_OPENABLE[self.plan.receptacles[rec].type_id] or self.rec_open[rec]

    def has_room(self, rec: int) -> bool:
        return len(self.contents[rec]) < C.CAPACITY[self.plan.receptacles[rec].type_id]

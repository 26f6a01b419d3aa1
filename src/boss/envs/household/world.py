"""The household world, vectorised: a batch of independent households stepped with numpy.

This is the one implementation of the household's dynamics. :class:`HouseholdEnv` is a batch of
one, :class:`HouseholdVectorEnv` a batch of many, and the dataset generator drives a batch
directly. All state lives in arrays with a leading batch dimension ``B``; every step is a fixed
number of array operations whatever ``B`` is, which is what makes batched stepping fast.

Indices use sentinels instead of -1 so lookups need no masking: an empty hand or content slot
holds ``NO_OBJ`` (a permanently inactive object row) and a cell without furniture maps to
``NO_REC`` (a permanently empty receptacle row).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from boss.envs.household import catalog as C
from boss.envs.household import floorplan as F
from boss.envs.household.skills import Skill, Snapshot, detect_completion

T = C.NUM_TYPES
VERBS = ("pickup", "put", "open", "close", "toggle_on", "toggle_off", "slice")
NAV_ACTIONS = ("move_ahead", "rotate_left", "rotate_right")
MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT = 0, 1, 2
PICKUP, PUT, OPEN, CLOSE, TOGGLE_ON, TOGGLE_OFF, SLICE = range(len(VERBS))
NUM_ACTIONS = len(NAV_ACTIONS) + len(VERBS) * T
CAP = C.MAX_CAPACITY
NO_OBJ = F.MAX_OBJECTS
NO_REC = F.MAX_RECEPTACLES
H, W = F.MAX_HEIGHT, F.MAX_WIDTH
# observation channels per cell: kind, receptacle state, CAP content types, CAP content states
NUM_CHANNELS = 2 + 2 * CAP
MAX_CHAIN = 32


def _skill_codes(skill: Skill) -> tuple[int, int, int]:
    """(kind, object type, receptacle type or -1) as the detector arrays hold a skill."""
    rec = skill.receptacle_parameter
    return int(skill.kind), C.type_id(skill.object), C.type_id(rec) if rec else -1


def action_id(verb: str, type_name: str) -> int:
    """The discrete action for ``verb`` applied to things of ``type_name``."""
    return len(NAV_ACTIONS) + VERBS.index(verb) * T + C.type_id(type_name)


def action_name(action: int) -> str:
    if not 0 <= action < NUM_ACTIONS:
        raise ValueError(f"action {action} is out of range [0, {NUM_ACTIONS})")
    if action < len(NAV_ACTIONS):
        return NAV_ACTIONS[action]
    verb, type_index = divmod(action - len(NAV_ACTIONS), T)
    return f"{VERBS[verb]} {C.TYPES[type_index].name}"


@dataclass(frozen=True)
class _StaticPlan:
    """A floorplan's arrays, padded to the world's fixed shapes, ready to copy into a slot."""

    plan: F.Floorplan
    cell_code: np.ndarray  # [H, W] uint8, what the view's first channel shows
    walkable: np.ndarray  # [H, W] bool
    rec_at: np.ndarray  # [H, W] int64, receptacle index or NO_REC
    rec_type: np.ndarray  # [NO_REC + 1] int64, -1 past the last receptacle
    visible: np.ndarray  # [H, W, 4, k, k] bool, line of sight from each pose


def view_offsets(view_size: int, centered: bool = False) -> np.ndarray:
    """World (dx, dy) of each egocentric view cell, per facing: ``[4, k, k, 2]``.

    The agent looks "up" the view from the bottom row's centre (as in MiniGrid) or, with
    ``centered``, from the centre of the window, seeing as far behind as ahead.
    """
    k = view_size
    agent_row = k // 2 if centered else k - 1
    forward = agent_row - np.arange(k)[:, None]  # row i is this many cells ahead
    right = np.arange(k)[None, :] - k // 2
    out = np.zeros((4, k, k, 2), np.int64)
    for d in range(4):
        fwd, rgt = F.DIR_VECTORS[d], F.DIR_VECTORS[(d + 1) % 4]
        out[d] = forward[..., None] * fwd + right[..., None] * rgt
    return out


def _line_of_sight(plan: F.Floorplan, offsets: np.ndarray,
                   see_through_walls: bool = False) -> np.ndarray:
    """visible[y, x, d, i, j]: no wall strictly between the agent's cell and view cell (i, j)."""
    k = offsets.shape[1]
    if see_through_walls:
        return np.ones((H, W, 4, k, k), bool)
    wall = np.ones((H + 2 * k, W + 2 * k), bool)  # pad so rays never leave the array
    wall[k:k + plan.height, k:k + plan.width] = plan.cells == F.WALL
    ys, xs = np.mgrid[0:H, 0:W]
    samples = np.linspace(0.0, 1.0, 2 * k + 1)[1:-1]  # interior points of each ray
    visible = np.ones((H, W, 4, k, k), bool)
    eps = 1e-9
    for d in range(4):
        off = offsets[d]  # [k, k, 2]
        tx = xs[..., None, None] + off[..., 0] + k
        ty = ys[..., None, None] + off[..., 1] + k
        for s in samples:
            fx = xs[..., None, None] + s * off[..., 0] + k
            fy = ys[..., None, None] + s * off[..., 1] + k
            # a point on a cell boundary touches two cells: it is blocked if either is a wall,
            # so what the agent sees does not depend on which way rounding goes
            xs_lo, xs_hi = np.floor(fx + 0.5 - eps).astype(int), np.ceil(fx - 0.5 + eps).astype(int)
            ys_lo, ys_hi = np.floor(fy + 0.5 - eps).astype(int), np.ceil(fy - 0.5 + eps).astype(int)
            for px in (xs_lo, xs_hi):
                for py in (ys_lo, ys_hi):
                    interior = (px != tx) | (py != ty)
                    visible[:, :, d] &= ~(wall[py, px] & interior)
    return visible


class HouseholdWorld:
    """A batch of ``num_envs`` households sharing one set of arrays.

    Lifecycle per env slot: :meth:`load` a floorplan, arrangement and pose, give it skills with
    :meth:`set_skills` / :meth:`append_skill`, then :meth:`step` the whole batch. After every
    load or step, :attr:`obs` and :attr:`action_mask` describe the current state.
    """

    def __init__(self, num_envs: int, view_size: int = 7, max_steps_per_skill: int = 40,
                 view_centered: bool = False, see_through_walls: bool = False):
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        if view_size < 3 or view_size % 2 == 0:
            raise ValueError(f"view_size must be an odd number >= 3, got {view_size}")
        if max_steps_per_skill < 1:
            raise ValueError(f"max_steps_per_skill must be positive, got {max_steps_per_skill}")
        B, R, N = num_envs, NO_REC + 1, NO_OBJ + 1
        self.num_envs, self.view_size, self.max_steps_per_skill = B, view_size, max_steps_per_skill
        self.view_centered, self.see_through_walls = view_centered, see_through_walls
        self._offsets = view_offsets(view_size, view_centered)
        self._statics: dict[str, _StaticPlan] = {}
        self._bank_index: dict[str, int] = {}
        self._visible_bank = np.zeros((0, H, W, 4, view_size, view_size), bool)
        self._b = np.arange(B)

        self.plans: list[F.Floorplan | None] = [None] * B
        self.plan_slot = np.zeros(B, np.int64)  # index into the visibility bank
        self.cell_code = np.zeros((B, H, W), np.uint8)
        self.walkable = np.zeros((B, H, W), bool)
        self.rec_at = np.full((B, H, W), NO_REC, np.int64)
        self.rec_type = np.full((B, R), -1, np.int64)

        self.agent_xy = np.zeros((B, 2), np.int64)
        self.agent_dir = np.zeros(B, np.int64)
        self.held = np.full(B, NO_OBJ, np.int64)
        self.obj_type = np.full((B, N), -1, np.int64)
        self.obj_rec = np.full((B, N), NO_REC, np.int64)
        self.obj_flags = np.zeros((B, N), np.uint8)
        self.rec_open = np.zeros((B, R), bool)
        self.rec_on = np.zeros((B, R), bool)
        self.rec_contents = np.full((B, R, CAP), NO_OBJ, np.int64)
        self.rec_feat = np.zeros((B, R, NUM_CHANNELS - 1), np.uint8)

        self.chain_kind = np.zeros((B, MAX_CHAIN), np.int64)
        self.chain_obj = np.full((B, MAX_CHAIN), -1, np.int64)
        self.chain_rec = np.full((B, MAX_CHAIN), -1, np.int64)
        self.chain_len = np.zeros(B, np.int64)
        self.chain_pos = np.zeros(B, np.int64)
        self.steps_since_progress = np.zeros(B, np.int64)
        # a skill some caller executes, detected apart from the chain: a planner's choice
        # (kind -1: none), so that the planner learns when *its* skill is done, not the task's
        self.exec_kind = np.full(B, -1, np.int64)
        self.exec_obj = np.full(B, -1, np.int64)
        self.exec_rec = np.full(B, -1, np.int64)

        k = view_size
        self.obs: dict[str, np.ndarray] = {
            "view": np.zeros((B, k, k, NUM_CHANNELS), np.uint8),
            "held": np.zeros((B, 2), np.uint8),
            "direction": np.zeros(B, np.int64),
        }
        self.action_mask = np.zeros((B, NUM_ACTIONS), bool)
        self._front_rec = np.full(B, NO_REC, np.int64)
        self._front_walkable = np.zeros(B, bool)

    # every array with a row per env (all of an env's state but its plan): what
    # :meth:`state_of` copies
    _PER_ENV = ("plan_slot", "cell_code", "walkable", "rec_at", "rec_type", "agent_xy",
                "agent_dir", "held", "obj_type", "obj_rec", "obj_flags", "rec_open", "rec_on",
                "rec_contents", "rec_feat", "chain_kind", "chain_obj", "chain_rec", "chain_len",
                "chain_pos", "steps_since_progress", "exec_kind", "exec_obj", "exec_rec",
                "action_mask", "_front_rec", "_front_walkable")

    def state_of(self, env: int) -> dict:
        """A copy of env slot ``env``'s whole state (:meth:`restore` puts it back, into any
        slot of a world with the same view settings)."""
        state = {name: getattr(self, name)[env].copy() for name in self._PER_ENV}
        state["obs"] = {k: v[env].copy() for k, v in self.obs.items()}
        state["plan"] = self.plans[env]
        return state

    def restore(self, env: int, state: dict) -> None:
        """Put env slot ``env`` back in a state :meth:`state_of` copied."""
        self._static(state["plan"])  # its visibility in this world's bank
        self.plans[env] = state["plan"]
        for name in self._PER_ENV:
            getattr(self, name)[env] = state[name]
        self.plan_slot[env] = self._bank_index[state["plan"].id]
        for k, v in self.obs.items():
            v[env] = state["obs"][k]

    # ------------------------------------------------------------------------------------------
    # loading

    def _static(self, plan: F.Floorplan) -> _StaticPlan:
        cached = self._statics.get(plan.id)
        if cached is not None and cached.plan is plan:
            return cached
        cell_code = np.zeros((H, W), np.uint8)
        cell_code[: plan.height, : plan.width] = plan.cells
        walkable = np.zeros((H, W), bool)
        walkable[: plan.height, : plan.width] = plan.walkable
        rec_at = np.full((H, W), NO_REC, np.int64)
        rec_type = np.full(NO_REC + 1, -1, np.int64)
        for i, r in enumerate(plan.receptacles):
            rec_at[r.y, r.x] = i
            rec_type[i] = r.type_id
        static = _StaticPlan(plan, cell_code, walkable, rec_at, rec_type,
                             _line_of_sight(plan, self._offsets, self.see_through_walls))
        self._statics[plan.id] = static
        self._visible_bank = np.concatenate([self._visible_bank, static.visible[None]])
        self._bank_index[plan.id] = len(self._visible_bank) - 1
        return static

    def load(self, env: int, plan: F.Floorplan, arrangement, agent: tuple[int, int, int],
             skills: list[Skill] = (), refresh: bool = True) -> None:
        """Put env slot ``env`` at the start of an episode in ``plan``.

        ``arrangement`` is a sequence of :class:`~floorplan.Placement`; ``agent`` is
        ``(x, y, facing)`` on a walkable cell. Receptacles start closed and switched off.
        With ``refresh=False`` the caller loads several envs and calls :meth:`refresh` once.
        """
        static = self._static(plan)
        x, y, d = agent
        if not (0 <= y < plan.height and 0 <= x < plan.width and plan.walkable[y, x]):
            raise ValueError(f"{plan.id}: agent start ({x}, {y}) is not a walkable cell")
        if d not in (0, 1, 2, 3):
            raise ValueError(f"facing must be 0-3 (N, E, S, W), got {d}")
        if len(arrangement) > F.MAX_OBJECTS:
            raise ValueError(f"at most {F.MAX_OBJECTS} objects, got {len(arrangement)}")
        self.plans[env] = plan
        self.plan_slot[env] = self._bank_index[plan.id]
        self.cell_code[env] = static.cell_code
        self.walkable[env] = static.walkable
        self.rec_at[env] = static.rec_at
        self.rec_type[env] = static.rec_type
        self.agent_xy[env] = (x, y)
        self.agent_dir[env] = d
        self.held[env] = NO_OBJ
        self.obj_type[env] = -1
        self.obj_rec[env] = NO_REC
        self.obj_flags[env] = 0
        self.rec_open[env] = False
        self.rec_on[env] = False
        self.rec_contents[env] = NO_OBJ
        n = len(arrangement)
        types = np.fromiter((p.type_id for p in arrangement), np.int64, n)
        recs = np.fromiter((p.receptacle for p in arrangement), np.int64, n)
        order = np.argsort(recs, kind="stable")
        slot = np.empty(n, np.int64)  # each object's position among its receptacle's contents
        slot[order] = np.arange(n) - np.searchsorted(recs[order], recs[order])
        rtype = static.rec_type[recs]
        bad = (rtype < 0) | (slot >= C.CAPACITY[rtype])
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{plan.id}: cannot place a {C.TYPES[types[i]].name} in "
                             f"receptacle {recs[i]}")
        self.obj_type[env, :n] = types
        self.obj_rec[env, :n] = recs
        self.obj_flags[env, :n] = np.where(rtype == C.FRIDGE, C.COOLED, 0)  # fridge food is cold
        self.rec_contents[env, recs, slot] = np.arange(n)
        self.set_skills(env, skills)
        self.set_executing(env, None)
        self._refresh_receptacles(np.full(NO_REC, env), np.arange(NO_REC))
        if refresh:
            self.refresh(np.array([env]))

    def refresh(self, envs: np.ndarray) -> None:
        """Recompute observations and action masks of ``envs`` after loading them."""
        self._refresh_derived(np.asarray(envs, dtype=np.int64))

    def set_skills(self, env: int, skills) -> None:
        """Reward this chain of skills, in order, from now on."""
        self.chain_len[env] = 0
        self.chain_pos[env] = 0
        self.steps_since_progress[env] = 0
        for skill in skills:
            self.append_skill(env, skill)

    def append_skill(self, env: int, skill: Skill) -> None:
        """Extend env's chain by one skill (how a chain grows as an LLM proposes next skills)."""
        n = self.chain_len[env]
        if n >= MAX_CHAIN:
            raise ValueError(f"a chain holds at most {MAX_CHAIN} skills")
        (self.chain_kind[env, n], self.chain_obj[env, n],
         self.chain_rec[env, n]) = _skill_codes(skill)
        self.chain_len[env] = n + 1
        if self.chain_pos[env] == n:
            self.steps_since_progress[env] = 0

    def set_executing(self, env: int, skill: Skill | None) -> None:
        """Detect ``skill`` in env from now on, apart from its chain
        (:attr:`StepOutcome.executing_completed`); None stops."""
        codes = (-1, -1, -1) if skill is None else _skill_codes(skill)
        self.exec_kind[env], self.exec_obj[env], self.exec_rec[env] = codes

    # ------------------------------------------------------------------------------------------
    # stepping

    def step(self, actions: np.ndarray, acting: np.ndarray | None = None) -> StepOutcome:
        """Apply one action per env. Envs with ``acting[b] == False`` are left untouched.

        Infeasible actions (masked in :attr:`action_mask`) are no-ops, as in ALFRED where a
        failed interaction leaves the world unchanged.
        """
        actions = np.asarray(actions, dtype=np.int64)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"expected {self.num_envs} actions, got shape {actions.shape}")
        if acting is None:
            acting = np.ones(self.num_envs, bool)
        bad = acting & ((actions < 0) | (actions >= NUM_ACTIONS))
        if bad.any():
            raise ValueError(f"action {int(actions[bad][0])} is out of range [0, {NUM_ACTIONS})")
        prev = Snapshot.of(self)
        safe = np.where(acting, actions, ROTATE_LEFT)
        feasible = self.action_mask[self._b, safe] & acting

        move = feasible & (safe == MOVE_AHEAD)
        self.agent_xy[move] += F.DIR_VECTORS[self.agent_dir[move]]
        self.agent_dir[feasible & (safe == ROTATE_LEFT)] -= 1
        self.agent_dir[feasible & (safe == ROTATE_RIGHT)] += 1
        self.agent_dir %= 4

        interact = feasible & (safe >= len(NAV_ACTIONS))
        verb, target = np.divmod(safe - len(NAV_ACTIONS), T)
        envs = np.flatnonzero(interact)
        if len(envs):
            recs = self._front_rec[envs]
            for v, apply in self._EFFECTS.items():
                sel = verb[envs] == v
                if sel.any():
                    apply(self, envs[sel], recs[sel], target[envs[sel]])
            self._refresh_receptacles(envs, recs)

        completed = detect_completion(prev, self) & acting
        executing = (detect_completion(prev, self, (self.exec_kind, self.exec_obj, self.exec_rec))
                     & acting if (self.exec_kind >= 0).any() else np.zeros(self.num_envs, bool))
        self.chain_pos += completed
        self.steps_since_progress = np.where(completed, 0, self.steps_since_progress + acting)
        chain_done = acting & (self.chain_len > 0) & (self.chain_pos >= self.chain_len)
        timed_out = (acting & ~chain_done & (self.chain_len > 0)
                     & (self.steps_since_progress >= self.max_steps_per_skill))
        self._refresh_derived()
        return StepOutcome(completed.astype(np.float32), completed, chain_done, timed_out,
                           feasible, executing)

    def current_skill_arrays(self):
        """(kind, object type, receptacle type) of each env's current skill; kind -1 if none."""
        pos = np.minimum(self.chain_pos, MAX_CHAIN - 1)
        active = self.chain_pos < self.chain_len
        kind = np.where(active, self.chain_kind[self._b, pos], -1)
        return kind, self.chain_obj[self._b, pos], self.chain_rec[self._b, pos]

    # effects of each interaction verb on the envs that performed it feasibly
    def _pickup(self, envs, recs, target):
        contents = self.rec_contents[envs, recs]  # [n, CAP]
        slot = np.argmax(self.obj_type[envs[:, None], contents] == target[:, None], axis=1)
        obj = contents[np.arange(len(envs)), slot]
        self.rec_contents[envs, recs, slot] = NO_OBJ
        self.held[envs] = obj
        self.obj_rec[envs, obj] = NO_REC

    def _put(self, envs, recs, target):
        slot = np.argmax(self.rec_contents[envs, recs] == NO_OBJ, axis=1)
        obj = self.held[envs]
        self.rec_contents[envs, recs, slot] = obj
        self.obj_rec[envs, obj] = recs
        self.held[envs] = NO_OBJ

    def _open(self, envs, recs, target):
        self.rec_open[envs, recs] = True

    def _close(self, envs, recs, target):
        self.rec_open[envs, recs] = False
        self._mark_contents(envs, recs, self.rec_type[envs, recs] == C.FRIDGE, C.COOLED,
                            C.IS_COOLABLE)

    def _toggle_on(self, envs, recs, target):
        self.rec_on[envs, recs] = True
        rtype = self.rec_type[envs, recs]
        self._mark_contents(envs, recs, rtype == C.MICROWAVE, C.HEATED, C.IS_HEATABLE)
        self._mark_contents(envs, recs, rtype == C.SINK, C.CLEANED, C.IS_CLEANABLE)

    def _toggle_off(self, envs, recs, target):
        self.rec_on[envs, recs] = False

    def _slice(self, envs, recs, target):
        contents = self.rec_contents[envs, recs]
        slot = np.argmax(self.obj_type[envs[:, None], contents] == target[:, None], axis=1)
        obj = contents[np.arange(len(envs)), slot]
        self.obj_type[envs, obj] = C.SLICED_FORM[target]

    _EFFECTS = {PICKUP: _pickup, PUT: _put, OPEN: _open, CLOSE: _close, TOGGLE_ON: _toggle_on,
                TOGGLE_OFF: _toggle_off, SLICE: _slice}

    def _mark_contents(self, envs, recs, which, flag, applies_to):
        """Set ``flag`` on the contents of the chosen receptacles whose type it applies to."""
        if not which.any():
            return
        envs, recs = envs[which], recs[which]
        contents = self.rec_contents[envs, recs]
        rows = envs[:, None]
        applies = applies_to[self.obj_type[rows, contents]]  # False for empty slots
        self.obj_flags[rows, contents] |= (flag * applies).astype(np.uint8)

    # ------------------------------------------------------------------------------------------
    # derived state: receptacle features, action mask, observation

    def _refresh_receptacles(self, envs, recs) -> None:
        """Recompute the observation features of receptacle ``recs[i]`` of env ``envs[i]``."""
        contents = self.rec_contents[envs, recs]  # [n, CAP]
        ctype = self.obj_type[envs[:, None], contents]
        hidden = C.IS_OPENABLE[self.rec_type[envs, recs]] & ~self.rec_open[envs, recs]
        shown = ~hidden[:, None]
        feat = self.rec_feat
        feat[envs, recs, 0] = self.rec_open[envs, recs] * C.OPEN + self.rec_on[envs, recs] * C.ON
        feat[envs, recs, 1:1 + CAP] = (ctype + 1) * shown
        feat[envs, recs, 1 + CAP:] = self.obj_flags[envs[:, None], contents] * shown

    def _refresh_derived(self, rows: np.ndarray | None = None) -> None:
        """Recompute what the agent sees and may do, for ``rows`` (default: every env)."""
        if rows is None:
            rows = self._b
        front = self.agent_xy[rows] + F.DIR_VECTORS[self.agent_dir[rows]]
        # the border is always wall, so the cell in front is always on the grid
        fx, fy = front[:, 0], front[:, 1]
        self._front_walkable[rows] = self.walkable[rows, fy, fx]
        self._front_rec[rows] = self.rec_at[rows, fy, fx]
        self.action_mask[rows] = self._compute_mask(rows)
        for key, value in self._compute_obs(rows).items():
            self.obs[key][rows] = value

    def _compute_mask(self, b: np.ndarray) -> np.ndarray:
        r = self._front_rec[b]
        mask = np.zeros((len(b), NUM_ACTIONS), bool)
        mask[:, MOVE_AHEAD] = self._front_walkable[b]
        mask[:, ROTATE_LEFT] = mask[:, ROTATE_RIGHT] = True

        rtype = self.rec_type[b, r]
        openable = C.IS_OPENABLE[rtype]
        is_open, is_on = self.rec_open[b, r], self.rec_on[b, r]
        accessible = (rtype >= 0) & (~openable | is_open)
        contents = self.rec_contents[b, r]
        ctype = self.obj_type[b[:, None], contents]  # [n, CAP], -1 for empty
        held = self.held[b]
        held_type = self.obj_type[b, held]
        empty_handed = held == NO_OBJ

        def allow(verb, rows, types):
            mask[rows, len(NAV_ACTIONS) + verb * T + types] = True

        rows, slots = np.nonzero((accessible & empty_handed)[:, None] & (ctype >= 0))
        allow(PICKUP, rows, ctype[rows, slots])
        room = (contents != NO_OBJ).sum(1) < C.CAPACITY[rtype]
        put = accessible & ~empty_handed & room & C.ACCEPTS[rtype, held_type]
        allow(PUT, *self._where(put, rtype))
        allow(OPEN, *self._where(openable & ~is_open & ~is_on, rtype))
        allow(CLOSE, *self._where(openable & is_open, rtype))
        toggle = C.TOGGLE_AS[rtype]
        allow(TOGGLE_ON, *self._where((toggle >= 0) & ~is_on & ~(openable & is_open), toggle))
        allow(TOGGLE_OFF, *self._where((toggle >= 0) & is_on, toggle))
        rows, slots = np.nonzero((accessible & C.IS_KNIFE[held_type])[:, None]
                                 & C.IS_SLICEABLE[ctype])
        allow(SLICE, rows, ctype[rows, slots])
        return mask

    @staticmethod
    def _where(condition, values):
        rows = np.flatnonzero(condition)
        return rows, values[rows]

    def _compute_obs(self, b: np.ndarray) -> dict[str, np.ndarray]:
        xy, facing = self.agent_xy[b], self.agent_dir[b]
        coords = xy[:, None, None, :] + self._offsets[facing]  # [n, k, k, 2]
        x, y = coords[..., 0], coords[..., 1]
        inside = (x >= 0) & (x < W) & (y >= 0) & (y < H)
        seen = inside & self._visible_bank[self.plan_slot[b], xy[:, 1], xy[:, 0], facing]
        # flat indices: one take per array is much faster than broadcast fancy indexing
        cell = (b[:, None, None] * H + np.minimum(np.maximum(y, 0), H - 1)) * W + np.minimum(
            np.maximum(x, 0), W - 1)
        kind = self.cell_code.reshape(-1).take(cell) * seen
        rec = np.where(seen, self.rec_at.reshape(-1).take(cell), NO_REC)
        rec += b[:, None, None] * (NO_REC + 1)
        view = np.empty(kind.shape + (NUM_CHANNELS,), np.uint8)
        view[..., 0] = kind
        view[..., 1:] = self.rec_feat.reshape(-1, NUM_CHANNELS - 1).take(rec, axis=0)
        held = self.held[b]
        held_obs = np.stack([self.obj_type[b, held] + 1, self.obj_flags[b, held]], axis=-1)
        return {"view": view, "held": held_obs.astype(np.uint8), "direction": facing}


@dataclass(frozen=True)
class StepOutcome:
    reward: np.ndarray  # [B] float32: 1 on the step that completes the current skill
    skill_completed: np.ndarray  # [B] bool
    chain_completed: np.ndarray  # [B] bool: every skill of the chain is done
    timed_out: np.ndarray  # [B] bool: the current skill ran out of steps
    action_feasible: np.ndarray  # [B] bool: the action was unmasked (and so took effect)
    executing_completed: np.ndarray | None = None  # [B] bool: the set_executing skill is done


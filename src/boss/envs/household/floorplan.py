"""Floorplans: multi-room grid layouts with furniture, and the objects placed in them.

Two sources, one representation (:class:`Floorplan`):

* ``train-0`` … ``train-{NUM_TRAIN-1}``: generated procedurally from their index (binary space
  partition into rooms, doorways on every split wall, room-typed furniture along the walls).
  Their object arrangement is re-sampled at every reset, so the dataset sees many arrangements.
* ``unseen-0`` … ``unseen-3``: hand-drawn maps with fixed object arrangements and fixed
  evaluation tasks (``floorplans/unseen-*.txt``). They are built differently from the training
  layouts, and a test checks that no training floorplan repeats one of them.
* ``val-0``: a hand-drawn map made the same way with 10 tasks of its own, for validation:
  practice settings are chosen there, and it appears in no reported table.

Cells are ``FLOOR``, ``WALL``, ``DOOR`` or ``FURNITURE_BASE + type_id`` for a receptacle or lamp;
every furniture cell is one receptacle *instance* (a kitchen counter is several instances).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources

import numpy as np

from boss.envs.household import catalog as C

FLOOR, WALL, DOOR = 1, 2, 3
FURNITURE_BASE = 4
MAX_HEIGHT = MAX_WIDTH = 16
MAX_RECEPTACLES = 48
MAX_OBJECTS = 40
NUM_TRAIN = 40
UNSEEN_IDS = tuple(f"unseen-{i}" for i in range(4))
VALIDATION_IDS = ("val-0",)

DIRECTIONS = "NESW"
# (dx, dy) per facing; y grows downwards (row index)
DIR_VECTORS = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]])

# map characters of the floorplan text format
CHAR_TO_TYPE = {
    "C": "countertop", "T": "dining_table", "t": "coffee_table", "F": "fridge",
    "M": "microwave", "S": "sink_basin", "B": "cabinet", "D": "drawer", "H": "shelf",
    "o": "sofa", "b": "bed", "k": "desk", "G": "garbage_can", "O": "stove_burner",
    "R": "dish_rack", "i": "side_table", "L": "lamp",
}
TYPE_TO_CHAR = {v: k for k, v in CHAR_TO_TYPE.items()}


@dataclass(frozen=True)
class Receptacle:
    type_id: int
    x: int
    y: int
    room: str

    @property
    def type(self) -> C.ThingType:
        return C.TYPES[self.type_id]


@dataclass(frozen=True)
class Placement:
    """One object of the arrangement: its type and the receptacle instance it starts in."""

    type_id: int
    receptacle: int


@dataclass(frozen=True)
class TaskSpec:
    """An evaluation task as written in a floorplan file (resolved by :mod:`tasks`)."""

    segments: tuple[tuple[str, tuple[str, ...]], ...]  # (family, args) in order
    start: tuple[int, int, int]  # x, y, facing
    instruction: str


@dataclass(frozen=True, eq=False)
class Floorplan:
    id: str
    cells: np.ndarray  # [H, W] uint8 cell codes
    room_of: np.ndarray  # [H, W] int8 index into rooms (-1 for walls and doors)
    rooms: tuple[str, ...]
    receptacles: tuple[Receptacle, ...]
    arrangement: tuple[Placement, ...]  # the fixed (unseen) or default (train) arrangement
    randomize_objects: bool
    tasks: tuple[TaskSpec, ...] = ()
    description: str = ""

    @property
    def height(self) -> int:
        return self.cells.shape[0]

    @property
    def width(self) -> int:
        return self.cells.shape[1]

    @property
    def walkable(self) -> np.ndarray:
        return (self.cells == FLOOR) | (self.cells == DOOR)

    def to_text(self) -> str:
        """The map as the characters of the floorplan text format."""
        rows = []
        for y in range(self.height):
            row = []
            for x in range(self.width):
                code = int(self.cells[y, x])
                if code >= FURNITURE_BASE:
                    row.append(TYPE_TO_CHAR[C.TYPES[code - FURNITURE_BASE].name])
                else:
                    row.append({FLOOR: ".", WALL: "#", DOOR: "+"}[code])
            rows.append("".join(row))
        return "\n".join(rows)


# ----------------------------------------------------------------------------------------------
# registry


def floorplan_ids(split: str = "all") -> list[str]:
    """Floorplan ids of a split: ``train``, ``unseen``, ``validation`` or ``all``."""
    train = [f"train-{i}" for i in range(NUM_TRAIN)]
    if split == "train":
        return train
    if split == "unseen":
        return list(UNSEEN_IDS)
    if split == "validation":
        return list(VALIDATION_IDS)
    if split == "all":
        return train + list(UNSEEN_IDS) + list(VALIDATION_IDS)
    raise ValueError(f"unknown floorplan split {split!r}; expected train, unseen, validation "
                     "or all")


@functools.cache
def get_floorplan(floorplan_id: str) -> Floorplan:
    """The floorplan with this id (``train-0`` … ``train-39``, ``unseen-0`` … ``unseen-3``,
    ``val-0``)."""
    if floorplan_id in UNSEEN_IDS or floorplan_id in VALIDATION_IDS:
        text = resources.files(__package__).joinpath(f"floorplans/{floorplan_id}.txt").read_text()
        return parse_floorplan(floorplan_id, text)
    prefix, _, index = floorplan_id.partition("-")
    if prefix == "train" and index.isdigit() and int(index) < NUM_TRAIN:
        return generate_floorplan(int(index))
    raise ValueError(
        f"unknown floorplan id {floorplan_id!r}; expected train-0 … train-{NUM_TRAIN - 1}, "
        f"unseen-0 … unseen-{len(UNSEEN_IDS) - 1} or {', '.join(VALIDATION_IDS)}"
    )


# ----------------------------------------------------------------------------------------------
# text format


def parse_floorplan(floorplan_id: str, text: str) -> Floorplan:
    """Parse the text format: ``map:``, ``rooms:``, ``objects:`` and ``tasks:`` sections.

    ``rooms:`` lines are ``name x y`` (a seed cell, flood-filled up to walls and doors);
    ``objects:`` lines are ``type @ receptacle_type x y``; ``tasks:`` lines are
    ``family args.. [+ family args..] @ x y D | instruction``.
    """
    sections: dict[str, list[str]] = {}
    current = None
    description = []
    for raw in text.splitlines():
        line = raw.rstrip()
        if not line or line.lstrip().startswith(";"):
            continue
        if line.startswith("#") and current is None:
            description.append(line.lstrip("# "))
            continue
        if line.endswith(":") and " " not in line:
            current = line[:-1]
            sections[current] = []
            continue
        if current is None:
            raise ValueError(f"{floorplan_id}: text before the first section: {line!r}")
        sections[current].append(line.strip() if current != "map" else line)

    def fail(msg):
        raise ValueError(f"{floorplan_id}: {msg}")

    rows = sections.get("map") or fail("missing map: section")
    if len({len(r) for r in rows}) != 1:
        fail("map rows differ in length")
    height, width = len(rows), len(rows[0])
    if height > MAX_HEIGHT or width > MAX_WIDTH:
        fail(f"map is {width}x{height}, at most {MAX_WIDTH}x{MAX_HEIGHT}")
    cells = np.full((height, width), WALL, np.uint8)
    for y, row in enumerate(rows):
        for x, ch in enumerate(row):
            if ch == ".":
                cells[y, x] = FLOOR
            elif ch == "+":
                cells[y, x] = DOOR
            elif ch in CHAR_TO_TYPE:
                cells[y, x] = FURNITURE_BASE + C.type_id(CHAR_TO_TYPE[ch])
            elif ch != "#":
                fail(f"unknown map character {ch!r} at ({x}, {y})")

    _check_border(floorplan_id, cells)
    room_seeds = []
    for line in sections.get("rooms", []):
        name, x, y = line.split()
        room_seeds.append((name, int(x), int(y)))
    room_of = _flood_rooms(cells, room_seeds, fail)
    rooms = tuple(name for name, _, _ in room_seeds)
    receptacles = _receptacles_from_cells(cells, room_of, rooms)

    arrangement = []
    at = {(r.x, r.y): i for i, r in enumerate(receptacles)}
    for line in sections.get("objects", []):
        obj, _, where = (s.strip() for s in line.partition("@"))
        rtype, x, y = where.split()
        index = at.get((int(x), int(y)))
        if index is None or receptacles[index].type.name != rtype:
            fail(f"objects: there is no {rtype} at ({x}, {y}) for the {obj}")
        arrangement.append(Placement(C.type_id(obj), index))

    tasks = []
    for line in sections.get("tasks", []):
        spec, _, instruction = (s.strip() for s in line.partition("|"))
        body, _, start = (s.strip() for s in spec.partition("@"))
        sx, sy, sd = start.split()
        segments = []
        for segment in body.split("+"):
            family, *args = segment.split()
            segments.append((family, tuple(args)))
        tasks.append(TaskSpec(tuple(segments), (int(sx), int(sy), DIRECTIONS.index(sd)),
                              instruction))

    plan = Floorplan(floorplan_id, cells, room_of, rooms, tuple(receptacles), tuple(arrangement),
                     randomize_objects=False, tasks=tuple(tasks),
                     description=" ".join(description))
    validate_floorplan(plan)
    return plan


def _check_border(floorplan_id: str, cells: np.ndarray) -> None:
    border = np.ones(cells.shape, bool)
    border[1:-1, 1:-1] = False
    if (cells[border] != WALL).any():
        raise ValueError(f"{floorplan_id}: the outer ring of the map must be wall")


def _flood_rooms(cells, seeds, fail) -> np.ndarray:
    room_of = np.full(cells.shape, -1, np.int8)
    for index, (name, x, y) in enumerate(seeds):
        if cells[y, x] in (WALL, DOOR):
            fail(f"room seed {name} at ({x}, {y}) is not inside a room")
        stack = [(x, y)]
        while stack:
            cx, cy = stack.pop()
            if room_of[cy, cx] != -1 or cells[cy, cx] in (WALL, DOOR):
                continue
            room_of[cy, cx] = index
            for dx, dy in DIR_VECTORS:
                stack.append((cx + dx, cy + dy))
    unlabelled = (room_of == -1) & (cells != WALL) & (cells != DOOR)
    if unlabelled.any():
        y, x = np.argwhere(unlabelled)[0]
        fail(f"cell ({x}, {y}) belongs to no room")
    return room_of


def _receptacles_from_cells(cells, room_of, rooms) -> list[Receptacle]:
    out = []
    for y, x in np.argwhere(cells >= FURNITURE_BASE):
        out.append(Receptacle(int(cells[y, x]) - FURNITURE_BASE, int(x), int(y),
                              rooms[room_of[y, x]]))
    return out


def _reachable(walkable: np.ndarray) -> np.ndarray:
    """Cells of the largest 4-connected walkable region."""
    labels = np.zeros(walkable.shape, int)
    sizes = [0]
    for y, x in np.argwhere(walkable):
        if labels[y, x]:
            continue
        sizes.append(0)
        stack = [(y, x)]
        while stack:
            cy, cx = stack.pop()
            if labels[cy, cx] or not walkable[cy, cx]:
                continue
            labels[cy, cx] = len(sizes) - 1
            sizes[-1] += 1
            for dx, dy in DIR_VECTORS:
                stack.append((cy + dy, cx + dx))
    return labels == int(np.argmax(sizes))


def _layout_problem(cells: np.ndarray) -> str | None:
    """Why this grid is not usable (cut-off floor, unreachable furniture), or None."""
    walkable = (cells == FLOOR) | (cells == DOOR)
    seen = _reachable(walkable)
    if (walkable & ~seen).any():
        y, x = np.argwhere(walkable & ~seen)[0]
        return f"floor cell ({x}, {y}) is cut off from the rest of the floor"
    for y, x in np.argwhere(cells >= FURNITURE_BASE):
        if not any(seen[y + dy, x + dx] for dx, dy in DIR_VECTORS):
            name = C.TYPES[int(cells[y, x]) - FURNITURE_BASE].name
            return f"{name} at ({x}, {y}) has no floor next to it"
    return None


def validate_floorplan(plan: Floorplan) -> None:
    """Raise ValueError unless every room is reachable and every piece of furniture usable."""
    _check_border(plan.id, plan.cells)
    problem = _layout_problem(plan.cells)
    if problem:
        raise ValueError(f"{plan.id}: {problem}")
    if len(plan.receptacles) > MAX_RECEPTACLES:
        raise ValueError(f"{plan.id}: {len(plan.receptacles)} receptacles, at most "
                         f"{MAX_RECEPTACLES}")
    load = np.zeros(len(plan.receptacles), int)
    for p in plan.arrangement:
        r = plan.receptacles[p.receptacle]
        if not C.ACCEPTS[r.type_id, p.type_id]:
            raise ValueError(f"{plan.id}: a {r.type.name} cannot hold a {C.TYPES[p.type_id].name}")
        load[p.receptacle] += 1
    for i in np.flatnonzero(load > C.CAPACITY[[r.type_id for r in plan.receptacles]]):
        raise ValueError(f"{plan.id}: too many objects in the {plan.receptacles[i].type.name} at "
                         f"({plan.receptacles[i].x}, {plan.receptacles[i].y})")
    if len(plan.arrangement) > MAX_OBJECTS:
        raise ValueError(f"{plan.id}: {len(plan.arrangement)} objects, at most {MAX_OBJECTS}")


# ----------------------------------------------------------------------------------------------
# procedural generation

# furniture per room type: (type, min count, max count); placed along the walls
ROOM_FURNITURE: dict[str, tuple[tuple[str, int, int], ...]] = {
    "kitchen": (("fridge", 1, 1), ("microwave", 1, 1), ("sink_basin", 1, 1),
                ("stove_burner", 1, 2), ("countertop", 2, 4), ("cabinet", 1, 2),
                ("drawer", 1, 2), ("dish_rack", 0, 1), ("garbage_can", 1, 1),
                ("dining_table", 0, 1)),
    "living_room": (("sofa", 1, 2), ("coffee_table", 1, 2), ("shelf", 1, 2), ("lamp", 1, 1),
                    ("side_table", 0, 1), ("dining_table", 0, 2), ("garbage_can", 0, 1)),
    "bedroom": (("bed", 1, 2), ("desk", 0, 1), ("drawer", 1, 2), ("shelf", 0, 1),
                ("lamp", 1, 1), ("side_table", 0, 1), ("garbage_can", 0, 1)),
    "bathroom": (("sink_basin", 1, 1), ("cabinet", 1, 1), ("shelf", 0, 1),
                 ("countertop", 0, 1), ("garbage_can", 0, 1), ("drawer", 0, 1)),
    "dining_room": (("dining_table", 1, 3), ("shelf", 0, 1), ("cabinet", 0, 1),
                    ("side_table", 0, 1), ("lamp", 0, 1)),
    "office": (("desk", 1, 2), ("shelf", 1, 2), ("lamp", 1, 1), ("side_table", 0, 1),
               ("garbage_can", 0, 1)),
}
EXTRA_ROOMS = ("bedroom", "bathroom", "dining_room", "office", "bedroom")


def generate_floorplan(index: int) -> Floorplan:
    """The procedurally generated training floorplan ``train-{index}`` (same index, same plan)."""
    rng = np.random.default_rng([7919, index])
    for _ in range(200):
        plan = _try_generate(f"train-{index}", rng)
        if plan is not None:
            return plan
    raise RuntimeError(f"could not generate train-{index}")  # pragma: no cover


def _try_generate(floorplan_id: str, rng: np.random.Generator) -> Floorplan | None:
    width, height = int(rng.integers(12, 17)), int(rng.integers(10, 14))
    num_rooms = int(rng.integers(3, 6))
    rects, splits = _partition(rng, (1, 1, width - 2, height - 2), num_rooms)
    if len(rects) < 3:
        return None
    cells = np.full((height, width), WALL, np.uint8)
    for x0, y0, x1, y1 in rects:
        cells[y0:y1 + 1, x0:x1 + 1] = FLOOR
    doors = []
    for wall in splits:
        candidates = [(x, y) for x, y in wall if _door_ok(cells, x, y)]
        if not candidates:
            return None
        x, y = candidates[rng.integers(len(candidates))]
        cells[y, x] = DOOR
        doors.append((x, y))

    order = np.argsort([-(r[2] - r[0] + 1) * (r[3] - r[1] + 1) for r in rects])
    names = ["kitchen", "living_room"] + list(rng.permutation(EXTRA_ROOMS))[: len(rects) - 2]
    if len(rects) >= 4 and "bathroom" not in names:
        names[-1] = "bathroom"
    room_of = np.full(cells.shape, -1, np.int8)
    room_names = []
    for slot, rect_index in enumerate(order):
        x0, y0, x1, y1 = rects[rect_index]
        room_of[y0:y1 + 1, x0:x1 + 1] = slot
        room_names.append(str(names[slot]))

    for slot, name in enumerate(room_names):
        for type_name, lo, hi in ROOM_FURNITURE[name]:
            for _ in range(int(rng.integers(lo, hi + 1))):
                placed = _place_furniture(cells, room_of, slot, C.type_id(type_name), rng)
                if not placed and lo > 0:
                    return None
    receptacles = _receptacles_from_cells(cells, room_of, room_names)
    plan = Floorplan(floorplan_id, cells, room_of, tuple(room_names), tuple(receptacles), (),
                     randomize_objects=True)
    try:
        validate_floorplan(plan)
    except ValueError:
        return None
    arrangement = sample_arrangement(plan, rng)
    return Floorplan(floorplan_id, cells, room_of, tuple(room_names), tuple(receptacles),
                     arrangement, randomize_objects=True)


def _partition(rng, root, num_rooms):
    """Binary space partition of the interior into rooms; returns rects and split walls."""
    rects, splits = [root], []
    while len(rects) < num_rooms:
        splittable = [r for r in rects if max(r[2] - r[0], r[3] - r[1]) + 1 >= 7]
        if not splittable:
            break
        rect = max(splittable, key=lambda r: (r[2] - r[0] + 1) * (r[3] - r[1] + 1))
        x0, y0, x1, y1 = rect
        vertical = (x1 - x0) > (y1 - y0) if (x1 - x0) != (y1 - y0) else bool(rng.integers(2))
        lo, hi = (x0, x1) if vertical else (y0, y1)
        cut = int(rng.integers(lo + 3, hi - 2))  # each side keeps at least 3 cells
        rects.remove(rect)
        if vertical:
            rects += [(x0, y0, cut - 1, y1), (cut + 1, y0, x1, y1)]
            splits.append([(cut, y) for y in range(y0, y1 + 1)])
        else:
            rects += [(x0, y0, x1, cut - 1), (x0, cut + 1, x1, y1)]
            splits.append([(x, cut) for x in range(x0, x1 + 1)])
    return rects, splits


def _door_ok(cells, x, y) -> bool:
    h, w = cells.shape
    horizontal_pass = 0 < x < w - 1 and cells[y, x - 1] == FLOOR and cells[y, x + 1] == FLOOR
    vertical_pass = 0 < y < h - 1 and cells[y - 1, x] == FLOOR and cells[y + 1, x] == FLOOR
    return horizontal_pass or vertical_pass


def _place_furniture(cells, room_of, room, type_id, rng) -> bool:
    """Put one piece on a free wall-side cell of the room that keeps the house walkable."""
    ys, xs = np.nonzero((room_of == room) & (cells == FLOOR))
    candidates = []
    for x, y in zip(xs, ys, strict=True):
        neighbours = [cells[y + dy, x + dx] for dx, dy in DIR_VECTORS]
        if WALL in neighbours and DOOR not in neighbours:
            candidates.append((x, y))
    for i in rng.permutation(len(candidates)):
        x, y = candidates[i]
        cells[y, x] = FURNITURE_BASE + type_id
        if _still_usable(cells):
            return True
        cells[y, x] = FLOOR
    return False


def _still_usable(cells) -> bool:
    return _layout_problem(cells) is None


# ----------------------------------------------------------------------------------------------
# object arrangements

# how many objects of each category a household holds (min, max), and a few must-haves so
# every task family can be posed: a knife, things to slice, heat, cool and clean
CATEGORY_COUNTS = {"food": (3, 6), "dish": (3, 5), "cookware": (1, 2), "utensil": (2, 4),
                   "bath": (1, 2), "small": (3, 6), "booklike": (2, 3), "ornament": (1, 2)}
# where things of a category tend to be, by receptacle type
AFFINITY = {
    "food": {"fridge": 3, "countertop": 3, "dining_table": 2, "microwave": 0.3,
             "sink_basin": 0.3, "garbage_can": 0.2},
    "dish": {"cabinet": 3, "countertop": 2, "dish_rack": 2, "dining_table": 2, "sink_basin": 1,
             "shelf": 0.5, "coffee_table": 0.5, "desk": 0.3, "fridge": 0.3, "microwave": 0.3,
             "side_table": 0.3},
    "cookware": {"stove_burner": 3, "cabinet": 2, "countertop": 2, "dish_rack": 1,
                 "sink_basin": 0.5, "fridge": 0.3},
    "utensil": {"drawer": 3, "countertop": 2, "dining_table": 1.5, "dish_rack": 1,
                "sink_basin": 0.5},
    "bath": {"shelf": 2, "cabinet": 2, "sink_basin": 1, "countertop": 1, "drawer": 0.5,
             "garbage_can": 0.2},
    "small": {"coffee_table": 2, "side_table": 2, "desk": 2, "drawer": 2, "sofa": 1.5, "bed": 1,
              "shelf": 1, "dining_table": 1, "countertop": 0.5},
    "booklike": {"shelf": 2, "desk": 2, "coffee_table": 2, "bed": 1.5, "sofa": 1.5,
                 "side_table": 1.5, "dining_table": 0.5},
    "ornament": {"shelf": 3, "side_table": 2, "coffee_table": 2, "desk": 1.5,
                 "dining_table": 1, "cabinet": 0.5},
}
ROOM_OF_CATEGORY = {"food": "kitchen", "dish": "kitchen", "cookware": "kitchen",
                    "utensil": "kitchen", "bath": "bathroom"}


@functools.cache
def _placement_tables(plan: Floorplan) -> tuple[np.ndarray, np.ndarray]:
    """(log_weights[type_id, receptacle], capacity[receptacle]) for sampling arrangements."""
    weights = np.zeros((C.NUM_TYPES, len(plan.receptacles)))
    for t in C.MOVABLES:
        t_id = C.type_id(t.name)
        for r, rec in enumerate(plan.receptacles):
            if C.ACCEPTS[rec.type_id, t_id]:
                room = 3.0 if ROOM_OF_CATEGORY.get(t.category) == rec.room else 1.0
                weights[t_id, r] = AFFINITY[t.category].get(rec.type.name, 0.0) * room
    with np.errstate(divide="ignore"):
        log_weights = np.log(weights)
    return log_weights, C.CAPACITY[[r.type_id for r in plan.receptacles]]


@functools.cache
def _types_by_category() -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for t in C.MOVABLES:
        out.setdefault(t.category, []).append(C.type_id(t.name))
    return out


def sample_arrangement(plan: Floorplan, rng: np.random.Generator) -> tuple[Placement, ...]:
    """A random, plausible arrangement of objects in the floorplan's receptacles."""
    by_category = _types_by_category()
    chosen = [C.type_id("knife" if rng.random() < 0.7 else "butter_knife")]
    for category, (lo, hi) in CATEGORY_COUNTS.items():
        pool = by_category[category]
        n = int(rng.integers(lo, hi + 1))
        chosen.extend(pool[i] for i in rng.integers(len(pool), size=n))
    return _place(plan, np.array(chosen[:MAX_OBJECTS]), rng)


def _place(plan: Floorplan, types: np.ndarray, rng: np.random.Generator):
    """Sample a receptacle for each object in proportion to its weights, respecting capacity.

    Gumbel-max sampling for all objects at once; objects that overflow a receptacle are
    re-sampled among the receptacles that still have room.
    """
    log_weights, capacity = _placement_tables(plan)
    keys = log_weights[types] + rng.gumbel(size=(len(types), len(plan.receptacles)))
    free = capacity.copy()
    where = np.full(len(types), -1)
    pending = np.arange(len(types))
    while len(pending):
        k = keys[pending]
        k[:, free <= 0] = -np.inf
        best = k.argmax(1)
        placeable = np.isfinite(k[np.arange(len(pending)), best])
        pending, best = pending[placeable], best[placeable]
        order = np.argsort(best, kind="stable")
        pending, best = pending[order], best[order]
        first = np.searchsorted(best, best)  # start of each receptacle's group
        accepted = (np.arange(len(best)) - first) < free[best]
        where[pending[accepted]] = best[accepted]
        np.subtract.at(free, best[accepted], 1)
        pending = np.sort(pending[~accepted])
    return tuple(Placement(int(t), int(r)) for t, r in zip(types, where, strict=True) if r >= 0)

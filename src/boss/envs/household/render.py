"""RGB pictures of a household: the whole map beside the agent's egocentric view.

For people and for MCAP episode logs. Furniture is a coloured tile (darker when an openable is
closed, with a yellow corner when switched on), objects are small squares coloured by category,
the agent is a red triangle pointing where it faces.
"""

from __future__ import annotations

import functools
import zlib

import numpy as np

from boss.envs.household import catalog as C
from boss.envs.household import floorplan as F

_BASE = {F.FLOOR: (226, 218, 198), F.WALL: (64, 64, 70), F.DOOR: (150, 104, 60)}
_UNSEEN = (16, 16, 20)
_CATEGORY = {"food": (214, 64, 48), "dish": (240, 240, 245), "cookware": (90, 90, 96),
             "utensil": (180, 180, 190), "bath": (90, 170, 230), "small": (240, 200, 40),
             "booklike": (120, 70, 170), "ornament": (230, 120, 190)}
_ON = (255, 230, 0)


def _furniture_colour(type_id: int) -> tuple[int, int, int]:
    h = zlib.crc32(C.TYPES[type_id].name.encode())
    return 70 + h % 150, 70 + (h >> 8) % 150, 70 + (h >> 16) % 150


def _tile(kind: int, state: int, contents, flags, tile: int) -> np.ndarray:
    """One cell: kind is the view's first channel, contents are type ids (+1, 0 empty). A
    map repeats few distinct cells (walls, floor, the same furniture), so each is drawn
    once and kept (a worker renders a picture every few steps)."""
    return _drawn_tile(kind, state, tuple(np.asarray(contents).tolist()),
                       tuple(np.asarray(flags).tolist()), tile)  # read-only: callers copy it


@functools.lru_cache(maxsize=4096)
def _drawn_tile(kind: int, state: int, contents: tuple[int, ...], flags: tuple[int, ...],
                tile: int) -> np.ndarray:
    img = np.empty((tile, tile, 3), np.uint8)
    if kind == 0 or kind < F.FURNITURE_BASE:
        img[:] = _UNSEEN if kind == 0 else _BASE[kind]
        img.flags.writeable = False
        return img
    type_id = kind - F.FURNITURE_BASE
    colour = np.array(_furniture_colour(type_id))
    if C.IS_OPENABLE[type_id] and not state & C.OPEN:
        colour = colour * 0.55
    img[:] = colour.astype(np.uint8)
    img[0, :] = img[-1, :] = img[:, 0] = img[:, -1] = (30, 30, 30)
    if state & C.ON:
        q = max(2, tile // 4)
        img[1:q + 1, -q - 1:-1] = _ON
    half, pad = tile // 2, max(1, tile // 8)
    for slot, (t, f) in enumerate(zip(contents, flags, strict=True)):
        if t == 0:
            continue
        y0, x0 = (slot // 2) * half + pad, (slot % 2) * half + pad
        square = img[y0:y0 + half - 2 * pad, x0:x0 + half - 2 * pad]
        square[:] = _CATEGORY[C.TYPES[t - 1].category]
        if f & C.HEATED:
            square[0, :] = (255, 60, 0)
        if f & C.COOLED:
            square[-1, :] = (80, 200, 255)
        if f & C.CLEANED:
            square[:, 0] = (120, 255, 120)
    img.flags.writeable = False
    return img


def _agent(img: np.ndarray, facing: int, held_type: int) -> None:
    """Draw the agent triangle into a tile image (pointing "up" when facing == 0)."""
    tile = img.shape[0]
    ys, xs = np.mgrid[0:tile, 0:tile]
    u = (ys + 0.5) / tile  # 0 at the tip
    inside = np.abs((xs + 0.5) / tile - 0.5) <= 0.42 * u
    inside &= (u >= 0.1) & (u <= 0.92)
    inside = np.rot90(inside, -facing)
    img[inside] = (220, 40, 40)
    if held_type >= 0:
        c, r = tile // 2, max(1, tile // 6)
        img[c - r:c + r, c - r:c + r] = _CATEGORY[C.TYPES[held_type].category]


def render_view(view: np.ndarray, held: np.ndarray, tile: int = 12,
                centered: bool = False) -> np.ndarray:
    """Picture of an egocentric observation: view [k, k, channels], held [2]."""
    k = view.shape[0]
    cap = (view.shape[2] - 2) // 2
    out = np.zeros((k * tile, k * tile, 3), np.uint8)
    for i in range(k):
        for j in range(k):
            cell = view[i, j]
            out[i * tile:(i + 1) * tile, j * tile:(j + 1) * tile] = _tile(
                int(cell[0]), int(cell[1]), cell[2:2 + cap], cell[2 + cap:], tile)
    row = k // 2 if centered else k - 1
    _agent(out[row * tile:(row + 1) * tile, (k // 2) * tile:(k // 2 + 1) * tile], 0,
           int(held[0]) - 1)
    return out


def render_world(world, env: int, tile: int = 12) -> np.ndarray:
    """The whole floorplan of ``world``'s env ``env`` next to the agent's view, as RGB."""
    plan: F.Floorplan = world.plans[env]
    h, w = plan.height, plan.width
    full = np.zeros((h * tile, w * tile, 3), np.uint8)
    feat = world.rec_feat[env]
    cap = C.MAX_CAPACITY
    for y in range(h):
        for x in range(w):
            rec = world.rec_at[env, y, x]
            kind = int(plan.cells[y, x])
            row = feat[rec]
            # the map shows what is inside closed furniture too; the view does not
            contents = world.obj_type[env, world.rec_contents[env, rec]] + 1
            flags = world.obj_flags[env, world.rec_contents[env, rec]]
            full[y * tile:(y + 1) * tile, x * tile:(x + 1) * tile] = _tile(
                kind, int(row[0]), contents[:cap], flags[:cap], tile)
    ax, ay = world.agent_xy[env]
    held_type = int(world.obj_type[env, world.held[env]])
    _agent(full[ay * tile:(ay + 1) * tile, ax * tile:(ax + 1) * tile],
           int(world.agent_dir[env]), held_type)
    view = render_view(world.obs["view"][env], world.obs["held"][env], tile,
                       world.view_centered)
    gap = tile // 2
    canvas = np.full((max(full.shape[0], view.shape[0]), full.shape[1] + gap + view.shape[1], 3),
                     255, np.uint8)
    canvas[:full.shape[0], :full.shape[1]] = full
    canvas[:view.shape[0], full.shape[1] + gap:] = view
    return canvas

"""The household described in text for ``boss tasks household`` and ``boss floorplans
household``: its evaluation suite (tasks, libraries, objects) and its floorplans drawn."""

from __future__ import annotations

from collections import Counter

from boss.envs.household import floorplan as F
from boss.envs.household.catalog import TYPES
from boss.envs.household.tasks import evaluation_suite, suite_floorplan, validation_suite


def _suite(layout: str | None):
    """Every floorplan with tasks (the evaluation ones, then validation), or ``layout``'s."""
    if layout is None:
        return (*evaluation_suite(), *validation_suite())
    return (suite_floorplan(layout),)


def split_of(floorplan_id: str) -> str:
    """``evaluation`` (an unseen floorplan, reported) or ``validation`` (where settings are
    chosen; in no reported table)."""
    return "validation" if floorplan_id in F.VALIDATION_IDS else "evaluation"


def suite_text(layout: str | None) -> str:
    return suite_table(_suite(layout))


def suite_dict(layout: str | None) -> dict:
    return suite_json(_suite(layout))


def layouts_text(show: str | None) -> str:
    """Every floorplan in one line each, or ``show`` drawn with its furniture and objects."""
    if show is not None:
        return floorplan_text(F.get_floorplan(show))
    lines = []
    for floorplan_id in F.floorplan_ids():
        plan = F.get_floorplan(floorplan_id)
        lines.append(f"{plan.id:<10} {plan.width:>2}x{plan.height:<2} "
                     f"{len(plan.receptacles):>2} furniture  {', '.join(plan.rooms)}")
    return "\n".join(lines)


def suite_json(suite) -> dict:
    out = []
    for entry in suite:
        plan = F.get_floorplan(entry.id)
        objects = []
        for p in plan.arrangement:
            rec = plan.receptacles[p.receptacle]
            objects.append({"type": TYPES[p.type_id].name, "receptacle": rec.type.name,
                            "x": rec.x, "y": rec.y})
        out.append({
            "id": entry.id,
            "split": split_of(entry.id),
            "rooms": list(plan.rooms),
            "skill_library": list(entry.skill_library),
            "objects": objects,
            "tasks": [{"instruction": t.instruction, "primitives": list(t.primitives),
                       "length": t.length, "skills": [str(s) for s in t.skills],
                       "start": {"x": t.start[0], "y": t.start[1],
                                 "facing": F.DIRECTIONS[t.start[2]]},
                       "expert_steps": list(t.expert_steps)}
                      for t in entry.tasks],
        })
    return {"floorplans": out}


def suite_table(suite) -> str:
    lines = []
    lengths = Counter()
    for entry in suite:
        plan = F.get_floorplan(entry.id)
        validation = (" [validation: settings are chosen here; in no reported table]"
                      if split_of(entry.id) == "validation" else "")
        lines.append(f"{entry.id}  ({', '.join(r.replace('_', ' ') for r in plan.rooms)}): "
                     f"{len(entry.tasks)} tasks, {len(entry.skill_library)} primitive skills "
                     f"in its initial library{validation}")
        for t in entry.tasks:
            lengths[t.length] += 1
            lines.append(f"  [{t.length}] {t.instruction}  (expert: {sum(t.expert_steps)} steps)")
    total = sum(lengths.values())
    lines.append(f"task lengths over {total} tasks: " + ", ".join(
        f"{n} skills x{lengths[n]}" for n in sorted(lengths)))
    return "\n".join(lines)


def floorplan_text(plan: F.Floorplan) -> str:
    legend = ", ".join(f"{c}={t.replace('_', ' ')}" for c, t in F.CHAR_TO_TYPE.items())
    lines = [f"{plan.id}: {plan.width}x{plan.height}, rooms: {', '.join(plan.rooms)}",
             plan.to_text(), f"legend: #=wall, .=floor, +=door, {legend}", "objects:"]
    for p in plan.arrangement:
        r = plan.receptacles[p.receptacle]
        lines.append(f"  {TYPES[p.type_id].name} @ {r.type.name} ({r.x}, {r.y}) in {r.room}")
    if plan.randomize_objects:
        lines.append("  (a training floorplan: objects are re-arranged at every reset)")
    return "\n".join(lines)

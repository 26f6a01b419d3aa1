"""``boss tasks jaco`` and ``boss floorplans jaco``: the kitchen's evaluation suite in the JSON
shape of the household's, and its table arrangements."""

from __future__ import annotations

from boss.envs.jaco import scene as S
from boss.envs.jaco.spec import ARRANGEMENT_OF, LAYOUT, VALIDATION_LAYOUT, check_layout
from boss.envs.jaco.tasks import JacoTask, skill_library, tasks_in


def expert_run(skills, max_steps_per_primitive: int = 200,
               arrangement: str = ARRANGEMENT_OF[LAYOUT]) -> tuple[list[int], bool]:
    """The noise-free expert through ``skills`` from a held-out arrangement's start state
    (it does not move, so one run decides): steps per completed primitive, and whether it
    completed them all."""
    from boss.envs.jaco.env import JacoKitchenEnv

    env = JacoKitchenEnv(arrangement, 0.0, max_steps_per_primitive)
    env.reset(seed=0, options={"skills": list(skills)})
    steps, count = [], 0
    while True:
        _, _, terminated, truncated, info = env.step(env.expert_action())
        count += 1
        if info["skill_completed"]:
            steps.append(count)
            count = 0
        if terminated or truncated:
            env.close()
            return steps, terminated


def expert_steps(task: JacoTask) -> list[int]:
    """Steps the noise-free expert takes per primitive of ``task`` from its start state."""
    return expert_run(task.skills, arrangement=task.arrangement)[0]


def _layouts(layout: str | None) -> list[str]:
    check_layout(layout)
    return [layout] if layout else list(ARRANGEMENT_OF)


def suite_dict(layout: str | None = None) -> dict:
    return {"floorplans": [layout_description(name) for name in _layouts(layout)]}


def layout_description(layout: str = LAYOUT) -> dict:
    arrangement = S.arrangement(ARRANGEMENT_OF[layout])
    objects = [{"type": name, "receptacle": "table", "x": xy[0], "y": xy[1]}
               for name, xy in (("black bowl", arrangement.bowl_xy),
                                ("gray plate", arrangement.plate_xy),
                                ("sink", arrangement.sink_xy),
                                ("dish rack", arrangement.rack_xy))]
    return {
        "id": layout, "rooms": ["kitchen table"],
        "skill_library": [text for text, _ in skill_library()], "objects": objects,
        "tasks": [{"instruction": t.instruction, "primitives": list(t.primitives),
                   "length": t.length, "skills": [str(s) for s in t.skills],
                   "start": {"arrangement": t.arrangement}, "expert_steps": expert_steps(t)}
                  for t in tasks_in(layout)]}


ROLES = {LAYOUT: "the evaluation arrangement", VALIDATION_LAYOUT: "the validation arrangement: "
         "settings are chosen here, never on the evaluation one"}


def suite_text(layout: str | None = None) -> str:
    lines = []
    for name in _layouts(layout):
        entry = layout_description(name)
        lines += [f"{entry['id']}  ({ROLES[name]}, {ARRANGEMENT_OF[name]!r}, held out): "
                  f"{len(entry['tasks'])} tasks, {len(entry['skill_library'])} primitive "
                  "skills in its initial library"]
        lines += [f"  [{t['length']}] {t['instruction']}  (expert: {sum(t['expert_steps'])} "
                  "steps)" for t in entry["tasks"]]
        lines.append("objects: " + ", ".join(f"{o['type']} at ({o['x']:.2f}, {o['y']:.2f}) m"
                                             for o in entry["objects"]))
    lines.append("skill library: " + "; ".join(layout_description()["skill_library"]))
    return "\n".join(lines)


def layouts_text(show: str | None) -> str:
    """The table arrangements (positions in m, x forward from the arm's base, y to its left),
    or one of them."""
    rows = [a for a in S.ARRANGEMENTS if show in (None, a.name)]
    if not rows:
        S.arrangement(show)  # raises, naming the arrangements
    lines = []
    for a in rows:
        layout = next((k for k, v in ARRANGEMENT_OF.items() if v == a.name), None)
        role = (f"held out: the layout {layout!r} practises and evaluates here" if layout
                else "training (the dataset; jittered at every reset)")
        lines.append(f"{a.name:<8} bowl {a.bowl_xy}  plate {a.plate_xy}  sink {a.sink_xy}  "
                     f"rack {a.rack_xy}  {role}")
    return "\n".join(lines)

"""Where a kitchen checkpoint's puts leave the bowl: `boss eval-skills`' own episodes, recording
for each put episode where the bowl was when the hand first opened and where it ended, relative
to the target region's centre (a diagnostic for a put that fails: does the policy travel?).

Prints one JSON object: eval-skills' successes per primitive type and, per put type, the
episodes, successes, median distance and (x, y) offset of the bowl's end from the target's
centre, and the median step of the first open command.

Usage: python benchmarks/put_probe.py CHECKPOINT [--floorplans validation] [--episodes 20]
       [--seed 0] [--out result.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import numpy as np


def probe(checkpoint: Path, floorplans: str, episodes: int, seed: int) -> dict:
    from boss.config import SkillEvalConfig
    from boss.envs.jaco import plugin
    from boss.envs.jaco.skills import bowl_state
    from boss.evaluation import evaluate_skills
    from learner.checkpoint import evaluate_checkpoint

    records: dict[int, dict] = {}
    step, close = plugin._SkillTests.step, plugin._SkillTests.close

    def target_xy(kitchen, skill):
        return kitchen.world.data.xpos[kitchen.world.ids.static_bodies[skill.target]][:2]

    def recording_step(self, actions, active):
        for env in np.flatnonzero(active):
            kitchen = self.batch.envs[env]
            skill = kitchen.skills[min(kitchen.completed, len(kitchen.skills) - 1)]
            record = records.setdefault(env, {"kind": str(skill), "first_open": None,
                                              "steps": 0})
            opens = int(round(float(actions[env][3]))) == 0
            if skill.verb == "put" and opens and record["first_open"] is None:
                record["first_open"] = record["steps"]
            record["steps"] += 1
        return step(self, actions, active)

    def recording_close(self):
        for env, kitchen in enumerate(self.batch.envs):
            record = records.setdefault(env, {"kind": self.kinds[env], "first_open": None,
                                              "steps": 0})
            skill = kitchen.skills[-1]
            record["valid"] = self.valid[env]
            record["success"] = kitchen.completed == len(kitchen.skills)
            if skill.verb == "put":
                state = bowl_state(kitchen.world, kitchen.contacts)
                record["end_offset_m"] = (state.pos_m[:2] - target_xy(kitchen, skill)).tolist()
        return close(self)

    plugin._SkillTests.step, plugin._SkillTests.close = recording_step, recording_close
    try:
        report = evaluate_checkpoint(checkpoint, evaluate_skills, SkillEvalConfig(
            floorplans=floorplans, episodes=episodes, seed=seed))
    finally:
        plugin._SkillTests.step, plugin._SkillTests.close = step, close
    puts = {}
    for kind in sorted({r["kind"] for r in records.values() if "end_offset_m" in r}):
        rows = [r for r in records.values() if r["kind"] == kind and r.get("valid")]
        offsets = np.array([r["end_offset_m"] for r in rows])
        opened = [r["first_open"] for r in rows if r["first_open"] is not None]
        puts[kind] = {
            "episodes": len(rows), "successes": sum(r["success"] for r in rows),
            "median_end_distance_m": round(float(np.median(np.linalg.norm(offsets, axis=1))), 3),
            "median_end_offset_m": np.round(np.median(offsets, axis=0), 3).tolist(),
            "median_first_open_step": statistics.median(opened) if opened else None}
    return {"floorplans": floorplans, "episodes": episodes, "seed": seed,
            "skill_types": {k: [v["successes"], v["episodes"]]
                            for k, v in report["skill_types"].items()},
            "puts": puts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--floorplans", default="validation")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if not args.checkpoint.is_file():
        raise SystemExit(f"put_probe: {args.checkpoint} is not a checkpoint file")
    result = probe(args.checkpoint, args.floorplans, args.episodes, args.seed)
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()

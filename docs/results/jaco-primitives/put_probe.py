# usage: PYTHONPATH=WORKTREE/src:WORKTREE python put_probe.py CHECKPOINT validation 20  (writes policy_RUN_validation.json here)
"""boss eval-skills on a checkpoint, recording per put episode where the bowl is when the policy
first opens the hand and where it ends, relative to the target region's centre."""
import sys, json, numpy as np
from pathlib import Path
from boss.config import SkillEvalConfig
from boss.envs.jaco import plugin
from boss.envs.jaco.skills import bowl_state, grasped, detect, region_contains
from boss.evaluation import evaluate_skills
from learner.checkpoint import evaluate_checkpoint

import os
records = {}
TRACE = os.environ.get('TRACE'); TRACE_ENVS = [int(x) for x in os.environ.get('TRACE_ENVS', '').split(',') if x]
orig_step, orig_close = plugin._SkillTests.step, plugin._SkillTests.close

def step(self, actions, active):
    for env in np.flatnonzero(active):
        k = self.batch.envs[env]
        skill = k.skills[k.completed] if k.completed < len(k.skills) else k.skills[-1]
        r = records.setdefault(env, {"kind": str(skill), "first_open": None, "steps": 0})
        st = bowl_state(k.world, k.contacts)
        if int(round(float(actions[env][3]))) == 0 and r["first_open"] is None and skill.verb == "put":
            c = k.world.data.xpos[k.world.ids.static_bodies[skill.target]]
            r["first_open"] = dict(step=r["steps"], bowl_minus_target=np.round(st.pos_m[:2] - c[:2], 3).tolist(),
                                   bowl_z=round(float(st.pos_m[2]), 3), held=grasped(st))
        r["steps"] += 1
        if TRACE and str(skill) == TRACE and env in TRACE_ENVS and r["steps"] <= 40:
            c = k.world.data.xpos[k.world.ids.static_bodies[skill.target]] if skill.verb == "put" else np.zeros(3)
            print(f"TRACE env{env} t{r['steps']:2d} a {np.round(actions[env],2).tolist()} pinch {np.round(k.world.pinch_m,3).tolist()} bowl-target {np.round(st.pos_m[:2]-c[:2],3).tolist()} bowl z {st.pos_m[2]:.3f} held {int(grasped(st))}")
    return orig_step(self, actions, active)

def close(self):
    for env, k in enumerate(self.batch.envs):
        r = records.setdefault(env, {"kind": self.kinds[env], "first_open": None, "steps": 0})
        skill = k.skills[-1]; st = bowl_state(k.world, k.contacts)
        r["valid"] = self.valid[env]
        r["success"] = k.completed == len(k.skills)
        if skill.verb == "put":
            c = k.world.data.xpos[k.world.ids.static_bodies[skill.target]]
            r.update(end_bowl_minus_target=np.round(st.pos_m[:2] - c[:2], 3).tolist(), end_bowl_z=round(float(st.pos_m[2]), 3),
                     end_held=grasped(st), end_touch=sorted(st.other_touches), end_pinch=np.round(k.world.pinch_m, 3).tolist(),
                     end_inside=region_contains(k.world, skill.target, st.pos_m[:2]), end_up=round(st.up_cos, 2))
    return orig_close(self)

plugin._SkillTests.step, plugin._SkillTests.close = step, close
ck, floor, eps = sys.argv[1], sys.argv[2], int(sys.argv[3])
greedy = len(sys.argv) > 4 and sys.argv[4] == "greedy"
report = evaluate_checkpoint(Path(ck), evaluate_skills, SkillEvalConfig(floorplans=floor, episodes=eps, greedy=greedy))
print(json.dumps({k: (v["successes"], v["episodes"]) for k, v in report["skill_types"].items()}))
for kind in ("put bowl in sink", "put bowl in rack", "put bowl on plate"):
    rows = [r for r in records.values() if r["kind"] == kind and r.get("valid")]
    print("==", kind, f"{sum(r['success'] for r in rows)}/{len(rows)}")
    for r in rows:
        fo = r["first_open"]
        print(f"  ok {int(r['success'])} first open {fo} | end bowl-target {r.get('end_bowl_minus_target')} z {r.get('end_bowl_z')} held {int(r.get('end_held'))} inside {int(r.get('end_inside'))} touch {r.get('end_touch')} up {r.get('end_up')} pinch {r.get('end_pinch')}")
json.dump({str(k): v for k, v in records.items()}, open(f"policy_{Path(ck).parent.parent.name}_{floor}.json", "w"), indent=0, default=str)

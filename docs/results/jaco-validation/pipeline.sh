#!/usr/bin/env bash
# issue 24: kitchen dataset (fingers observation), pretraining, per-primitive skills before
# practice, one validation report per practice rule on jaco-val (BOSS-Rand, seed 0), the rule
# chosen by a rule fixed beforehand (highest mean return of BOSS-Rand on jaco-val; ties -> the
# earlier, simpler rule), then the final report on jaco seed by seed, each published.
# code 7d5168c (/work/wt2)
set -u
cd /work/wt2
export PYTHONPATH=/work/wt2/src:/work/wt2 HF_HUB_OFFLINE=1
PY=/work/main/.venv/bin/python
R=/work/main/runs/jaco
mkdir -p $R
log() { echo "$(date -u +%FT%TZ) $*" >> $R/log; }
boss() { $PY -c "import sys; from boss.app.cli import main; sys.exit(main())" "$@"; }
step() {  # name, then the command; skipped when done; waits while runs/jaco/PAUSE exists
  local name=$1; shift
  [ -f $R/.done-$name ] && return 0
  while [ -f $R/PAUSE ]; do sleep 10; done
  log "start $name"
  "$@" > $R/$name.out 2> $R/$name.err
  local rc=$?
  log "end $name rc=$rc"
  [ $rc -eq 0 ] || { log "stopped: $name failed"; exit 1; }
  touch $R/.done-$name
}
step dataset boss dataset jaco --out $R/dataset
step pretrain boss pretrain --dataset $R/dataset --out $R/pretrain --num-updates 20000 --batch-size 256
CK=$R/pretrain/checkpoints/latest.pt
for F in validation unseen; do
  step skills-pre-$F boss eval-skills --checkpoint $CK --floorplans $F --episodes 20 --json
done
RULES=("all 1" "successful 1" "all 15" "successful 15")
for RULE in "${RULES[@]}"; do
  set -- $RULE; IM=$1; ADV=$2; NAME=val-$IM-adv$ADV
  METHODS=boss-rand; [ "$NAME" = val-all-adv1 ] && METHODS=boss-rand,no-bootstrap
  step $NAME boss report jaco --checkpoint $CK --dataset $R/dataset --floorplans jaco-val \
    --methods $METHODS --seeds 0 --imitate $IM --advantage-steps $ADV --out $R/$NAME
  TRAINED=$R/$NAME/cells/boss-rand/jaco-val/seed-0/train
  step skills-post-$NAME boss eval-skills --checkpoint $TRAINED/checkpoints/latest.pt \
    --floorplans validation --episodes 20 --json
  step anatomy-$NAME $PY benchmarks/actor_loss_anatomy.py $CK $TRAINED/checkpoints/latest.pt
  step stats-$NAME boss episodes stats $TRAINED --json
  step publish-$NAME boss report publish $R/$NAME /work/main/docs/results/jaco-val-$IM-adv$ADV
done
# the choice, written down before the final report runs
if [ ! -f $R/choice.json ]; then
  $PY - "$R" > $R/choice.json <<'PYEOF'
import json, sys
R = sys.argv[1]
rules = [("all", 1), ("successful", 1), ("all", 15), ("successful", 15)]
rows = []
for im, adv in rules:
    cell = json.load(open(f"{R}/val-{im}-adv{adv}/cells/boss-rand/jaco-val/seed-0/eval.json"))
    rows.append({"imitate": im, "advantage_steps": adv, "mean_return": cell["mean_return"],
                 "success_rate": cell["success_rate"]})
best = max(rows, key=lambda r: r["mean_return"])   # max keeps the first of equal ones
print(json.dumps({"criterion": "highest BOSS-Rand mean return on jaco-val, seed 0; ties: the earlier rule",
                  "candidates": rows, "chosen": best}, indent=1))
PYEOF
  log "choice $(cat $R/choice.json | tr -d '\n ')"
fi
IM=$($PY -c "import json;print(json.load(open('$R/choice.json'))['chosen']['imitate'])")
ADV=$($PY -c "import json;print(json.load(open('$R/choice.json'))['chosen']['advantage_steps'])")
for S in 0 1 2 3 4; do
  step final-$S boss report jaco --checkpoint $CK --dataset $R/dataset --seeds $S \
    --imitate $IM --advantage-steps $ADV --out $R/final/seed-$S
  step publish-final-$S boss report publish $R/final/seed-$S /work/main/docs/results/jaco-v2
done
step skills-post-final boss eval-skills --checkpoint $R/final/seed-0/cells/boss/jaco/seed-0/train/checkpoints/latest.pt \
  --floorplans unseen --episodes 20 --json
log "all done"

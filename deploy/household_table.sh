#!/bin/bash
# issue 37: the household table (docs/results/household-50k/plan-table.json), one cell at a time,
# published after every cell; BOSS's cell is published with the two cells that read its run.
set -e
# usage: deploy/household_table.sh WORKTREE WORKDIR [PUBLISHED]
#   WORKTREE: a git worktree at the plan's commit, with .venv; WORKDIR: where the dataset and the
#   report directory go; PUBLISHED: a results folder holding cells an earlier machine published
#   (e.g. main's docs/results/household-50k), merged in and skipped. Resumable.
T=$(realpath ${1:?WORKTREE}); W=$(realpath -m ${2:?WORKDIR}); R=$W/report-dir; D=$W/dataset; PUB=$T/docs/results/household-50k
mkdir -p $W
cd $T
export PYTHONPATH=$T/src:$T HF_HUB_OFFLINE=1 OMP_NUM_THREADS=2 MKL_NUM_THREADS=2
B=$T/.venv/bin/boss
if [ ! -f $D/.done ]; then rm -rf $D; $B dataset household --out $D && touch $D/.done; fi
echo "dataset ready $(date)"
# cells published by an earlier machine: skipped here
[ -n "$3" ] && mkdir -p $PUB && cp -rn $(realpath $3)/. $PUB/
for f in $(cd $PUB && ls -d cells/*/*/seed-* 2>/dev/null); do
  [ -f $PUB/$f/eval.json ] && [ ! -f $R/report/$f/eval.json ] && mkdir -p $R/report/$f && cp $PUB/$f/eval.json $R/report/$f/eval.json
done
cell() { $B report household --out $R/report --checkpoint $T/src/boss/pretrained/household-60k.pt --dataset $D \
  --methods $1 --floorplans $2 --seeds $3 --num-env-steps 50000 --episodes-per-task 10; }
done_() { [ -f $R/report/cells/$1/$2/seed-$3/eval.json ]; }
# publish every finished cell but a BOSS cell whose two dependants have not finished: `boss
# report publish` copies whatever has an eval.json, so such a BOSS cell's is set aside meanwhile
held() { ls $R/report/cells/boss/*/seed-*/eval.json.held 2>/dev/null || true; }
restore() { for h in $(held); do mv $h ${h%.held}; done; }
publish() {
  for e in $(ls $R/report/cells/boss/*/seed-*/eval.json 2>/dev/null); do
    c=${e%/eval.json}; s=${c##*seed-}; f=$(basename $(dirname $c))
    { done_ saycan-boss $f $s && done_ no-bootstrap-matched $f $s; } || mv $e $e.held
  done
  if ! $B report publish $R/report $PUB > /dev/null; then restore; exit 1; fi
  restore; echo "published $* $(date)"
}
restore  # what a publish that was killed set aside
for S in 0 1 2 3 4; do for F in unseen-0 unseen-1 unseen-2 unseen-3; do
  # the cells that stand alone first, each published when it ends: a machine that is lost
  # mid-way loses at most the cell in progress
  for M in no-bootstrap boss-rand boss-rand-llm-names oracle cic saycan saycan-p saycan-pf; do
    done_ $M $F $S || { cell $M $F $S; publish $M $F $S; }
  done
  if ! done_ boss $F $S || ! done_ saycan-boss $F $S || ! done_ no-bootstrap-matched $F $S; then
    # nothing is published between these three, so a lost machine never leaves a published
    # BOSS cell whose dependants would need its run (only its checkpoint and update count)
    if done_ boss $F $S && [ ! -d $R/report/cells/boss/$F/seed-$S/train ]; then
      echo "boss $F $S published without its run: its dependants cannot run"; exit 1; fi
    cell boss $F $S; cell saycan-boss $F $S; cell no-bootstrap-matched $F $S
    publish boss+saycan-boss+matched $F $S
  fi
done; done
echo "table done $(date)"

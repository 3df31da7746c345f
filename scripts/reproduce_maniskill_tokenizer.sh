#!/usr/bin/env bash
# Reproduces docs/tokenizer.md "ManiSkill in pd_joint_delta_pos (#19 item 1)" on one CPU core, state-only
# (no rendering) but for one rendering cross-check: the train split's expert actions (gea-collect's attempts, run seed 0, without frames),
# a ManiSkill-only tokenizer (small config, --augment-noise 0.2), the closed loop raw vs tokenized on the
# test split's closed-loop episodes, and how much i.i.d. action noise the two insertion tasks tolerate.
# Stages: data | train | eval | noise (default: all). Measured stage by stage on one core at load ~2: data 5 min,
# train 2, eval 6 + 5 (more insertion episodes) + 5 (rendering), noise 6.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_NUM_THREADS=1
STAGE=${1:-all}
A=runs/data/maniskill-train-actions
OUT=runs/maniskill-tokenizer
TOK=$OUT/tok-n0.2
ATTEMPTS=(PushCube:24 PickCube:24 StackCube:24 PegInsertionSide:32 PlugCharger:64)
CHECK=scripts/maniskill_tracking_check.py

if [[ $STAGE == all || $STAGE == data ]]; then
  for spec in "${ATTEMPTS[@]}"; do
    task=${spec%%:*} n=${spec##*:}
    $PY $CHECK "$task" "$n" --seeds closed-loop --split train --save-actions "$A/$task-0-$n.npz" | tail -2
  done
fi

if [[ $STAGE == all || $STAGE == train ]]; then
  files=()
  for spec in "${ATTEMPTS[@]}"; do files+=("$A/${spec%%:*}-0-${spec##*:}.npz"); done
  $PY -m gea_agent.tokenizer.train --data "${files[@]}" --config small --augment-noise 0.2 --out $TOK
fi

if [[ $STAGE == all || $STAGE == eval ]]; then
  for spec in PushCube:10 PickCube:10 StackCube:10 PegInsertionSide:30 PlugCharger:40; do
    task=${spec%%:*} n=${spec##*:}
    $PY $CHECK "$task" "$n" --seeds closed-loop --tokenizer $TOK --json "$TOK/$task-n$n.json" | tail -1
  done
  # more episodes of the two insertion tasks: test episodes 30-59 and 40-79
  $PY $CHECK PegInsertionSide 30 --start 30 --seeds closed-loop --tokenizer $TOK --json $TOK/PegInsertionSide-s30-n30.json | tail -1
  $PY $CHECK PlugCharger 40 --start 40 --seeds closed-loop --tokenizer $TOK --json $TOK/PlugCharger-s40-n40.json | tail -1
  # the rendering benchmark on three episodes of each (the same outcomes and steps as the state-only rows)
  $PY benchmarks/tokenizer_closed_loop.py --tokenizer $TOK --benchmark maniskill --tasks PegInsertionSide PlugCharger \
    --episodes 3 --render-size 32 --json $TOK/closed-loop-render.json | tail -2
fi

if [[ $STAGE == all || $STAGE == noise ]]; then
  for spec in PlugCharger:0.001:40 PlugCharger:0.005:40 PlugCharger:0.02:40 PegInsertionSide:0.005:30; do
    IFS=: read -r task noise n <<< "$spec"
    $PY $CHECK "$task" "$n" --seeds closed-loop --noise "$noise" --json "$OUT/noise-$task-$noise-n$n.json" | tail -1
  done
fi

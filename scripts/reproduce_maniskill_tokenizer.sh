#!/usr/bin/env bash
# Reproduces docs/tokenizer.md "ManiSkill in pd_joint_delta_pos (#19 item 1)" on one CPU core, state-only
# (no rendering): the train split's expert actions (gea-collect's attempts, run seed 0, without frames),
# a ManiSkill-only tokenizer (small config, --augment-noise 0.2), the closed loop raw vs tokenized on the
# test split's closed-loop episodes, and how much i.i.d. action noise the insertion tasks tolerate, for the
# domain's expert (PlugCharger re-plans, gea_envs/domains/maniskill.py REPLAN) and, as --expert plan, for the
# expert before re-planning (every task tracks the plan made at reset).
# Stages: data | train | eval | noise | render (default: data train eval noise). An action file that exists
# is kept (delete it to re-collect). Session 9, one core at load ~2-3: data ~3 min (PlugCharger alone; the other
# four files from session 8), train ~2.5, eval ~12, noise ~12, render ~5.
# CODEBOOKS=N (environment) trains and evaluates a tokenizer of N residual codebooks (N tokens an action) in
# $OUT/tok-n0.2-cbN instead; unset, the config's (small: 2, the paper's) and $OUT/tok-n0.2 as before.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_NUM_THREADS=1
STAGES=${*:-data train eval noise}
A=runs/data/maniskill-train-actions
OUT=runs/maniskill-tokenizer-replan
CODEBOOKS=${CODEBOOKS:-}
TOK=$OUT/tok-n0.2${CODEBOOKS:+-cb$CODEBOOKS}
# The re-planning experts' actions (PlugCharger since session 9, PegInsertionSide since session 13) live in
# files of their own.
REPLANNED=" PlugCharger PegInsertionSide "
ATTEMPTS=(PushCube:24 PickCube:24 StackCube:24 PegInsertionSide:64 PlugCharger:64)
CHECK=scripts/maniskill_tracking_check.py
has() { [[ " $STAGES " == *" $1 "* || " $STAGES " == *" all "* ]]; }
file_of() { local task=$1 n=$2; [[ $REPLANNED == *" $task "* ]] && echo "$A/$task-replan-0-$n.npz" || echo "$A/$task-0-$n.npz"; }
mkdir -p "$OUT" "$A"

if has data; then
  for spec in "${ATTEMPTS[@]}"; do
    task=${spec%%:*} n=${spec##*:} f=$(file_of "${spec%%:*}" "${spec##*:}")
    [[ -f $f ]] && { echo "kept $f"; continue; }
    $PY $CHECK "$task" "$n" --seeds closed-loop --split train --save-actions "$f" | tail -2
  done
fi

if has train; then
  files=()
  for spec in "${ATTEMPTS[@]}"; do files+=("$(file_of "${spec%%:*}" "${spec##*:}")"); done
  $PY -m gea_agent.tokenizer.train --data "${files[@]}" --config small --augment-noise 0.2 \
    ${CODEBOOKS:+--num-codebooks "$CODEBOOKS"} --out $TOK
fi

if has eval; then
  for spec in PushCube:10 PickCube:10 StackCube:10 PegInsertionSide:30 PlugCharger:40; do
    task=${spec%%:*} n=${spec##*:}
    $PY $CHECK "$task" "$n" --seeds closed-loop --tokenizer $TOK --json "$TOK/$task-n$n.json" | tail -1
  done
  # more episodes of the two insertion tasks: test episodes 30-59 and 40-79
  $PY $CHECK PegInsertionSide 30 --start 30 --seeds closed-loop --tokenizer $TOK --json $TOK/PegInsertionSide-s30-n30.json | tail -1
  $PY $CHECK PlugCharger 40 --start 40 --seeds closed-loop --tokenizer $TOK --json $TOK/PlugCharger-s40-n40.json | tail -1
fi

if has noise; then
  # the re-planning PlugCharger expert and the one before it (--expert plan), on the same 40 episodes
  for expert in auto plan; do
    for noise in 0.005 0.02; do
      $PY $CHECK PlugCharger 40 --seeds closed-loop --expert $expert --noise $noise \
        --json "$OUT/noise-PlugCharger-$expert-$noise-n40.json" | tail -1
    done
  done
fi

if has render; then
  # the rendering benchmark on three episodes of each (the same outcomes and steps as the state-only rows)
  $PY benchmarks/tokenizer_closed_loop.py --tokenizer $TOK --benchmark maniskill --tasks PegInsertionSide PlugCharger \
    --episodes 3 --render-size 32 --json $TOK/closed-loop-render.json | tail -2
fi

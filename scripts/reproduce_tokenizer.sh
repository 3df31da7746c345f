#!/usr/bin/env bash
# Reproduces the multi-embodiment action tokenizer of docs/tokenizer.md on a 2-core CPU: expert data of
# every continuous domain (Meta-World 4-dim, ManiSkill 8 in pd_joint_delta_pos, PlayTable 7, highway
# racetrack 1, dm-control cartpole 1 from the committed SB3 SAC expert on the privileged state, Home's
# HomePick / HomePlace / HomeNav 3 from their shortest-path experts), one
# tokenizer over all of them (padded to the largest, 8), per-dataset held-out reconstruction, and
# closed-loop expert runs through the tokenizer. Every step resumes if interrupted (gea-collect and the
# leaderboard do; a ManiSkill action file that exists is kept).
# Stages: data | train | eval (default: all).
# ManiSkill's actions come state-only (no frames: the tokenizer reads actions alone) from
# scripts/maniskill_tracking_check.py, the same actions gea-collect records (docs/tokenizer.md), and are
# shared with scripts/reproduce_maniskill_tokenizer.sh; its closed loop is the state-only check too.
# CODEBOOKS=N (environment, default 4) sets the residual codebooks, i.e. action tokens a step: the
# paper's 2 fails ManiSkill's insertion tasks (docs/tokenizer.md), so 4 is this recipe's default.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_NUM_THREADS=1
STAGE=${1:-all}
CODEBOOKS=${CODEBOOKS:-4}
SAC=sb3:gea_agent/checkpoints/sb3-dmc-cartpole-swingup-sac-state
MS=runs/data/maniskill-train-actions
MS_HELDOUT=runs/data/maniskill-heldout-actions
MS_TRAIN=("$MS/PushCube-0-24.npz" "$MS/PickCube-0-24.npz" "$MS/StackCube-0-24.npz"
          "$MS/PegInsertionSide-replan-0-64.npz" "$MS/PlugCharger-replan-0-64.npz")
MS_TASKS=(PushCube PickCube StackCube PegInsertionSide PlugCharger)
DATA=(runs/data/metaworld-train-64 "${MS_TRAIN[@]}" runs/data/playtable-train-64
      runs/data/highway-train-64 runs/data/dmc-train-64 runs/data/home_pick-train-64 runs/data/home_place-train-64
      runs/data/home_nav-train-64)
HOME_BENCHMARKS=(home_pick home_place home_nav)
MS_HELDOUT_FILES=()
for task in "${MS_TASKS[@]}"; do MS_HELDOUT_FILES+=("$MS_HELDOUT/$task-64-4.npz"); done
HELDOUT=(runs/data/metaworld-heldout-64 "${MS_HELDOUT_FILES[@]}" runs/data/playtable-heldout-64
         runs/data/highway-heldout-64 runs/data/dmc-heldout-64 runs/data/home_pick-heldout-64
         runs/data/home_place-heldout-64 runs/data/home_nav-heldout-64)
TOK=runs/tokenizer/continuous-small-cb$CODEBOOKS
CHECK=scripts/maniskill_tracking_check.py

if [[ $STAGE == all || $STAGE == data ]]; then
  $BIN/gea-collect --benchmark dmc --tasks cartpole-swingup --expert $SAC \
    --split train --episodes 10 --render-size 64 --workers 1 --out runs/data/dmc-train-64 --quiet
  $BIN/gea-collect --benchmark highway --tasks racetrack --split train --episodes 10 --render-size 64 --workers 1 \
    --out runs/data/highway-train-64 --quiet
  $BIN/gea-collect --benchmark playtable --split train --episodes 5 --render-size 64 --workers 2 --out runs/data/playtable-train-64 --quiet
  $BIN/gea-collect --benchmark metaworld --split train --episodes 10 --render-size 64 --workers 2 --out runs/data/metaworld-train-64 --quiet
  bash scripts/reproduce_maniskill_tokenizer.sh data
  for home in "${HOME_BENCHMARKS[@]}"; do
    $BIN/gea-collect --benchmark $home --split train --episodes 5 --render-size 64 --workers 2 --out runs/data/$home-train-64 --quiet
  done
  # Disjoint held-out sets (run seed 1; ManiSkill: the train split's attempts 64-67, after the ones above):
  # 10% of so few episodes is too few actions to measure on.
  $BIN/gea-collect --benchmark metaworld --split train --episodes 3 --render-size 64 --workers 2 --seed 1 --out runs/data/metaworld-heldout-64 --quiet
  $BIN/gea-collect --benchmark dmc --tasks cartpole-swingup --expert $SAC \
    --split train --episodes 2 --seed 1 --render-size 64 --out runs/data/dmc-heldout-64 --quiet
  $BIN/gea-collect --benchmark highway --tasks racetrack --split train --episodes 2 --seed 1 --render-size 64 --out runs/data/highway-heldout-64 --quiet
  $BIN/gea-collect --benchmark playtable --split train --episodes 1 --seed 1 --render-size 64 --out runs/data/playtable-heldout-64 --quiet
  for home in "${HOME_BENCHMARKS[@]}"; do
    $BIN/gea-collect --benchmark $home --split train --episodes 1 --seed 1 --render-size 64 --workers 2 --out runs/data/$home-heldout-64 --quiet
  done
  for task in "${MS_TASKS[@]}"; do
    f=$MS_HELDOUT/$task-64-4.npz
    [[ -f $f ]] || $BIN/python $CHECK "$task" 4 --start 64 --seeds closed-loop --split train --save-actions "$f" | tail -1
  done
fi

if [[ $STAGE == all || $STAGE == train ]]; then
  # --augment-noise 0.2: half of each batch with noise, so codes cover the states a tokenized closed loop
  # drifts into (it is what ManiSkill's delta actions need, docs/tokenizer.md)
  $BIN/python -m gea_agent.tokenizer.train --data "${DATA[@]}" --config small --updates 6000 --augment-noise 0.2 \
    --num-codebooks "$CODEBOOKS" --out "$TOK" --threads 1
fi

if [[ $STAGE == all || $STAGE == eval ]]; then
  $BIN/python benchmarks/tokenizer_reconstruction.py --tokenizer "$TOK" --data "${DATA[@]}" --json "$TOK/reconstruction.json"
  $BIN/python benchmarks/tokenizer_reconstruction.py --tokenizer "$TOK" --split all --json "$TOK/reconstruction-seed1.json" \
    --data "${HELDOUT[@]}"
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer "$TOK" --benchmark metaworld --episodes 3 --json "$TOK/closed-loop-metaworld.json" \
    --tasks reach push pick-place door-open drawer-open button-press peg-insert-side window-open plate-slide soccer
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer "$TOK" --benchmark playtable --episodes 2 --render-size 64 \
    --tasks open-drawer close-drawer move-slider-left turn-on-lightbulb lift-red-block-table push-pink-block-right \
    stack-block rotate-blue-block-left --json "$TOK/closed-loop-playtable.json"
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer "$TOK" --benchmark home_pick --episodes 3 --render-size 64 \
    --tasks red-ball blue-key rubber-duck traffic-cone --json "$TOK/closed-loop-home_pick.json"
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer "$TOK" --benchmark home_place --episodes 3 --render-size 64 \
    --tasks table fridge shelf --json "$TOK/closed-loop-home_place.json"
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer "$TOK" --benchmark home_nav --episodes 3 --render-size 64 \
    --tasks sofa bed sink --json "$TOK/closed-loop-home_nav.json"
  # ManiSkill state-only, on the test split's closed-loop episodes (the counts of reproduce_maniskill_tokenizer.sh)
  for spec in PushCube:10 PickCube:10 StackCube:10 PegInsertionSide:60 PlugCharger:80; do
    task=${spec%%:*} n=${spec##*:}
    $BIN/python $CHECK "$task" "$n" --seeds closed-loop --tokenizer "$TOK" --json "$TOK/closed-loop-maniskill-$task-n$n.json" | tail -1
  done
fi

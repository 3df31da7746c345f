#!/usr/bin/env bash
# Reproduces the multi-embodiment action tokenizer of docs/tokenizer.md on a 2-core CPU: expert data of
# every continuous domain (Meta-World 4-dim, ManiSkill 8, PlayTable 7, highway racetrack 1, dm-control
# cartpole 1 from an SB3 SAC expert on the privileged state), one tokenizer over all of them (padded
# to the largest, 8), per-dataset held-out reconstruction, and closed-loop expert runs through the
# tokenizer. Every step resumes if interrupted (gea-collect, gea-baselines, gea-leaderboard do).
# Stages: data | train | eval (default: all).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
export MUJOCO_GL=${MUJOCO_GL:-egl}
STAGE=${1:-all}
DATA=(runs/data/metaworld-train-64 runs/data/maniskill-train-64 runs/data/playtable-train-64
      runs/data/highway-train-64 runs/data/dmc-train-64)
TOK=runs/tokenizer/continuous-small

if [[ $STAGE == all || $STAGE == data ]]; then
  $BIN/gea-collect --benchmark metaworld --split train --episodes 10 --render-size 64 --workers 2 --out runs/data/metaworld-train-64 --quiet
  $BIN/gea-collect --benchmark maniskill --split train --episodes 20 --render-size 64 --workers 1 --out runs/data/maniskill-train-64 --quiet
  $BIN/gea-collect --benchmark playtable --split train --episodes 5 --render-size 64 --workers 1 --out runs/data/playtable-train-64 --quiet
  $BIN/gea-collect --benchmark highway --tasks racetrack --split train --episodes 10 --render-size 64 --workers 1 \
    --out runs/data/highway-train-64 --quiet
  # dm-control has no scripted expert: SAC on the privileged state labels the pixel episodes.
  $BIN/gea-baselines train --benchmark dmc --task cartpole-swingup --algo sac --observation state --timesteps 100000 \
    --seed 0 --no-progress --out runs/sb3/dmc-cartpole-swingup-sac-state
  $BIN/gea-collect --benchmark dmc --tasks cartpole-swingup --expert sb3:runs/sb3/dmc-cartpole-swingup-sac-state \
    --split train --episodes 10 --render-size 64 --workers 1 --out runs/data/dmc-train-64 --quiet
  # Disjoint held-out sets (run seed 1): 10% of so few episodes is too few actions to measure on.
  $BIN/gea-collect --benchmark metaworld --split train --episodes 3 --render-size 64 --workers 2 --seed 1 --out runs/data/metaworld-heldout-64 --quiet
  $BIN/gea-collect --benchmark dmc --tasks cartpole-swingup --expert sb3:runs/sb3/dmc-cartpole-swingup-sac-state \
    --split train --episodes 2 --seed 1 --render-size 64 --out runs/data/dmc-heldout-64 --quiet
  $BIN/gea-collect --benchmark highway --tasks racetrack --split train --episodes 2 --seed 1 --render-size 64 --out runs/data/highway-heldout-64 --quiet
  $BIN/gea-collect --benchmark playtable --split train --episodes 1 --seed 1 --render-size 64 --out runs/data/playtable-heldout-64 --quiet
  $BIN/gea-collect --benchmark maniskill --split train --episodes 3 --seed 1 --render-size 64 --out runs/data/maniskill-heldout-64 --quiet
fi

if [[ $STAGE == all || $STAGE == train ]]; then
  $BIN/python -m gea_agent.tokenizer.train --data "${DATA[@]}" --config small --updates 6000 --out $TOK --threads 1
fi

if [[ $STAGE == all || $STAGE == eval ]]; then
  $BIN/python benchmarks/tokenizer_reconstruction.py --tokenizer $TOK --data "${DATA[@]}" --json $TOK/reconstruction.json
  $BIN/python benchmarks/tokenizer_reconstruction.py --tokenizer $TOK --split all --json $TOK/reconstruction-seed1.json \
    --data "${DATA[@]/train/heldout}"
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer $TOK --benchmark metaworld --episodes 3 --json $TOK/closed-loop-metaworld.json \
    --tasks reach push pick-place door-open drawer-open button-press peg-insert-side window-open plate-slide soccer
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer $TOK --benchmark maniskill --episodes 5 --render-size 64 \
    --tasks PushCube PickCube StackCube --json $TOK/closed-loop-maniskill.json
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer $TOK --benchmark playtable --episodes 2 --render-size 64 \
    --tasks open-drawer close-drawer move-slider-left turn-on-lightbulb lift-red-block-table push-pink-block-right \
    stack-block rotate-blue-block-left --json $TOK/closed-loop-playtable.json
fi

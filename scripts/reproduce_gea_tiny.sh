#!/usr/bin/env bash
# Reproduces the embedded tiny GEA (gea_agent/checkpoints/gea-tiny) and the numbers of docs/gea.md's section
# "The embedded model" (its results table, held-out losses and teacher-forced diagnostic; not its synthetic
# probe, whose numbers predate today's benchmarks/gea_grounding.py) on a 2-core
# CPU: expert data, the action tokenizer, SFT on BabyAI + Meta-World and on each domain alone (same
# budget: the paper's "Impact of Multi-Domain Data" ablation, small), then leaderboard runs on the
# test splits. Each step resumes if interrupted (gea-collect, gea-sft and gea-leaderboard all do).
# Stages: data | train | diagnose | eval (default: all).
# Wall time measured here: see docs/gea.md.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
export MUJOCO_GL=${MUJOCO_GL:-egl}
STAGE=${1:-all}

if [[ $STAGE == all || $STAGE == data ]]; then
  $BIN/gea-collect --benchmark babyai --split train --episodes 60 --render-size 64 --workers 1 --out runs/data/babyai-train-64 --quiet
  $BIN/gea-collect --benchmark babyai --split train --episodes 5 --render-size 64 --workers 1 --seed 1 --out runs/data/babyai-heldout-64 --quiet
  $BIN/gea-collect --benchmark metaworld --split train --episodes 10 --render-size 64 --workers 2 --out runs/data/metaworld-train-64 --quiet
  $BIN/gea-collect --benchmark metaworld --split train --episodes 3 --render-size 64 --workers 2 --seed 1 --out runs/data/metaworld-heldout-64 --quiet
  $BIN/python -m gea_agent.tokenizer.train --data runs/data/metaworld-train-64 --config compact --out runs/tokenizer/metaworld-compact --threads 1
fi

COMMON=(--action-tokenizer runs/tokenizer/metaworld-compact --backbone tiny --steps 4000 --batch-size 8 --lr 1e-3
        --log-every 100 --val-every 1000 --val-samples 256 --save-every 500)
if [[ $STAGE == all || $STAGE == train ]]; then
  $BIN/gea-sft --data runs/data/babyai-train-64 runs/data/metaworld-train-64 \
    --val-data runs/data/babyai-heldout-64 runs/data/metaworld-heldout-64 "${COMMON[@]}" --out runs/gea/tiny-multi
  $BIN/gea-sft --data runs/data/babyai-train-64 --val-data runs/data/babyai-heldout-64 "${COMMON[@]}" --out runs/gea/tiny-babyai
  $BIN/gea-sft --data runs/data/metaworld-train-64 --val-data runs/data/metaworld-heldout-64 "${COMMON[@]}" --out runs/gea/tiny-metaworld
fi

# The teacher-forced diagnostic of docs/gea.md: accuracy 0.543 against the majority rate 0.543 on 300 held-out
# spans (re-run 2026-12-21 on a fresh collection of the data stage's babyai-heldout-64: the same, 38 s).
if [[ $STAGE == all || $STAGE == diagnose ]]; then
  $BIN/python benchmarks/gea_grounding.py --checkpoint gea_agent/checkpoints/gea-tiny --data runs/data/babyai-heldout-64
fi

# Meta-World: ten of the 45 tasks (a full 45 x 5 sweep of a failing agent is ~500 steps an episode).
MW_TASKS=reach,push,pick-place,door-open,drawer-open,drawer-close,button-press,button-press-topdown,window-open,plate-slide
EVAL=(--workers 1 --batch-size 8 --video-episodes 0)
if [[ $STAGE == all || $STAGE == eval ]]; then
  for run in multi babyai; do
    $BIN/gea-leaderboard run --agent gea:runs/gea/tiny-$run --label "GEA tiny ($run)" --benchmarks babyai \
      --episodes 10 "${EVAL[@]}" --out runs/lb/gea-tiny-$run-babyai
  done
  # docs/gea.md's "sampled at temperature 1" row: the shipped gea:tiny (= runs/gea/tiny-multi as committed;
  # gea:runs/gea/tiny-multi,temperature=1.0 scores a fresh retrain). Sampling is seeded per episode: re-run on
  # 2026-12-21 (interrupted and resumed once) it gave the published 38.2 [31.8, 44.7] again, ~10 min at load ~4.
  $BIN/gea-leaderboard run --agent gea:tiny,temperature=1.0 --label "GEA tiny (multi), sampled T=1" \
    --benchmarks babyai --episodes 10 "${EVAL[@]}" --out runs/lb/gea-tiny-multi-babyai-sampled
  for run in multi metaworld; do
    $BIN/gea-leaderboard run --agent gea:runs/gea/tiny-$run --label "GEA tiny ($run)" --benchmarks metaworld \
      --tasks $MW_TASKS --episodes 3 "${EVAL[@]}" --out runs/lb/gea-tiny-$run-metaworld
  done
  for agent in expert random; do
    $BIN/gea-leaderboard run --agent $agent --benchmarks babyai --episodes 10 "${EVAL[@]}" --out runs/lb/$agent-babyai
    $BIN/gea-leaderboard run --agent $agent --benchmarks metaworld --tasks $MW_TASKS --episodes 3 "${EVAL[@]}" \
      --out runs/lb/$agent-metaworld
  done
  $BIN/gea-leaderboard compare runs/lb/expert-babyai runs/lb/gea-tiny-multi-babyai runs/lb/gea-tiny-multi-babyai-sampled \
    runs/lb/gea-tiny-babyai-babyai runs/lb/random-babyai --out runs/lb/compare-babyai
  $BIN/gea-leaderboard compare runs/lb/expert-metaworld runs/lb/gea-tiny-multi-metaworld \
    runs/lb/gea-tiny-metaworld-metaworld runs/lb/random-metaworld --out runs/lb/compare-metaworld
fi

#!/usr/bin/env bash
# Reproduces the grounding measurements of docs/gea.md ("Does it see?", issue #15) on a 2-core CPU:
# the 17x larger BabyAI expert data at 128 px, the diagnostics of the old checkpoint, the
# synthetic probe with and without the visual-token fix, and the BabyAI SFT runs of the table.
# Every step resumes if interrupted (gea-collect and gea-sft do); `long` is the open-ended run
# that a later session continues (40,000 updates at ~40 samples/s is ~4.5 h of one core).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
export MUJOCO_GL=${MUJOCO_GL:-egl}
STAGE=${1:-all}
SIX=GoToRedBallGrey,GoToRedBall,GoToObj,GoToLocalS8N7,OpenDoorColor,PickupLoc

# session 21's shares of the domains other than MiniWoB
SHARES21=babyai=3,metaworld=1.5,highway=0.5,langr=0.5,home_pick=1.5,home_place=3,home_nav=0.5
generalist_mixture() {  # INIT WEIGHTS [gea-sft flags]: every domain of the generalist, MiniWoB's 200 a task,
  local init=$1 weights=$2  # and the NAME=DIR datasets of the array EXTRA_DATA if set (session 26's DAgger labels)
  shift 2
  $BIN/gea-sft --init $init --action-tokenizer $init/action_tokenizer "$@" \
    --data runs/data/babyai-train-128-17k \
    runs/data/metaworld-train-128-5 runs/data/highway-train-128-25 runs/data/langr-train-128-1500 \
    runs/data/home_pick-train-128-vis250 runs/data/home_place-train-128-vis500 runs/data/home_nav-train-128-vis50 \
    runs/data/miniwob-train-128-200 ${EXTRA_DATA[@]+"${EXTRA_DATA[@]}"} \
    --val-data runs/data/babyai-heldout-128 runs/data/home_place-heldout-128-vis runs/data/miniwob-heldout-128 \
    --weights $weights --batch-size 16 --warmup-fraction 0.02 --log-every 250 --save-every 500
}

six_and_miniwob() {  # RUN PREVIOUS: six BabyAI levels x 20 and MiniWoB 22 x 10, paired vs the shipped model,
  local run=$1 previous=$2  # random and PREVIOUS (the run it continues)
  $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks babyai --tasks $SIX --episodes 20 --workers 1 \
    "${LB[@]}" --out runs/lb/$run-six20
  $BIN/gea-leaderboard paired runs/lb/$run-six20 runs/lb/ft-miniwob-babyai17
  $BIN/gea-leaderboard paired runs/lb/$run-six20 runs/lb/$previous-six20
  $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks miniwob --episodes 10 --workers 1 "${LB[@]}" \
    --out runs/lb/$run-miniwob
  for base in random-miniwob ft-miniwob-miniwob $previous-miniwob; do
    $BIN/gea-leaderboard paired runs/lb/$run-miniwob runs/lb/$base
  done
}

miniwob5x_generalist() {  # OUT [gea-sft flags]: session 21's model + MiniWoB's 200 a task at weight 3 (sessions 22-23)
  local out=$1
  shift
  generalist_mixture runs/gea/ft-miniwob $SHARES21,miniwob=3 "$@" --steps 10000 --lr 2e-4 --val-every 2000 --out "$out"
}

replay_data() {  # the generalist's domains, smaller than session 11's sets (sessions 15 and 19)
  local highway=highway-fast,merge,roundabout,intersection
  $BIN/gea-collect --benchmark babyai --split train --episodes 300 --render-size 128 --workers 1 --chunk-size 100 \
    --out runs/data/babyai-train-128-5k --quiet
  $BIN/gea-collect --benchmark babyai --split train --episodes 25 --seed 1 --render-size 128 --workers 1 \
    --chunk-size 50 --out runs/data/babyai-heldout-128 --quiet
  $BIN/gea-collect --benchmark langr --tasks train --episodes 1500 --workers 1 --chunk-size 100 \
    --out runs/data/langr-train-128-1500 --quiet
  $BIN/gea-collect --benchmark langr --tasks train --episodes 100 --seed 1 --workers 1 --chunk-size 100 \
    --out runs/data/langr-heldout-128 --quiet
  $BIN/gea-collect --benchmark metaworld --split train --episodes 5 --render-size 128 --workers 1 \
    --out runs/data/metaworld-train-128-5 --quiet
  $BIN/gea-collect --benchmark highway --tasks ${highway//,/ } --episodes 25 --render-size 128 --workers 1 \
    --chunk-size 25 --out runs/data/highway-train-128-25 --quiet
}

if [[ $STAGE == all || $STAGE == data ]]; then  # 4 min 15 s for 6,800 episodes (71k steps) on one core
  $BIN/gea-collect --benchmark babyai --split train --episodes 400 --render-size 128 --workers 1 --chunk-size 50 \
    --out runs/data/babyai-train-128 --quiet
  $BIN/gea-collect --benchmark babyai --split train --episodes 25 --seed 1 --render-size 128 --workers 1 \
    --chunk-size 50 --out runs/data/babyai-heldout-128 --quiet
  $BIN/gea-collect --benchmark babyai --tasks GoToRedBallNoDists --split train --episodes 400 --render-size 128 \
    --workers 1 --chunk-size 100 --out runs/data/babyai-nodists-train-128 --quiet
fi

if [[ $STAGE == all || $STAGE == diagnose ]]; then
  $BIN/python benchmarks/gea_grounding.py --checkpoint gea_agent/checkpoints/gea-tiny \
    --data runs/data/babyai-heldout-128 --samples 200
  $BIN/python benchmarks/gea_grounding.py --synthetic --backbone tiny --updates 400
fi

if [[ $STAGE == all || $STAGE == probes ]]; then  # ~20 min: the real-frame probes of docs/gea.md, session 5
  $BIN/python benchmarks/gea_grounding.py --babyai heading,side --backbone tiny --modes standardize,batch \
    --vision-stem conv --updates 1000 --batch-size 16 --cnn
fi

# The runs up to session 4 used "standardize" (then the default); the batch stage overrides it.
COMMON=(--backbone tiny --image-size 64 --batch-size 16 --log-every 250 --save-every 500 --visual-tokens standardize)
if [[ $STAGE == all || $STAGE == train ]]; then
  # All 17 levels, 64 px frames (2 x 2 tiles per visual token) and 128 px (one tile per token).
  $BIN/gea-sft --data runs/data/babyai-train-128 --val-data runs/data/babyai-heldout-128 "${COMMON[@]}" \
    --steps 4000 --lr 1e-3 --val-every 1000 --out runs/gea/p1-tiny-std-babyai400
  $BIN/gea-sft --data runs/data/babyai-train-128 --val-data runs/data/babyai-heldout-128 "${COMMON[@]}" \
    --image-size 128 --patch-size 8 --steps 4000 --lr 1e-3 --val-every 1000 --out runs/gea/p2-tiny-std-babyai400-128
  # The easiest level alone: learning rate and the conv stem.
  for lr in 1e-3 3e-3; do
    $BIN/gea-sft --data runs/data/babyai-nodists-train-128 "${COMMON[@]}" --steps 1500 --lr $lr \
      --out runs/gea/nodists-lr$lr
  done
  $BIN/gea-sft --data runs/data/babyai-nodists-train-128 "${COMMON[@]}" --steps 1500 --lr 2e-3 --vision-stem conv \
    --out runs/gea/nodists-conv
  # No earlier actions in the prompt (context 1); stopped at step 7000 in docs/gea.md.
  $BIN/gea-sft --data runs/data/babyai-train-128 --val-data runs/data/babyai-heldout-128 "${COMMON[@]}" \
    --vision-stem conv --context 1 --steps 20000 --lr 2e-3 --warmup-fraction 0.01 --val-every 500 --out runs/gea/c1-babyai-conv
  # The same at lr 1e-3 (stopped at step 13,250 in docs/gea.md). Its last checkpoint (step 13,000, with
  # the optimizer state) is committed in training/, so a new checkout resumes it instead of starting over.
  [[ -d runs/gea/c1-babyai-conv-lr1e-3 ]] || { mkdir -p runs/gea && cp -r training/c1-babyai-conv-lr1e-3 runs/gea/; }
  $BIN/gea-sft --data runs/data/babyai-train-128 --val-data runs/data/babyai-heldout-128 "${COMMON[@]}" \
    --vision-stem conv --context 1 --steps 30000 --lr 1e-3 --warmup-fraction 0.01 --val-every 1000 \
    --out runs/gea/c1-babyai-conv-lr1e-3
fi

if [[ $STAGE == all || $STAGE == batch ]]; then  # session 5: visual tokens "batch" (stopped at step 21,250, 62 min)
  $BIN/gea-sft --data runs/data/babyai-train-128 --val-data runs/data/babyai-heldout-128 "${COMMON[@]}" \
    --vision-stem conv --visual-tokens batch --context 1 --steps 24000 --lr 1e-3 --warmup-fraction 0.01 \
    --val-every 1000 --val-samples 256 --out runs/gea/bn-babyai
fi

# Session 6: the frame summary (a small CNN over the [0, 1] frame, its vector at the frame's newline
# token): the "side" probe, then BabyAI alone and BabyAI + Meta-World at the same budget (24,000 x 16).
FS=(--backbone tiny --image-size 64 --batch-size 16 --log-every 250 --save-every 1000 --visual-tokens batch
    --vision-stem conv --frame-summary cnn --context 1 --steps 24000 --lr 1e-3 --warmup-fraction 0.01
    --val-every 1000 --val-samples 256)
if [[ $STAGE == all || $STAGE == summary ]]; then
  $BIN/python benchmarks/gea_grounding.py --babyai side --modes batch --vision-stem conv --frame-summary cnn \
    --updates 1000 --batch-size 16
  $BIN/gea-sft --data runs/data/babyai-train-128 --val-data runs/data/babyai-heldout-128 "${FS[@]}" \
    --out runs/gea/fs-cnn-babyai
  # Meta-World: 20 expert episodes a task (900, 67,898 steps) and 2 held-out; its own compact tokenizer (5 min).
  $BIN/gea-collect --benchmark metaworld --split train --episodes 20 --render-size 128 --workers 1 \
    --out runs/data/metaworld-train-128 --quiet
  $BIN/gea-collect --benchmark metaworld --split train --episodes 2 --seed 1 --render-size 128 --workers 1 \
    --out runs/data/metaworld-heldout-128 --quiet
  [[ -f runs/tokenizer/metaworld-compact-128/tokenizer.json ]] || $BIN/python -m gea_agent.tokenizer.train \
    --data runs/data/metaworld-train-128 --config compact --out runs/tokenizer/metaworld-compact-128 --threads 1
  $BIN/gea-sft --data runs/data/babyai-train-128 runs/data/metaworld-train-128 \
    --val-data runs/data/babyai-heldout-128 runs/data/metaworld-heldout-128 \
    --action-tokenizer runs/tokenizer/metaworld-compact-128 "${FS[@]}" --out runs/gea/fs-cnn-generalist
  for run in fs-cnn-babyai fs-cnn-generalist; do
    $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks babyai --tasks $SIX --episodes 20 --split test \
      --workers 1 --batch-size 10 --video-episodes 0 --out runs/lb/$run-six
  done
  # All 17 levels x 100 test episodes, the paper's protocol (docs/gea.md: ~35 min on the shared cores).
  $BIN/gea-leaderboard run --agent gea:runs/gea/fs-cnn-babyai --benchmarks babyai --episodes 100 --split test \
    --workers 2 --batch-size 10 --video-episodes 0 --out runs/lb/fs-cnn-babyai-17x100
fi

# Session 8: the generalist as a warm start. gea:babyai (the summary stage's fs-cnn-babyai, shipped) is
# given Meta-World's compact tokenizer (new vocabulary rows) and trained on BabyAI + Meta-World, BabyAI
# weighted 2:1, 10,000 x 16 spans at lr 5e-4 (~50 min on one core beside other jobs). Needs the
# summary stage's Meta-World data and tokenizer.
if [[ $STAGE == warm ]]; then
  $BIN/gea-sft --init babyai --action-tokenizer runs/tokenizer/metaworld-compact-128 \
    --data runs/data/babyai-train-128 runs/data/metaworld-train-128 \
    --val-data runs/data/babyai-heldout-128 runs/data/metaworld-heldout-128 \
    --weights babyai=2 --steps 10000 --batch-size 16 --lr 5e-4 --warmup-fraction 0.02 \
    --log-every 250 --save-every 1000 --val-every 1000 --val-samples 256 --out runs/gea/warm-generalist
  $BIN/gea-leaderboard run --agent gea:runs/gea/warm-generalist --benchmarks babyai --tasks $SIX --episodes 20 \
    --split test --workers 1 --batch-size 10 --video-episodes 0 --out runs/lb/warm-generalist-six
fi

# Session 10: DART-style data against the greedy loops, and the paper's data size. The session-8 generalist is trained
# on for 4,000 x 16 spans at lr 2e-4 on BabyAI recorded with the expert perturbed (--random-action-prob 0.2:
# a random other action runs at 20% of the steps, the expert's label is recorded) or on the clean BabyAI
# data (the control at equal budget), or on the paper's amount of BabyAI data (50k episodes); all with 5
# Meta-World episodes a task, BabyAI weighted 2:1. (The 8,000-step run on the 50k set: --steps 8000.)
if [[ $STAGE == dart ]]; then
  # The start of every run: the generalist as shipped in session 8 (gea:generalist is this stage's result
  # since session 10), taken from git history.
  START=runs/gea/generalist-s8
  [[ -f $START/gea.json ]] || { mkdir -p $START && git archive 91b4615 gea_agent/checkpoints/gea-generalist \
    | tar -x --strip-components=3 -C $START; }
  $BIN/gea-collect --benchmark babyai --split train --episodes 400 --render-size 128 --workers 1 --chunk-size 50 \
    --out runs/data/babyai-train-128 --quiet
  $BIN/gea-collect --benchmark babyai --split train --episodes 25 --seed 1 --render-size 128 --workers 1 \
    --chunk-size 50 --out runs/data/babyai-heldout-128 --quiet
  $BIN/gea-collect --benchmark babyai --split train --episodes 400 --render-size 128 --workers 1 --chunk-size 50 \
    --random-action-prob 0.2 --out runs/data/babyai-train-128-dart20 --quiet
  $BIN/gea-collect --benchmark metaworld --split train --episodes 5 --render-size 128 --workers 1 \
    --out runs/data/metaworld-train-128-5 --quiet
  # The paper's BabyAI data size: 50k episodes, 2,941 a level (the 400-a-level set copied, then extended).
  [[ -d runs/data/babyai-train-128-50k ]] || cp -r runs/data/babyai-train-128 runs/data/babyai-train-128-50k
  $BIN/gea-collect --benchmark babyai --split train --episodes 2941 --render-size 128 --workers 2 --chunk-size 100 \
    --out runs/data/babyai-train-128-50k --quiet
  for run in clean:babyai-train-128 dart20:babyai-train-128-dart20 50k-4000:babyai-train-128-50k; do
    $BIN/gea-sft --init $START --data runs/data/${run#*:} runs/data/metaworld-train-128-5 \
      --val-data runs/data/babyai-heldout-128 --weights babyai=2 --steps 4000 --batch-size 16 --lr 2e-4 \
      --warmup-fraction 0.02 --log-every 250 --save-every 1000 --val-every 1000 --out runs/gea/ft-${run%%:*}
    $BIN/gea-leaderboard run --agent gea:runs/gea/ft-${run%%:*} --benchmarks babyai --tasks $SIX --episodes 100 \
      --split test --workers 1 --batch-size 10 --video-episodes 0 --out runs/lb/ft-${run%%:*}-six
  done
  $BIN/gea-sft --init $START --data runs/data/babyai-train-128-50k runs/data/metaworld-train-128-5 \
    --val-data runs/data/babyai-heldout-128 --weights babyai=2 --steps 8000 --batch-size 16 --lr 2e-4 \
    --warmup-fraction 0.02 --log-every 250 --save-every 1000 --val-every 1000 --out runs/gea/ft-50k-8000
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-50k-8000 --benchmarks babyai --tasks $SIX --episodes 100 \
    --split test --workers 1 --batch-size 10 --video-episodes 0 --out runs/lb/ft-50k-8000-six
fi

if [[ $STAGE == domains ]]; then  # session 11: highway's meta-action tasks and LangR join the generalist
  HIGHWAY=highway-fast,merge,roundabout,intersection
  # The start: session 10's gea:generalist (the dart stage's ft-50k-4000), taken from git history.
  START=runs/gea/generalist-s10
  [[ -f $START/gea.json ]] || { mkdir -p $START && git archive 3f573a6 gea_agent/checkpoints/gea-generalist \
    | tar -x --strip-components=3 -C $START; }
  $BIN/gea-collect --benchmark highway --tasks ${HIGHWAY//,/ } --episodes 100 --render-size 128 --workers 1 \
    --chunk-size 25 --out runs/data/highway-train-128 --quiet
  $BIN/gea-collect --benchmark highway --tasks ${HIGHWAY//,/ } --episodes 10 --seed 1 --render-size 128 \
    --workers 1 --chunk-size 10 --out runs/data/highway-heldout-128 --quiet
  $BIN/gea-collect --benchmark langr --tasks train --episodes 6000 --workers 1 --chunk-size 100 \
    --out runs/data/langr-train-128 --quiet
  $BIN/gea-collect --benchmark langr --tasks train --episodes 100 --seed 1 --workers 1 --chunk-size 100 \
    --out runs/data/langr-heldout-128 --quiet
  # BabyAI replay: the first 1,000 episodes a level of the 50k set's seed stream (17k episodes).
  $BIN/gea-collect --benchmark babyai --split train --episodes 1000 --render-size 128 --workers 1 --chunk-size 100 \
    --out runs/data/babyai-train-128-17k --quiet
  $BIN/gea-collect --benchmark babyai --split train --episodes 25 --seed 1 --render-size 128 --workers 1 \
    --chunk-size 50 --out runs/data/babyai-heldout-128 --quiet
  $BIN/gea-collect --benchmark metaworld --split train --episodes 5 --render-size 128 --workers 1 \
    --out runs/data/metaworld-train-128-5 --quiet
  $BIN/gea-sft --init $START --data runs/data/babyai-train-128-17k runs/data/metaworld-train-128-5 \
    runs/data/highway-train-128 runs/data/langr-train-128 \
    --val-data runs/data/babyai-heldout-128 runs/data/langr-heldout-128 \
    --weights babyai=2,highway=0.5,langr=0.5 --steps 4000 --batch-size 16 --lr 2e-4 --warmup-fraction 0.02 \
    --log-every 250 --save-every 1000 --val-every 1000 --out runs/gea/ft-domains
  # The BC specialists on the same data (one per action space: intersection has 3 meta-actions, the others 5).
  BC=(--val-episodes-per-task 0 --extractor patch_cnn --patch 8 --layer-norm --image-size 128 --eval-every 500
      --log-every 100)
  $BIN/gea-bc --data runs/data/langr-train-128 --val-data runs/data/langr-heldout-128 "${BC[@]}" --steps 2000 \
    --out runs/bc/langr
  $BIN/gea-bc --data runs/data/highway-train-128 --tasks highway-fast merge roundabout \
    --val-data runs/data/highway-heldout-128 "${BC[@]}" --steps 1000 --out runs/bc/highway
  $BIN/gea-bc --data runs/data/highway-train-128 --tasks intersection --val-data runs/data/highway-heldout-128 \
    "${BC[@]}" --steps 1000 --out runs/bc/highway-intersection
  LB=(--split test --workers 1 --batch-size 10 --video-episodes 0)
  for agent in gea:runs/gea/ft-domains gea:$START random; do
    name=${agent##*/}
    $BIN/gea-leaderboard run --agent $agent --benchmarks highway --tasks $HIGHWAY --episodes 20 "${LB[@]}" \
      --out runs/lb/$name-highway4
    $BIN/gea-leaderboard run --agent $agent --benchmarks langr --episodes 20 "${LB[@]}" --out runs/lb/$name-langr
  done
  $BIN/gea-leaderboard run --agent bc:runs/bc/langr --benchmarks langr --episodes 20 "${LB[@]}" --out runs/lb/bc-langr
  $BIN/gea-leaderboard run --agent bc:runs/bc/highway --benchmarks highway --tasks highway-fast,merge,roundabout \
    --episodes 20 "${LB[@]}" --out runs/lb/bc-highway3
  $BIN/gea-leaderboard run --agent bc:runs/bc/highway-intersection --benchmarks highway --tasks intersection \
    --episodes 20 "${LB[@]}" --out runs/lb/bc-highway-intersection
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-domains --benchmarks babyai --tasks $SIX --episodes 100 \
    "${LB[@]}" --out runs/lb/ft-domains-six
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-domains --benchmarks metaworld --episodes 5 --split test \
    --workers 1 --batch-size 15 --video-episodes 0 --out runs/lb/ft-domains-mw
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-domains --benchmarks babyai --episodes 100 "${LB[@]}" \
    --out runs/lb/ft-domains-six  # the six levels' run extended to all 17
fi

if [[ $STAGE == home ]]; then  # session 15: Home (HomePick / HomePlace / HomeNav) in the generalist's data (not shipped)
  HIGHWAY=highway-fast,merge,roundabout,intersection
  HOMES=(home_pick home_place home_nav)
  # The start: session 11's gea:generalist (still the shipped one), taken from git history.
  START=runs/gea/generalist-s11
  [[ -f $START/gea.json ]] || { mkdir -p $START && git archive 0864b55 gea_agent/checkpoints/gea-generalist \
    | tar -x --strip-components=3 -C $START; }
  for home in "${HOMES[@]}"; do  # 25 expert episodes a task (20 + 10 + 10 tasks), 4.4 min; held out 2 a task
    $BIN/gea-collect --benchmark $home --split train --episodes 25 --render-size 128 --workers 1 --chunk-size 25 \
      --out runs/data/$home-train-128 --quiet
    $BIN/gea-collect --benchmark $home --split train --episodes 2 --seed 1 --render-size 128 --workers 1 \
      --chunk-size 25 --out runs/data/$home-heldout-128 --quiet
  done
  # Replay of the domains it knows, smaller than session 11's sets (30 min of one core in all).
  replay_data
  # Home joins through its normalisers alone: the generalist's Meta-World codebooks, every code unchanged,
  # over Home's declared action range [-1, 1] (min/max would put Place's "hold" next to its release).
  TOK=runs/tokenizer/generalist-home
  [[ -f $TOK/tokenizer.json ]] || $BIN/python -m gea_agent.tokenizer.extend --declared-range \
    --tokenizer $START/action_tokenizer --data runs/data/{home_pick,home_place,home_nav}-train-128 --out $TOK
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer $TOK --benchmark home_pick --episodes 3 --render-size 64 \
    --tasks red-ball blue-key rubber-duck traffic-cone --json $TOK/closed-loop-home_pick.json
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer $TOK --benchmark home_place --episodes 3 \
    --render-size 64 --tasks table fridge shelf --json $TOK/closed-loop-home_place.json
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer $TOK --benchmark home_nav --episodes 3 --render-size 64 \
    --tasks sofa bed sink --json $TOK/closed-loop-home_nav.json
  $BIN/gea-sft --init $START --action-tokenizer $TOK --data runs/data/babyai-train-128-5k \
    runs/data/metaworld-train-128-5 runs/data/highway-train-128-25 runs/data/langr-train-128-1500 \
    runs/data/{home_pick,home_place,home_nav}-train-128 \
    --val-data runs/data/babyai-heldout-128 runs/data/langr-heldout-128 runs/data/{home_pick,home_place,home_nav}-heldout-128 \
    --weights babyai=2,highway=0.5,langr=0.5,home_pick=0.5,home_place=0.5,home_nav=0.5 --steps 4000 --batch-size 16 \
    --lr 2e-4 --warmup-fraction 0.02 --log-every 250 --save-every 1000 --val-every 1000 --out runs/gea/ft-home
  # The same data with Home's share raised from 0.27 to 0.47, 4,000 more updates from ft-home.
  $BIN/gea-sft --init runs/gea/ft-home --data runs/data/babyai-train-128-5k \
    runs/data/metaworld-train-128-5 runs/data/highway-train-128-25 runs/data/langr-train-128-1500 \
    runs/data/{home_pick,home_place,home_nav}-train-128 \
    --val-data runs/data/babyai-heldout-128 runs/data/langr-heldout-128 runs/data/{home_pick,home_place,home_nav}-heldout-128 \
    --weights babyai=2,highway=0.5,langr=0.5,home_pick=1.5,home_place=1,home_nav=1 --steps 4000 --batch-size 16 \
    --lr 2e-4 --warmup-fraction 0.02 --log-every 250 --save-every 1000 --val-every 1000 --out runs/gea/ft-home2
  $BIN/python benchmarks/gea_grounding.py --checkpoint runs/gea/ft-home \
    --data runs/data/{home_pick,home_place,home_nav}-heldout-128 --samples 300
  LB=(--split test --workers 1 --batch-size 10 --video-episodes 0)
  for agent in gea:runs/gea/ft-home random; do
    name=${agent##*/}
    for home in "${HOMES[@]}"; do
      $BIN/gea-leaderboard run --agent $agent --benchmarks $home --episodes 10 "${LB[@]}" --out runs/lb/$name-$home
    done
  done
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-home2 --benchmarks home_pick --episodes 10 "${LB[@]}" \
    --out runs/lb/ft-home2-home_pick
  $BIN/gea-leaderboard paired runs/lb/ft-home-home_pick runs/lb/random-home_pick
  $BIN/gea-leaderboard paired runs/lb/ft-home2-home_pick runs/lb/random-home_pick
  # The BC reference on HomePick: 25 episodes a task, then 250 (same seed stream, same 1,500 updates).
  BC=(--val-episodes-per-task 0 --extractor patch_cnn --patch 8 --layer-norm --image-size 128 --eval-every 500
      --log-every 100 --steps 1500)
  $BIN/gea-collect --benchmark home_pick --split train --episodes 250 --render-size 128 --workers 1 --chunk-size 50 \
    --out runs/data/home_pick-train-128-250 --quiet
  $BIN/gea-bc --data runs/data/home_pick-train-128 --val-data runs/data/home_pick-heldout-128 "${BC[@]}" \
    --out runs/bc/home_pick
  $BIN/gea-bc --data runs/data/home_pick-train-128-250 --val-data runs/data/home_pick-heldout-128 "${BC[@]}" \
    --out runs/bc/home_pick-250
  $BIN/gea-bc --data runs/data/home_pick-train-128-250 --val-data runs/data/home_pick-heldout-128 "${BC[@]}" \
    --frame-stack 8 --out runs/bc/home_pick-250-fs8
  for run in home_pick:bc-home_pick home_pick-250:bc250-home_pick home_pick-250-fs8:bc250fs8-home_pick; do
    $BIN/gea-leaderboard run --agent bc:runs/bc/${run%%:*} --benchmarks home_pick --episodes 10 "${LB[@]}" \
      --out runs/lb/${run#*:}
    $BIN/gea-leaderboard paired runs/lb/${run#*:} runs/lb/random-home_pick
  done
  # The shipped generalist on the same six levels (the baseline for a paired comparison).
  $BIN/gea-leaderboard run --agent gea:$START --benchmarks babyai --tasks $SIX --episodes 100 "${LB[@]}" \
    --out runs/lb/generalist-s11-six
fi

if [[ $STAGE == home-visual ]]; then  # session 19: Home data from VisualServoExpert; the shipped gea:generalist
  HIGHWAY=highway-fast,merge,roundabout,intersection
  VIS=gea_envs.domains.home.expert:VisualServoExpert
  LB=(--split test --workers 1 --batch-size 10 --video-episodes 0)
  BC=(--val-episodes-per-task 0 --extractor patch_cnn --patch 8 --layer-norm --image-size 128 --eval-every 500
      --log-every 100 --steps 1500)
  START=runs/gea/generalist-s11  # session 11's gea:generalist, the shipped one until session 19
  [[ -f $START/gea.json ]] || { mkdir -p $START && git archive f1ad7d5 gea_agent/checkpoints/gea-generalist \
    | tar -x --strip-components=3 -C $START; }
  $BIN/python benchmarks/home_experts.py --episodes 5 --split test --expert planner
  $BIN/python benchmarks/home_experts.py --episodes 5 --split test --expert visual
  # Data (4.4 min for HomePick's 5,000 episodes): the visual expert, the planner (the control), DART-style.
  $BIN/gea-collect --benchmark home_pick --split train --episodes 250 --render-size 128 --workers 1 --chunk-size 50 \
    --expert $VIS --out runs/data/home_pick-train-128-vis250 --quiet
  $BIN/gea-collect --benchmark home_pick --split train --episodes 250 --render-size 128 --workers 1 --chunk-size 50 \
    --expert $VIS --random-action-prob 0.2 --out runs/data/home_pick-train-128-vis250-dart --quiet
  $BIN/gea-collect --benchmark home_pick --split train --episodes 250 --render-size 128 --workers 1 --chunk-size 50 \
    --out runs/data/home_pick-train-128-250 --quiet
  $BIN/gea-collect --benchmark home_pick --split train --episodes 2 --seed 1 --render-size 128 --workers 1 \
    --chunk-size 25 --out runs/data/home_pick-heldout-128 --quiet
  $BIN/gea-collect --benchmark home_place --split train --episodes 100 --render-size 128 --workers 1 --chunk-size 50 \
    --expert $VIS --out runs/data/home_place-train-128-vis100 --quiet
  $BIN/gea-collect --benchmark home_nav --split train --episodes 50 --render-size 128 --workers 1 --chunk-size 25 \
    --expert $VIS --out runs/data/home_nav-train-128-vis50 --quiet
  for home in home_pick home_place home_nav; do
    $BIN/gea-collect --benchmark $home --split train --episodes 2 --seed 1 --render-size 128 --workers 1 \
      --chunk-size 25 --expert $VIS --out runs/data/$home-heldout-128-vis --quiet
  done
  # Replay of the domains the generalist knows (about 15 min of one core in all), BabyAI also at 1,000 a level.
  replay_data
  $BIN/gea-collect --benchmark babyai --split train --episodes 1000 --render-size 128 --workers 1 --chunk-size 100 \
    --out runs/data/babyai-train-128-17k --quiet
  # The BC CNN on HomePick: planner vs visual-servo labels, more updates, DART (3 min each at 1,500 updates).
  $BIN/gea-leaderboard run --agent random --benchmarks home_pick --episodes 10 "${LB[@]}" --out runs/lb/random-home_pick
  for run in home_pick-train-128-250:bc250 home_pick-train-128-vis250:bcvis250 home_pick-train-128-vis250-dart:bcvis250dart; do
    data=${run%%:*}; name=${run#*:}
    heldout=runs/data/home_pick-heldout-128-vis; [[ $name == bc250 ]] && heldout=runs/data/home_pick-heldout-128
    $BIN/gea-bc --data runs/data/$data --val-data $heldout "${BC[@]}" --out runs/bc/${data#home_pick-train-128-}
    $BIN/gea-leaderboard run --agent bc:runs/bc/${data#home_pick-train-128-} --benchmarks home_pick --episodes 10 \
      "${LB[@]}" --out runs/lb/$name-home_pick
    $BIN/gea-leaderboard paired runs/lb/$name-home_pick runs/lb/random-home_pick
  done
  $BIN/gea-bc --data runs/data/home_pick-train-128-vis250 --val-data runs/data/home_pick-heldout-128-vis "${BC[@]}" \
    --steps 5000 --eval-every 1000 --log-every 500 --out runs/bc/vis250-5k
  $BIN/gea-leaderboard run --agent bc:runs/bc/vis250-5k --benchmarks home_pick --episodes 10 "${LB[@]}" \
    --out runs/lb/bcvis250-5k-home_pick
  $BIN/gea-leaderboard paired runs/lb/bcvis250-home_pick runs/lb/bc250-home_pick
  # GEA with all three Home sets (ft-home-vis, not shipped) and with HomePick's only (ft-pick-vis: shipped).
  for tok in generalist-home-vis:"home_pick-train-128-vis250 home_place-train-128-vis100 home_nav-train-128-vis50" \
             generalist-pick-vis:home_pick-train-128-vis250; do
    dirs=(${tok#*:}); $BIN/python -m gea_agent.tokenizer.extend --declared-range \
      --tokenizer $START/action_tokenizer --data "${dirs[@]/#/runs/data/}" --out runs/tokenizer/${tok%%:*}
  done
  $BIN/python benchmarks/tokenizer_closed_loop.py --tokenizer runs/tokenizer/generalist-pick-vis --benchmark home_pick \
    --episodes 3 --render-size 64 --tasks red-ball blue-key rubber-duck traffic-cone --expert $VIS
  $BIN/gea-sft --init $START --action-tokenizer runs/tokenizer/generalist-home-vis --data runs/data/babyai-train-128-5k \
    runs/data/metaworld-train-128-5 runs/data/highway-train-128-25 runs/data/langr-train-128-1500 \
    runs/data/home_pick-train-128-vis250 runs/data/home_place-train-128-vis100 runs/data/home_nav-train-128-vis50 \
    --val-data runs/data/babyai-heldout-128 runs/data/langr-heldout-128 runs/data/home_{pick,place,nav}-heldout-128-vis \
    --weights babyai=2,highway=0.5,langr=0.5,home_pick=1.5,home_place=1,home_nav=1 --steps 6000 --batch-size 16 \
    --lr 2e-4 --warmup-fraction 0.02 --log-every 250 --save-every 1000 --val-every 1000 --out runs/gea/ft-home-vis
  $BIN/gea-sft --init $START --action-tokenizer runs/tokenizer/generalist-pick-vis --data runs/data/babyai-train-128-17k \
    runs/data/metaworld-train-128-5 runs/data/highway-train-128-25 runs/data/langr-train-128-1500 \
    runs/data/home_pick-train-128-vis250 \
    --val-data runs/data/babyai-heldout-128 runs/data/langr-heldout-128 runs/data/home_pick-heldout-128-vis \
    --weights babyai=4,metaworld=2,highway=1,langr=1,home_pick=2 --steps 5000 --batch-size 16 \
    --lr 2e-4 --warmup-fraction 0.02 --log-every 250 --save-every 1000 --val-every 1000 --out runs/gea/ft-pick-vis
  for home in home_pick home_place home_nav; do
    [[ $home == home_pick ]] || $BIN/gea-leaderboard run --agent random --benchmarks $home --episodes 10 "${LB[@]}" \
      --out runs/lb/random-$home
    $BIN/gea-leaderboard run --agent gea:runs/gea/ft-home-vis --benchmarks $home --episodes 10 "${LB[@]}" \
      --out runs/lb/ft-home-vis-$home
    $BIN/gea-leaderboard paired runs/lb/ft-home-vis-$home runs/lb/random-$home
  done
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-home-vis,temperature=1.0 --benchmarks home_pick --episodes 10 \
    "${LB[@]}" --out runs/lb/ft-home-vis-t1-home_pick
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-pick-vis --benchmarks home_pick --episodes 10 "${LB[@]}" \
    --out runs/lb/ft-pick-vis-home_pick
  $BIN/gea-leaderboard paired runs/lb/ft-pick-vis-home_pick runs/lb/random-home_pick
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-pick-vis,temperature=1.0 --benchmarks home_pick --episodes 10 \
    "${LB[@]}" --out runs/lb/generalist-t1-home_pick
  $BIN/gea-leaderboard paired runs/lb/generalist-t1-home_pick runs/lb/ft-pick-vis-home_pick
  for run in place:vis100 nav:vis50; do  # the CNN on HomePlace / HomeNav
    $BIN/gea-bc --data runs/data/home_${run%%:*}-train-128-${run#*:} --val-data runs/data/home_${run%%:*}-heldout-128-vis \
      "${BC[@]}" --out runs/bc/home_${run%%:*}-${run#*:}
    $BIN/gea-leaderboard run --agent bc:runs/bc/home_${run%%:*}-${run#*:} --benchmarks home_${run%%:*} --episodes 10 \
      "${LB[@]}" --out runs/lb/bc${run#*:}-home_${run%%:*}
    $BIN/gea-leaderboard paired runs/lb/bc${run#*:}-home_${run%%:*} runs/lb/random-home_${run%%:*}
  done
  $BIN/gea-collect --benchmark metaworld --split train --episodes 2 --seed 1 --render-size 128 --workers 1 \
    --out runs/data/metaworld-heldout-128 --quiet
  $BIN/gea-collect --benchmark highway --tasks ${HIGHWAY//,/ } --episodes 5 --seed 1 --render-size 128 --workers 1 \
    --chunk-size 25 --out runs/data/highway-heldout-128 --quiet
  # Does HomePlace's budget matter? From the shipped model, HomePlace at half the spans (not shipped).
  $BIN/python -m gea_agent.tokenizer.extend --declared-range --tokenizer runs/gea/ft-pick-vis/action_tokenizer \
    --data runs/data/home_place-train-128-vis100 --out runs/tokenizer/generalist-pick-place-vis
  $BIN/gea-sft --init runs/gea/ft-pick-vis --action-tokenizer runs/tokenizer/generalist-pick-place-vis \
    --data runs/data/babyai-train-128-17k runs/data/home_pick-train-128-vis250 runs/data/home_place-train-128-vis100 \
    --val-data runs/data/home_place-heldout-128-vis --weights babyai=1,home_pick=1,home_place=2 --steps 3000 \
    --batch-size 16 --lr 2e-4 --warmup-fraction 0.02 --log-every 250 --save-every 1000 --val-every 1000 \
    --out runs/gea/ft-place-diag
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-place-diag --benchmarks home_place --episodes 10 "${LB[@]}" \
    --out runs/lb/ft-place-diag-home_place
  $BIN/gea-leaderboard paired runs/lb/ft-place-diag-home_place runs/lb/random-home_place
  for ckpt in gea_agent/checkpoints/gea-generalist $START; do
    $BIN/python benchmarks/gea_grounding.py --checkpoint $ckpt --data runs/data/babyai-heldout-128 \
      runs/data/langr-heldout-128 runs/data/home_pick-heldout-128-vis runs/data/metaworld-heldout-128 \
      runs/data/highway-heldout-128 --samples 300
  done
  for agent in generalist-s11 ft-home-vis ft-pick-vis; do  # the six levels, then (ft-pick-vis) all 17
    $BIN/gea-leaderboard run --agent gea:runs/gea/$agent --benchmarks babyai --tasks $SIX --episodes 100 "${LB[@]}" \
      --out runs/lb/$agent-six
  done
  $BIN/gea-leaderboard paired runs/lb/ft-home-vis-six runs/lb/generalist-s11-six
  $BIN/gea-leaderboard paired runs/lb/ft-pick-vis-six runs/lb/generalist-s11-six
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-pick-vis --benchmarks babyai --episodes 100 "${LB[@]}" \
    --out runs/lb/ft-pick-vis-six
  for agent in generalist-s11 ft-pick-vis; do
    $BIN/gea-leaderboard run --agent gea:runs/gea/$agent --benchmarks metaworld --episodes 5 --split test --workers 1 \
      --batch-size 15 --video-episodes 0 --out runs/lb/$agent-mw
  done
  $BIN/gea-leaderboard paired runs/lb/ft-pick-vis-mw runs/lb/generalist-s11-mw
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-pick-vis --benchmarks highway --tasks $HIGHWAY --episodes 20 \
    "${LB[@]}" --out runs/lb/ft-pick-vis-highway
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-pick-vis --benchmarks langr --episodes 20 "${LB[@]}" \
    --out runs/lb/ft-pick-vis-langr
fi

if [[ $STAGE == home-all ]]; then  # session 20: HomePlace and HomeNav join the generalist (shipped); needs home-visual
  S19=runs/gea/generalist-s19  # session 19's gea:generalist (= its runs/gea/ft-pick-vis), the start
  [[ -f $S19/gea.json ]] || { mkdir -p $S19 && git archive f8f5045 gea_agent/checkpoints/gea-generalist \
    | tar -x --strip-components=3 -C $S19; }
  LB=(--split test --workers 1 --batch-size 10 --video-episodes 0)
  $BIN/python -m gea_agent.tokenizer.extend --declared-range --tokenizer $S19/action_tokenizer \
    --data runs/data/home_place-train-128-vis100 runs/data/home_nav-train-128-vis50 --out runs/tokenizer/generalist-home2-vis
  # (Session 20 ran this as runs/gea/ft-home2, the name the shipped run.json records; renamed so that it does not
  # resume session 15's ft-home2 of the home stage.) 12,000 x 16 spans (66 min on one core beside a gea-rl run): HomePlace at 0.29 of the spans, ~5 passes
  # over its 10,797 steps (session 19's ft-place-diag: ~2.2; the CNN's 62.0: ~9).
  $BIN/gea-sft --init $S19 --action-tokenizer runs/tokenizer/generalist-home2-vis --data runs/data/babyai-train-128-17k \
    runs/data/metaworld-train-128-5 runs/data/highway-train-128-25 runs/data/langr-train-128-1500 \
    runs/data/home_pick-train-128-vis250 runs/data/home_place-train-128-vis100 runs/data/home_nav-train-128-vis50 \
    --val-data runs/data/babyai-heldout-128 runs/data/home_place-heldout-128-vis runs/data/home_nav-heldout-128-vis \
    --weights babyai=3,metaworld=1.5,highway=0.5,langr=0.5,home_pick=1.5,home_place=3,home_nav=0.5 --steps 12000 \
    --batch-size 16 --lr 2e-4 --warmup-fraction 0.02 --log-every 250 --save-every 1000 --val-every 2000 \
    --out runs/gea/ft-home-all
  A=gea:runs/gea/ft-home-all
  for home in home_place home_nav home_pick; do
    $BIN/gea-leaderboard run --agent $A --benchmarks $home --episodes 10 "${LB[@]}" --out runs/lb/ft-home-all-$home
    $BIN/gea-leaderboard ends runs/lb/ft-home-all-$home
  done
  $BIN/gea-leaderboard paired runs/lb/ft-home-all-home_place runs/lb/random-home_place
  $BIN/gea-leaderboard paired runs/lb/ft-home-all-home_nav runs/lb/random-home_nav
  $BIN/gea-leaderboard paired runs/lb/ft-home-all-home_pick runs/lb/ft-pick-vis-home_pick
  $BIN/gea-leaderboard run --agent $A --benchmarks babyai --tasks $SIX --episodes 100 "${LB[@]}" --out runs/lb/ft-home-all-six
  $BIN/gea-leaderboard paired runs/lb/ft-home-all-six runs/lb/ft-pick-vis-six
  $BIN/gea-leaderboard run --agent $A --benchmarks babyai --episodes 100 "${LB[@]}" --out runs/lb/ft-home-all-six  # all 17
  $BIN/gea-leaderboard paired runs/lb/ft-home-all-six runs/lb/ft-pick-vis-six
  $BIN/gea-leaderboard run --agent $A --benchmarks highway --tasks highway-fast,merge,roundabout,intersection \
    --episodes 20 "${LB[@]}" --out runs/lb/ft-home-all-highway
  $BIN/gea-leaderboard run --agent $A --benchmarks langr --episodes 20 "${LB[@]}" --out runs/lb/ft-home-all-langr
  $BIN/gea-leaderboard run --agent $A --benchmarks metaworld --episodes 5 --split test --workers 1 --batch-size 15 \
    --video-episodes 0 --out runs/lb/ft-home-all-mw
  for b in highway langr mw; do $BIN/gea-leaderboard paired runs/lb/ft-home-all-$b runs/lb/ft-pick-vis-$b; done
  $BIN/python benchmarks/gea_grounding.py --checkpoint runs/gea/ft-home-all --data runs/data/babyai-heldout-128 \
    runs/data/langr-heldout-128 runs/data/home_{pick,place,nav}-heldout-128-vis runs/data/metaworld-heldout-128 \
    runs/data/highway-heldout-128 --samples 300
fi

if [[ $STAGE == miniwob ]]; then  # session 21: MiniWoB joins the generalist (typing through open-text decoding), HomePlace x5
  S20=runs/gea/generalist-s20  # session 20's gea:generalist, the start
  [[ -f $S20/gea.json ]] || { mkdir -p $S20 && git archive c8ce003 gea_agent/checkpoints/gea-generalist \
    | tar -x --strip-components=3 -C $S20; }
  LB=(--split test --workers 1 --batch-size 10 --video-episodes 0)
  $BIN/gea-collect --benchmark miniwob --split train --episodes 40 --render-size 128 --workers 1 --chunk-size 40 \
    --out runs/data/miniwob-train-128-40 --quiet  # 880 episodes, ~5 min
  $BIN/gea-collect --benchmark miniwob --split train --episodes 5 --seed 1 --render-size 128 --workers 1 \
    --chunk-size 40 --out runs/data/miniwob-heldout-128 --quiet
  $BIN/gea-collect --benchmark miniwob --split test --episodes 5 --render-size 128 --workers 1 --chunk-size 40 \
    --out runs/data/miniwob-test-128 --quiet  # the offline step-accuracy ground truth
  # HomePlace: 5x session 20's episodes (its teacher-forced accuracy was at the majority rate on 1,000)
  $BIN/gea-collect --benchmark home_place --split train --episodes 500 --render-size 128 --workers 1 --chunk-size 50 \
    --expert gea_envs.domains.home.expert:VisualServoExpert --out runs/data/home_place-train-128-vis500 --quiet
  $BIN/gea-sft --init $S20 --action-tokenizer $S20/action_tokenizer --data runs/data/babyai-train-128-17k \
    runs/data/metaworld-train-128-5 runs/data/highway-train-128-25 runs/data/langr-train-128-1500 \
    runs/data/home_pick-train-128-vis250 runs/data/home_place-train-128-vis500 runs/data/home_nav-train-128-vis50 \
    runs/data/miniwob-train-128-40 \
    --val-data runs/data/babyai-heldout-128 runs/data/home_place-heldout-128-vis runs/data/miniwob-heldout-128 \
    --weights babyai=3,metaworld=1.5,highway=0.5,langr=0.5,home_pick=1.5,home_place=3,home_nav=0.5,miniwob=1 \
    --steps 10000 --batch-size 16 --lr 2e-4 --warmup-fraction 0.02 --log-every 250 --save-every 1000 \
    --val-every 2000 --out runs/gea/ft-miniwob
  A=gea:runs/gea/ft-miniwob
  $BIN/gea-leaderboard run --agent $A --benchmarks miniwob --episodes 10 "${LB[@]}" --out runs/lb/ft-miniwob-miniwob
  $BIN/gea-leaderboard run --agent random --benchmarks miniwob --episodes 10 "${LB[@]}" --out runs/lb/random-miniwob
  $BIN/gea-leaderboard paired runs/lb/ft-miniwob-miniwob runs/lb/random-miniwob
  $BIN/gea-leaderboard step-accuracy --agent $A --dataset runs/data/miniwob-test-128 --out runs/lb/ft-miniwob-steps
  $BIN/gea-leaderboard step-accuracy --agent random --dataset runs/data/miniwob-test-128 --out runs/lb/random-miniwob-steps
  for home in home_place home_nav home_pick; do
    $BIN/gea-leaderboard run --agent $A --benchmarks $home --episodes 10 "${LB[@]}" --out runs/lb/ft-miniwob-$home
    $BIN/gea-leaderboard ends runs/lb/ft-miniwob-$home
    $BIN/gea-leaderboard paired runs/lb/ft-miniwob-$home runs/lb/ft-home2-$home  # session 20's
  done
  $BIN/gea-leaderboard run --agent $A --benchmarks babyai --tasks $SIX --episodes 100 "${LB[@]}" --out runs/lb/ft-miniwob-six
  $BIN/gea-leaderboard paired runs/lb/ft-miniwob-six runs/lb/ft-home2-six
  $BIN/gea-leaderboard run --agent $A --benchmarks metaworld --episodes 5 --split test --workers 1 --batch-size 15 \
    --video-episodes 0 --out runs/lb/ft-miniwob-mw
  $BIN/gea-leaderboard paired runs/lb/ft-miniwob-mw runs/lb/ft-home2-mw
  $BIN/python benchmarks/gea_grounding.py --checkpoint runs/gea/ft-miniwob --data runs/data/babyai-heldout-128 \
    runs/data/langr-heldout-128 runs/data/home_{pick,place,nav}-heldout-128-vis runs/data/metaworld-heldout-128 \
    runs/data/highway-heldout-128 runs/data/miniwob-heldout-128 --samples 300
fi

if [[ $STAGE == taps ]]; then  # session 22: why greedy GEA taps one place on MiniWoB (needs the miniwob stage's data)
  LB=(--split test --workers 1 --batch-size 10 --video-episodes 0)
  A=runs/gea/ft-miniwob  # session 21's gea:generalist
  $BIN/gea-collect --benchmark miniwob --split train --episodes 200 --seed 3 --render-size 128 --workers 1 \
    --chunk-size 40 --out runs/data/miniwob-train-128-200 --quiet  # 4,400 episodes, ~60 min beside other jobs
  # Can it read where an element is? x / y / both, from the shipped model, beside the small CNN
  $BIN/python benchmarks/gea_grounding.py --checkpoint $A --taps runs/data/miniwob-train-128-200 \
    runs/data/miniwob-train-128-40 runs/data/miniwob-heldout-128 --tap-tasks focus-text,click-test --axes x,y,xy \
    --updates 600 --batch-size 16 --cnn
  # MiniWoB alone on 40 and on 200 episodes a task (not generalists: they show what MiniWoB's data can teach)
  $BIN/gea-sft --init $A --action-tokenizer $A/action_tokenizer --data runs/data/miniwob-train-128-40 \
    --val-data runs/data/miniwob-heldout-128 --steps 800 --batch-size 16 --lr 1e-3 --warmup-fraction 0.02 \
    --log-every 100 --save-every 400 --val-every 400 --out runs/gea/probe-mw-only-lr1e-3
  $BIN/gea-sft --init $A --action-tokenizer $A/action_tokenizer --data runs/data/miniwob-train-128-200 \
    --val-data runs/data/miniwob-heldout-128 --steps 1500 --batch-size 16 --lr 1e-3 --warmup-fraction 0.02 \
    --log-every 250 --save-every 500 --val-every 1500 --out runs/gea/probe-mw-only-5x
  for run in probe-mw-only-lr1e-3 probe-mw-only-5x; do
    $BIN/gea-leaderboard step-accuracy --agent gea:runs/gea/$run --dataset runs/data/miniwob-test-128 \
      --out runs/lb/$run-steps
  done
  $BIN/gea-leaderboard run --agent gea:runs/gea/probe-mw-only-5x --benchmarks miniwob --episodes 10 "${LB[@]}" \
    --out runs/lb/probe-mw-only-5x-miniwob
  $BIN/gea-leaderboard paired runs/lb/probe-mw-only-5x-miniwob runs/lb/random-miniwob
  # The same MiniWoB-only run with each frame centred after the batch norm (visual tokens batch_center)
  $BIN/gea-sft --init $A --init-visual-tokens batch_center --action-tokenizer $A/action_tokenizer \
    --data runs/data/miniwob-train-128-200 --val-data runs/data/miniwob-heldout-128 --steps 1500 --batch-size 16 \
    --lr 1e-3 --warmup-fraction 0.02 --log-every 250 --save-every 500 --val-every 1500 \
    --out runs/gea/probe-mw-only-5x-center
  $BIN/gea-leaderboard step-accuracy --agent gea:runs/gea/probe-mw-only-5x-center \
    --dataset runs/data/miniwob-test-128 --out runs/lb/probe-mw-only-5x-center-steps
  # The generalist, MiniWoB's 200-a-task data at weight 3 (~3 h; resumable: rerun the same command). Session 22
  # stopped this batch_center run at step 2,000 and its visual-tokens-batch twin (`miniwob5x_generalist
  # runs/gea/ft-miniwob5x`, session 23 finished it) at 1,500
  miniwob5x_generalist runs/gea/ft-center5x --init-visual-tokens batch_center
fi

if [[ $STAGE == digits ]]; then  # session 23: the tiny tokenizer spelled a tap's column two ways (needs taps' data)
  A=runs/gea/ft-miniwob
  TAPS=(runs/data/miniwob-train-128-200 runs/data/miniwob-train-128-40 runs/data/miniwob-heldout-128)
  # click-test's button column, three seeds: the checkpoint's tokenizer (+ the linear heads), then digits split
  $BIN/python benchmarks/gea_grounding.py --checkpoint $A --taps "${TAPS[@]}" --tap-tasks click-test --axes x \
    --updates 600 --batch-size 16 --seeds 0,1,2 --head     # ~4 min a fine-tune on a free core
  $BIN/python benchmarks/gea_grounding.py --checkpoint $A --taps "${TAPS[@]}" --tap-tasks click-test --axes x \
    --updates 600 --batch-size 16 --seeds 0,1,2 --split-digits
  # focus-text + click-test, x, digits split, with the heads (session 22's mixture)
  $BIN/python benchmarks/gea_grounding.py --checkpoint $A --taps "${TAPS[@]}" --tap-tasks focus-text,click-test \
    --axes x --updates 600 --batch-size 16 --split-digits --head
  $BIN/python benchmarks/gea_grounding.py --checkpoint $A --taps "${TAPS[@]}" --tap-tasks focus-text,click-test \
    --axes x --updates 2000 --batch-size 16 --split-digits   # session 22's 2,000-update x probe, digits split
  # the generalist of the taps stage (runs/gea/ft-miniwob5x) again with --init-split-digits: the only difference
  miniwob5x_generalist runs/gea/ft-digits5x --init-split-digits   # ~60-90 min beside another job
  LB=(--split test --batch-size 10 --video-episodes 0)
  for run in ft-miniwob5x ft-digits5x; do
    $BIN/gea-leaderboard step-accuracy --agent gea:runs/gea/$run --dataset runs/data/miniwob-test-128 \
      --out runs/lb/$run-steps
  done
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-miniwob5x --benchmarks miniwob --episodes 10 --workers 1 "${LB[@]}" \
    --out runs/lb/ft-miniwob5x-miniwob
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-digits5x --benchmarks miniwob --episodes 10 --workers 2 "${LB[@]}" \
    --out runs/lb/ft-digits5x-miniwob
  for base in random-miniwob ft-miniwob-miniwob ft-miniwob5x-miniwob; do
    $BIN/gea-leaderboard paired runs/lb/ft-digits5x-miniwob runs/lb/$base
  done
  # Next (started at the end of session 23, resumable; ~0.5 s an update): MiniWoB alone with digits split and 4x
  # session 22's updates, ~4,400 spans a task, against probe-mw-only-5x (1,500 updates, 21.4 online)
  $BIN/gea-sft --init $A --init-split-digits --action-tokenizer $A/action_tokenizer --data runs/data/miniwob-train-128-200 \
    --val-data runs/data/miniwob-heldout-128 --steps 6000 --batch-size 16 --lr 1e-3 --warmup-fraction 0.02 \
    --log-every 250 --save-every 500 --val-every 6000 --out runs/gea/probe-mw-only-digits-6k
  $BIN/gea-leaderboard run --agent gea:runs/gea/probe-mw-only-digits-6k --benchmarks miniwob --episodes 10 --workers 2 \
    "${LB[@]}" --out runs/lb/probe-mw-only-digits-6k-miniwob
  $BIN/gea-leaderboard paired runs/lb/probe-mw-only-digits-6k-miniwob runs/lb/random-miniwob
  $BIN/gea-leaderboard paired runs/lb/probe-mw-only-digits-6k-miniwob runs/lb/probe-mw-only-5x-miniwob
  $BIN/gea-leaderboard step-accuracy --agent gea:runs/gea/probe-mw-only-digits-6k --dataset runs/data/miniwob-test-128 \
    --out runs/lb/probe-mw-only-digits-6k-steps
  $BIN/python benchmarks/gea_grounding.py --checkpoint runs/gea/probe-mw-only-digits-6k --data runs/data/miniwob-heldout-128 \
    --samples 300
  # Session 24: ft-digits5x continued for 6,000 x 16 spans with MiniWoB at 60% of them (~2,600 more spans a task,
  # ~4,200 in all, near the probe's 4,400), the other domains replayed at their shares of ft-digits5x's mixture
  generalist_mixture runs/gea/ft-digits5x $SHARES21,miniwob=16 --steps 6000 --lr 5e-4 --val-every 6000 --out runs/gea/ft-digits-mw16  # ~50 min
  $BIN/gea-leaderboard run --agent gea:runs/gea/ft-digits-mw16 --benchmarks miniwob --episodes 10 --workers 2 \
    "${LB[@]}" --out runs/lb/ft-digits-mw16-miniwob
  $BIN/gea-leaderboard paired runs/lb/ft-digits-mw16-miniwob runs/lb/random-miniwob
  $BIN/gea-leaderboard paired runs/lb/ft-digits-mw16-miniwob runs/lb/ft-miniwob-miniwob
  $BIN/gea-leaderboard step-accuracy --agent gea:runs/gea/ft-digits-mw16 --dataset runs/data/miniwob-test-128 \
    --out runs/lb/ft-digits-mw16-steps
  $BIN/python benchmarks/gea_grounding.py --checkpoint runs/gea/ft-digits-mw16 --data runs/data/miniwob-heldout-128 \
    runs/data/babyai-heldout-128 --samples 300
  # two ways on from there, 4,000 x 16 spans each of the same mixture, side by side (~35 min): ft-digits-mw16 further
  # (lr 5e-4), and the MiniWoB-only model replaying every domain (lr 2e-4)
  generalist_mixture runs/gea/ft-digits-mw16 $SHARES21,miniwob=16 --steps 4000 --lr 5e-4 --val-every 4000 --out runs/gea/ft-digits-mw16b &
  generalist_mixture runs/gea/probe-mw-only-digits-6k $SHARES21,miniwob=16 --steps 4000 --lr 2e-4 --val-every 4000 --out runs/gea/probe6k-replay
  wait
  for run in ft-digits-mw16b probe6k-replay; do
    $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks miniwob --episodes 10 --workers 1 "${LB[@]}" \
      --out runs/lb/$run-miniwob
    $BIN/gea-leaderboard paired runs/lb/$run-miniwob runs/lb/random-miniwob
    $BIN/gea-leaderboard step-accuracy --agent gea:runs/gea/$run --dataset runs/data/miniwob-test-128 \
      --out runs/lb/$run-steps
  done
  $BIN/gea-leaderboard run --agent gea:runs/gea/probe6k-replay --benchmarks babyai --tasks $SIX --episodes 20 --workers 1 "${LB[@]}" \
    --out runs/lb/probe6k-replay-six20
  $BIN/gea-leaderboard paired runs/lb/probe6k-replay-six20 runs/lb/ft-miniwob-babyai17
  # started at the end of session 24, resumable: the replay again, longer and weighted toward the domains it lost
  generalist_mixture runs/gea/probe6k-replay \
    babyai=6,metaworld=3,highway=0.5,langr=1,home_pick=3,home_place=3,home_nav=0.5,miniwob=4 \
    --steps 8000 --lr 2e-4 --val-every 4000 --out runs/gea/probe6k-replay2
  # Session 25: its evaluations, then 1,500 and 3,000 x 16 more with BabyAI at 81% (docs/gea.md, "The replay, longer")
  six_and_miniwob probe6k-replay2 probe6k-replay
  $BIN/gea-leaderboard ends runs/lb/probe6k-replay2-six20
  $BIN/python benchmarks/gea_grounding.py --checkpoint runs/gea/probe6k-replay2 --data runs/data/babyai-heldout-128 \
    runs/data/miniwob-heldout-128 --samples 300
  BABYAI81=babyai=20,metaworld=1,highway=0.2,langr=0.3,home_pick=1,home_place=1,home_nav=0.2,miniwob=1
  generalist_mixture runs/gea/probe6k-replay2 $BABYAI81 --steps 1500 --lr 2e-4 --val-every 1500 \
    --out runs/gea/probe6k-replay2-bab
  six_and_miniwob probe6k-replay2-bab probe6k-replay2
  generalist_mixture runs/gea/probe6k-replay2-bab $BABYAI81 --steps 3000 --lr 2e-4 --val-every 3000 \
    --out runs/gea/probe6k-replay2-bab2
  six_and_miniwob probe6k-replay2-bab2 probe6k-replay2-bab
fi

if [[ $STAGE == dagger ]]; then  # session 26: DAgger labels on probe6k-replay2's own states (needs digits' runs)
  LB=(--split test --batch-size 10 --video-episodes 0)
  FIFTEEN="GoToRedBallGrey GoToRedBall GoToRedBallNoDists GoToObj GoToObjS4 GoToLocalS8N7 GoToRedBlueBall GoToDoor
    OpenRedDoor OpenDoorColor OpenDoorLoc OpenTwoDoors OpenRedBlueDoors PickupLoc PickupDist"  # not Open, Pickup: slow
  # the learner (greedy) acts at 75% of the steps, the bot's action is every state's label; 19 min on one core
  $BIN/gea-collect --benchmark babyai --split train --episodes 200 --render-size 128 --workers 1 --chunk-size 50 \
    --seed 1 --learner gea:runs/gea/probe6k-replay2 --learner-prob 0.75 --tasks $FIFTEEN \
    --out runs/data/babyai-train-128-dagger-r2
  REPLAY2=metaworld=3,highway=0.5,langr=1,home_pick=3,home_place=3,home_nav=0.5,miniwob=4  # probe6k-replay2's, less BabyAI
  EXTRA_DATA=(babyai_dagger=runs/data/babyai-train-128-dagger-r2)
  generalist_mixture runs/gea/probe6k-replay2 babyai=6,babyai_dagger=6,$REPLAY2 --steps 3000 --lr 2e-4 \
    --val-every 3000 --out runs/gea/replay2-dagger                                            # 23 min
  EXTRA_DATA=()
  # the control: the same steps and BabyAI share, expert demonstrations only
  generalist_mixture runs/gea/probe6k-replay2 babyai=12,$REPLAY2 --steps 3000 --lr 2e-4 --val-every 3000 \
    --out runs/gea/replay2-babctl
  six_and_miniwob replay2-dagger probe6k-replay2
  six_and_miniwob replay2-babctl probe6k-replay2
  $BIN/gea-leaderboard paired runs/lb/replay2-dagger-six20 runs/lb/replay2-babctl-six20
  $BIN/gea-leaderboard paired runs/lb/replay2-dagger-miniwob runs/lb/replay2-babctl-miniwob
  # DAgger's second round: the bot labels replay2-dagger's own states (26 min beside two jobs), 3,000 x 16 more
  $BIN/gea-collect --benchmark babyai --split train --episodes 200 --render-size 128 --workers 1 --chunk-size 50 \
    --seed 2 --learner gea:runs/gea/replay2-dagger --learner-prob 0.75 --tasks $FIFTEEN \
    --out runs/data/babyai-train-128-dagger-r3
  EXTRA_DATA=(babyai_dagger=runs/data/babyai-train-128-dagger-r2 babyai_dagger2=runs/data/babyai-train-128-dagger-r3)
  generalist_mixture runs/gea/replay2-dagger babyai=4,babyai_dagger=4,babyai_dagger2=4,$REPLAY2 --steps 3000 \
    --lr 2e-4 --val-every 3000 --out runs/gea/replay2-dagger2
  six_and_miniwob replay2-dagger2 replay2-dagger
  for run in replay2-dagger replay2-dagger2; do  # six levels x 100, the shipped model's protocol (~8 min each)
    $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks babyai --tasks $SIX --episodes 100 --workers 1 \
      "${LB[@]}" --out runs/lb/$run-six100
  $BIN/gea-leaderboard run --agent gea:$G --benchmarks babyai --tasks $SIX --episodes 100 --workers 1 "${LB[@]}" \
    --out runs/lb/s28-shipped-six100
  $BIN/gea-leaderboard paired runs/lb/$run-six100 runs/lb/s28-shipped-six100
    $BIN/gea-leaderboard paired runs/lb/$run-six100 runs/lb/ft-miniwob-babyai17 --tasks $SIX
  done
  $BIN/gea-leaderboard paired runs/lb/replay2-dagger2-six100 runs/lb/replay2-dagger-six100
  # the third round's labels (replay2-dagger2's states), for the next session
  $BIN/gea-collect --benchmark babyai --split train --episodes 200 --render-size 128 --workers 1 --chunk-size 50 \
    --seed 3 --learner gea:runs/gea/replay2-dagger2 --learner-prob 0.75 --tasks $FIFTEEN \
    --out runs/data/babyai-train-128-dagger-r4
fi

if [[ $STAGE == domain ]]; then  # session 27: per-domain visual-token statistics, from the shipped model alone
  LB=(--split test --batch-size 10 --video-episodes 0)
  G=gea_agent/checkpoints/gea-generalist
  $BIN/gea-collect --benchmark babyai --split train --episodes 25 --seed 1 --render-size 128 --workers 1 \
    --chunk-size 50 --out runs/data/babyai-heldout-128 --quiet
  $BIN/gea-collect --benchmark miniwob --split train --episodes 5 --seed 1 --render-size 128 --workers 1 \
    --chunk-size 40 --out runs/data/miniwob-heldout-128 --quiet                                # 1.5 min
  $BIN/gea-collect --benchmark miniwob --split test --episodes 5 --render-size 128 --workers 1 --chunk-size 40 \
    --out runs/data/miniwob-test-128 --quiet
  # where the shared norm leaves each domain's acting frames, then the same after the switch, no update made
  for flag in "" --domain-norm; do
    $BIN/python benchmarks/gea_grounding.py --checkpoint $G --data runs/data/babyai-heldout-128 \
      runs/data/miniwob-heldout-128 --samples 300 $flag                                     # ~2 min
  done
  $BIN/gea-collect --benchmark babyai --split train --episodes 300 --render-size 128 --workers 1 --chunk-size 100 \
    --out runs/data/babyai-train-128-5k --quiet
  $BIN/gea-collect --benchmark miniwob --split train --episodes 40 --render-size 128 --workers 1 --chunk-size 40 \
    --out runs/data/miniwob-train-128-40 --quiet                                             # ~11 min
  # the same fine-tune of the shipped model, shared statistics against per-domain ones, with MiniWoB at 75% of
  # the spans (mw) and at 20% (mw20, a minority as in the generalist's mixture); ~24 min each, two side by side
  $BIN/gea-leaderboard step-accuracy --agent gea:$G --dataset runs/data/miniwob-test-128 --out runs/lb/s27-shipped-steps
  $BIN/gea-leaderboard run --agent gea:$G --benchmarks babyai --tasks $SIX --episodes 20 --workers 1 "${LB[@]}" \
    --out runs/lb/s27-shipped-six20
  for mix in mw:babyai=1,miniwob=3 mw20:babyai=4,miniwob=1; do
    for arm in shared:batch domain:batch_domain; do
      run=s27-${mix%%:*}-${arm%%:*}
      $BIN/gea-sft --init $G --action-tokenizer $G/action_tokenizer --init-split-digits \
        --init-visual-tokens ${arm#*:} --data runs/data/babyai-train-128-5k runs/data/miniwob-train-128-40 \
        --val-data runs/data/babyai-heldout-128 runs/data/miniwob-heldout-128 --weights ${mix#*:} \
        --batch-size 16 --warmup-fraction 0.02 --log-every 250 --save-every 500 --steps 2000 --lr 1e-3 \
        --val-every 1000 --out runs/gea/$run
      $BIN/gea-leaderboard step-accuracy --agent gea:runs/gea/$run --dataset runs/data/miniwob-test-128 \
        --out runs/lb/$run-steps
      $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks babyai --tasks $SIX --episodes 20 \
        --workers 1 "${LB[@]}" --out runs/lb/$run-six20
      $BIN/gea-leaderboard paired runs/lb/$run-six20 runs/lb/s27-shipped-six20
      $BIN/python benchmarks/gea_grounding.py --checkpoint runs/gea/$run --data runs/data/babyai-heldout-128 \
        runs/data/miniwob-heldout-128 --samples 100
    done
    $BIN/gea-leaderboard paired runs/lb/s27-${mix%%:*}-domain-six20 runs/lb/s27-${mix%%:*}-shared-six20
  done
  # MiniWoB online for the arm with the highest step accuracy, beside random on the same episodes (~8 min each)
  $BIN/gea-leaderboard run --agent gea:runs/gea/s27-mw-shared --benchmarks miniwob --episodes 10 --workers 2 \
    "${LB[@]}" --out runs/lb/s27-mw-shared-miniwob
  $BIN/gea-leaderboard run --agent random --benchmarks miniwob --episodes 10 --workers 2 "${LB[@]}" \
    --out runs/lb/s27-random-miniwob
  $BIN/gea-leaderboard paired runs/lb/s27-mw-shared-miniwob runs/lb/s27-random-miniwob
fi

if [[ $STAGE == grow ]]; then  # session 28: room for MiniWoB (a grown model) and DAgger labels that hold BabyAI
  LB=(--split test --batch-size 10 --video-episodes 0)
  G=gea_agent/checkpoints/gea-generalist
  FIFTEEN="GoToRedBallGrey GoToRedBall GoToRedBallNoDists GoToObj GoToObjS4 GoToLocalS8N7 GoToRedBlueBall GoToDoor
    OpenRedDoor OpenDoorColor OpenDoorLoc OpenTwoDoors OpenRedBlueDoors PickupLoc PickupDist"
  # the bot's labels on the shipped model's own states (it acts greedily at 75% of the steps); ~25 min beside a run
  $BIN/gea-collect --benchmark babyai --split train --episodes 200 --render-size 128 --workers 1 --chunk-size 50 \
    --seed 1 --learner gea:$G --learner-prob 0.75 --tasks $FIFTEEN --out runs/data/babyai-train-128-dagger-shipped
  # session 27's 75% MiniWoB fine-tune (s27-mw-shared, the control) changed one way each: grown first, or
  # half of its BabyAI spans DAgger labels, or both (~30 min each, two side by side)
  sft75() {  # OUT [gea-sft flags]
    local out=$1
    shift
    $BIN/gea-sft --init $G --action-tokenizer $G/action_tokenizer --init-split-digits \
      --val-data runs/data/babyai-heldout-128 runs/data/miniwob-heldout-128 --batch-size 16 --warmup-fraction 0.02 \
      --log-every 250 --save-every 500 --steps 2000 --lr 1e-3 --val-every 1000 --out runs/gea/$out "$@"  # last wins
  }
  GROW=text_layers=4,text_intermediate=512,vision_layers=3,vision_intermediate=256
  MIX=(--data runs/data/babyai-train-128-5k runs/data/miniwob-train-128-40)
  DAGGER=(--data runs/data/babyai-train-128-5k babyai_dagger=runs/data/babyai-train-128-dagger-shipped
    runs/data/miniwob-train-128-40)
  sft75 s28-mw-grown --init-grow $GROW "${MIX[@]}" --weights babyai=1,miniwob=3
  sft75 s28-mw-dagger "${DAGGER[@]}" --weights babyai=0.5,babyai_dagger=0.5,miniwob=3
  sft75 s28-mw-grown-dagger --init-grow $GROW "${DAGGER[@]}" --weights babyai=0.5,babyai_dagger=0.5,miniwob=3
  for run in s28-mw-grown s28-mw-dagger s28-mw-grown-dagger; do
    $BIN/gea-leaderboard step-accuracy --agent gea:runs/gea/$run --dataset runs/data/miniwob-test-128 \
      --out runs/lb/$run-steps
    $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks babyai --tasks $SIX --episodes 20 \
      --workers 1 "${LB[@]}" --out runs/lb/$run-six20
    $BIN/gea-leaderboard paired runs/lb/$run-six20 runs/lb/s27-shipped-six20
    $BIN/gea-leaderboard paired runs/lb/$run-six20 runs/lb/s27-mw-shared-six20
  done
  # the DAgger arm's recipe three times as long, on MiniWoB's 200 episodes a task (28 min to collect)
  $BIN/gea-collect --benchmark miniwob --split train --episodes 200 --seed 3 --render-size 128 --workers 1 \
    --chunk-size 40 --out runs/data/miniwob-train-128-200 --quiet
  sft75 s28-mw200-dagger-6k --data runs/data/babyai-train-128-5k \
    babyai_dagger=runs/data/babyai-train-128-dagger-shipped runs/data/miniwob-train-128-200 \
    --weights babyai=0.5,babyai_dagger=0.5,miniwob=3 --steps 6000 --val-every 2000
  run=s28-mw200-dagger-6k
  $BIN/gea-leaderboard step-accuracy --agent gea:runs/gea/$run --dataset runs/data/miniwob-test-128 \
    --out runs/lb/$run-steps
  $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks babyai --tasks $SIX --episodes 20 --workers 1 \
    "${LB[@]}" --out runs/lb/$run-six20
  $BIN/gea-leaderboard paired runs/lb/$run-six20 runs/lb/s27-shipped-six20
  $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks babyai --tasks $SIX --episodes 100 --workers 1 \
    "${LB[@]}" --out runs/lb/$run-six100
  $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks miniwob --episodes 10 --workers 2 "${LB[@]}" \
    --out runs/lb/$run-miniwob
  $BIN/gea-leaderboard paired runs/lb/$run-miniwob runs/lb/s27-random-miniwob
fi

if [[ $STAGE == long ]]; then
  $BIN/gea-sft --data runs/data/babyai-train-128 --val-data runs/data/babyai-heldout-128 "${COMMON[@]}" \
    --vision-stem conv --steps 40000 --lr 2e-3 --warmup-fraction 0.01 --val-every 500 --val-samples 256 \
    --out runs/gea/long-babyai-conv
fi

if [[ $STAGE == all || $STAGE == eval ]]; then
  for run in p1-tiny-std-babyai400 long-babyai-conv c1-babyai-conv c1-babyai-conv-lr1e-3 bn-babyai; do
    [[ -f runs/gea/$run/gea.json ]] || continue
    $BIN/python benchmarks/gea_grounding.py --checkpoint runs/gea/$run --data runs/data/babyai-heldout-128 --samples 200
    $BIN/gea-leaderboard run --agent gea:runs/gea/$run --benchmarks babyai --tasks $SIX --episodes 20 --split test \
      --workers 1 --batch-size 10 --video-episodes 0 --out runs/lb/$run-six
  done
fi

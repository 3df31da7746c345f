#!/usr/bin/env bash
# Reproduces docs/rl.md "From the generalist at 8,192 samples an update (session 16)" (issue #17) on a
# 2-core CPU: GEA-Base (gea:generalist) on four BabyAI levels, greedy and sampled (T=1); stage 2
# (gea-rl, PPO + 0.1 SFT) on those levels' train split; the Success-SFT arm (GEA-Base's own sampled
# successes, 300 a level, then SFT); IQL on every attempt of that collection; every arm on the same 200
# test episodes a level.
# Every step resumes if interrupted (gea-rl from train_state/, gea-collect and gea-sft from their
# directories, gea-leaderboard from its episodes.jsonl).
#   bash scripts/reproduce_gea_rl.sh [data|base|online|snapshot N|success|iql|evals|table|all|s17|s18|s20|s25|s26|s27]
# s17 (not in all): session 17's runs (docs/rl.md "Session 17"): the step critic, PPO at T=0.25 and the
# context-3 base, each on the same test episodes; it needs the data and base stages.
# s18 (not in all): session 18's runs (docs/rl.md "Session 18"): s17's run A with a privileged critic and
# BabyAI's progress reward, at GAE lambda 0.95 and 0.3; it needs the data and base stages.
# s20 (not in all): session 20's run on HomePick (docs/rl.md "Session 20"): PPO + 0.1 SFT from session 19's
# generalist on all 20 objects' train split, then the test split greedy and sampled; it needs the HomePick
# data of scripts/reproduce_gea_grounding.sh home-visual.
# s25 (not in all): session 25's runs (docs/rl.md "Session 25"): PPO from the shipped generalist on one level with
# 4 epochs, the same as a contextual bandit (gamma 0, dense progress reward), and where the moved probability went.
# s26 (not in all; after s25): the three-level run continued to 60 updates, its evaluations, and the supervised
# progress fit with LoRA on the vision side too (gea-rl --lora-target vision).
# s27 (not in all): three levels where greedy decoding loops (GoToDoor, GoToRedBlueBall, GoToRedBall): PPO sampled
# at T=0.25, where the rollouts meet loops as greedy decoding does, against the same at T=1 (stopped at 17 updates).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
STAGE=${1:-all}
# GEA-Base of every run here (sessions 16-18) is session 11's gea:generalist; session 19 shipped a new one
# (with HomePick), so the base is taken from git history, byte-identical to what those sessions ran.
BASE=runs/gea/generalist-s11
[[ -f $BASE/gea.json ]] || { mkdir -p $BASE && git archive f1ad7d5 gea_agent/checkpoints/gea-generalist \
  | tar -x --strip-components=3 -C $BASE; }
LEVELS=GoToLocalS8N7,GoToRedBlueBall,PickupDist,PickupLoc
IDS="gea/BabyAI-GoToLocalS8N7-v0 gea/BabyAI-GoToRedBlueBall-v0 gea/BabyAI-PickupDist-v0 gea/BabyAI-PickupLoc-v0"
RUN=runs/rl/s16-bigbatch
UPDATES=${UPDATES:-25}  # session 16 stopped there (docs/rl.md)
LB=(--benchmarks babyai --tasks $LEVELS --episodes 200 --split test --workers 1 --batch-size 16 --video-episodes 0)
# Not the paper's (its values are gea-rl's defaults): lr 4e-3 (the paper's 3e-4 moves this LoRA ~1e-4 KL an
# update, docs/rl.md), value lr 1e-3 (a 256-wide MLP learning from scratch), no LoRA dropout (the rollout's
# log-probs are then exactly the update's at its first step), LoRA r 16 on a 128-wide LM.
RL=(--init $BASE --env-ids $IDS --envs-per-task 16 --render-size 128 --lr 4e-3 --value-lr 1e-3 --lora-r 16
    --lora-alpha 32 --lora-dropout 0 --value-hidden 256 --sft-data runs/data/babyai-train-128-5k
    runs/data/metaworld-train-128-5)

evaluate() {  # evaluate AGENT NAME LABEL: greedy and sampled at T=1, 200 test episodes a level each
  $BIN/gea-leaderboard run --agent "$1" --label "$3, greedy" "${LB[@]}" --out "runs/lb/s16-$2-greedy"
  $BIN/gea-leaderboard run --agent "$1,temperature=1.0" --label "$3, T=1" "${LB[@]}" --out "runs/lb/s16-$2-t1"
}

if [[ $STAGE == all || $STAGE == data ]]; then  # the joint SFT's stage-1 data (scripts/reproduce_gea_grounding.sh)
  $BIN/gea-collect --benchmark babyai --split train --episodes 300 --render-size 128 --workers 1 --chunk-size 100 \
    --out runs/data/babyai-train-128-5k --quiet
  $BIN/gea-collect --benchmark metaworld --split train --episodes 5 --render-size 128 --workers 1 \
    --out runs/data/metaworld-train-128-5 --quiet
fi

if [[ $STAGE == all || $STAGE == base ]]; then  # ~4 min each
  evaluate gea:$BASE base "GEA-Base (generalist)"
fi

if [[ $STAGE == all || $STAGE == online ]]; then  # ~4 min an update on one core beside another job
  # Session 16 stopped after update 25; its train_state is committed in training/, so a new checkout
  # resumes it (UPDATES=25 only writes $RUN/model) instead of starting over.
  [[ -d $RUN ]] || { mkdir -p runs/rl && cp -r training/gea-rl-s16-bigbatch $RUN; }
  $BIN/gea-rl "${RL[@]}" --updates "$UPDATES" --out $RUN
fi

if [[ $STAGE == snapshot ]]; then  # the online arm as it stands after update N, while the run goes on
  N=$2
  SNAP=$RUN-u$N
  saved=$($BIN/python -c "import torch; print(torch.load('$RUN/train_state/state.pt', weights_only=False)['update'])")
  [[ $saved == "$N" ]] || { echo "$RUN/train_state holds update $saved, not $N" >&2; exit 1; }
  rm -rf $SNAP && mkdir -p $SNAP && cp -r $RUN/run.json $RUN/log.csv $RUN/train_state $SNAP/
  $BIN/gea-rl "${RL[@]}" --updates "$N" --out $SNAP  # resumes at N and only writes $SNAP/model
  evaluate gea:$SNAP/model "rl-u$N" "GEA (PPO + 0.1 SFT), $N updates"
fi

if [[ $STAGE == all || $STAGE == success ]]; then
  # GEA-Base samples (T=1) on the train split until 300 successes a level (failures kept, for IQL).
  $BIN/gea-collect --benchmark babyai --tasks ${LEVELS//,/ } --episodes 300 --render-size 128 --chunk-size 100 \
    --expert gea:$BASE,temperature=1 --keep-failures --out runs/data/s16-base-t1-rl-levels
  $BIN/gea-sft --init $BASE --data runs/data/s16-base-t1-rl-levels --steps 1500 --batch-size 16 --lr 2e-4 \
    --warmup-fraction 0.02 --log-every 250 --save-every 500 --val-every 100000 --out runs/gea/s16-success-sft
fi

if [[ $STAGE == all || $STAGE == iql ]]; then  # offline RL on the same attempts, successes and failures
  $BIN/gea-iql --init $BASE --data runs/data/s16-base-t1-rl-levels --out runs/rl/s16-iql --updates 2000 \
    --batch-size 16 --lora-r 16 --lora-alpha 32 --lora-dropout 0 --value-hidden 256 --save-every 250 --log-every 100
  # beta 300: BabyAI's Q - V is ~0.002, so at IQL's beta 3 every AWR weight is ~1 (behaviour cloning)
  $BIN/gea-iql --init $BASE --data runs/data/s16-base-t1-rl-levels --out runs/rl/s16-iql-beta300 --updates 2000 \
    --batch-size 16 --lora-r 16 --lora-alpha 32 --lora-dropout 0 --value-hidden 256 --save-every 250 --log-every 100 \
    --beta 300
fi

if [[ $STAGE == all || $STAGE == evals ]]; then
  evaluate gea:$RUN/model rl "GEA (PPO + 0.1 SFT), $UPDATES updates"
  evaluate gea:runs/gea/s16-success-sft success-sft "Success SFT"
  evaluate gea:runs/rl/s16-iql/model iql "IQL"
  evaluate gea:runs/rl/s16-iql-beta300/model iql-beta300 "IQL beta 300"
fi

if [[ $STAGE == all || $STAGE == table ]]; then
  $BIN/gea-leaderboard compare runs/lb/s16-{base,rl,success-sft,iql,iql-beta300}-greedy \
    runs/lb/s16-{base,rl,success-sft,iql,iql-beta300}-t1
  for arm in rl success-sft iql iql-beta300; do
    $BIN/gea-leaderboard paired runs/lb/s16-$arm-t1 runs/lb/s16-base-t1
    $BIN/gea-leaderboard paired runs/lb/s16-$arm-greedy runs/lb/s16-base-greedy
  done
fi

if [[ $STAGE == s17 ]]; then  # ~65 s an update on one core; the two runs side by side, then the fine-tunes
  S17=(--init $BASE --env-ids $IDS --envs-per-task 16 --render-size 128 --lr 2e-3 --value-lr 1e-3 --ent-coef 1e-2
       --critic-state step --lora-r 16 --lora-alpha 32 --lora-dropout 0 --value-hidden 256
       --sft-data runs/data/babyai-train-128-5k runs/data/metaworld-train-128-5)
  $BIN/gea-rl "${S17[@]}" --updates 60 --out runs/rl/s17-step-lr2e-3-ent1e-2
  $BIN/gea-rl "${S17[@]}" --temperature 0.25 --updates 40 --out runs/rl/s17-t025-step-lr2e-3
  for c in 3 1; do
    $BIN/gea-sft --init $BASE --init-context $c --data runs/data/babyai-train-128-5k \
      runs/data/metaworld-train-128-5 --val-data runs/data/babyai-heldout-128 --weights babyai=2 --steps 2000 \
      --batch-size 16 --lr 2e-4 --warmup-fraction 0.02 --log-every 250 --save-every 500 --val-every 1000 \
      --out runs/gea/s17-ctx$c
  done
  A=runs/rl/s17-step-lr2e-3-ent1e-2/model
  $BIN/gea-leaderboard run --agent gea:$A --label "step critic, greedy" "${LB[@]}" --out runs/lb/s17-rl-greedy
  $BIN/gea-leaderboard run --agent gea:$A,temperature=1.0 --label "step critic, T=1" "${LB[@]}" --out runs/lb/s17-rl-t1
  $BIN/gea-leaderboard run --agent gea:runs/rl/s17-t025-step-lr2e-3/model --label "T=0.25, greedy" "${LB[@]}" \
    --out runs/lb/s17-t025-greedy
  for c in 3 1; do
    $BIN/gea-leaderboard run --agent gea:runs/gea/s17-ctx$c --label "context $c, greedy" "${LB[@]}" \
      --out runs/lb/s17-ctx$c-greedy
  done
  for run in s17-rl-greedy s17-t025-greedy s17-ctx3-greedy s17-ctx1-greedy; do
    $BIN/gea-leaderboard paired runs/lb/$run runs/lb/s16-base-greedy
  done
  $BIN/gea-leaderboard paired runs/lb/s17-rl-t1 runs/lb/s16-base-t1
  $BIN/gea-leaderboard paired runs/lb/s17-ctx3-greedy runs/lb/s17-ctx1-greedy
  # Meta-World, held out of RL, on 24 tasks x the first 2 test episodes (docs/rl.md paired these against
  # runs/lb/generalist-s11-mw: the same episodes of a session-11 run of the same weights; here GEA-Base reruns them)
  MW=assembly,basketball,button-press-topdown,button-press-topdown-wall,button-press,button-press-wall
  MW=$MW,coffee-button,coffee-pull,coffee-push,dial-turn,disassemble,door-close,door-open,drawer-close,drawer-open
  MW=$MW,faucet-open,faucet-close,hammer,handle-press-side,handle-press,handle-pull-side,handle-pull,lever-pull
  MW=$MW,peg-insert-side
  $BIN/gea-leaderboard run --agent gea:$A --benchmarks metaworld --tasks $MW --episodes 2 --split test --workers 1 \
    --batch-size 16 --video-episodes 0 --out runs/lb/s17-rl-mw
  $BIN/gea-leaderboard run --agent gea:$BASE --benchmarks metaworld --tasks $MW --episodes 2 --split test \
    --workers 1 --batch-size 16 --video-episodes 0 --out runs/lb/s17-base-mw
  $BIN/gea-leaderboard paired runs/lb/s17-rl-mw runs/lb/s17-base-mw
fi

if [[ $STAGE == s18 ]]; then  # ~70 s an update on one core each; the runs two at a time
  # s17's run A with the critic reading BabyAI's privileged state (its shortest path to the subgoal) and
  # BabyAI's potential-based progress reward (0.1 an action of that path), at the paper's GAE lambda 0.95
  # and at 0.3. The shorter diagnostic runs of docs/rl.md "Session 18" are these with the changes it names.
  S18=(--init $BASE --env-ids $IDS --envs-per-task 16 --render-size 128 --lr 2e-3 --value-lr 1e-3 --ent-coef 1e-2
       --critic-state privileged --env-options progress_reward=0.1 --lora-r 16 --lora-alpha 32 --lora-dropout 0
       --value-hidden 256 --sft-data runs/data/babyai-train-128-5k runs/data/metaworld-train-128-5)
  S18_UPDATES=${S18_UPDATES:-80}
  $BIN/gea-rl "${S18[@]}" --updates $S18_UPDATES --out runs/rl/s18-shaped &
  $BIN/gea-rl "${S18[@]}" --gae-lambda 0.3 --updates $S18_UPDATES --out runs/rl/s18-shaped-lam03
  wait
  $BIN/python benchmarks/gea_rl_credit.py --run runs/rl/s18-shaped-lam03
  for arm in shaped shaped-lam03; do
    $BIN/gea-leaderboard run --agent gea:runs/rl/s18-$arm/model --label "$arm, greedy" "${LB[@]}" \
      --out runs/lb/s18-$arm-greedy
    $BIN/gea-leaderboard run --agent gea:runs/rl/s18-$arm/model,temperature=1.0 --label "$arm, T=1" "${LB[@]}" \
      --out runs/lb/s18-$arm-t1
    $BIN/gea-leaderboard paired runs/lb/s18-$arm-greedy runs/lb/s16-base-greedy
    $BIN/gea-leaderboard paired runs/lb/s18-$arm-t1 runs/lb/s16-base-t1
  done
fi

if [[ $STAGE == s20 ]]; then  # ~60 s an update of 5,120 samples on one core beside another job
  # HomePick, the paper's E_PPO task, from session 19's gea:generalist (the first base that beats random
  # there), with Home's privileged critic state and its dense Habitat-style reward.
  BASE19=runs/gea/generalist-s19
  [[ -f $BASE19/gea.json ]] || { mkdir -p $BASE19 && git archive f8f5045 gea_agent/checkpoints/gea-generalist \
    | tar -x --strip-components=3 -C $BASE19; }
  PICK=$($BIN/python -c "import yaml; print(' '.join('gea/HomePick-' + t + '-v0' for t in \
    yaml.safe_load(open('benchmarks.yaml'))['benchmarks']['home_pick']['tasks']))")
  $BIN/gea-rl --init $BASE19 --out runs/rl/s20-pick --env-ids $PICK --envs-per-task 2 --render-size 128 \
    --updates 60 --lr 2e-3 --value-lr 1e-3 --ent-coef 1e-3 --critic-state privileged --lora-r 16 --lora-alpha 32 \
    --lora-dropout 0 --value-hidden 256 \
    --sft-data runs/data/home_pick-train-128-vis250 runs/data/babyai-train-128-5k runs/data/metaworld-train-128-5
  PICK_LB=(--benchmarks home_pick --episodes 10 --split test --workers 1 --batch-size 10 --video-episodes 0)
  for arm in runs/rl/s20-pick/model:s20-rl-pick $BASE19:s20-base-pick; do
    $BIN/gea-leaderboard run --agent gea:${arm%%:*} "${PICK_LB[@]}" --out runs/lb/${arm#*:}-greedy
    $BIN/gea-leaderboard run --agent gea:${arm%%:*},temperature=1.0 "${PICK_LB[@]}" --out runs/lb/${arm#*:}-t1
  done
  $BIN/gea-leaderboard paired runs/lb/s20-rl-pick-greedy runs/lb/s20-base-pick-greedy
  $BIN/gea-leaderboard paired runs/lb/s20-rl-pick-t1 runs/lb/s20-base-pick-t1
  $BIN/gea-leaderboard ends runs/lb/s20-rl-pick-greedy runs/lb/s20-base-pick-greedy runs/lb/s20-rl-pick-t1 \
    runs/lb/s20-base-pick-t1
fi

if [[ $STAGE == s25 ]]; then  # ~40 s an update on one core beside another job; the evals ~2 min each
  S25=(--init gea_agent/checkpoints/gea-generalist --render-size 128 --epochs 4 --minibatches 4 --lr 2e-3
       --value-lr 1e-3 --ent-coef 1e-3 --critic-state privileged --lora-r 16 --lora-alpha 32 --lora-dropout 0
       --value-hidden 256 --sft-coef 0)
  L0=gea/BabyAI-GoToLocalS8N7-v0
  $BIN/gea-rl "${S25[@]}" --env-ids $L0 --envs-per-task 32 --updates 40 --env-options progress_reward=0.1 \
    --out runs/rl/s25-one-level-ep4                                                           # 31 min
  $BIN/gea-rl "${S25[@]}" --env-ids $L0 --envs-per-task 16 --updates 15 --env-options progress_reward=1.0 \
    --gamma 0 --gae-lambda 0 \
    --out runs/rl/s25-bandit-gamma0                                                           # 6 min
  L1=(--benchmarks babyai --tasks GoToLocalS8N7 --episodes 200 --split test --workers 1 --batch-size 16 --video-episodes 0)
  for arm in gea_agent/checkpoints/gea-generalist:s25-base-l1 runs/rl/s25-one-level-ep4/model:s25-ep4-l1; do
    $BIN/gea-leaderboard run --agent gea:${arm%%:*},temperature=1.0 "${L1[@]}" --out runs/lb/${arm#*:}-t1
    $BIN/gea-leaderboard run --agent gea:${arm%%:*} "${L1[@]}" --out runs/lb/${arm#*:}-greedy
  done
  $BIN/gea-leaderboard paired runs/lb/s25-ep4-l1-t1 runs/lb/s25-base-l1-t1
  $BIN/gea-leaderboard paired runs/lb/s25-ep4-l1-greedy runs/lb/s25-base-l1-greedy
  $BIN/python benchmarks/gea_rl_credit.py --run runs/rl/s25-bandit-gamma0 --envs-per-task 8
  for run in s25-one-level-ep4 s25-bandit-gamma0; do
    $BIN/python benchmarks/gea_rl_policy_shift.py --base gea_agent/checkpoints/gea-generalist \
      --other runs/rl/$run/model --episodes 30                                                  # ~1.5 min
  done
  $BIN/python benchmarks/gea_rl_policy_shift.py --base gea_agent/checkpoints/gea-generalist --fit-progress 120 \
    --episodes 20                                                                               # ~5 min
  $BIN/python benchmarks/gea_rl_policy_shift.py --base gea_agent/checkpoints/gea-generalist --fit-progress 120 \
    --episodes 20 --levels GoToRedBallGrey,PickupDist
  # three levels whose credit the frame shows more of (the fit above), 16 envs each: 30 updates, 44 min
  L3=PickupDist,PickupLoc,GoToRedBallGrey
  $BIN/gea-rl "${S25[@]}" --env-ids gea/BabyAI-PickupDist-v0 gea/BabyAI-PickupLoc-v0 gea/BabyAI-GoToRedBallGrey-v0 \
    --envs-per-task 16 --updates 30 --env-options progress_reward=0.1 --out runs/rl/s25-three-ep4
  LB3=(--benchmarks babyai --tasks $L3 --episodes 200 --split test --workers 1 --batch-size 16 --video-episodes 0)
  for arm in gea_agent/checkpoints/gea-generalist:s25-base-l3 runs/rl/s25-three-ep4/model:s25-three; do
    $BIN/gea-leaderboard run --agent gea:${arm%%:*} "${LB3[@]}" --out runs/lb/${arm#*:}-greedy
    $BIN/gea-leaderboard run --agent gea:${arm%%:*},temperature=1.0 "${LB3[@]}" --out runs/lb/${arm#*:}-t1
  done
  for decoding in greedy t1; do
    $BIN/gea-leaderboard paired runs/lb/s25-three-$decoding runs/lb/s25-base-l3-$decoding
    $BIN/gea-leaderboard paired runs/lb/s25-three-$decoding runs/lb/s25-base-l3-$decoding --tasks GoToRedBallGrey
  done
fi

if [[ $STAGE == s26 ]]; then  # ~40 s an update beside other jobs: 30 more updates ~35 min; the evals ~3 min each
  S25=(--init gea_agent/checkpoints/gea-generalist --render-size 128 --epochs 4 --minibatches 4 --lr 2e-3
       --value-lr 1e-3 --ent-coef 1e-3 --critic-state privileged --lora-r 16 --lora-alpha 32 --lora-dropout 0
       --value-hidden 256 --sft-coef 0)
  # s25's 30-update model is kept aside (what docs/rl.md's session-25 rows measured), then the run resumes to 60
  [[ -d runs/rl/s25-three-ep4-u30-model ]] || cp -r runs/rl/s25-three-ep4/model runs/rl/s25-three-ep4-u30-model
  $BIN/gea-rl "${S25[@]}" --env-ids gea/BabyAI-PickupDist-v0 gea/BabyAI-PickupLoc-v0 gea/BabyAI-GoToRedBallGrey-v0 \
    --envs-per-task 16 --updates 60 --env-options progress_reward=0.1 --out runs/rl/s25-three-ep4
  LB3=(--benchmarks babyai --tasks PickupDist,PickupLoc,GoToRedBallGrey --episodes 200 --split test --workers 1
       --batch-size 16 --video-episodes 0)
  $BIN/gea-leaderboard run --agent gea:runs/rl/s25-three-ep4/model,temperature=1.0 "${LB3[@]}" --out runs/lb/s26-three-u60-t1
  $BIN/gea-leaderboard run --agent gea:runs/rl/s25-three-ep4/model "${LB3[@]}" --out runs/lb/s26-three-u60-greedy
  for decoding in t1 greedy; do
    $BIN/gea-leaderboard paired runs/lb/s26-three-u60-$decoding runs/lb/s25-base-l3-$decoding
    $BIN/gea-leaderboard paired runs/lb/s26-three-u60-$decoding runs/lb/s25-base-l3-$decoding --tasks GoToRedBallGrey
    $BIN/gea-leaderboard paired runs/lb/s26-three-u60-$decoding runs/lb/s25-three-$decoding
  done
  $BIN/python benchmarks/gea_rl_policy_shift.py --base gea_agent/checkpoints/gea-generalist --fit-progress 120 \
    --episodes 20 --lora-target vision                                                          # ~8 min
fi

if [[ $STAGE == s27 ]]; then  # ~2 min an update beside other jobs; the evals ~3-5 min each
  S25=(--init gea_agent/checkpoints/gea-generalist --render-size 128 --epochs 4 --minibatches 4 --lr 2e-3
       --value-lr 1e-3 --ent-coef 1e-3 --critic-state privileged --lora-r 16 --lora-alpha 32 --lora-dropout 0
       --value-hidden 256 --sft-coef 0)
  G=gea_agent/checkpoints/gea-generalist
  # which levels: the base at T=1 on 50 train episodes a level, against its greedy 17 x 100 (docs/gea.md)
  $BIN/gea-leaderboard run --agent gea:$G,temperature=1.0 --benchmarks babyai \
    --tasks GoToRedBall,GoToRedBlueBall,GoToDoor,OpenTwoDoors,OpenRedBlueDoors,OpenDoorLoc --episodes 50 --split train \
    --workers 1 --batch-size 16 --video-episodes 0 --out runs/lb/s27-base-select-t1
  IDS=(gea/BabyAI-GoToDoor-v0 gea/BabyAI-GoToRedBlueBall-v0 gea/BabyAI-GoToRedBall-v0)
  $BIN/gea-rl "${S25[@]}" --env-ids "${IDS[@]}" --envs-per-task 16 --updates 30 --env-options progress_reward=0.1 \
    --temperature 0.25 --out runs/rl/s27-loops-t025                                          # ~55 min
  $BIN/gea-rl "${S25[@]}" --env-ids "${IDS[@]}" --envs-per-task 16 --updates 17 --env-options progress_reward=0.1 \
    --temperature 1.0 --out runs/rl/s27-loops-t1        # stopped at 17 updates to free a core (~30 min)
  LB3=(--benchmarks babyai --tasks GoToDoor,GoToRedBlueBall,GoToRedBall --episodes 200 --split test --workers 1
       --batch-size 16 --video-episodes 0)
  for arm in $G:s27-base-loops runs/rl/s27-loops-t025/model:s27-loops-t025 runs/rl/s27-loops-t1/model:s27-loops-t1-u17; do
    for decoding in greedy:"" t025:,temperature=0.25 t1:,temperature=1.0; do
      $BIN/gea-leaderboard run --agent gea:${arm%%:*}${decoding#*:} "${LB3[@]}" --out runs/lb/${arm#*:}-${decoding%%:*}
    done
  done
  for run in s27-loops-t025 s27-loops-t1-u17; do
    for decoding in greedy t025 t1; do
      $BIN/gea-leaderboard paired runs/lb/$run-$decoding runs/lb/s27-base-loops-$decoding
    done
  done
fi

if [[ $STAGE == s28 ]]; then  # online RL from the stage-1-free model (the paper's "MLLM + online RL" arm); ~35 min
  # The tiny model of the generalist's architecture, no stage 1: built on BabyAI's data (its text tokenizer and
  # token-norm statistics), saved after one update at lr 0, so its weights are the initialisation's.
  $BIN/gea-sft --data runs/data/babyai-train-128-5k --context 1 --vision-stem conv --frame-summary cnn \
    --visual-tokens batch --steps 1 --lr 0 --batch-size 16 --save-every 1 --val-every 100000 --log-every 1 \
    --out runs/gea/s28-stage1-free
  # session 16's levels and settings, PPO only (no stage-1 data to add), to session 16's 25 updates (204,800 steps)
  $BIN/gea-rl --init runs/gea/s28-stage1-free --env-ids $IDS --envs-per-task 16 --render-size 128 --lr 4e-3 \
    --value-lr 1e-3 --lora-r 16 --lora-alpha 32 --lora-dropout 0 --value-hidden 256 --updates 25 \
    --out runs/rl/s28-stage1-free
  for arm in runs/gea/s28-stage1-free:base runs/rl/s28-stage1-free/model:ppo25; do
    $BIN/gea-leaderboard run --agent gea:${arm%%:*} "${LB[@]}" --out runs/lb/s28-free-${arm#*:}-greedy
  done
  $BIN/gea-leaderboard paired runs/lb/s28-free-ppo25-greedy runs/lb/s28-free-base-greedy
fi

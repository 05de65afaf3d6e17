#!/usr/bin/env bash
# How the board was seeded: every zoo agent (their vecnormalize.pkl converted with convert-stats: our own
# files) and plain-SB3 agents (SAC, TD3 on LunarLanderContinuous-v3), one submission at a time.
# Run from the repository root:
#   bash results/leaderboard-agents/seed_board.sh [NAME ...]        # quick entries (default: every agent)
#   QUICK= WORKERS=2 bash results/leaderboard-agents/seed_board.sh ppo-Hopper-v5   # a full entry
# Cells are cached per work dir (runs/leaderboard-cache/<name>[-full]), so rerunning resumes.
set -u
PY=.venv/bin/python
RR=.venv/bin/robust-rl
Z=robust_rl/agents/zoo
S=results/leaderboard-agents/zoo-stats
A=results/leaderboard-agents
QUICK=${QUICK---quick}
WORKERS=${WORKERS:-1}
if [ -n "$QUICK" ]; then SUFFIX=""; else SUFFIX="-full"; fi

# name  env  algo  model
AGENTS="
ppo-Hopper-v5 Hopper-v5 ppo $Z/ppo-Hopper-v5/model.zip
ppo-las-Hopper-v5 Hopper-v5 ppo $Z/ppo-las-Hopper-v5/model.zip
ppo-robust-Hopper-v5 Hopper-v5 ppo $Z/ppo-robust-Hopper-v5/model.zip
ppo-Walker2d-v5 Walker2d-v5 ppo $Z/ppo-Walker2d-v5/model.zip
ppo-robust-Walker2d-v5 Walker2d-v5 ppo $Z/ppo-robust-Walker2d-v5/model.zip
ppo-HalfCheetah-v5 HalfCheetah-v5 ppo $Z/ppo-HalfCheetah-v5/model.zip
ppo-LunarLanderContinuous-v3 LunarLanderContinuous-v3 ppo $Z/ppo-LunarLanderContinuous-v3/model.zip
ppo-las-LunarLanderContinuous-v3 LunarLanderContinuous-v3 ppo $Z/ppo-las-LunarLanderContinuous-v3/model.zip
ppo-robust-LunarLanderContinuous-v3 LunarLanderContinuous-v3 ppo $Z/ppo-robust-LunarLanderContinuous-v3/model.zip
ddqn-LunarLanderContinuous-v3 LunarLanderContinuous-v3 ddqn $Z/ddqn-LunarLanderContinuous-v3/model.zip
ddqn-las-LunarLanderContinuous-v3 LunarLanderContinuous-v3 ddqn $Z/ddqn-las-LunarLanderContinuous-v3/model.zip
sac-LunarLanderContinuous-v3 LunarLanderContinuous-v3 sac $A/sac-LunarLanderContinuous-v3/model.zip
td3-LunarLanderContinuous-v3 LunarLanderContinuous-v3 td3 $A/td3-LunarLanderContinuous-v3/model.zip
ppo-BipedalWalker-v3 BipedalWalker-v3 ppo $Z/ppo-BipedalWalker-v3/model.zip
ddqn-BipedalWalker-v3 BipedalWalker-v3 ddqn $Z/ddqn-BipedalWalker-v3/model.zip
"

submit() {  # name env algo model
  local name=$1 env=$2 algo=$3 model=$4 stats="" zoo=$Z/$1
  if [ -f "$zoo/vecnormalize.pkl" ]; then
    stats=$S/$name.npz
    [ -f "$stats" ] || $RR leaderboard convert-stats "$zoo/vecnormalize.pkl" --out "$stats"
  fi
  if [ ! -f "$model" ] && [ "$A/$name/model.zip" = "$model" ]; then  # a plain-SB3 agent not trained yet
    case $name in
      sac-*) $PY $A/train_sb3.py sac "$env" 20000 0 ;;
      td3-*) $PY $A/train_sb3.py td3 "$env" 50000 0 ;;
    esac
  fi
  echo "== $(date -u +%T) submit $name ${QUICK:-full}"
  $RR leaderboard submit "$model" --env "$env" --algo "$algo" --name "$name" $QUICK --workers "$WORKERS" \
      ${stats:+--obs-norm "$stats"} --work-dir "runs/leaderboard-cache/$name$SUFFIX" \
      || echo "!! $name failed"
}

names=("$@")
while read -r name env algo model; do
  [ -n "$name" ] || continue
  if [ ${#names[@]} -gt 0 ] && [[ ! " ${names[*]} " == *" $name "* ]]; then continue; fi
  submit "$name" "$env" "$algo" "$model"
done <<< "$AGENTS"
echo "== $(date -u +%T) done"

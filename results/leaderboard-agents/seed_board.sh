#!/usr/bin/env bash
# How the board was seeded: the zoo agents (their vecnormalize.pkl converted with convert-stats, our own files)
# and two plain-SB3 agents (SAC, TD3 on LunarLanderContinuous-v3), one job at a time, quick entries first.
# Run from the repository root:  nohup nice -n 10 bash results/leaderboard-agents/seed_board.sh > seed.log 2>&1 &
set -u
PY=.venv/bin/python
RR=.venv/bin/robust-rl
Z=robust_rl/agents/zoo
S=results/leaderboard-agents/zoo-stats
A=results/leaderboard-agents
QUICK=${QUICK:---quick}

submit() {  # name env algo model [stats]
  local name=$1 env=$2 algo=$3 model=$4 stats=${5:-}
  echo "== $(date -u +%T) submit $name"
  $RR leaderboard submit "$model" --env "$env" --algo "$algo" --name "$name" $QUICK \
      ${stats:+--obs-norm "$stats"} --work-dir "runs/leaderboard-cache/$name" || echo "!! $name failed"
}
for n in ppo-Hopper-v5 ppo-las-Hopper-v5 ppo-Walker2d-v5 ppo-HalfCheetah-v5 ppo-BipedalWalker-v3; do
  [ -f $S/$n.npz ] || $RR leaderboard convert-stats $Z/$n/vecnormalize.pkl --out $S/$n.npz
done
[ -f $A/sac-LunarLanderContinuous-v3/model.zip ] || $PY $A/train_sb3.py sac LunarLanderContinuous-v3 20000 0
[ -n "${BENCH:-}" ] && $PY benchmarks/leaderboard_cost.py --episodes 1 --clean-episodes 3
submit ppo-LunarLanderContinuous-v3 LunarLanderContinuous-v3 ppo $Z/ppo-LunarLanderContinuous-v3/model.zip
submit sac-LunarLanderContinuous-v3 LunarLanderContinuous-v3 sac $A/sac-LunarLanderContinuous-v3/model.zip
submit ppo-Hopper-v5 Hopper-v5 ppo $Z/ppo-Hopper-v5/model.zip $S/ppo-Hopper-v5.npz
submit ppo-las-Hopper-v5 Hopper-v5 ppo $Z/ppo-las-Hopper-v5/model.zip $S/ppo-las-Hopper-v5.npz
submit ddqn-LunarLanderContinuous-v3 LunarLanderContinuous-v3 ddqn $Z/ddqn-LunarLanderContinuous-v3/model.zip
[ -f $A/td3-LunarLanderContinuous-v3/model.zip ] || $PY $A/train_sb3.py td3 LunarLanderContinuous-v3 10000 0
submit td3-LunarLanderContinuous-v3 LunarLanderContinuous-v3 td3 $A/td3-LunarLanderContinuous-v3/model.zip
submit ppo-las-LunarLanderContinuous-v3 LunarLanderContinuous-v3 ppo $Z/ppo-las-LunarLanderContinuous-v3/model.zip
submit ddqn-las-LunarLanderContinuous-v3 LunarLanderContinuous-v3 ddqn $Z/ddqn-las-LunarLanderContinuous-v3/model.zip
submit ppo-Walker2d-v5 Walker2d-v5 ppo $Z/ppo-Walker2d-v5/model.zip $S/ppo-Walker2d-v5.npz
submit ppo-HalfCheetah-v5 HalfCheetah-v5 ppo $Z/ppo-HalfCheetah-v5/model.zip $S/ppo-HalfCheetah-v5.npz
submit ppo-BipedalWalker-v3 BipedalWalker-v3 ppo $Z/ppo-BipedalWalker-v3/model.zip $S/ppo-BipedalWalker-v3.npz
submit ddqn-BipedalWalker-v3 BipedalWalker-v3 ddqn $Z/ddqn-BipedalWalker-v3/model.zip
echo "== $(date -u +%T) done"

#!/usr/bin/env bash
# Ablation of the worst-case NAF fine-tune (README.md): train the two arms (60k steps, seed 0, as the first run),
# then evaluate each final model exactly as the first run was evaluated. Resumable: finished pieces are skipped.
# Usage: bash results/ddqn-robust-lunarlander/ablation.sh [finetune|target-only]...
set -euo pipefail
cd "$(dirname "$0")/../.."
R=results/ddqn-robust-lunarlander
ENV=LunarLanderContinuous-v3
for arm in "${@:-finetune target-only}"; do
  for a in $arm; do
    run=runs/ddqn-ablation-$a
    [ -f "$run/ddqn-$ENV-s0/model.zip" ] || .venv/bin/robust-rl train "$R/ablation-$a.yaml" --env $ENV --seed 0 \
      --timesteps 60000 --out "$run" --threads 1 --no-progress
    model=$run/ddqn-$ENV-s0/model.zip
    [ -f "$R/$a"_none.json ] || .venv/bin/robust-rl attack --agent "$model" --algo ddqn --env $ENV --attack none \
      --episodes 50 --json "$R/$a"_none.json
    for B in 1.0 1.5; do
      for att in universal las; do
        [ -f "$R/${a}_${att}_B$B.json" ] || .venv/bin/robust-rl attack --agent "$model" --algo ddqn --env $ENV \
          --threat attacks/action-l2l2-h5.yaml --attack $att --budget $B --episodes 10 --json "$R/${a}_${att}_B$B.json"
      done
    done
  done
done

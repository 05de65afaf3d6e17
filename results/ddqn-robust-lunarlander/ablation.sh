#!/usr/bin/env bash
# Ablation of the worst-case NAF fine-tune (README.md): train the two arms (60k steps, seed 0, as the first run),
# then evaluate each final model exactly as the first run was evaluated. Resumable: finished pieces are skipped.
# Usage: bash results/ddqn-robust-lunarlander/ablation.sh [finetune|target-only|target-w0.1|...]...
# SEED=N (default 0) trains with that seed; its files are then named <arm>-sN_*.json.
set -euo pipefail
cd "$(dirname "$0")/../.."
R=results/ddqn-robust-lunarlander
ENV=LunarLanderContinuous-v3
SEED=${SEED:-0}
for arm in "${@:-finetune target-only}"; do
  for a in $arm; do
    run=runs/ddqn-ablation-$a
    tag=$a
    if [ "$SEED" != 0 ]; then run=$run-s$SEED; tag=$a-s$SEED; fi
    [ -f "$run/ddqn-$ENV-s$SEED/model.zip" ] || .venv/bin/robust-rl train "$R/ablation-$a.yaml" --env $ENV \
      --seed "$SEED" --timesteps 60000 --out "$run" --threads 1 --no-progress
    model=$run/ddqn-$ENV-s$SEED/model.zip
    [ -f "$R/$tag"_none.json ] || .venv/bin/robust-rl attack --agent "$model" --algo ddqn --env $ENV --attack none \
      --episodes 50 --json "$R/$tag"_none.json
    for B in 1.0 1.5; do
      for att in universal las; do
        [ -f "$R/${tag}_${att}_B$B.json" ] || .venv/bin/robust-rl attack --agent "$model" --algo ddqn --env $ENV \
          --threat attacks/action-l2l2-h5.yaml --attack $att --budget $B --episodes 10 --json "$R/${tag}_${att}_B$B.json"
      done
    done
  done
done

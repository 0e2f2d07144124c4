#!/usr/bin/env bash
# Demo-world learning check: AKGVP-Base vs Random for one seed (argument), through the same
# `akgvp train` / `akgvp evaluate` commands; prints both test-set metric lines.
#   bash benchmarks/learning_check/run.sh 0 [RUNS_DIR]
set -euo pipefail
seed=${1:?seed}
runs=${2:-runs/learning_check}
here=$(dirname "$0")
mkdir -p "$runs"
export HF_HUB_OFFLINE=1
sed "s/^seed: 0/seed: $seed/" "$here/akgvp-base.yaml" > "$runs/akgvp-base-s$seed.yaml"
sed -e "s/^seed: 0/seed: $seed/" -e "s/name: akgvp-base/name: random/" -e "s/total_steps: 200000/total_steps: 32/" \
    "$here/akgvp-base.yaml" > "$runs/random-s$seed.yaml"
for nav in akgvp-base random; do
  akgvp train "$runs/$nav-s$seed.yaml" --run-dir "$runs/$nav-s$seed" --resume --quiet
  ckpt=best; [ "$nav" = random ] && ckpt=last
  echo "$nav seed $seed: $(akgvp evaluate --run-dir "$runs/$nav-s$seed" --checkpoint $ckpt | head -1)"
done

#!/usr/bin/env bash
# Demo-world learning check: one navigator config of this folder (default akgvp-base) vs Random
# for one seed, through the same `akgvp train` / `akgvp evaluate` commands; prints both test-set
# metric lines. ENVS (optional) replaces train.envs_per_worker (runs named CONFIG-eENVS-sSEED), for
# comparing envs per update (same env-step budget, same seeds; docs/training.md).
#   bash benchmarks/learning_check/run.sh SEED [RUNS_DIR] [CONFIG] [ENVS]    e.g. run.sh 0 runs/lc baseline
set -euo pipefail
seed=${1:?seed}
runs=${2:-runs/learning_check}
nav=${3:-akgvp-base}
envs=${4:-}
here=$(dirname "$0")
[ -f "$here/$nav.yaml" ] || { echo "run.sh: CONFIG: expected one of: $(cd "$here" && ls ./*.yaml | sed 's|./||; s|.yaml||' | tr '\n' ' '), got '$nav'" >&2; exit 2; }
[ -z "$envs" ] || [[ "$envs" =~ ^[1-9][0-9]*$ ]] || { echo "run.sh: ENVS: expected a positive integer, got '$envs'" >&2; exit 2; }
mkdir -p "$runs"
export HF_HUB_OFFLINE=1
name=$nav${envs:+-e$envs}
sed -e "s/^seed: 0/seed: $seed/" ${envs:+-e "s/envs_per_worker: [0-9]*/envs_per_worker: $envs/"} "$here/$nav.yaml" > "$runs/$name-s$seed.yaml"
sed -e "s/^seed: 0/seed: $seed/" -e "s/navigator: {name: [a-z-]*}/navigator: {name: random}/" \
    -e "s/total_steps: [0-9]*/total_steps: 32/" "$here/$nav.yaml" > "$runs/random-s$seed.yaml"
for run in "$name" random; do
  akgvp train "$runs/$run-s$seed.yaml" --run-dir "$runs/$run-s$seed" --resume --quiet
  ckpt=best; [ "$run" = random ] && ckpt=last
  echo "$run seed $seed: $(akgvp evaluate --run-dir "$runs/$run-s$seed" --checkpoint $ckpt | sed -n 1p)"
done

#!/usr/bin/env bash
# How a family's budget is chosen on validation, never on test: Table I's rows trained for STEPS env
# steps (default 100k) with a validation every 10k, seeds $SEEDS (default "0 1": the plateau rule
# is checked on at least two), on the data `dvc repro` built; prints each row's val SR at every
# validation, and writes the plateau rule's verdict per row and seed (`akgvp budget`, the rule of
# akgvp.harness.budget) to $OUT/tableI-main-budget.json and .png (default reports/demo/budget-check,
# committed: the file a budget in the specs was chosen from). Nothing here reads the test episodes'
# results. The same rule, applied to the runs of `make demo` themselves, is
# `reports/demo/tables/table<N>-<family>-budget.json`.
#   [SEEDS="0 1"] [OUT=DIR] [VAL_EVERY=10000] [TRAIN="key: value, ..."] \
#     bash benchmarks/learning_check/budget.sh [STEPS] [RUNS_DIR] [VARIANT ...]
# TRAIN adds train settings to every row's demo budget (e.g. TRAIN="lr_final: 1.0e-4": a candidate
# departure, compared on validation with the same seeds without it).
#   e.g. bash benchmarks/learning_check/budget.sh 100000 runs/budget "AKGVP (Base)" HOZ
set -euo pipefail
steps=${1:-100000}
runs=${2:-runs/budget}
shift $(( $# > 2 ? 2 : $# ))
[[ "$steps" =~ ^[1-9][0-9]*$ ]] || { echo "budget.sh: STEPS: expected a positive integer, got '$steps'" >&2; exit 2; }
variants=("$@")
[ ${#variants[@]} -gt 0 ] || variants=("AKGVP (Base)" "AKGVP (CI)" "Baseline" "HOZ" "L-sTDE" "EmbCLIP")
mkdir -p "$runs"
export HF_HUB_OFFLINE=1
cp experiments/base.yaml "$runs/base.yaml"
# every row's demo budget -> STEPS with a validation (and checkpoint) every 10k
every=${VAL_EVERY:-10000}
[[ "$every" =~ ^[1-9][0-9]*$ ]] || { echo "budget.sh: VAL_EVERY: expected a positive integer, got '$every'" >&2; exit 2; }
extra=${TRAIN:+, $TRAIN}
sed -E -e "s/total_steps: [0-9]+(, workers: 1, envs_per_worker: 16, rollout: [0-9]+, lr: [0-9.e-]+(, max_episode_steps: [0-9]+)?), val_every: [0-9]+, checkpoint_every: [0-9]+/total_steps: $steps\1, val_every: $every, checkpoint_every: $every$extra/" \
    -e "s/demo: \{train: \{total_steps: [0-9]+, val_every: [0-9]+\}\}/demo: {train: {total_steps: $steps, val_every: $every$extra}}/" \
    experiments/main.yaml > "$runs/main.yaml"
grep -q "total_steps: $steps, workers: 1, envs_per_worker: 16" "$runs/main.yaml" \
  || { echo "budget.sh: experiments/main.yaml: budget.demo.train: expected 'total_steps: N, workers: 1, envs_per_worker: 16, ...', not found" >&2; exit 2; }
args=()
for v in "${variants[@]}"; do args+=(--variant "$v"); done
read -ra seeds <<< "${SEEDS:-0 1}"
akgvp run "$runs/main.yaml" --profile demo --seeds "${seeds[@]}" "${args[@]}" --jobs 2 --tracking-uri "sqlite:///$runs/mlflow.db" \
    --runs-root "$runs/runs" --no-progress
akgvp budget "$runs/main.yaml" --profile demo --seeds "${seeds[@]}" "${args[@]}" --tracking-uri "sqlite:///$runs/mlflow.db" \
    --out "${OUT:-reports/demo/budget-check}"
python - "$runs/runs/main" <<'PY'
import json, sys
from pathlib import Path
for curves in sorted(Path(sys.argv[1]).glob("*/*/curves.json")):
    c = json.loads(curves.read_text())
    print(f"{curves.parent.parent.name:>16} {curves.parent.name:>8}  val SR " + "  ".join(f"{int(x['steps']) // 1000}k {x['val_SR']:.3f}" for x in c))
PY

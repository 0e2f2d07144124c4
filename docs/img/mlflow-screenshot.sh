#!/bin/bash
# How docs/img/mlflow-training-runs.png was made: the MLflow 3.18 UI over a tiny run's database,
# in Debian's headless chromium driven over the DevTools protocol (docs/img/mlflow_cdp.py).
#   the database:  akgvp run experiments/main.yaml --profile tiny --seeds 0 1 --variant Random \
#                      --variant Baseline --variant "AKGVP (CI)" --tracking-uri sqlite:///$PWD/mlflow.db
#   this script:   docs/img/mlflow-screenshot.sh mlflow.db docs/img/mlflow-training-runs.png
# The UI's GenAI / Model-training switch (MLflow >= 3.5) wins over the experiment's
# mlflow.experimentKind tag, so the URL names the training view (?workflowType=machine_learning);
# the shared view of akgvp's experiments (tracking.py) picks the metric columns.
set -euo pipefail
db=$(realpath "$1"); out=$2; port=${PORT:-5917}; here=$(dirname "$0")
MLFLOW_SERVER_ENABLE_JOB_EXECUTION=false mlflow server --backend-store-uri "sqlite:///$db" \
    --host 127.0.0.1 --port "$port" --workers 1 > /tmp/mlflow-screenshot-server.log 2>&1 &
server=$!
chromium --headless=new --no-sandbox --disable-gpu --hide-scrollbars --remote-debugging-address=127.0.0.1 \
    --remote-debugging-port=9222 --user-data-dir="$(mktemp -d)" about:blank > /tmp/mlflow-screenshot-chrome.log 2>&1 &
chrome=$!
trap 'kill $server $chrome' EXIT
for _ in $(seq 90); do curl -sf "http://127.0.0.1:$port/health" > /dev/null && break; sleep 1; done
exp=$(curl -sf "http://127.0.0.1:$port/api/2.0/mlflow/experiments/get-by-name?experiment_name=akgvp-main" \
      | python3 -c 'import json,sys; print(json.load(sys.stdin)["experiment"]["experiment_id"])')
# the URL akgvp run prints: the training view, and akgvp's shared view (SR / SPL / DTS and the
# parents' mean / std as columns; ⊞ expands a parent into its seeds)
url=$(python -c "from akgvp.harness.tracking import ui_url; print(ui_url('$exp', 'http://127.0.0.1:$port'))")
CDP_SIZE=2400x1000 python "$here/mlflow_cdp.py" "$url" "$out" \
    "[...document.querySelectorAll('label,button,span')].find(e => e.textContent.trim() === 'Expand rows').click() || 'expanded'" \
    "[...document.querySelectorAll('button')].filter(b => /close/i.test(b.getAttribute('aria-label') || '')).forEach(b => b.click()) || 'closed'"

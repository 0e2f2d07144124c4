#!/bin/bash
# How docs/img/mlflow-training-runs.png was made: the MLflow 3.18 UI over a tiny run's database,
# in Debian's headless chromium driven over the DevTools protocol (docs/img/mlflow_cdp.py).
#   the database:  akgvp run experiments/main.yaml --profile tiny --seeds 0 1 --variant Random \
#                      --variant Baseline --variant "AKGVP (CI)" --tracking-uri sqlite:///$PWD/mlflow.db
#   this script:   docs/img/mlflow-screenshot.sh mlflow.db docs/img/mlflow-training-runs.png
# The UI's GenAI / Model-training switch (MLflow >= 3.5) wins over the experiment's
# mlflow.experimentKind tag, so the URL names the training view (?workflowType=machine_learning);
# the runs table shows no metric columns until chosen, so the steps pick SR / SPL in "Columns".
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
pick='(names => { const pop = document.querySelector("[data-radix-popper-content-wrapper]"); const out = [];
  for (const n of names) { const el = [...pop.querySelectorAll("*")].filter(e => e.children.length === 0 && e.textContent.trim() === n)[0];
    if (el) { (el.closest("[role=menuitemcheckbox],[role=option],[role=treeitem],label,li") || el).click(); out.push(n); } }
  return out; })(["test_SR","test_SPL","test_SR_mean","test_SR_std","test_SPL_mean","test_SPL_std"])'
python "$here/mlflow_cdp.py" "http://127.0.0.1:$port/#/experiments/$exp/runs?workflowType=machine_learning" "$out" \
    "[...document.querySelectorAll('button')].find(b => b.textContent.trim() === 'Columns').click() || 'clicked'" \
    "$pick" \
    "document.dispatchEvent(new KeyboardEvent('keydown', {key: 'Escape', bubbles: true})) || 'esc'" \
    "[...document.querySelectorAll('button')].find(b => b.getAttribute('aria-label') === 'Close').click() || 'closed'"

#!/bin/bash
# How docs/img/dvc-plots-offline.png and docs/img/rerun-web-histogram.png were made, from the tiny
# smoke pipeline's output (`dvc exp run -S profile=tiny`): they show the wiring, not results.
#   docs/img/screenshots.sh RUN.rrd     (from the repository's folder, after the tiny pipeline)
# 1. `dvc plots show` with the offline template (tools/plots_offline.py), opened from file:// in a
#    chromium that has no network (--disable-background-networking, and this machine reaches none).
# 2. The Rerun web viewer on 127.0.0.1 over one run's recording of Figure 3's episodes.
# The MLflow screenshot: docs/img/mlflow-screenshot.sh. Servers bind to 127.0.0.1 and are stopped by PID.
set -euo pipefail
rrd=$(realpath "$1"); here=$(dirname "$0"); out=$(mktemp -d)
dvc plots show -o "$out/plots" > /dev/null
chromium --headless=new --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking \
    --disable-component-update --disable-sync --hide-scrollbars --user-data-dir="$(mktemp -d)" --window-size=1400,2300 \
    --virtual-time-budget=15000 --screenshot="$here/dvc-plots-offline.png" "file://$out/plots/index.html" 2> /dev/null
rerun --web-viewer --bind 127.0.0.1 --web-viewer-port 9093 --port 9879 "$rrd" > /tmp/rerun-screenshot.log 2>&1 &
viewer=$!
chromium --headless=new --no-sandbox --disable-quic --no-first-run --disable-background-networking --disable-component-update \
    --disable-sync --enable-unsafe-swiftshader --use-angle=swiftshader --hide-scrollbars --remote-debugging-address=127.0.0.1 \
    --remote-debugging-port=9222 --user-data-dir="$(mktemp -d)" about:blank > /tmp/rerun-screenshot-chrome.log 2>&1 &
chrome=$!
trap 'kill $viewer $chrome; pkill -P $viewer 2>/dev/null || true' EXIT
sleep 3
CDP_WAIT=100 CDP_SIZE=1800x1100 python "$here/mlflow_cdp.py" \
    "http://127.0.0.1:9093/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9879%2Fproxy" "$here/rerun-web-histogram.png"

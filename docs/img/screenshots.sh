#!/bin/bash
# How docs/img/dvc-plots-offline.png and docs/img/rerun-web-histogram.png were made, from the tiny
# smoke pipeline's output (`dvc exp run -S profile=tiny`): they show the wiring, not results.
#   docs/img/screenshots.sh RUN.rrd     (from the repository's folder, after the tiny pipeline)
# 1. `dvc plots show` with the offline template (tools/plots_offline.py), opened from file:// in a
#    chromium that has no network (--disable-background-networking, and this machine reaches none).
# 2. The Rerun web viewer on 127.0.0.1 over one run's recording of Figure 3's episodes, which opens
#    on the step timeline at each episode's end (the trajectory and its action histogram).
# The MLflow screenshot: docs/img/mlflow-screenshot.sh. Servers bind to 127.0.0.1 and are stopped by PID.
set -euo pipefail
rrd=$(realpath "$1"); here=$(dirname "$0"); out=$(mktemp -d)
dvc plots show -o "$out/plots" > /dev/null
chromium --headless=new --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking \
    --disable-component-update --disable-sync --hide-scrollbars --user-data-dir="$(mktemp -d)" --window-size=1400,2300 \
    --virtual-time-budget=15000 --screenshot="$here/dvc-plots-offline.png" "file://$out/plots/index.html" 2> /dev/null
# The recording is served over HTTP (with a CORS header: the viewer's page is another origin) and
# opened by the viewer's ?url= like any .rrd link: a file loads whole, where a stream through the
# viewer's gRPC proxy (`rerun --web-viewer RUN.rrd`) had shown its first rows only when captured.
python -c "
import functools, http.server as h
class H(h.SimpleHTTPRequestHandler):
    def end_headers(self):
        self.send_header('Access-Control-Allow-Origin', '*'); super().end_headers()
h.ThreadingHTTPServer(('127.0.0.1', 8765), functools.partial(H, directory='$(dirname "$rrd")')).serve_forever()" \
    > /tmp/rerun-screenshot-http.log 2>&1 &
files=$!
rerun --web-viewer --bind 127.0.0.1 --web-viewer-port 9093 --port 9879 > /tmp/rerun-screenshot.log 2>&1 &
viewer=$!
chromium --headless=new --no-sandbox --disable-quic --no-first-run --disable-background-networking --disable-component-update \
    --disable-sync --enable-unsafe-swiftshader --use-angle=swiftshader --hide-scrollbars --remote-debugging-address=127.0.0.1 \
    --remote-debugging-port=9222 --user-data-dir="$(mktemp -d)" about:blank > /tmp/rerun-screenshot-chrome.log 2>&1 &
chrome=$!
trap 'pkill -P $viewer 2>/dev/null; kill $files $viewer $chrome' EXIT  # the viewer's own child first: once its parent is gone it has none
sleep 3
link=$(python -c "import sys, urllib.parse as u; print(u.quote('http://127.0.0.1:8765/' + sys.argv[1], safe=''))" "$(basename "$rrd")")
CDP_WAIT=60 CDP_SIZE=1800x1100 python "$here/mlflow_cdp.py" "http://127.0.0.1:9093/?url=$link" "$here/rerun-web-histogram.png"

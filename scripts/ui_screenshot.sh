#!/usr/bin/env bash
# Look at a tracking store the way a researcher does: start `mlflow server` on 127.0.0.1
# on a free port, open the experiment's runs table and the compare view of two runs in
# headless Chromium, save both screenshots, stop the server by its PID.
#
#   scripts/ui_screenshot.sh [STORE_URI] [OUT_DIR] [RUN_ID RUN_ID]
#
# STORE_URI defaults to $MLFLOW_TRACKING_URI or sqlite:///results/mlflow.db; OUT_DIR to
# docs/; without run ids the newest finished `ours` and `regression` runs are compared.
# Needs Debian's chromium (apt-get install -y chromium). Not a CI test.
set -euo pipefail
cd "$(dirname "$0")/.."
STORE="${1:-${MLFLOW_TRACKING_URI:-sqlite:///$PWD/results/mlflow.db}}"
OUT="${2:-docs}"
RUN_A="${3:-}"; RUN_B="${4:-}"
PY=.venv/bin/python
CHROMIUM="$(command -v chromium || command -v chromium-browser || true)"
[ -n "$CHROMIUM" ] || { echo "ui_screenshot: needs chromium (apt-get install -y chromium)"; exit 2; }
mkdir -p "$OUT"
PORT="$($PY -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
ARTIFACTS="$(mktemp -d)"; PROFILE="$(mktemp -d)"
MLFLOW_SERVER_ENABLE_JOB_EXECUTION=false .venv/bin/mlflow server --backend-store-uri "$STORE" \
  --artifacts-destination "$ARTIFACTS" --host 127.0.0.1 --port "$PORT" --workers 1 \
  >"$OUT/.mlflow-server.log" 2>&1 &
SERVER=$!
trap 'kill "$SERVER" 2>/dev/null; wait "$SERVER" 2>/dev/null; rm -rf "$PROFILE" "$ARTIFACTS" "$OUT/.mlflow-server.log"' EXIT
BASE="http://127.0.0.1:$PORT"
for _ in $(seq 120); do
  $PY -c "import urllib.request; urllib.request.urlopen('$BASE/health', timeout=2)" 2>/dev/null && break
  sleep 0.5
done
# The experiment and, unless given, the two runs to compare (over the REST API).
read -r EXPERIMENT RUN_A RUN_B < <($PY - "$BASE" "$RUN_A" "$RUN_B" <<'PY'
import json, sys, urllib.request
base, run_a, run_b = sys.argv[1:4]
def call(path, body=None):
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(base + path, data, {"Content-Type": "application/json"})
    return json.loads(urllib.request.urlopen(request, timeout=20).read())
experiment = call("/api/2.0/mlflow/experiments/get-by-name?experiment_name=viewbench")
experiment_id = experiment["experiment"]["experiment_id"]
def newest(method):
    runs = call("/api/2.0/mlflow/runs/search", {
        "experiment_ids": [experiment_id], "max_results": 1, "order_by": ["start_time DESC"],
        "filter": f"tags.method = '{method}' and attributes.status = 'FINISHED'"})["runs"]
    return runs[0]["info"]["run_id"]
print(experiment_id, run_a or newest("ours"), run_b or newest("regression"))
PY
)
shoot() {  # URL FILE [WIDTH,HEIGHT]
  "$CHROMIUM" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
    --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$PROFILE" --window-size="${3:-1600,1000}" --virtual-time-budget=20000 \
    --hide-scrollbars --screenshot="$2" "$1" >/dev/null 2>&1
  echo "$2"
}
# MLflow 3 remembers a GenAI/model-training switch per browser (new profiles start on
# GenAI); workflowType picks model training whatever the profile remembers.
shoot "$BASE/#/experiments/$EXPERIMENT/runs?workflowType=machine_learning" \
  "$OUT/mlflow_experiment.png"
COMPARE="$BASE/#/compare-runs?runs=%5B%22$RUN_A%22,%22$RUN_B%22%5D&experiments=%5B%22$EXPERIMENT%22%5D&workflowType=machine_learning"
shoot "$COMPARE" "$OUT/mlflow_compare.png" 1600,2400

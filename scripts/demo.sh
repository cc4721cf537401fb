#!/usr/bin/env bash
# make demo: the baselines table, then the paper's online experiment end to end on the embedded
# default (the daemon is its own zenoh router): train the GNN obstacle policy with PPO, evaluate
# it against every controller on 10, 14 and 18 obstacles, write demo/REPORT.md with the figures.
# DEMO_BUDGET scales the training frames (1 = about 10 minutes on 2 idle cores); DEMO_ENDPOINT moves
# the daemon off the default tcp/127.0.0.1:7447. Exits non-zero when any step fails.
set -euo pipefail
cd "$(dirname "$0")/.."

BIN=target/release/envopt
PY=.venv/bin/python
BUDGET=${DEMO_BUDGET:-1}
ENDPOINT=${DEMO_ENDPOINT:-tcp/127.0.0.1:7447}
TRIALS=${DEMO_TRIALS:-20}
OUT=demo/out
# Frames (decisions per world, TorchRL's unit) at DEMO_BUDGET=1.
BASE_FRAMES=${DEMO_BASE_FRAMES:-400000}
FRAMES=$("$PY" -c "import sys; b = float(sys.argv[1]); assert b > 0, 'DEMO_BUDGET must be positive'; print(max(int($BASE_FRAMES * b), 1))" "$BUDGET")

echo "== envopt demo: baselines (20 episodes per scenario and controller)"
"$BIN" compare --episodes 20
"$BIN" check --scenario offline_grid
"$BIN" check --scenario online_continuous

echo "== daemon on $ENDPOINT (with the CPU kernels of training, pinned unless ENVOPT_CPU=native: its libm too)"
# The settings first, so that the daemon starts at once and the check below sees a failed bind.
PINNED_ENV=$("$PY" -m envopt.cpu)
(eval "$PINNED_ENV"; exec "$BIN" serve --listen "$ENDPOINT" --no-state) &
DAEMON=$!
stop_daemon() {
    if kill -0 "$DAEMON" 2>/dev/null; then
        kill -TERM "$DAEMON"
        wait "$DAEMON" || true
    fi
}
trap stop_daemon EXIT
sleep 0.5
if ! kill -0 "$DAEMON" 2>/dev/null; then
    echo "demo: the daemon did not start on $ENDPOINT (is the port in use? set DEMO_ENDPOINT)" >&2
    exit 1
fi

rm -rf "$OUT"
mkdir -p "$OUT"
TRAIN=(-m envopt.train --scenario online --obstacles 10 --frames "$FRAMES" --out "$OUT/online" --endpoint "$ENDPOINT")
echo "== training: python ${TRAIN[*]}"
"$PY" "${TRAIN[@]}"

EVAL=(-m envopt.evaluate --checkpoint "$OUT/online/checkpoint.pt" --obstacles 10,14,18 --trials "$TRIALS" --out "$OUT/eval" --endpoint "$ENDPOINT")
echo "== evaluation: python ${EVAL[*]}"
"$PY" "${EVAL[@]}"

"$PY" -m envopt.report --run "$OUT/online" --eval "$OUT/eval" --out demo/REPORT.md --figures demo/figures --command "make demo DEMO_BUDGET=$BUDGET"
stop_daemon
trap - EXIT
echo "== done: demo/REPORT.md"

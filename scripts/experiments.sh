#!/usr/bin/env bash
# The README's learning results: the online GNN (plain and energy-saving) and the offline CNN
# designer, each trained on 10 obstacles, evaluated on 10..18 with 20 trials per count.
#   make experiments [EXP_BUDGET=1] [EXP_OUT=runs]
# A run folder that already holds a checkpoint is resumed up to the budget (so the demo's
# checkpoint can be reused by copying demo/out/online to $OUT/online). About 30 min at budget 1.
set -euo pipefail
cd "$(dirname "$0")/.."

BIN=target/release/envopt
PY=.venv/bin/python
BUDGET=${EXP_BUDGET:-1}
OUT=${EXP_OUT:-runs}
ONLINE_FRAMES=$("$PY" -c "import sys; print(int(160000 * float(sys.argv[1])))" "$BUDGET")
OFFLINE_FRAMES=$("$PY" -c "import sys; print(int(300000 * float(sys.argv[1])))" "$BUDGET")
ENDPOINT=$("$PY" -c "from envopt.daemon import free_endpoint; print(free_endpoint())")

"$BIN" serve --listen "$ENDPOINT" --no-state &
DAEMON=$!
trap 'kill -TERM $DAEMON 2>/dev/null; wait $DAEMON || true' EXIT
sleep 0.5

train() {  # folder frames flags...
    local dir=$1 frames=$2
    shift 2
    if [ -f "$dir/checkpoint.pt" ]; then
        "$PY" -m envopt.train --resume "$dir/checkpoint.pt" --frames "$frames" --endpoint "$ENDPOINT" --no-progress
    else
        "$PY" -m envopt.train --frames "$frames" --out "$dir" --endpoint "$ENDPOINT" --no-progress "$@"
    fi
}

train "$OUT/online" "$ONLINE_FRAMES" --scenario online --obstacles 10
train "$OUT/energy" "$ONLINE_FRAMES" --scenario online --obstacles 10 --energy-saving
# Offline: one decision per design turn (no action repeat), a sparse reward at the end of a
# 20-turn episode (γ = 0.99, unscaled), β = 0.1 and an entropy bonus: with β = 0.5 the
# stopped-move penalty swamps the team reward and the designer learns to stay put.
train "$OUT/offline" "$OFFLINE_FRAMES" --scenario offline --obstacles 10 --action-repeat 1 --gamma 0.99 --lmbda 0.95 --reward-scale 1 --minibatch 400 --beta 0.1 --entropy-coef 0.01

"$PY" -m envopt.evaluate --checkpoint "$OUT/online/checkpoint.pt" --energy-checkpoint "$OUT/energy/checkpoint.pt" \
    --obstacles 10-18 --trials 20 --out "$OUT/eval_online" --endpoint "$ENDPOINT"
"$PY" -m envopt.evaluate --checkpoint "$OUT/offline/checkpoint.pt" --obstacles 10-18 --trials 20 \
    --out "$OUT/eval_offline" --endpoint "$ENDPOINT"
echo "== results: $OUT/eval_online/results.md, $OUT/eval_offline/results.md"

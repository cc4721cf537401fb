#!/usr/bin/env bash
# The online levers (docs/learning_levers.md, "Online levers against both heuristics"): each
# lever trained on seed 0 for 400 000 frames, two runs at a time with one torch thread each, each
# evaluated on the 50 validation trials (seeds 1000000..1000049) at 10, 14 and 18 obstacles
# against every online baseline; nothing here touches the test trials. The runs' metrics.csv go
# to docs/online_levers/ (the curves: scripts/plot_levers.py online).
#   scripts/online_levers.sh [LEVERS_OUT=runs/levers] [LEVERS_ONLY="mix mix_k2"]
set -euo pipefail
cd "$(dirname "$0")/.."

BIN=${ENVOPT_BIN:-target/release/envopt}
PY=${PY:-.venv/bin/python}
OUT=${LEVERS_OUT:-runs/levers}
FRAMES=${LEVERS_FRAMES:-400000}
ONLY=${LEVERS_ONLY:-}
mkdir -p "$OUT" docs/online_levers
ENDPOINT=$("$PY" -c "from envopt.daemon import free_endpoint; print(free_endpoint())")

"$BIN" serve --listen "$ENDPOINT" --no-state &
DAEMON=$!
trap 'kill -TERM $DAEMON 2>/dev/null; wait $DAEMON || true' EXIT
sleep 0.5

# name, then the flags on top of the defaults (make demo's settings)
LEVERS=(
    "base|--obstacles 10"
    "sp03|--obstacles 10 --energy-saving --speed-penalty 0.03"
    "mix|--obstacle-mix 10,14,18"
    "mix_sp03|--obstacle-mix 10,14,18 --energy-saving --speed-penalty 0.03"
    "mix_k2|--obstacle-mix 10,14,18 --layers 2"
    "mix_hold3|--obstacle-mix 10,14,18 --action-repeat 3"
    "mix_hold10|--obstacle-mix 10,14,18 --action-repeat 10"  # not run yet (24 December: stopped for time)
)

lever() {  # name flags
    local name=$1 flags=$2 dir="$OUT/$1"
    if [ ! -f "$dir/checkpoint.pt" ]; then
        # shellcheck disable=SC2086
        "$PY" -m envopt.train --frames "$FRAMES" --seed 0 --out "$dir" --endpoint "$ENDPOINT" --no-progress $flags \
            > "$OUT/$name.log" 2>&1
    fi
    "$PY" -m envopt.evaluate --checkpoint "$dir/checkpoint.pt" --obstacles 10,14,18 --trials 50 --split validation \
        --out "$OUT/eval_$name" --endpoint "$ENDPOINT" --no-figures >> "$OUT/$name.log" 2>&1
    cp "$dir/metrics.csv" "docs/online_levers/$name.csv"
    echo "== $name: $OUT/eval_$name"
}

# Two at a time: a new lever starts as soon as either running one ends (wait -n), so no core
# idles behind a longer run started earlier.
RUNNING=0
FAILED=0
for entry in "${LEVERS[@]}"; do
    name=${entry%%|*}
    flags=${entry#*|}
    if [ -n "$ONLY" ] && [[ " $ONLY " != *" $name "* ]]; then
        continue
    fi
    if [ "$RUNNING" -ge 2 ]; then
        wait -n || FAILED=1
        RUNNING=$((RUNNING - 1))
    fi
    lever "$name" "$flags" &
    RUNNING=$((RUNNING + 1))
done
while [ "$RUNNING" -gt 0 ]; do
    wait -n || FAILED=1
    RUNNING=$((RUNNING - 1))
done
if [ "$FAILED" != 0 ]; then
    echo "online_levers: a lever failed; its log is $OUT/<name>.log" >&2
    exit 1
fi

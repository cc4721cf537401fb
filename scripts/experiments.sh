#!/usr/bin/env bash
# The README's learning results:
#   - the online GNN for seeds 0, 1 and 2 with the defaults (make demo's settings): each trained
#     to 400 000 frames (the demo's budget) and evaluated at 10, 14 and 18 obstacles, then resumed
#     to 1 200 000 frames (about 21 minutes on an idle 2-core machine, within the 30-minute
#     budget) and evaluated on 10..18 with 50 trials per count against every baseline, then
#     aggregated over the seeds (docs/results_online.md, each seed's table in
#     docs/results_online/; the 400 000-frame ones in docs/results_online_400k.md);
#   - the energy-saving sweep of the speed-penalty weight (0, 0.03, 0.1, 0.3, 1) for seeds 0, 1
#     and 2, evaluated on the validation trials (docs/energy/validation/: the weight is chosen
#     there) and on the test trials at 10, 14 and 18 (docs/energy/: the trade-off of travel
#     against SPL and PCTSpeed over the seeds);
#   - the offline CNN designer and the paper-faithful designer with straight guidance for seeds
#     0, 1 and 2, 400 000 frames each, evaluated on the test trials on 10..18, 50 per count,
#     against every offline baseline (heuristic_corridor among them), the designer also under A*
#     (docs/results_offline.md, docs/results_offline_astar.md, docs/results_offline_paper.md).
#   make experiments [EXP_BUDGET=1] [EXP_OUT=runs] [EXP_SEEDS="0 1 2"] [EXP_TRIALS=50]
#                    [EXP_PARTS="online energy offline offline_paper"] [EXP_PARALLEL=0]
# EXP_PARTS picks the parts to run (each writes its own docs files). EXP_PARALLEL=1 trains the
# seeds of an offline part at once, one process each (the offline trainings use one thread), and
# evaluates them after; the default trains them one after the other.
# A run folder that already holds a checkpoint is resumed up to the budget (so the demo's
# checkpoint is seed 0's 400 000 frames: cp -r demo/out/online runs/online_s0). About 6 hours at
# budget 1 on 2 cores with the pinned CPU kernels: 3 × ~30 min online, 15 × ~5 min energy sweep,
# 6 offline trainings (three at a time took 80 minutes each; not timed alone), the evaluations.
set -euo pipefail
cd "$(dirname "$0")/.."

BIN=target/release/envopt
PY=.venv/bin/python
BUDGET=${EXP_BUDGET:-1}
OUT=${EXP_OUT:-runs}
SEEDS=${EXP_SEEDS:-0 1 2}
TRIALS=${EXP_TRIALS:-50}
PARTS=" ${EXP_PARTS:-online energy offline offline_paper} "
PARALLEL=${EXP_PARALLEL:-0}
part() { [[ $PARTS == *" $1 "* ]]; }
DEMO_FRAMES=$("$PY" -c "import sys; print(int(400000 * float(sys.argv[1])))" "$BUDGET")
ONLINE_FRAMES=$("$PY" -c "import sys; print(int(1200000 * float(sys.argv[1])))" "$BUDGET")
ENERGY_FRAMES=$("$PY" -c "import sys; print(int(160000 * float(sys.argv[1])))" "$BUDGET")
OFFLINE_FRAMES=$("$PY" -c "import sys; print(int(400000 * float(sys.argv[1])))" "$BUDGET")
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

train_seeds() {  # folder-prefix frames flags...: train "<prefix><seed>" for every seed (--seed added), at once if EXP_PARALLEL=1
    local prefix=$1 frames=$2 pids=() failed=0
    shift 2
    for s in $SEEDS; do
        if [ "$PARALLEL" = 1 ]; then
            train "$prefix$s" "$frames" "$@" --seed "$s" &
            pids+=($!)
        else
            train "$prefix$s" "$frames" "$@" --seed "$s"
        fi
    done
    for pid in "${pids[@]}"; do wait "$pid" || failed=1; done
    [ "$failed" = 0 ] || { echo "experiments: a training of $prefix* failed" >&2; return 1; }
}

if part online; then
EVALS=()
EVALS_DEMO=()
for s in $SEEDS; do
    train "$OUT/online_s$s" "$DEMO_FRAMES" --scenario online --obstacles 10 --seed "$s"
    if [ ! -f "$OUT/online_s${s}_400k/checkpoint.pt" ]; then
        mkdir -p "$OUT/online_s${s}_400k"
        cp "$OUT/online_s$s/checkpoint.pt" "$OUT/online_s$s/metrics.csv" "$OUT/online_s$s/config.json" "$OUT/online_s${s}_400k/"
    fi
    "$PY" -m envopt.evaluate --checkpoint "$OUT/online_s${s}_400k/checkpoint.pt" --obstacles 10,14,18 --trials "$TRIALS" --split test \
        --out "$OUT/eval_online_s${s}_400k" --endpoint "$ENDPOINT" --no-figures
    EVALS_DEMO+=("$OUT/eval_online_s${s}_400k")
    train "$OUT/online_s$s" "$ONLINE_FRAMES"
    "$PY" -m envopt.evaluate --checkpoint "$OUT/online_s$s/checkpoint.pt" --obstacles 10-18 --trials "$TRIALS" --split test \
        --out "$OUT/eval_online_s$s" --endpoint "$ENDPOINT" --no-figures
    EVALS+=("$OUT/eval_online_s$s")
done
"$PY" -m envopt.seeds "${EVALS[@]}" --out docs/results_online.md --copy-to docs/results_online \
    --title "Online results over training seeds ($ONLINE_FRAMES frames each)" --command "make experiments EXP_BUDGET=$BUDGET"
"$PY" -m envopt.seeds "${EVALS_DEMO[@]}" --out docs/results_online_400k.md --copy-to docs/results_online_400k \
    --title "Online results over training seeds ($DEMO_FRAMES frames each, the demo's budget)" --command "make experiments EXP_BUDGET=$BUDGET"
fi

if part energy; then
# Energy saving (paper Fig. 4b): SPL against travel as the speed penalty's weight grows. Trained
# once; evaluated on the validation trials (where the shipped weight is chosen: at 14 obstacles
# the best trade-off within 0.02 on both metrics, else the smallest weight that halves the
# travel; docs/energy/validation/) and on the test trials (reported; docs/energy/).
ENERGY_ARGS=(--weights 0,0.03,0.1,0.3,1 --seeds "${SEEDS// /,}" --frames "$ENERGY_FRAMES" --obstacles 10,14,18 --trials "$TRIALS" --endpoint "$ENDPOINT")
"$PY" -m envopt.energy "${ENERGY_ARGS[@]}" --train-only --out "$OUT/energy"
mkdir -p "$OUT/energy_val" docs/energy/validation
[ -e "$OUT/energy_val/runs" ] || ln -s ../energy/runs "$OUT/energy_val/runs"
"$PY" -m envopt.energy "${ENERGY_ARGS[@]}" --split validation --out "$OUT/energy_val"
"$PY" -m envopt.energy "${ENERGY_ARGS[@]}" --split test --out "$OUT/energy"
cp "$OUT/energy/energy.md" "$OUT/energy/energy.json" docs/energy/
cp "$OUT/energy_val/energy.md" docs/energy/validation/
[ -f "$OUT/energy/energy.png" ] && cp "$OUT/energy/energy.png" docs/energy/
[ -f "$OUT/energy_val/energy.png" ] && cp "$OUT/energy_val/energy.png" docs/energy/validation/
fi

if part offline; then
# Offline (issue 25 items 1 and 4): the designer with the defaults of
# envopt.learn.config.OFFLINE_DEFAULTS (the corridor plane, the shaping reward, gamma 0.01;
# docs/learning_levers.md, "Offline"), seeds 0..2, 400 000 frames each (70-80 minutes each on
# this machine with the pinned kernels, three at a time; not timed alone), trained under straight
# guidance (in which the unmodified layout deadlocks; README, "Scenarios"). Each is evaluated on
# the test trials against every offline baseline, heuristic_corridor among them, under straight
# guidance and under A*.
train_seeds "$OUT/offline_s" "$OFFLINE_FRAMES" --scenario offline --obstacles 10 --guidance straight
EVALS_OFF=()
EVALS_OFF_ASTAR=()
for s in $SEEDS; do
    for g in straight astar; do
        "$PY" -m envopt.evaluate --checkpoint "$OUT/offline_s$s/checkpoint.pt" --obstacles 10-18 --trials "$TRIALS" --split test \
            --guidance "$g" --out "$OUT/eval_offline_s${s}_$g" --endpoint "$ENDPOINT" --no-figures
    done
    EVALS_OFF+=("$OUT/eval_offline_s${s}_straight")
    EVALS_OFF_ASTAR+=("$OUT/eval_offline_s${s}_astar")
done
"$PY" -m envopt.seeds "${EVALS_OFF[@]}" --out docs/results_offline.md --copy-to docs/results_offline \
    --title "Offline results over training seeds ($OFFLINE_FRAMES frames each; straight guidance; test trials)" --command "make experiments EXP_BUDGET=$BUDGET"
"$PY" -m envopt.seeds "${EVALS_OFF_ASTAR[@]}" --out docs/results_offline_astar.md --copy-to docs/results_offline_astar \
    --title "Offline results over training seeds ($OFFLINE_FRAMES frames each, trained under straight guidance, evaluated under A*; test trials)" --command "make experiments EXP_BUDGET=$BUDGET"
"$PY" -m envopt.evaluate --checkpoint "$OUT/offline_s0/checkpoint.pt" --obstacles 10-18 --trials "$TRIALS" --split test \
    --guidance straight --out "$OUT/eval_offline_s0_figures" --endpoint "$ENDPOINT"
cp "$OUT/eval_offline_s0_figures/fig_metrics_offline.png" docs/figures/fig_metrics_offline.png
fi

if part offline_paper; then
# The paper-faithful designer (--no-corridor-plane --shaping 0: the paper's observation and
# reward, every other setting the offline part's), the same seeds and budget, evaluated the same
# way under straight guidance (docs/results_offline_paper.md).
train_seeds "$OUT/offline_paper_s" "$OFFLINE_FRAMES" --scenario offline --obstacles 10 --guidance straight --no-corridor-plane --shaping 0
EVALS_OFF_PAPER=()
for s in $SEEDS; do
    "$PY" -m envopt.evaluate --checkpoint "$OUT/offline_paper_s$s/checkpoint.pt" --obstacles 10-18 --trials "$TRIALS" --split test \
        --guidance straight --out "$OUT/eval_offline_paper_s$s" --endpoint "$ENDPOINT" --no-figures
    EVALS_OFF_PAPER+=("$OUT/eval_offline_paper_s$s")
done
"$PY" -m envopt.seeds "${EVALS_OFF_PAPER[@]}" --out docs/results_offline_paper.md --copy-to docs/results_offline_paper \
    --title "The paper-faithful offline designer over training seeds ($OFFLINE_FRAMES frames each; straight guidance; test trials)" --command "make experiments EXP_BUDGET=$BUDGET"
fi
echo "== results: docs/results_online.md, docs/energy/energy.md, docs/results_offline.md"

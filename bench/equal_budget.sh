#!/usr/bin/env bash
# Equal-CPU-budget comparison of the models on thermal-nl data (docs/results.md, "Models at an
# equal CPU budget"): every model trains for the same minutes on one CPU thread, then
# `smnet eval --compare` makes the paper-style table and the R2-against-minutes curves.
#
#   bench/equal_budget.sh                 # BUDGET=25 min, two lanes of one thread each
#   BUDGET=5 TRIALS=600 bench/equal_budget.sh      # a quick look
#
# Phase 1: anchored, smnet-s, pointnet2, kpconv, pointnet (N=2048 clouds) and mlp (fixed node
# order), each with --time-budget BUDGET, test scored every EVAL_EVERY minutes of training.
# Then smnet-s is resumed to EXTEND minutes (its paper schedule is a constant rate, so the
# resumed curve is the one a longer run draws) to show where its curve goes with more time; the
# report scores every model at its last evaluation within BUDGET.
# Structure caches are built before the clock starts (once per model; not part of the budget).
# Logs: $W/logs/MODEL.log (one line per evaluation); runs: $W/runs/MODEL/budget.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
W=${WORK:-bench_out/equal_budget}
BUDGET=${BUDGET:-25}
EXTEND=${EXTEND:-$((2 * BUDGET))}
EVAL_EVERY=${EVAL_EVERY:-2.5}
TRIALS=${TRIALS:-5200}
TEST=${TEST:-200}
POINTS=${POINTS:-2048}
mkdir -p "$W/logs"

[ -f "$W/raw.h5" ] || smnet simulate thermal-nl -n "$TRIALS" --seed 1 --jobs 2 -o "$W/raw.h5"
[ -f "$W/train.h5" ] || smnet preprocess "$W/raw.h5" -o "$W/train.h5" --points "$POINTS" \
    --test "$TEST" --seed 0 --jobs 2
[ -f "$W/train_fixed.h5" ] || smnet preprocess "$W/raw.h5" -o "$W/train_fixed.h5" \
    --fixed-order --points "$POINTS" --test "$TEST" --seed 0 --jobs 2

run() {  # run MODEL DATA [OPTION...]: one budgeted training, resumable
    local m=$1 data=$2 dir="$W/runs/$1/budget"
    shift 2
    if [ -f "$dir/summary.json" ]; then return; fi
    if [ -f "$dir/last.pt" ]; then
        smnet train --resume "$dir" --threads 1 2>> "$W/logs/$m.log"
    else
        # --epochs far beyond the budget: the clock, not the epoch count, ends every run
        smnet train "$data" --model "$m" --epochs 1000 --time-budget "$BUDGET" \
            --eval-every "$EVAL_EVERY" --threads 1 --jobs 1 --seed 0 \
            --project "$W/runs" --name budget "$@" 2> "$W/logs/$m.log"
    fi
    echo "$(date +%T) done $m" >&2
}

extend() {  # phase 2: the same smnet-s run resumed to EXTEND minutes
    local dir="$W/runs/smnet-s/budget"
    smnet train --resume "$dir" --time-budget "$EXTEND" --threads 1 2>> "$W/logs/smnet-s.log"
    echo "$(date +%T) done smnet-s to $EXTEND min" >&2
}

# Two lanes of one thread each (this machine has 2 cores), about equally long.
(run anchored "$W/train.h5"; run pointnet "$W/train.h5"; run kpconv "$W/train.h5"
 run mlp "$W/train_fixed.h5") &
# smnet-s as the paper trained it (its defaults since are norm=fixed and AdamW: docs/results.md)
(run smnet-s "$W/train.h5" -c norm=batch --optimizer sgd; extend; run pointnet2 "$W/train.h5") &
wait

mkdir -p "$W/compare"
smnet eval --compare "$W/runs/" -o "$W/compare" --force | tee "$W/compare/table.txt"
python bench/equal_budget_report.py "$W/runs" --budget "$BUDGET" | tee "$W/compare/report.md"

#!/usr/bin/env bash
# Rebuild the shipped ONNX models (src/smnet_cli/assets/models/) from scratch, on a CPU:
# simulate -> preprocess -> train (anchored) -> eval -> export -> manifest, per device.
#
#   examples/train_shipped_models.sh [DEVICE...]        # default: thermal pneumatic ionic3d ionic2d
#
# Sizes and budgets, as shipped (override with the environment): trials 5200 for thermal, 16200
# for ionic3d, 2200 for pneumatic and ionic2d (200 of them test), or TRIALS for all; EPOCHS=10,
# except thermal, which trains for THERMAL_BUDGET=25 minutes on one thread, and ionic3d,
# IONIC3D_BUDGET=105 minutes on IONIC3D_THREADS=2 (alone on the 2-core machine: 12.4 epochs);
# WORK=shipwork; TRAIN_SEED=0 (another seed measures the spread of a retrained model); points per
# cloud 2048 (ionic2d 1024: its surface has only 1369 nodes; ionic3d 2048 of its 2168 nodes, with
# --voxel 0.00875 so that none are merged), or POINTS for all. The thermal model learns the geometrically nonlinear variant
# (thermal-nl, the FEA solved per sample, ~0.3 CPU s each); the others their linear bases.
# ionic3d then fine-tunes TUNE_BUDGET=30 minutes on TUNE_TARGETS=3000 targets of each regime that
# the closed loop labelled (TUNE=0: off).
# SHIP=0 leaves the package's models and manifest as they are (the ONNX file stays in WORK).
# Needs the train and sim extras: pip install -e '.[train,sim]'.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
EPOCHS=${EPOCHS:-10}
WORK=${WORK:-shipwork}
mkdir -p "$WORK"

ship() {
    local dev=$1 sim=$1
    [ "$dev" = thermal ] && sim=thermal-nl
    local trials=${TRIALS:-16200} points=${POINTS:-2048}   # 16200: ionic3d
    [ -z "${TRIALS:-}" ] && { [ "$dev" = pneumatic ] || [ "$dev" = ionic2d ]; } && trials=2200
    [ -z "${TRIALS:-}" ] && [ "$dev" = thermal ] && trials=5200
    local budget=(--epochs "$EPOCHS") note="" threads=1
    if [ "$dev" = thermal ]; then
        budget=(--epochs 1000 --time-budget "${THERMAL_BUDGET:-25}")
        note="; train --time-budget ${THERMAL_BUDGET:-25}"
    fi
    # ionic3d underfits at 4,000 trials and 10 epochs (CHANGELOG.md, 0.1.0)
    if [ "$dev" = ionic3d ]; then
        threads=${IONIC3D_THREADS:-2}
        budget=(--epochs 1000 --time-budget "${IONIC3D_BUDGET:-105}")
        note="; train --time-budget ${IONIC3D_BUDGET:-105} --threads $threads"
    fi
    # ionic3d: 2,048 points and half the default voxel, so every surface node keeps its cell
    # (CHANGELOG.md, 0.1.0: 1,536 points at 0.0175 capped any reader at R2
    # 0.82-0.88)
    local voxel=()
    [ "$dev" = ionic3d ] && voxel=(--voxel 0.00875)
    [ -z "${POINTS:-}" ] && [ "$dev" = ionic2d ] && points=1024
    local raw="$WORK/${dev}_raw.h5" train="$WORK/${dev}_train.h5" run="$WORK/runs/anchored/$dev"
    [ -f "$raw" ] || smnet simulate "$sim" -n "$trials" --seed 1 --jobs 2 -o "$raw"
    [ -f "$train" ] || smnet preprocess "$raw" -o "$train" --points "$points" "${voxel[@]}" \
        --test 200 --seed 0
    if [ -f "$run/last.pt" ]; then   # resumable: continue an interrupted run
        smnet train --resume "$run" --threads "$threads"
    else
        smnet train "$train" --model anchored "${budget[@]}" --threads "$threads" \
            --project "$WORK/runs" --name "$dev" --seed "${TRAIN_SEED:-0}"
    fi
    local scored="$train"
    if [ "$dev" = ionic3d ] && [ "${TUNE:-1}" != 0 ]; then
        tune
        note="$note; then with targets labelled by examples/label_targets.py (features seed 31001, all-over seed 31002): train --init --lr 3e-4 --time-budget ${TUNE_BUDGET:-30} --threads $threads; test: 200 trials of simulate $sim --seed 2"
    fi
    smnet eval "$run/best.pt" "$scored" -o "$run/eval" --force --json > "$run/eval.json"
    smnet export "$run/best.pt" -o "$WORK/$dev.onnx" --force
    [ "${SHIP:-1}" = 0 ] && return    # SHIP=0: train and export only, the package untouched
    python examples/ship_model.py "$dev" "$WORK/$dev.onnx" "$run" "$run/eval" \
        --data "smnet simulate $sim -n $trials --seed 1; preprocess --points $points${voxel[*]:+ ${voxel[*]}} --test 200$note"
}

# ionic3d, after its simulated trials: a fine-tune on 3,000 sculpted targets of each regime that
# the closed loop labelled with the first model (the network alone had been further than the
# rest shape on held-out targets shaped all over; CHANGELOG.md). Its test split holds labelled
# targets too, so the model is scored on fresh simulated trials. Sets run and scored (TUNE=0: off).
tune() {
    local prep=(--points "$points" "${voxel[@]}") lab=() spec regime seed
    smnet export "$run/best.pt" -o "$WORK/$dev-base.onnx" --force
    for spec in features:31001 all-over:31002; do
        regime=${spec%%:*} seed=${spec##*:}
        lab+=("$WORK/${dev}_$regime.h5")
        [ -f "${lab[-1]}" ] || python examples/label_targets.py "$dev" -n "${TUNE_TARGETS:-3000}" --seed "$seed" \
            --regime "$regime" --voxel "${voxel[1]}" --points "$points" \
            --model "$WORK/$dev-base.onnx" -o "${lab[-1]}"
    done
    local mix_raw="$WORK/${dev}_mix_raw.h5" mix="$WORK/${dev}_mix.h5" fresh="$WORK/${dev}_fresh.h5"
    [ -f "$mix_raw" ] || smnet ingest --merge "$raw" "${lab[@]}" -o "$mix_raw"
    [ -f "$mix" ] || smnet preprocess "$mix_raw" -o "$mix" "${prep[@]}" --test 200 --seed 0
    local tuned="$WORK/runs/anchored/$dev-tuned"
    [ -f "$tuned/best.pt" ] || smnet train "$mix" --model anchored --init "$run/best.pt" \
        --lr 3e-4 --epochs 1000 --time-budget "${TUNE_BUDGET:-30}" --threads "$threads" \
        --project "$WORK/runs" --name "$dev-tuned" --seed "${TRAIN_SEED:-0}"
    [ -f "$WORK/${dev}_fresh_raw.h5" ] || smnet simulate "$sim" -n 400 --seed 2 -o "$WORK/${dev}_fresh_raw.h5"
    [ -f "$fresh" ] || smnet preprocess "$WORK/${dev}_fresh_raw.h5" -o "$fresh" "${prep[@]}" --test 200 --seed 0
    run="$tuned" scored="$fresh"
}

for dev in "${@:-thermal pneumatic ionic3d ionic2d}"; do
    for d in $dev; do ship "$d"; done
done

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
    smnet eval "$run/best.pt" "$train" -o "$run/eval" --force --json > "$run/eval.json"
    smnet export "$run/best.pt" -o "$WORK/$dev.onnx" --force
    [ "${SHIP:-1}" = 0 ] && return    # SHIP=0: train and export only, the package untouched
    python examples/ship_model.py "$dev" "$WORK/$dev.onnx" "$run" "$run/eval" \
        --data "smnet simulate $sim -n $trials --seed 1; preprocess --points $points${voxel[*]:+ ${voxel[*]}} --test 200$note"
}

for dev in "${@:-thermal pneumatic ionic3d ionic2d}"; do
    for d in $dev; do ship "$d"; done
done

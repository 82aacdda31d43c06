#!/usr/bin/env bash
# The whole smnet pipeline on a small simulated dataset, in a few minutes on one CPU core:
#   simulate -> preprocess -> train -> eval -> export -> invert -> compare -> reproduce, and
#   fit-forward (a forward surrogate fitted from the same trials).
#
# Usage:  examples/end_to_end.sh [WORK_DIR]
#   WORK_DIR must be new or empty (default: a fresh folder under $TMPDIR or /tmp); it is kept, so
#   every intermediate file can be inspected afterwards. docs/tutorial.md walks through the same
#   steps with their output.
# Sizes (environment): TRIALS=600 POINTS=512 EPOCHS=2. Two epochs on 500 training samples only
# prove that the pipeline runs (test R2 stays near 0); see docs/tutorial.md for sizes that learn.
set -euo pipefail

TRIALS=${TRIALS:-600}
POINTS=${POINTS:-512}
EPOCHS=${EPOCHS:-2}
PYTHON=${PYTHON:-python3} # the interpreter of the environment smnet is installed in (numpy)
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

work=${1:-$(mktemp -d "${TMPDIR:-/tmp}/smnet-e2e.XXXXXX")}
mkdir -p "$work"
if [ -n "$(ls -A "$work")" ]; then
    echo "error: $work is not empty; pass a new or empty folder" >&2
    exit 2
fi
cd "$work"
start=$SECONDS

step() { # print the command (stderr), then run it
    echo "+ $*" >&2
    "$@"
}

# 1. Data: random commands through the thermal cube's shipped forward model -> raw dataset.
step smnet simulate thermal -n "$TRIALS" --seed 0 -o raw.h5
# 2. Training set: surface points, normalised, voxel-averaged, POINTS per sample, a test split.
step smnet preprocess raw.h5 -o train.h5 --points "$POINTS" --test 100
# 3. Train the device-aware model; the run folder's path is the only line on stdout.
run=$(step smnet train train.h5 --model anchored --epochs "$EPOCHS" --threads 1)
# 4. Scores on the test split, error maps, and the reproduction error through the forward model.
step smnet eval "$run"
# 5. ONNX for the torch-free runtime (parity-checked against torch before the file appears).
step smnet export "$run/best.pt" -o thermal.onnx

# 6. A target the device can take: random commands (kept aside) pushed through the forward model.
"$PYTHON" -c "import numpy as np; np.savetxt('target_commands.csv', \
np.random.default_rng(7).uniform(-1, 1, (1, 152)), delimiter=',', fmt='%.3f')"
step smnet reproduce target_commands.csv --mech thermal -o target.ply
# 7. Scan -> commands (one row, one column per actuator), with the predicted shape beside it.
step smnet invert target.ply --model thermal.onnx --wide -o commands.csv --reproduce reproduced/
# 8. How close is the predicted shape? (both clouds in the model's normalised frame)
step smnet compare reproduced/target.scan.ply reproduced/target.reproduced.ply --plot error.png
# 9. The commands through the forward model in metres, against the target.
step smnet reproduce commands.csv --mech thermal -o shape.ply
step smnet compare target.ply shape.ply --csv
# 10. A forward surrogate fitted from the trials themselves ("how linear is my device?").
step smnet fit-forward raw.h5 -o forward.npz

echo "end_to_end: done in $((SECONDS - start)) s; files in $work" >&2

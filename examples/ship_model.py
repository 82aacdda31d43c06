"""Record an exported model in the package's shipped-model manifest (used by train_shipped_models.sh).

    python examples/ship_model.py NAME MODEL.onnx RUN_DIR EVAL_DIR --data "thermal-nl, 4200 trials"

Copies MODEL.onnx to src/smnet_cli/assets/models/NAME.onnx and writes its manifest entry: sha256,
device, model and preset config, the data it was trained on, epochs, wall time, test MSE/MAE/R2 and
the reproduction Chamfer distance, read from the run's summary.json and eval's scores.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from smnet_cli.runtime.shipped import MODELS_DIR, add_to_manifest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name")
    ap.add_argument("onnx", type=Path)
    ap.add_argument("run", type=Path, help="run folder of smnet train (summary.json)")
    ap.add_argument("eval", type=Path, help="output folder of smnet eval (scores.json)")
    ap.add_argument("--data", required=True, help="what the model was trained on, in words")
    args = ap.parse_args()

    summary = json.loads((args.run / "summary.json").read_text())
    scores = json.loads((args.eval / "scores.json").read_text())
    rep = scores.get("reproduction") or {}
    run = summary["repeats"][0]
    target = MODELS_DIR / f"{args.name}.onnx"
    MODELS_DIR.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(args.onnx, target)
    entry = add_to_manifest(
        target,
        args.name,
        {
            "preset": summary["model"],
            "data": args.data,
            "n_train": summary["n_train"],
            "n_test": summary["n_test"],
            "epochs": run["epochs"],
            "best_epoch": scores.get("epoch"),
            "wall_time_s": round(run["train_s"], 1),
            "threads": summary["options"]["threads"],
            "test": {k: round(v, 6) for k, v in scores["scores"].items()},
            "reproduction": {
                k: rep[k] for k in ("chamfer", "hausdorff", "point_error", "unit") if k in rep
            },
        },
    )
    print(json.dumps({k: entry[k] for k in ("file", "sha256", "bytes", "test")}, indent=2))


if __name__ == "__main__":
    main()

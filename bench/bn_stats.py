"""Is a checkpoint's eval mode that of its weights? Train R2 three ways on its first 16 training
clouds (one batch): eval mode (the saved BatchNorm statistics), train mode (the batch's own
statistics) and eval mode after `models.norms.recompute_batchnorm` at the saved weights.

    python bench/bn_stats.py runs/kpconv/kpconv/last.pt train512.h5     # bench/memorise.py's data

A gap between the first and the third is BatchNorm statistics trailing the weights (results.md,
memorisation); `smnet train --bn-clouds` closes it.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from smnet_cli.evaluation.metrics import scores
from smnet_cli.models.norms import recompute_batchnorm
from smnet_cli.structure.batches import Samples, TrainData, ensure_cache, iter_batches
from smnet_cli.training.checkpoint import build_from_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("trainset")
    ap.add_argument("--clouds", type=int, default=16)
    args = ap.parse_args()
    torch.set_num_threads(1)
    ck = torch.load(args.checkpoint, weights_only=True, map_location="cpu")
    model = build_from_checkpoint(ck)
    data = TrainData.open(args.trainset)
    cache = ensure_cache(data, ck["model_name"], ck["config"])
    idx = data.indices("train")[: args.clouds]
    ((_, batch, y),) = list(iter_batches(Samples(data, cache, idx), ck["model_name"], len(idx)))
    x = {n: torch.as_tensor(batch[n]) for n in model.input_names}

    def r2(train: bool) -> float:
        model.train(train)
        with torch.no_grad():
            return scores(y.astype(np.float64), model(**x).double().numpy())["r2"]

    print(f"{args.checkpoint} (epoch {ck.get('epoch')}), {len(idx)} training clouds:")
    print(f"  eval mode, saved statistics     R2 {r2(False):.6f}")
    print(f"  train mode, batch statistics    R2 {r2(True):.6f}")
    before = {k: v.clone() for k, v in model.state_dict().items() if k.endswith("running_mean")}
    n = recompute_batchnorm(model, [x])
    shift = [
        float(
            (model.state_dict()[k] - v).abs().max()
            / model.state_dict()[k[:-4] + "var"].sqrt().mean()
        )
        for k, v in before.items()
    ]
    print(f"  eval mode, statistics recomputed R2 {r2(False):.6f}")
    if n:
        print(f"  {n} BatchNorm layers; running means moved by at most {max(shift):.3f} of a std")


if __name__ == "__main__":
    main()

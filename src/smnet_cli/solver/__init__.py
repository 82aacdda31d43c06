"""The inverse solver's numerical core: forward models, and commands found through them.

Torch-free (numpy + scipy): `forward` (the `ForwardModel` container and its `.npz` layout),
`bases` (the shipped bases of the built-in devices, sha256-checked), `surrogate` (fit a linear or
quadratic forward model to a lab's FEA trials: `smnet fit-forward`), `refine` (bounded
Gauss-Newton on the Chamfer distance: `invert --refine` and `--method optimize`) with its parts
`frames` (the frame rule and its derivative), `matching` (nearest-neighbour correspondences) and
`step` (the step's normal equations and the box-constrained minimiser, `gram`, `boxqp`),
`free_pose` (the loop with the scan's pose fitted too), `closed_loop` (that solver in a trained
model's frame, reused across the scans of a run).

The network's answer comes from `smnet_cli.runtime` (ONNX); `runtime.invert` chains it with this
package. Torch code (a differentiable forward model for training) goes in `solver/torch/`, a
subpackage the torch-free import test leaves out; nothing else here may import torch.
"""

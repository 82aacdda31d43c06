"""The differentiable part of the solver (torch): a forward model and the shape objective's
geometry, for training against the shape (`smnet train --loss shape|both`). The rest of
`solver/` is torch-free; only `training/` imports this package."""

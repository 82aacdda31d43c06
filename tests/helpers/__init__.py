"""Helpers shared by the test modules: test modules never import each other, they import these.

`paths` (fixtures, the repository), `runtime_kit` (a tiny trained-and-exported model
kit), `model_kit` (torch model checks), `grid_raw` (a small raw dataset on a grid),
`refine_reference` (the closed loop's reference method: the speed baseline refine is held to).
"""

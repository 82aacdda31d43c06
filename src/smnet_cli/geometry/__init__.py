"""Point-cloud kernels in numpy/scipy (never torch): sampling, neighbours, normals, outliers, ICP,
similarity metrics and shape complexity. Shared by preprocessing, the models' neighbourhood
precompute (`structure/`) and the torch-free runtime.

All take `(N, 3)` arrays; see each module for conventions (shadow padding in `neighbors`, the
voxel-key rule in `sampling`, the metric definitions in `metrics`, the re-gridding in `complexity`).
"""

from smnet_cli.geometry.align import IcpResult, icp, rotation_angle_deg
from smnet_cli.geometry.complexity import (
    cube_complexity,
    height_field_complexity,
    shape_complexity,
    surface_complexity,
)
from smnet_cli.geometry.metrics import chamfer, compare_clouds, hausdorff, nn_distances
from smnet_cli.geometry.neighbors import SupportIndex, ball_query, knn, radius_neighbors, three_nn
from smnet_cli.geometry.normals import pca_normals
from smnet_cli.geometry.outliers import (
    far_strays,
    remove_statistical_outliers,
    statistical_outliers,
    surface_strays,
)
from smnet_cli.geometry.sampling import (
    as_points,
    farthest_point_sampling,
    lexicographic_order,
    random_subsample,
    voxel_keys,
    voxel_mean,
)

__all__ = [
    "IcpResult",
    "SupportIndex",
    "as_points",
    "ball_query",
    "chamfer",
    "compare_clouds",
    "cube_complexity",
    "far_strays",
    "farthest_point_sampling",
    "hausdorff",
    "height_field_complexity",
    "icp",
    "knn",
    "lexicographic_order",
    "nn_distances",
    "pca_normals",
    "radius_neighbors",
    "random_subsample",
    "remove_statistical_outliers",
    "rotation_angle_deg",
    "shape_complexity",
    "statistical_outliers",
    "surface_strays",
    "surface_complexity",
    "three_nn",
    "voxel_keys",
    "voxel_mean",
]

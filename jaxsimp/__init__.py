"""jaxsimp: differentiable JAX kernels that simplify 3D data and compress animations."""

from ._affine import apply_affine, fit_affine, normalise_frames
from ._contraction import ContractionResult, contract, plane_quadrics
from ._dso import ShapeOperator, dso_from_points, shape_operator
from ._eigh3 import eigh3_smallest
from ._errors import JaxsimpError
from ._metrics import animation_errors, bbox_diagonal, bpvf, kg_error, vertex_errors
from ._neighbours import adaptive_radius, ball_neighbours, grid_cells, knn
from ._normals import covariance_eigh, estimate_normals, orient_normals, pca_normals, surface_variation
from ._octree import OctreeCells, OctreeResult, octree_simplify
from ._pca import axis_pca, pca_frames
from ._point_error import point_set_error, point_to_mesh_distance, sample_surface, surface_error
from ._pointio import PointData, PointFileError, read_points, write_points
from ._simplify import PointCloudError, Simplified, check_points, simplify
from ._synthetic import procedural_animation

__all__ = [
    "ContractionResult",
    "JaxsimpError",
    "OctreeCells",
    "OctreeResult",
    "PointCloudError",
    "PointData",
    "PointFileError",
    "ShapeOperator",
    "Simplified",
    "adaptive_radius",
    "animation_errors",
    "apply_affine",
    "axis_pca",
    "ball_neighbours",
    "bbox_diagonal",
    "bpvf",
    "check_points",
    "contract",
    "covariance_eigh",
    "dso_from_points",
    "eigh3_smallest",
    "estimate_normals",
    "fit_affine",
    "grid_cells",
    "kg_error",
    "knn",
    "normalise_frames",
    "octree_simplify",
    "orient_normals",
    "pca_frames",
    "pca_normals",
    "plane_quadrics",
    "point_set_error",
    "point_to_mesh_distance",
    "procedural_animation",
    "read_points",
    "sample_surface",
    "shape_operator",
    "simplify",
    "surface_error",
    "surface_variation",
    "vertex_errors",
    "write_points",
]

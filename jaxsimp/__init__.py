"""jaxsimp: differentiable JAX kernels that simplify 3D data and compress animations."""

from ._affine import apply_affine, fit_affine, normalise_frames
from ._contraction import ContractionResult, contract, plane_quadrics
from ._dso import ShapeOperator, dso_from_points, shape_operator
from ._dummy_merge import merge_dummy_vertices
from ._eigh3 import eigh3_smallest
from ._errors import JaxsimpError
from ._flip import flip_edges
from ._hierarchy import (
    Hierarchy,
    depth_first_hierarchy,
    level_meshes,
    one_ring_hierarchy,
    vertex_quadrics,
)
from ._lod_export import MESH_SUFFIXES, read_lod_usd, write_lod_usd, write_mesh
from ._lod_pipeline import LodResult, level_counts, reconstruct_lod
from ._mesh_topology import Mesh, TopologyReport, boundary_loops, fill_small_holes, topology_report
from ._metrics import animation_errors, bbox_diagonal, bpvf, kg_error, vertex_errors
from ._metro import mesh_error, sample_surface
from ._neighbours import adaptive_radius, ball_neighbours, grid_cells, isolated_points, knn
from ._normals import (
    covariance_eigh,
    estimate_normals,
    orient_normals,
    pca_normals,
    surface_variation,
)
from ._octree import OctreeCells, OctreeResult, octree_simplify
from ._pca import axis_pca, pca_frames
from ._point_error import point_set_error, point_to_mesh_distance
from ._pointio import PointData, PointFileError, read_points, write_points
from ._reconstruct import ReconstructionError, reconstruct
from ._simplify import PointCloudError, Simplified, check_points, simplify
from ._synthetic import procedural_animation
from ._vertex_fit import fit_vertices

__all__ = [
    "ContractionResult",
    "Hierarchy",
    "JaxsimpError",
    "LodResult",
    "MESH_SUFFIXES",
    "Mesh",
    "OctreeCells",
    "OctreeResult",
    "PointCloudError",
    "PointData",
    "PointFileError",
    "ReconstructionError",
    "ShapeOperator",
    "Simplified",
    "TopologyReport",
    "adaptive_radius",
    "animation_errors",
    "apply_affine",
    "axis_pca",
    "ball_neighbours",
    "bbox_diagonal",
    "boundary_loops",
    "bpvf",
    "check_points",
    "contract",
    "covariance_eigh",
    "depth_first_hierarchy",
    "dso_from_points",
    "eigh3_smallest",
    "estimate_normals",
    "fill_small_holes",
    "fit_affine",
    "fit_vertices",
    "flip_edges",
    "grid_cells",
    "isolated_points",
    "kg_error",
    "knn",
    "level_counts",
    "level_meshes",
    "merge_dummy_vertices",
    "mesh_error",
    "normalise_frames",
    "octree_simplify",
    "one_ring_hierarchy",
    "orient_normals",
    "pca_frames",
    "pca_normals",
    "plane_quadrics",
    "point_set_error",
    "point_to_mesh_distance",
    "procedural_animation",
    "read_lod_usd",
    "read_points",
    "reconstruct",
    "reconstruct_lod",
    "sample_surface",
    "shape_operator",
    "simplify",
    "surface_variation",
    "topology_report",
    "vertex_errors",
    "vertex_quadrics",
    "write_lod_usd",
    "write_mesh",
    "write_points",
]

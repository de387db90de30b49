"""jaxsimp: differentiable JAX kernels that simplify 3D data and compress animations.

The public names are flat (`jaxsimp.simplify`), defined in one private subpackage per domain:
`_points` (neighbourhoods, normals, DSO, octree, pair contraction), `_mesh` (reconstruction,
topology, hierarchy and levels of detail, Metro error), `_anim` (affine track, per-axis PCA,
animation metrics, skinning decomposition), `_losses` (differentiable losses: KG, chamfer,
point–mesh distance, surface sampling, mesh regularisers, device kNN), and the tools beside
them, which the kernels never import: `_io` (point and mesh files, USD) and `_cli` (the
`jaxsimp` command).
Semi-public steps live in `jaxsimp.internal`.

Names load on first use (PEP 562), so `import jaxsimp` costs no JAX, SciPy, trimesh or USD
import until a function that needs one is called.
"""

import lazy_loader as _lazy

__version__ = "0.1.0"

_SUBMODULE_ATTRS = {
    "_errors": [
        "JaxsimpError",
        "OutlierWarning",
        "PointCloudError",
        "PointFileError",
        "ReconstructionError",
    ],
    "_anim._affine": ["apply_affine", "fit_affine", "normalise_frames"],
    "_anim._metrics": ["animation_errors", "bbox_diagonal", "bpvf", "kg_error", "vertex_errors"],
    "_anim._pca": ["axis_pca", "pca_frames"],
    "_anim._skinning": ["Skinning", "rotation_quaternions", "skin_decompose", "skin_frames"],
    "_anim._synthetic": ["procedural_animation"],
    "_losses._animation_errors": ["kg_loss", "vertex_max_loss", "vertex_rms_loss"],
    "_losses._chamfer": ["chamfer_distance"],
    "_losses._knn": ["knn_points"],
    "_losses._regularisers": [
        "mesh_edge_loss",
        "mesh_laplacian_smoothing",
        "mesh_normal_consistency",
    ],
    "_losses._sampling": ["sample_mesh_points"],
    "_losses._triangle_distance": [
        "face_point_distance",
        "mesh_candidates",
        "point_face_distance",
        "point_mesh_face_distance",
        "point_triangle_distance",
    ],
    "_padding": ["pad_stack"],
    "_points._dso": ["ShapeOperator", "dso_from_points", "shape_operator"],
    "_points._neighbours": [
        "adaptive_radius",
        "ball_neighbours",
        "grid_cells",
        "isolated_points",
        "knn",
    ],
    "_points._normals": ["estimate_normals", "orient_normals", "pca_normals", "surface_variation"],
    "_points._octree": ["OctreeCells"],
    "_points._simplify": ["Simplified", "simplify"],
    "_points._synthetic": ["procedural_points"],
    "_mesh._dummy_merge": ["merge_dummy_vertices"],
    "_mesh._flip": ["flip_edges"],
    "_mesh._hierarchy": ["Hierarchy"],
    "_mesh._lod": ["LodResult", "reconstruct_lod"],
    "_mesh._metro": ["mesh_error", "sample_surface"],
    "_mesh._point_error": ["point_set_error", "point_to_mesh_distance"],
    "_mesh._reconstruct": ["reconstruct"],
    "_mesh._topology": ["Mesh", "TopologyReport", "topology_report"],
    "_mesh._vertex_fit": ["fit_vertices"],
    "_io._meshes": ["read_lod_usd", "write_lod_usd", "write_mesh"],
    "_io._points": ["PointData", "read_points", "write_points"],
}

__getattr__, __dir__, __all__ = _lazy.attach(
    __name__, submodules=["internal"], submod_attrs=_SUBMODULE_ATTRS
)
__all__ = sorted(__all__)

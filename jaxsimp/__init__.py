"""jaxsimp: differentiable JAX kernels that simplify 3D data and compress animations."""

from ._dummy_merge import merge_dummy_vertices
from ._errors import JaxsimpError
from ._mesh_topology import Mesh, TopologyReport, boundary_loops, fill_small_holes, topology_report
from ._metrics import animation_errors, bbox_diagonal, bpvf, kg_error, vertex_errors
from ._metro import mesh_error
from ._reconstruct import ReconstructionError, reconstruct
from ._synthetic import procedural_animation

__all__ = [
    "JaxsimpError",
    "Mesh",
    "ReconstructionError",
    "TopologyReport",
    "animation_errors",
    "bbox_diagonal",
    "boundary_loops",
    "bpvf",
    "fill_small_holes",
    "kg_error",
    "merge_dummy_vertices",
    "mesh_error",
    "procedural_animation",
    "reconstruct",
    "topology_report",
    "vertex_errors",
]

"""jaxsimp: differentiable JAX kernels that simplify 3D data and compress animations."""

from ._errors import JaxsimpError
from ._metrics import animation_errors, bbox_diagonal, bpvf, kg_error, vertex_errors
from ._synthetic import procedural_animation

__all__ = [
    "JaxsimpError",
    "animation_errors",
    "bbox_diagonal",
    "bpvf",
    "kg_error",
    "procedural_animation",
    "vertex_errors",
]

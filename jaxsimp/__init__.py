"""jaxsimp: differentiable JAX kernels that simplify 3D data and compress animations."""

from ._affine import apply_affine, fit_affine, normalise_frames
from ._errors import JaxsimpError
from ._metrics import animation_errors, bbox_diagonal, bpvf, kg_error, vertex_errors
from ._pca import axis_pca, pca_frames
from ._synthetic import procedural_animation

__all__ = [
    "JaxsimpError",
    "animation_errors",
    "apply_affine",
    "axis_pca",
    "bbox_diagonal",
    "bpvf",
    "fit_affine",
    "kg_error",
    "normalise_frames",
    "pca_frames",
    "procedural_animation",
    "vertex_errors",
]

"""jaxsimp: differentiable JAX kernels that simplify 3D data and compress animations."""

from ._errors import JaxsimpError

__all__ = ["JaxsimpError"]

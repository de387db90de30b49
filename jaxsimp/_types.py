"""Shape aliases used in annotations across jaxsimp (jaxtyping; checked under pytest only)."""

import jax
import numpy as np
from jaxtyping import Float, Int

ArrayLike = jax.Array | np.ndarray

Frames = Float[ArrayLike, "F V 3"]
Faces = Int[ArrayLike, "T 3"]
Affines = Float[ArrayLike, "F 4 4"]
Points = Float[ArrayLike, "N 3"]

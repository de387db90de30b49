"""Shape aliases used in annotations across jaxsimp (jaxtyping; checked under pytest only)."""

from typing import Union

import jax
import numpy as np
from jaxtyping import Float, Int

ArrayLike = Union[jax.Array, np.ndarray]

Frames = Float[ArrayLike, "F V 3"]
Faces = Int[ArrayLike, "T 3"]
Affines = Float[ArrayLike, "F 4 4"]
Points = Float[ArrayLike, "N 3"]

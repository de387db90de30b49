"""Point clouds (thesis ch. 3-4): neighbourhoods, normals, the discrete shape operator, the
coplanarity octree and DSO-aware pair contraction, and `simplify`, which runs them."""

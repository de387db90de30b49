"""Files: point clouds (PLY, OBJ, XYZ, NPZ), meshes and USD levels of detail. A tool beside
the kernels: nothing in `_points`, `_mesh` or `_anim` imports it."""

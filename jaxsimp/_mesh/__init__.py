"""Triangle meshes from simplified points: interpolating reconstruction, dummy-vertex merging,
vertex fitting and edge flips, topology, the octree hierarchy and levels of detail, and the
Metro-style surface errors."""

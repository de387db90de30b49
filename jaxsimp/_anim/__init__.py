"""Mesh animations (thesis ch. 5): the per-frame affine track, per-axis PCA, the KG/RMS/max
error metrics and a procedural test animation. The `.apca` file format lives in `apca`."""

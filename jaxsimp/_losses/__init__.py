"""Differentiable losses and device neighbourhoods: KG and vertex errors, chamfer, point–triangle
and point–mesh distances, surface sampling, mesh regularisers, tiled kNN."""

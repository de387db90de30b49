"""Merge the octree's dummy vertices into the real ones after reconstruction (thesis 4.1.6).

Dummy vertices (4.1.5) are added where an octree leaf is much larger than its neighbours so
that the interpolating reconstruction leaves no hole there; once the mesh exists they are
removed by half-edge collapse: each dummy d moves onto its nearest real one-ring neighbour r,
faces holding both d and r disappear, and every other face of d now uses r.

A collapse is taken only when it keeps the mesh an oriented manifold: the link condition
(d and r share exactly the opposite vertices of the faces on edge d–r; Dey et al. 1999) and no
face of d flips its normal. Collapses run in parallel rounds over dummies that are at least
three edges apart, so no two collapses touch the same face.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
from jaxtyping import Bool

from .._types import ArrayLike
from ._topology import Mesh, boundary_loops, cut_ears, face_normals


def _unique_edges(faces: np.ndarray) -> np.ndarray:
    e = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], -1).reshape(-1, 2), axis=1)
    return np.unique(e, axis=0)


def _spread_min(value: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """value at each vertex lowered to the minimum over its one-ring."""
    out = value.copy()
    np.minimum.at(out, edges[:, 0], value[edges[:, 1]])
    np.minimum.at(out, edges[:, 1], value[edges[:, 0]])
    return out


def _valid_collapses(v: np.ndarray, faces: np.ndarray, d: np.ndarray, r: np.ndarray) -> np.ndarray:
    """For candidate collapses d[i] → r[i]: link condition and no flipped face."""
    n, m = len(v), len(faces)
    corner_face = np.repeat(np.arange(m), 3)
    incidence = scipy.sparse.csr_matrix(
        (np.ones(3 * m), (faces.ravel(), corner_face)), shape=(n, m)
    )
    edges = _unique_edges(faces)
    adjacency = scipy.sparse.csr_matrix(
        (np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())), shape=(n, n)
    )
    common = np.asarray(adjacency[d].multiply(adjacency[r]).sum(axis=1)).ravel()
    on_edge = incidence[d].multiply(incidence[r]).tocsr()
    faces_on_edge = np.diff(on_edge.indptr)
    # In a manifold each face on edge d–r adds one distinct opposite vertex to both one-rings.
    link_ok = common == faces_on_edge
    rest = (incidence[d] - on_edge).tocoo()
    row, face = rest.row[rest.data > 0], rest.col[rest.data > 0]
    before = faces[face]
    after = np.where(before == d[row, None], r[row, None], before)
    dots = np.einsum("ij,ij->i", face_normals(v, after), face_normals(v, before))
    flipped = np.zeros(len(d), dtype=bool)
    np.logical_or.at(flipped, row, dots <= 0)
    return link_ok & ~flipped


def _remove_stars(v: np.ndarray, faces: np.ndarray, stuck: np.ndarray) -> np.ndarray:
    """Delete the faces of each stuck dummy and close the hole its link leaves."""
    existing = set((_unique_edges(faces) @ np.array([len(v), 1])).tolist())
    new_faces = []
    # A loop over the few dummies no collapse could remove, never over the mesh.
    for d in stuck.tolist():
        star = faces[np.any(faces == d, axis=1)]
        loops = boundary_loops(star, len(v))
        if len(loops) == 1 and not np.isin(loops[0], stuck).any():
            # The remaining mesh traverses the link the other way round.
            new_faces.extend(cut_ears(v, loops[0][::-1].tolist(), existing) or [])
    faces = faces[~np.isin(faces, stuck).any(axis=1)]
    return np.concatenate([faces, np.asarray(new_faces, dtype=np.int64).reshape(-1, 3)])


def merge_dummy_vertices(mesh: Mesh, is_dummy: Bool[ArrayLike, " V"]) -> tuple[Mesh, np.ndarray]:
    """Collapse every dummy vertex onto its nearest real neighbour that keeps the mesh valid.

    mesh: a Mesh from `reconstruct`; is_dummy: bool [V] (e.g. `Simplified.dummy`).
    A dummy that no valid collapse can remove loses its faces and its link loop is closed by
    ear cutting instead (a boundary dummy just loses its faces).
    Returns (mesh without the dummies, kept) where kept int64 [V'] are the indices of the
    returned vertices in the input mesh: the real vertices in their order."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64).copy()
    dummy = np.asarray(is_dummy, dtype=bool)
    if dummy.shape != (len(v),):
        raise ValueError(f"is_dummy must have shape ({len(v)},), got {dummy.shape}")
    pending = dummy.copy()
    big = np.iinfo(np.int64).max
    while True:
        pending &= np.isin(np.arange(len(v)), faces)
        if not pending.any():
            break
        edges = _unique_edges(faces)
        # Candidates: one-ring edges from a pending dummy to a real vertex, nearest first.
        both = np.concatenate([edges, edges[:, ::-1]])
        cand = both[pending[both[:, 0]] & ~dummy[both[:, 1]]]
        has_real = np.zeros(len(v), dtype=bool)
        has_real[cand[:, 0]] = True
        rank = np.where(pending & has_real, np.arange(len(v)), big)
        first = _spread_min(_spread_min(rank, edges), edges)
        cand = cand[first[cand[:, 0]] == cand[:, 0]]
        if len(cand) == 0:
            break
        length = np.linalg.norm(v[cand[:, 0]] - v[cand[:, 1]], axis=1)
        cand = cand[np.lexsort((length, cand[:, 0]))]
        selected = np.unique(cand[:, 0])
        cand = cand[_valid_collapses(v, faces, cand[:, 0], cand[:, 1])]
        if len(cand):
            cand = cand[np.r_[True, cand[1:, 0] != cand[:-1, 0]]]
        # A dummy with no valid collapse leaves the rounds (so they end) and stays a vertex.
        pending[np.setdiff1d(selected, cand[:, 0])] = False
        if len(cand) == 0:
            continue
        target = np.arange(len(v))
        target[cand[:, 0]] = cand[:, 1]
        faces = target[faces]
        faces = faces[
            (faces[:, 0] != faces[:, 1])
            & (faces[:, 1] != faces[:, 2])
            & (faces[:, 2] != faces[:, 0])
        ]
        pending[cand[:, 0]] = False
    faces = _remove_stars(v, faces, np.flatnonzero(dummy & np.isin(np.arange(len(v)), faces)))
    used = np.isin(np.arange(len(v)), faces)
    kept = np.concatenate([np.flatnonzero(~dummy), np.flatnonzero(dummy & used)])
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    return Mesh(vertices=np.asarray(mesh.vertices)[kept], faces=remap[faces].astype(np.int32)), kept

"""Topology of triangle meshes: directed-edge checks, boundary loops, small-hole filling.

The reconstruction (thesis 3.4, 4.1.7) promises an oriented 2-manifold-with-boundary: every
directed edge is used by at most one face. That single invariant gives both properties the
reconstruction needs: an undirected edge then has at most two faces (no non-manifold edges) and two
faces sharing an edge traverse it in opposite directions (consistent orientation).

Boundary loops are the cycles of the boundary half-edges (those without a twin); at a vertex
where several open fans meet, incoming and outgoing boundary half-edges are paired in a fixed
order so that the successor map is a permutation and the loops are its cycles.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from jaxtyping import Float, Int

from .._types import ArrayLike, Faces

Vertices = Float[ArrayLike, "V 3"]


class Mesh(NamedTuple):
    """A triangle mesh: `vertices` float [V, 3] and `faces` int32 [T, 3] (counter-clockwise
    seen from outside, i.e. along the oriented normals the mesh was built from)."""

    vertices: np.ndarray
    faces: np.ndarray


class TopologyReport(NamedTuple):
    """Counts that say whether a mesh is a clean oriented manifold: the edge and vertex counts
    all 0 but `boundary_loops`; `components` the pieces the surface should have (1 for a
    single-piece scan); `euler_characteristic` V − E + F over the referenced vertices (2 per
    closed sphere-like piece, 2 − 2g − b for a piece of genus g with b boundary loops)."""

    boundary_loops: int
    boundary_edges: int
    non_manifold_edges: int
    inconsistent_edges: int
    non_manifold_vertices: int
    euler_characteristic: int
    unreferenced_vertices: int  # of the n_vertices, those in no face
    components: int  # edge-connected pieces of faces (faces sharing an edge are one piece)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unnormalised face normals (b − a) × (c − a), twice the area long, [T, 3]."""
    v, f = vertices, faces
    return np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])


def half_edges(faces: np.ndarray) -> np.ndarray:
    return np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1).reshape(-1, 2)


def edge_keys(edges: np.ndarray, n_vertices: int) -> np.ndarray:
    return edges[:, 0].astype(np.int64) * n_vertices + edges[:, 1]


def boundary_half_edges(faces: Faces, n_vertices: int) -> Int[np.ndarray, "B 2"]:
    """Directed edges (a, b) of `faces` whose twin (b, a) is not used by any face."""
    he = half_edges(np.asarray(faces, dtype=np.int64))
    keys = edge_keys(he, n_vertices)
    twin = edge_keys(he[:, ::-1], n_vertices)
    return he[~np.isin(twin, keys)]


def _loop_successor(boundary: np.ndarray) -> np.ndarray:
    """successor[i]: the boundary half-edge that leaves the head of half-edge i."""
    by_tail = np.lexsort((boundary[:, 1], boundary[:, 0]))
    by_head = np.lexsort((boundary[:, 0], boundary[:, 1]))
    # Each vertex has as many incoming as outgoing boundary half-edges (one per open fan), so
    # the k-th incoming edge of a vertex is paired with its k-th outgoing edge.
    successor = np.empty(len(boundary), dtype=np.int64)
    successor[by_head] = by_tail
    return successor


def boundary_loops(faces: Faces, n_vertices: int) -> list[np.ndarray]:
    """Boundary loops as vertex-index arrays, each in the direction of its half-edges."""
    boundary = boundary_half_edges(faces, n_vertices)
    if len(boundary) == 0:
        return []
    successor = _loop_successor(boundary)
    if not np.array_equal(boundary[successor, 0], boundary[:, 1]):
        # Only a mesh with a used directed edge twice can unbalance in- and out-degrees.
        raise ValueError("faces reuse a directed edge; boundary loops are undefined")
    n = len(boundary)
    graph = scipy.sparse.coo_matrix((np.ones(n), (np.arange(n), successor)), shape=(n, n))
    n_loops, label = scipy.sparse.csgraph.connected_components(
        graph, directed=True, connection="weak"
    )
    loops = []
    for loop_id in range(n_loops):
        start = int(np.flatnonzero(label == loop_id)[0])
        order = [start]
        while (nxt := int(successor[order[-1]])) != start:
            order.append(nxt)
        loops.append(boundary[order, 0])
    return loops


def topology_report(faces: Faces, n_vertices: int) -> TopologyReport:
    """Boundary loops and edges, non-manifold edges (> 2 faces), edges traversed twice in the
    same direction, non-manifold vertices (> 1 fan; -1 when the orientation is inconsistent),
    V - E + F over referenced vertices, vertices of [0, n_vertices) in no face and the
    edge-connected pieces of faces. Without a consistent orientation the loops are counted as
    connected groups of one-face edges."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    he = half_edges(f)
    undirected = np.sort(he, axis=1)
    _, und_count = np.unique(edge_keys(undirected, n_vertices), return_counts=True)
    _, dir_count = np.unique(edge_keys(he, n_vertices), return_counts=True)
    consistent = np.all(dir_count == 1)
    loops = (
        len(boundary_loops(f, n_vertices))
        if consistent
        else _undirected_loops(undirected, n_vertices)
    )
    used = np.unique(f)
    return TopologyReport(
        boundary_loops=loops,
        boundary_edges=int(np.sum(und_count == 1)),
        non_manifold_edges=int(np.sum(und_count > 2)),
        inconsistent_edges=int(np.sum(dir_count > 1)),
        non_manifold_vertices=_count_non_manifold_vertices(f, n_vertices) if consistent else -1,
        euler_characteristic=int(len(used) - len(und_count) + len(f)),
        unreferenced_vertices=int(n_vertices - len(used)),
        components=int(len(np.unique(_face_components(f, n_vertices)))),
    )


def _face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Edge-connected component label of every face, [T] (faces sharing an edge share one)."""
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64)
    keys = edge_keys(np.sort(half_edges(faces), axis=1), n_vertices)
    order = np.argsort(keys, kind="stable")
    same = keys[order][1:] == keys[order][:-1]
    a, b = order[:-1][same] // 3, order[1:][same] // 3
    graph = scipy.sparse.coo_matrix((np.ones(len(a)), (a, b)), shape=(len(faces), len(faces)))
    return scipy.sparse.csgraph.connected_components(graph, directed=False)[1]


def _undirected_loops(undirected: np.ndarray, n_vertices: int) -> int:
    """Loops of a mesh without a consistent orientation: connected groups of edges that have
    exactly one face (two loops touching at a vertex count once)."""
    keys, first, count = np.unique(
        edge_keys(undirected, n_vertices), return_index=True, return_counts=True
    )
    edges = undirected[first[count == 1]]
    if len(edges) == 0:
        return 0
    graph = scipy.sparse.coo_matrix(
        (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices)
    )
    _, label = scipy.sparse.csgraph.connected_components(graph, directed=False)
    return len(np.unique(label[edges[:, 0]]))


def _corner_fans(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Fan label of every corner (face-major order): corners at one vertex share a label when
    their faces are edge-connected around that vertex."""
    # Corner i of a face sits at v = f[i], leaves along (v, f[i+1]) and arrives from f[i-1].
    # Two corners at v are neighbours in a fan when one leaves along (v, w) and the other's
    # face arrives along (w, v): match out-edge keys with reversed in-edge keys.
    out_key = edge_keys(np.stack([faces, np.roll(faces, -1, 1)], -1).reshape(-1, 2), n_vertices)
    in_rev_key = edge_keys(np.stack([faces, np.roll(faces, 1, 1)], -1).reshape(-1, 2), n_vertices)
    order = np.argsort(out_key)
    pos = np.minimum(np.searchsorted(out_key[order], in_rev_key), len(order) - 1)
    hit = out_key[order][pos] == in_rev_key
    n = 3 * len(faces)
    graph = scipy.sparse.coo_matrix(
        (np.ones(int(hit.sum())), (np.flatnonzero(hit), order[pos[hit]])), shape=(n, n)
    )
    return scipy.sparse.csgraph.connected_components(graph, directed=False)[1]


def _count_non_manifold_vertices(faces: np.ndarray, n_vertices: int) -> int:
    """Vertices whose faces form more than one fan (edge-connected group around the vertex)."""
    if len(faces) == 0:
        return 0
    fans = np.unique(np.stack([faces.reshape(-1), _corner_fans(faces, n_vertices)], 1), axis=0)
    return int(np.sum(np.bincount(fans[:, 0], minlength=n_vertices) > 1))


def drop_small_components(faces: Faces, n_vertices: int, *, min_faces: int) -> np.ndarray:
    """The faces of the edge-connected components that have at least `min_faces` faces (e.g.
    16): isolated scraps, which hole filling would otherwise close into tiny pillows."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return f.astype(np.int32)
    label = _face_components(f, n_vertices)
    return f[np.bincount(label)[label] >= min_faces].astype(np.int32)


def minor_fan_faces(faces: Faces, n_vertices: int) -> np.ndarray:
    """Indices of the faces that make vertices non-manifold: at every vertex with several
    fans, the faces of all fans but its largest."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return np.zeros(0, dtype=np.int64)
    label = _corner_fans(f, n_vertices)
    fan, corner_fan, size = np.unique(label, return_inverse=True, return_counts=True)
    vertex_of_fan = np.zeros(len(fan), dtype=np.int64)
    vertex_of_fan[corner_fan] = f.reshape(-1)
    # Largest fan per vertex: sort fans by (vertex, -size) and keep the first of each vertex.
    order = np.lexsort((-size, vertex_of_fan))
    largest = np.zeros(len(fan), dtype=bool)
    largest[order[np.r_[True, vertex_of_fan[order][1:] != vertex_of_fan[order][:-1]]]] = True
    return np.unique(np.flatnonzero(~largest[corner_fan]) // 3)


def fill_small_holes(
    vertices: Vertices, faces: Faces, *, max_edges: int, max_width: float = 2.0
) -> np.ndarray:
    """Close the boundary loops that are artefacts or below the sampling resolution.

    A loop of at most `max_edges` edges (e.g. 64) is closed when its width, 2 · area /
    perimeter (area: the norm of the loop's vector area), is at most `max_width` (e.g. 2.0)
    times its mean edge length: cracks of any length and round holes of up to about 4π·max_width/2
    edges. Wider loops are left open: they are holes of the input. Ears are cut smallest 3D
    angle first; an ear whose new edge already exists is skipped, so every directed edge stays
    unique; a loop where every ear would duplicate an edge (a fold on its rim) loses the faces
    along its rim and is retried as the larger loop. Returns the new face array."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    for _ in range(_EXPANSIONS + 1):
        f, blocked = _fill_pass(v, f, max_edges=max_edges, max_width=max_width)
        if len(blocked) == 0:
            break
        # Where every ear would duplicate an edge, a fold sits on the rim: drop the faces
        # along the rim and fill the larger loop on the next pass.
        f = f[~np.isin(np.arange(len(f)), blocked)]
    return f.astype(np.int32)


_EXPANSIONS = 2  # rim-expansion retries for loops that ear cutting cannot close


def _fill_pass(v, f, *, max_edges, max_width):
    he_keys = edge_keys(half_edges(f), len(v))
    order = np.argsort(he_keys)
    existing: set[int] | None = None  # undirected edge keys, built on the first ear cut
    new_faces, blocked = [], []
    # A Python loop over loops and their few vertices, never over the mesh's vertices.
    for loop in boundary_loops(f, len(v)):
        rim = edge_keys(np.stack([loop, np.roll(loop, -1)], 1), len(v))
        owner = order[np.searchsorted(he_keys, rim, sorter=order)] // 3
        if len(loop) == 3:
            # A triangle adds no new edge; the rim of a lone triangle is left open, as closing
            # it would make a two-faced pillow.
            if not owner[0] == owner[1] == owner[2]:
                new_faces.append(tuple(loop[::-1].tolist()))
            continue
        if len(loop) > max_edges or _loop_width(v[loop]) > max_width:
            continue
        if existing is None:
            existing = set(edge_keys(np.sort(half_edges(f), axis=1), len(v)).tolist())
        ears = cut_ears(v, loop.tolist(), existing)
        if ears is None:
            blocked.append(owner)
        else:
            new_faces.extend(ears)
    f = np.concatenate([f, np.asarray(new_faces, dtype=np.int64).reshape(-1, 3)])
    return f, np.unique(np.concatenate(blocked)) if blocked else np.zeros(0, dtype=np.int64)


def _loop_width(ring: np.ndarray) -> float:
    """2 · |vector area| / perimeter, in units of the mean edge length."""
    edges = np.roll(ring, -1, axis=0) - ring
    lengths = np.linalg.norm(edges, axis=1)
    centred = ring - ring.mean(axis=0)
    area = 0.5 * np.linalg.norm(np.cross(centred, np.roll(centred, -1, axis=0)).sum(axis=0))
    perimeter = lengths.sum()
    return float(2.0 * area / perimeter / (perimeter / len(ring))) if perimeter > 0 else 0.0


def cut_ears(
    v: np.ndarray, loop: list[int], existing: set[int]
) -> list[tuple[int, int, int]] | None:
    """Faces closing `loop` (in the direction of the mesh's boundary half-edges), or None
    when every ear would duplicate an edge. `existing` holds the undirected edge keys
    min·V + max and receives the new edges (only when the loop closes)."""
    # Plain Python floats: loops are a few to 64 vertices, where NumPy's per-call cost was
    # most of the hole filling. Only the two corners next to a cut ear change their angle.
    pts = {i: tuple(v[i].tolist()) for i in loop}
    cos = [
        _corner_cos(pts[loop[i - 1]], pts[loop[i]], pts[loop[(i + 1) % len(loop)]])
        for i in range(len(loop))
    ]
    added = []
    n_vertices = len(v)
    out = []
    while len(loop) > 3:
        m = len(loop)
        for i in sorted(range(m), key=cos.__getitem__, reverse=True):
            a, c = loop[(i - 1) % m], loop[(i + 1) % m]
            key = min(a, c) * n_vertices + max(a, c)
            if key not in existing:
                break
        else:
            existing.difference_update(added)
            return None
        existing.add(key)
        added.append(key)
        out.append((c, loop[i], a))
        del loop[i], cos[i]
        m -= 1
        for at in ((i - 1) % m, i % m):
            cos[at] = _corner_cos(pts[loop[at - 1]], pts[loop[at]], pts[loop[(at + 1) % m]])
    a, b, c = loop
    out.append((c, b, a))
    return out


def _corner_cos(p: tuple, q: tuple, r: tuple) -> float:
    """Cosine of the angle at q between q→p and q→r."""
    ax, ay, az = p[0] - q[0], p[1] - q[1], p[2] - q[2]
    bx, by, bz = r[0] - q[0], r[1] - q[1], r[2] - q[2]
    den = math.sqrt(ax * ax + ay * ay + az * az) * math.sqrt(bx * bx + by * by + bz * bz) + 1e-300
    return (ax * bx + ay * by + az * bz) / den

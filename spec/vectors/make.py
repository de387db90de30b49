"""Regenerate the conformance vectors of this format version (run once per released version).

python spec/vectors/make.py   # writes spec/vectors/*.apca, *.npz, vectors.json

Existing vectors are frozen: a new format version adds files, it never rewrites old ones.
"""

import argparse
import hashlib
import json
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parents[1]), str(HERE.parents[1] / "codec")]

import apca  # noqa: E402
import jaxsimp  # noqa: E402
from apca import _container, _search  # noqa: E402
from apca._container import Chunk, pack, unpack  # noqa: E402


def _tiny() -> tuple[np.ndarray, np.ndarray]:
    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    t = np.arange(3, dtype=np.float32)[:, None, None]
    frames = base[None] * (1 + 0.1 * t) + np.array([0.5, -0.25, 2.0], np.float32) * t
    frames[:, 3, 2] += 0.05 * np.sin(t[:, 0, 0])
    return frames, np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], np.int32)


def _mixed_mesh() -> tuple[np.ndarray, np.ndarray]:
    """8 frames of a mesh that exercises FACES codec 2 (spec §6.6): an 8 × 8-vertex grid with a
    hole (boundaries), a closed tetrahedron (a second component), a fin of three triangles on one
    edge (non-manifold), a triangle of opposite orientation, 3 unreferenced vertices; vertices
    numbered at random (fixed seed), so that the chain differences of codec 1 cost more."""
    gx, gy = np.meshgrid(np.arange(8.0), np.arange(8.0), indexing="ij")
    grid = np.stack([gx.ravel(), gy.ravel(), np.zeros(64)], 1)
    quads = [
        (8 * i + j, 8 * (i + 1) + j, 8 * (i + 1) + j + 1, 8 * i + j + 1)
        for i in range(7)
        for j in range(7)
        if (i, j) not in ((2, 3), (2, 4))
    ]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    tet = np.array([[0, 0, 2], [1, 0, 2], [0, 1, 2], [0, 0, 3]], float) + [9, 0, 0]
    tris += [(64, 65, 66), (64, 67, 65), (64, 66, 67), (65, 67, 66)]
    fin = np.array([[0, 0, 4], [1, 0, 4], [0.5, 1, 4], [0.5, -1, 4], [0.5, 0, 5]], float)
    tris += [(68, 69, 70), (69, 68, 71), (69, 68, 72)]  # three triangles on the edge 68–69
    tris += [(0, 9, 1)]  # the grid's first quad once more, oriented the other way
    spare = np.array([[9, 9, 9], [-1, 2, 0], [3, -2, 1]], float)
    rest = np.concatenate([grid, tet, fin, spare])
    t = np.arange(8)[:, None, None]
    frames = rest[None] + 0.1 * np.sin(0.7 * t + rest[None, :, :1]) + 0.05 * t
    perm = np.random.default_rng(18).permutation(len(rest))  # old vertex perm[i] is new i
    new = np.empty_like(perm)
    new[perm] = np.arange(len(perm))
    return frames[:, perm].astype(np.float32), new[np.array(tris)].astype(np.int32)


def _with_unknown_chunk(data: bytes) -> bytes:
    """A file with an extra optional chunk of unknown type 200 that decoders must skip."""
    _, chunks = unpack(data)
    return pack(chunks + [Chunk(200, b"future optional data", required=False)])


def vectors() -> dict[str, bytes]:
    """The vectors that `main` writes when absent (the 1.0 ones came from the 1.0 encoder, whose
    `kg` path was the fixed-precision search; they are frozen and never regenerated)."""
    tiny, tiny_faces = _tiny()
    proc, proc_faces = jaxsimp.procedural_animation(n_frames=16, rings=6, segments=5, shear=0.1)
    mixed, mixed_faces = _mixed_mesh()
    return {
        "tiny": apca.encode(tiny, faces=tiny_faces, fps=30.0, bases=(1, 1, 1)),
        "no_affine": apca.encode(proc, affine=False, bases=(2, 0, 3), fps=24.0),
        "unknown_chunk": _with_unknown_chunk(apca.encode(tiny, bases=(0, 1, 0))),
        # 1.1: entropy codec 2 with mesh prediction (FACES required), and with Morton order.
        "rd_mesh": apca.encode(proc, faces=proc_faces, kg=0.5, metadata={"name": "tube"}),
        "rd_index": apca.encode(proc, kg=0.2, affine=False),
        # 1.2: entropy codec 3 (parent contexts), pinned: on a clip this small codec 2 is smaller.
        "rd_context": _pinned_codec(3, proc, faces=proc_faces, kg=0.2),
        # 1.3: FACES codec 2 (gate traversal, vertex order kept) and 3 (vertices renumbered).
        "faces_mixed": apca.encode(mixed, faces=mixed_faces, kg=1.0),
        "faces_reorder": apca.encode(mixed, faces=mixed_faces, kg=1.0, reorder=True),
    }


def _pinned_codec(entropy: int, frames, **options) -> bytes:
    saved, _search.CODECS = _search.CODECS, (entropy,)
    try:
        return apca.encode(frames, **options)
    finally:
        _search.CODECS = saved


def main(argv: list[str] | None = None) -> None:
    argparse.ArgumentParser(
        description="Write the conformance vectors of this format version that spec/vectors/ "
        "lacks (*.apca, *.npz, vectors.json); existing vectors are frozen and never rewritten."
    ).parse_args(argv)
    index = (
        json.loads((HERE / "vectors.json").read_text()) if (HERE / "vectors.json").exists() else {}
    )
    for name, data in vectors().items():
        if name in index:
            continue  # frozen
        (HERE / f"{name}.apca").write_bytes(data)
        rec = apca.decode(data)
        np.savez(
            HERE / f"{name}.npz",
            frames=apca.decode_frames(rec),
            mean=rec.mean,
            affine=rec.affine,
            **{f"bases_{a}": rec.bases[i] for i, a in enumerate("xyz")},
            **{f"coeffs_{a}": rec.coeffs[i] for i, a in enumerate("xyz")},
            # since 1.3: the decoded triangle list, exactly (FACES codecs 2, 3 fix its order)
            **({"faces": rec.faces} if name.startswith("faces_") else {}),
        )
        index[name] = {
            "file": f"{name}.apca",
            "bytes": len(data),
            "sha256": hashlib.sha256(data).hexdigest(),
            "version": f"{_container.MAJOR}.{unpack(data)[0]}",
            "preamble_hex": data[:20].hex(" "),
        }
    (HERE / "vectors.json").write_text(json.dumps(index, indent=2) + "\n")


if __name__ == "__main__":
    main()

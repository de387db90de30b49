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


def _with_unknown_chunk(data: bytes) -> bytes:
    """A file with an extra optional chunk of unknown type 200 that decoders must skip."""
    _, chunks = unpack(data)
    return pack(chunks + [Chunk(200, b"future optional data", required=False)])


def vectors() -> dict[str, bytes]:
    """The vectors that `main` writes when absent (the 1.0 ones came from the 1.0 encoder, whose
    `kg` path was the fixed-precision search; they are frozen and never regenerated)."""
    tiny, tiny_faces = _tiny()
    proc, proc_faces = jaxsimp.procedural_animation(n_frames=16, rings=6, segments=5, shear=0.1)
    return {
        "tiny": apca.encode(tiny, faces=tiny_faces, fps=30.0, bases=(1, 1, 1)),
        "no_affine": apca.encode(proc, affine=False, bases=(2, 0, 3), fps=24.0),
        "unknown_chunk": _with_unknown_chunk(apca.encode(tiny, bases=(0, 1, 0))),
        # 1.1: entropy codec 2 with mesh prediction (FACES required), and with Morton order.
        "rd_mesh": apca.encode(proc, faces=proc_faces, kg=0.5, metadata={"name": "tube"}),
        "rd_index": apca.encode(proc, kg=0.2, affine=False),
        # 1.2: entropy codec 3 (parent contexts), pinned: on a clip this small codec 2 is smaller.
        "rd_context": _pinned_codec(3, proc, faces=proc_faces, kg=0.2),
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

"""Read/write speed of apca.read_animation / write_animation per format, against peers.

Usage: OPENBLAS_NUM_THREADS=1 python benchmarks/io_formats.py [SEQUENCE.npz ...]
(default: every $JAXSIMP_DATA/anim/*.npz, JAXSIMP_DATA defaulting to ../shared/data). Each figure
is the best of 7 runs (2 for OBJ folders, ours and trimesh alike); every read is
checked bit-for-bit against the source frames. "read" includes faces, fps and the NaN/Inf
check. Peers, in the same process: np.load of vertices and faces for .npz,
trimesh.load(process=False, maintain_order=True) per frame for the OBJ folder.
"""

import os
import pathlib
import sys
import tempfile
import time

import numpy as np
import trimesh

import apca

DATA = pathlib.Path(
    os.environ.get("JAXSIMP_DATA", pathlib.Path(__file__).parents[1] / ".." / "shared" / "data")
)


def best(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def size(path: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in path.iterdir()) if path.is_dir() else path.stat().st_size


def trimesh_folder(folder: pathlib.Path) -> np.ndarray:
    files = sorted(folder.glob("frame_*.obj"))
    meshes = [trimesh.load(f, process=False, maintain_order=True) for f in files]
    return np.stack([np.asarray(m.vertices, np.float32) for m in meshes])


def main(paths):
    print(
        f"{'sequence':<16} {'format':<7} {'MB':>7} {'write s':>8} {'read s':>7} {'chunks s':>8} "
        f"{'peer':<16} {'peer s':>7} {'peer/ours':>9}"
    )
    for source in paths:
        anim = apca.read_animation(source)
        with tempfile.TemporaryDirectory() as tmp:
            for name in ("a.npz", "a.pc2", "a.mdd", "objs/"):
                target = pathlib.Path(tmp) / name
                n = 2 if name == "objs/" else 7
                write_s, _ = best(
                    lambda: apca.write_animation(target, anim.frames, faces=anim.faces, fps=24), n
                )
                read_s, back = best(lambda: apca.read_animation(target), n)
                assert np.array_equal(back.frames, anim.frames), name
                chunk_s, chunks = best(lambda: list(apca.iter_animation_chunks(target, 32)), n)
                assert np.array_equal(np.concatenate(chunks), anim.frames), name
                peer, peer_s = "", float("nan")
                if name == "a.npz":
                    peer = "np.load"
                    peer_s, theirs = best(
                        lambda: (lambda d: (d["vertices"], d["faces"]))(np.load(target)), n
                    )
                    assert np.array_equal(theirs[0], anim.frames)
                elif name == "objs/":
                    peer = "trimesh.load"
                    peer_s, theirs = best(lambda: trimesh_folder(target), n)
                    assert np.array_equal(theirs, anim.frames)
                print(
                    f"{pathlib.Path(source).stem:<16} {name.strip('a./'):<7} "
                    f"{size(target) / 1e6:>7.2f} "
                    f"{write_s:>8.3f} {read_s:>7.3f} {chunk_s:>8.3f} {peer:<16} {peer_s:>7.3f} "
                    f"{peer_s / read_s:>9.2f}"
                )


if __name__ == "__main__":
    sequences = sys.argv[1:] or sorted((DATA / "anim").glob("*.npz"))
    if not sequences:
        sys.exit(f"no sequences given and none in {DATA / 'anim'}")
    main(sequences)

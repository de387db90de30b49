"""Streaming rate–distortion encoder (apca.encode_chunks, apca encode --stream): same files as
the in-memory encoder, independent of the chunking, bounded memory, chunk errors."""

import json
import tracemalloc

import numpy as np
import pytest

import apca
import jaxsimp
from apca import _cli, _streaming
from apca._cli import main


@pytest.fixture(scope="module")
def tube():
    frames, faces = jaxsimp.procedural_animation(n_frames=40, rings=8, segments=6, shear=0.1)
    return np.asarray(frames, np.float32), np.asarray(faces)


def _chunks(x, n):
    return lambda: (x[s : s + n] for s in range(0, len(x), n))


def test_stream_equals_in_memory_file_when_the_pca_is_exact(tube):
    # min(F, V) = 40 ≤ rank + 8: one exact PCA pass, so the very same bytes.
    x, faces = tube
    for options in (
        {"faces": faces, "kg": 0.5},
        {"kg": 0.2, "affine": False},
        {"faces": faces, "max_error": 0.002},
    ):
        assert apca.encode_chunks(_chunks(x, 9), **options) == apca.encode(x, **options)


def test_file_does_not_depend_on_the_chunk_sizes(tube):
    x, faces = tube
    files = {apca.encode_chunks(_chunks(x, n), faces=faces, kg=0.3, rank=6) for n in (1, 7, len(x))}
    assert len(files) == 1


def test_randomized_pca_meets_the_target_within_a_percent_of_in_memory(tube):
    x, faces = tube
    for kg in (0.5, 0.1):
        mem = apca.encode(x, faces=faces, kg=kg)
        # rank 4 < min(F, V): truncated, iterated, grown by doubling while the search uses it all.
        data = apca.encode_chunks(_chunks(x, 16), n_frames=len(x), faces=faces, kg=kg, rank=4)
        got = jaxsimp.kg_error(x, apca.decode_frames(apca.decode(data)))
        assert 0.85 * kg <= got <= kg
        assert abs(len(data) / len(mem) - 1) < 0.01


def test_bpvf_budget_on_the_stream_path(tube):
    x, _ = tube
    data = apca.encode_chunks(_chunks(x, 13), bpvf=3.0, affine=False)
    assert 0.9 * 3.0 <= jaxsimp.bpvf(len(data), *x.shape[:2]) <= 3.0


def test_range_svd_is_exact_at_full_width_and_close_when_truncated():
    rng = np.random.default_rng(3)
    f, v = 60, 50
    ys = [
        rng.standard_normal((f, 8)) @ np.diag(2.0 ** -np.arange(8)) @ rng.standard_normal((8, v))
        + 1e-4 * rng.standard_normal((f, v))
        for _ in range(3)
    ]
    ys = [y - y.mean(0) for y in ys]
    planes = lambda name: ((s, [y[s : s + 7] for y in ys]) for s in range(0, f, 7))  # noqa: E731
    exact = [np.linalg.svd(y, compute_uv=False) for y in ys]
    for (s, vt), ref in zip(_streaming.range_svd(planes, f, v, cols=50, passes=1), exact):
        np.testing.assert_allclose(s, ref[: len(s)], rtol=0, atol=1e-10 * ref[0])
        np.testing.assert_allclose(vt @ vt.T, np.eye(len(s)), atol=1e-8)
    for (s, vt), ref, y in zip(_streaming.range_svd(planes, f, v, cols=12, passes=3), exact, ys):
        np.testing.assert_allclose(s[:8], ref[:8], rtol=1e-6)
        # The leading subspace: projecting Y onto it leaves the tail energy only.
        left = y - (y @ vt[:8].T) @ vt[:8]
        assert np.linalg.norm(left) <= 1.001 * np.sqrt((ref[8:] ** 2).sum())


def test_peak_memory_is_far_below_the_input():
    # Frames made per chunk (never held whole): 2400 × 400 float64 would be 23 MB.
    f, v = 2400, 400
    rng = np.random.default_rng(0)
    base, d1, d2 = (rng.standard_normal((v, 3)) for _ in range(3))

    def open_chunks():
        for s in range(0, f, 20):
            t = np.arange(s, min(s + 20, f))[:, None, None] / 50.0
            yield (
                base + np.sin(t) * d1 + np.cos(2.3 * t) * d2 + 1e-3 * np.sin(7.1 * t + base)
            ).astype(np.float32)

    # Once untraced first, on a few frames: loading (or compiling) the numba kernels and JAX's
    # first compiles allocate tens of MB of Python objects once per process, whatever the input.
    apca.encode_chunks(lambda: (c[:, :40] for c in open_chunks()), kg=0.5, rank=8, affine=False)
    tracemalloc.start()
    try:
        data = apca.encode_chunks(open_chunks, kg=0.5, rank=8, affine=False)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 0.25 * f * v * 3 * 8  # measured 3.4 MB; the in-memory encoder peaks at 45 MB here
    assert apca.decode(data).n_frames == f


def test_bad_chunks_name_the_chunk_and_frame(tube):
    x, _ = tube
    bad_v = lambda: iter([x[:5], x[5:9, :-1]])  # noqa: E731
    with pytest.raises(
        ValueError, match=r"chunk 1 \(frames from 5\): 47 vertices, but the first chunk has 48"
    ):
        apca.encode_chunks(bad_v)
    nan = x.copy()
    nan[11, 3, 1] = np.nan
    with pytest.raises(ValueError, match=r"chunk 2 \(frames from 10\): NaN or Inf at frame 11"):
        apca.encode_chunks(_chunks(nan, 5))
    with pytest.raises(ValueError, match=r"chunk 1 .*empty chunk"):
        apca.encode_chunks(lambda: iter([x[:3], x[3:3], x[3:]]))
    with pytest.raises(ValueError, match="yielded no frames"):
        apca.encode_chunks(lambda: iter([]))
    with pytest.raises(ValueError, match=r"shape \[f, V, 3\]"):
        apca.encode_chunks(lambda: iter([x[0]]))
    with pytest.raises(TypeError, match="open_chunks"):
        apca.encode_chunks(iter([x]))
    with pytest.raises(ValueError, match="yielded 40 frames on pass 1, expected 41"):
        apca.encode_chunks(_chunks(x, 8), n_frames=41)
    once = iter([x])
    with pytest.raises(ValueError, match="no frames on pass 2 .*fresh iterator"):
        apca.encode_chunks(lambda: once)
    calls = []

    def shrinking():  # a one-shot generator passed where a re-iterable source is needed
        calls.append(1)
        return iter([x] if len(calls) == 1 else [x[:20]])

    with pytest.raises(ValueError, match="yielded 20 frames on pass 2, expected 40"):
        apca.encode_chunks(shrinking, affine=False)
    for name, value in (("rank", 0), ("power_iters", 11), ("n_frames", 0)):
        with pytest.raises(ValueError, match=name):
            apca.encode_chunks(_chunks(x, 8), **{name: value})
    with pytest.raises(ValueError, match="face indices"):
        apca.encode_chunks(_chunks(x, 8), faces=np.array([[0, 1, 48]]))


def test_cli_stream_writes_the_in_memory_file_and_counts_passes(tmp_path, tube):
    x, faces = tube
    src = tmp_path / "tube.npz"
    np.savez(src, vertices=x, faces=faces)
    assert (
        main(
            [
                "encode",
                str(src),
                "-o",
                str(tmp_path / "s.apca"),
                "--stream",
                "--chunk",
                "6",
                "--kg",
                "0.5",
                "--report",
                str(tmp_path / "r.json"),
            ]
        )
        == 0
    )
    assert main(["encode", str(src), "-o", str(tmp_path / "m.apca"), "--kg", "0.5"]) == 0
    assert (tmp_path / "s.apca").read_bytes() == (tmp_path / "m.apca").read_bytes()
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["passes"] >= 4 and report["chunk_frames"] == 6
    expected = jaxsimp.animation_errors(x, apca.decode_frames(apca.read(tmp_path / "s.apca")))
    for key in ("kg", "rms", "max"):
        assert report["errors_percent"][key] == pytest.approx(expected[key], rel=1e-6)
    assert (
        main(["encode", str(src), "-o", str(tmp_path / "b.apca"), "--stream", "--bases", "1,1,1"])
        == 2
    )
    with pytest.raises(SystemExit) as exit_:
        main(["encode", str(src), "-o", str(tmp_path / "b.apca"), "--stream", "--chunk", "0"])
    assert exit_.value.code == 2


def test_read_animation_header_matches_read_animation(tmp_path, tube):
    x, faces = tube
    for name in ("a.npz", "a.pc2", "a.mdd", "objs/"):
        path = tmp_path / name
        apca.write_animation(path, x[:5], faces=faces, fps=30.0)
        head, anim = apca.read_animation_header(path), apca.read_animation(path)
        assert (head.n_frames, head.n_vertices, head.fps) == (
            anim.n_frames,
            anim.n_vertices,
            anim.fps,
        )
        assert (head.faces is None) == (anim.faces is None)
        if head.faces is not None:
            np.testing.assert_array_equal(head.faces, anim.faces)
    with pytest.raises(apca.ApcaError, match="truncated"):
        (tmp_path / "cut.pc2").write_bytes((tmp_path / "a.pc2").read_bytes()[:-4])
        apca.read_animation_header(tmp_path / "cut.pc2")


def test_cli_streams_automatically_above_the_size_threshold(tmp_path, tube, monkeypatch):
    x, faces = tube
    src = tmp_path / "tube.pc2"
    apca.write_animation(src, x)
    monkeypatch.setattr(_cli, "STREAM_BYTES", x.nbytes - 1)
    assert (
        main(
            [
                "encode",
                str(src),
                "-o",
                str(tmp_path / "a.apca"),
                "--kg",
                "0.4",
                "--report",
                str(tmp_path / "r.json"),
            ]
        )
        == 0
    )
    assert "passes" in json.loads((tmp_path / "r.json").read_text())
    monkeypatch.setattr(_cli, "STREAM_BYTES", x.nbytes)
    assert (
        main(
            [
                "encode",
                str(src),
                "-o",
                str(tmp_path / "b.apca"),
                "--kg",
                "0.4",
                "--report",
                str(tmp_path / "r.json"),
            ]
        )
        == 0
    )
    assert "passes" not in json.loads((tmp_path / "r.json").read_text())
    assert (tmp_path / "a.apca").read_bytes() == (tmp_path / "b.apca").read_bytes()

"""Readers and writers: round trips, golden bytes, frame order, streaming, errors, atomicity."""

import errno
import os
import pathlib
import struct
import zipfile

import numpy as np
import pytest

import apca
import jaxsimp
from apca import _io_cache, _io_npz, _io_obj

FORMATS = ["anim.npz", "anim.pc2", "anim.mdd", "frames/"]


def _animation(n_frames=5, n_vertices=7, seed=0):
    rng = np.random.default_rng(seed)
    frames = rng.normal(size=(n_frames, n_vertices, 3)).astype(np.float32) * 10
    faces = rng.integers(0, n_vertices, size=(2 * n_vertices, 3)).astype(np.int32)
    return frames, faces


def _error(match_all, call, *args, **kwargs):
    """Run call, expect a one-line ApcaError containing every string of match_all."""
    with pytest.raises(apca.ApcaError) as info:
        call(*args, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    for part in match_all:
        assert str(part) in message, message
    return info.value


def _leftovers(folder: pathlib.Path):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def _obj(vertices, faces=(), extra=""):
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, np.float64).tolist()]
    lines += ["f " + " ".join(str(i + 1) for i in face) for face in faces]
    return "\n".join(lines) + "\n" + extra


# -- round trips ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", FORMATS)
def test_round_trip_is_exact(tmp_path, name):
    frames, faces = _animation()
    apca.write_animation(tmp_path / name, frames, faces=faces, fps=25.0)
    anim = apca.read_animation(tmp_path / name)
    assert anim.frames.dtype == np.float32 and anim.frames.shape == frames.shape
    np.testing.assert_array_equal(anim.frames, frames)
    if name.endswith((".pc2", ".mdd")):
        assert anim.faces is None  # point caches store no connectivity
    else:
        assert anim.faces.dtype == np.int32
        np.testing.assert_array_equal(anim.faces, faces)
    assert anim.fps == {"anim.npz": 25.0, "anim.mdd": 25.0}.get(name)
    assert _leftovers(tmp_path) == []


def test_obj_round_trips_every_float32_bit_pattern_exactly(tmp_path):
    """'%.9g' has enough digits for float32: random finite bit patterns, subnormals, extremes."""
    rng = np.random.default_rng(1)
    bits = rng.integers(0, 2**32, size=30_000, dtype=np.uint64).astype(np.uint32)
    values = bits.view(np.float32)
    values = values[np.isfinite(values)]
    finfo = np.finfo(np.float32)
    special = np.array(
        [0.0, -0.0, finfo.max, -finfo.max, finfo.tiny, finfo.smallest_subnormal, 1 / 3], np.float32
    )
    values = np.concatenate([special, values])[: 3 * (values.size // 3)]
    frames = values.reshape(1, -1, 3)
    apca.write_animation(tmp_path / "out", frames, faces=np.array([[0, 1, 2]]))
    back = apca.read_animation(tmp_path / "out").frames
    np.testing.assert_array_equal(back.view(np.uint32), frames.view(np.uint32))  # also keeps -0.0


def test_float64_input_is_stored_as_float32(tmp_path):
    frames, _ = _animation()
    apca.write_animation(tmp_path / "a.pc2", frames.astype(np.float64) + 1e-12)
    np.testing.assert_array_equal(apca.read_animation(tmp_path / "a.pc2").frames, frames)


@pytest.mark.parametrize("fps", [24.0, 25.0, 29.97, 30.0, 59.94, 120.0])
def test_mdd_frame_rate_round_trips(tmp_path, fps):
    frames, _ = _animation(n_frames=50)
    apca.write_animation(tmp_path / "a.mdd", frames, fps=fps)
    assert apca.read_animation(tmp_path / "a.mdd").fps == fps


def test_mdd_rate_that_is_not_3_decimals_comes_back_within_float32_rounding(tmp_path):
    frames, _ = _animation(n_frames=50)
    apca.write_animation(tmp_path / "a.mdd", frames, fps=30000 / 1001)
    assert apca.read_animation(tmp_path / "a.mdd").fps == pytest.approx(30000 / 1001, rel=1e-6)


def test_mdd_without_a_constant_rate_has_no_fps(tmp_path):
    frames, _ = _animation(n_frames=3, n_vertices=1)
    uneven = struct.pack(">ii3f", 3, 1, 0.0, 0.1, 0.5) + frames.astype(">f4").tobytes()
    (tmp_path / "a.mdd").write_bytes(uneven)
    assert apca.read_animation(tmp_path / "a.mdd").fps is None
    apca.write_animation(tmp_path / "one.mdd", frames[:1])
    assert apca.read_animation(tmp_path / "one.mdd").fps is None


def test_fps_argument_overrides_the_file(tmp_path):
    frames, _ = _animation()
    apca.write_animation(tmp_path / "a.pc2", frames)
    assert apca.read_animation(tmp_path / "a.pc2", fps=30).fps == 30.0
    with pytest.raises(ValueError, match="fps"):
        apca.read_animation(tmp_path / "a.pc2", fps=0)


# -- golden bytes from the format descriptions ------------------------------------------------


GOLDEN_FRAMES = np.array([[[1, 2, 3], [4, 5, 6]], [[-1, 0.5, 0], [7, 8, 9.25]]], np.float32)


def test_pc2_golden_bytes(tmp_path):
    expected = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, 2, 0.0, 1.0, 2)
    expected += struct.pack("<12f", 1, 2, 3, 4, 5, 6, -1, 0.5, 0, 7, 8, 9.25)
    apca.write_animation(tmp_path / "g.pc2", GOLDEN_FRAMES)
    assert (tmp_path / "g.pc2").read_bytes() == expected
    (tmp_path / "hand.pc2").write_bytes(expected)
    np.testing.assert_array_equal(apca.read_animation(tmp_path / "hand.pc2").frames, GOLDEN_FRAMES)


def test_mdd_golden_bytes(tmp_path):
    expected = struct.pack(">ii", 2, 2) + struct.pack(">2f", 0.0, 1 / 24)
    expected += struct.pack(">12f", 1, 2, 3, 4, 5, 6, -1, 0.5, 0, 7, 8, 9.25)
    apca.write_animation(tmp_path / "g.mdd", GOLDEN_FRAMES, fps=24)
    assert (tmp_path / "g.mdd").read_bytes() == expected
    (tmp_path / "hand.mdd").write_bytes(expected)
    anim = apca.read_animation(tmp_path / "hand.mdd")
    np.testing.assert_array_equal(anim.frames, GOLDEN_FRAMES)
    assert anim.fps == 24.0


def test_obj_golden_text(tmp_path):
    apca.write_animation(tmp_path / "o", GOLDEN_FRAMES, faces=np.array([[0, 1, 1]]))
    assert sorted(os.listdir(tmp_path / "o")) == ["frame_0001.obj", "frame_0002.obj"]
    text = (tmp_path / "o" / "frame_0002.obj").read_text()
    assert text == "v -1 0.5 0\nv 7 8 9.25\nf 1 2 2\n"


# -- OBJ input ----------------------------------------------------------------------------


def test_obj_frames_are_ordered_by_number_not_name(tmp_path):
    for n in (10, 2, 1):
        (tmp_path / f"{n}.obj").write_text(_obj([[n, 0, 0]]))
    (tmp_path / "notes.txt").write_text("not a frame")
    assert apca.read_animation(tmp_path).frames[:, 0, 0].tolist() == [1, 2, 10]
    assert apca.read_animation(tmp_path / "*.obj").frames[:, 0, 0].tolist() == [1, 2, 10]


def test_obj_zero_padded_names_and_single_file(tmp_path):
    for n in (3, 1, 2):
        (tmp_path / f"horse-{n:04d}.obj").write_text(_obj([[n, 0, 0]]))
    assert apca.read_animation(tmp_path / "horse-*.obj").frames[:, 0, 0].tolist() == [1, 2, 3]
    one = apca.read_animation(tmp_path / "horse-0002.obj")
    assert one.frames.shape == (1, 1, 3) and one.frames[0, 0, 0] == 2 and one.faces is None


def test_obj_parser_reads_the_common_variants(tmp_path):
    text = (
        "# comment\r\nmtllib a.mtl\r\no body\r\nv 0 0 0\r\nv 1 0 0 1.0\r\n  v 1 1 0 0.5 0.5 0.5\r\n"
        "vn 0 0 1\r\nvt 0 0\r\nv 0 1 0 # trailing comment\r\ng group\r\nusemtl m\r\ns off\r\n"
        "f 1/1/1 2/1/1 3//1 4\r\nf -4 -3 -1\r\nv 5 5 5\r\nf\t-1 1 2\r\nl 1 2"
    )
    (tmp_path / "m.obj").write_bytes(text.encode())
    anim = apca.read_animation(tmp_path / "m.obj")
    assert anim.frames[0].tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [5, 5, 5]]
    assert anim.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 3], [4, 0, 1]]


def test_obj_parser_matches_trimesh_on_real_frames(tmp_path, data_dir):
    trimesh = pytest.importorskip("trimesh")
    data = np.load(data_dir / "anim" / "pcow.npz")
    apca.write_animation(tmp_path / "cow", data["vertices"][:2], faces=data["faces"])
    ours = _io_obj.parse_obj(tmp_path / "cow" / "frame_0002.obj")
    theirs = trimesh.load(tmp_path / "cow" / "frame_0002.obj", process=False, maintain_order=True)
    np.testing.assert_array_equal(ours.vertices, np.asarray(theirs.vertices, np.float32))
    np.testing.assert_array_equal(ours.faces, theirs.faces)


def test_read_points_and_read_animation_share_the_obj_parser(tmp_path):
    import jaxsimp

    text = (
        "v 0 0 0\nv 1 0 0 1.0\nv 1 1 0\nv 0 1 0\nv 9 9 9\n"  # the last one is unreferenced
        "vn 0 0 1\nvn 0 0 1\nvn 0 1 0\nvn 1 0 0 0.5\nvn 0 -1 0\nvt 0 0\n"
        "f 1/1/1 2/1/2 3/1/3 4/1/4\nf -5//1 3//3 -2//4\n"
    )
    (tmp_path / "m.obj").write_text(text)
    points = jaxsimp.read_points(tmp_path / "m.obj")
    anim = apca.read_animation(tmp_path / "m.obj")
    vertices = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [9, 9, 9]]
    faces = [[0, 1, 2], [0, 2, 3], [0, 2, 3]]
    assert points.points.tolist() == anim.frames[0].tolist() == vertices
    assert points.faces.tolist() == anim.faces.tolist() == faces
    assert points.points.dtype == np.float32 and points.faces.dtype == np.int32
    normals = [[0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [0, -1, 0]]
    assert points.normals.dtype == np.float32 and points.normals.tolist() == normals
    (tmp_path / "few.obj").write_text(text.replace("vn 0 -1 0\n", ""))
    assert jaxsimp.read_points(tmp_path / "few.obj").normals is None  # one vn per v, or none
    (tmp_path / "bad.obj").write_text(text.replace("f -5", "f 6"))
    with pytest.raises(jaxsimp.PointFileError, match="line 13.*outside the 5 vertices"):
        jaxsimp.read_points(tmp_path / "bad.obj")
    _error(
        ["bad.obj", "line 13", "outside the 5 vertices"], apca.read_animation, tmp_path / "bad.obj"
    )


def test_write_obj_replaces_only_a_folder_of_its_own_frames(tmp_path):
    frames, faces = _animation(n_frames=3)
    apca.write_animation(tmp_path / "out", frames, faces=faces)
    apca.write_animation(tmp_path / "out", frames[:2] + 1, faces=faces)
    assert sorted(os.listdir(tmp_path / "out")) == ["frame_0001.obj", "frame_0002.obj"]
    np.testing.assert_array_equal(apca.read_animation(tmp_path / "out").frames, frames[:2] + 1)
    (tmp_path / "out" / "keep.txt").write_text("mine")
    _error(["out", "keep.txt"], apca.write_animation, tmp_path / "out", frames, faces=faces)
    assert (tmp_path / "out" / "keep.txt").read_text() == "mine"
    assert _leftovers(tmp_path) == []
    with pytest.raises(ValueError, match="faces"):
        apca.write_animation(tmp_path / "new", frames)
    _error(["x.obj", "folder"], apca.write_animation, tmp_path / "x.obj", frames, faces=faces)


# -- streaming ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FORMATS)
def test_chunks_concatenate_to_the_whole_animation(tmp_path, name):
    frames, faces = _animation(n_frames=11)
    apca.write_animation(tmp_path / name, frames, faces=faces)
    chunks = list(apca.iter_animation_chunks(tmp_path / name, 4))
    assert [c.shape for c in chunks] == [(4, 7, 3), (4, 7, 3), (3, 7, 3)]
    assert all(c.dtype == np.float32 for c in chunks)
    np.testing.assert_array_equal(np.concatenate(chunks), frames)


def test_chunks_from_compressed_float64_and_fortran_npz(tmp_path):
    frames, faces = _animation(n_frames=9)
    np.savez_compressed(tmp_path / "c.npz", vertices=frames.astype(np.float64), faces=faces)
    np.savez(tmp_path / "f.npz", vertices=np.asfortranarray(frames))
    for name in ("c.npz", "f.npz"):
        assert (
            np.concatenate(list(apca.iter_animation_chunks(tmp_path / name, 2))).tolist()
            == frames.tolist()
        )
        np.testing.assert_array_equal(apca.read_animation(tmp_path / name).frames, frames)


def test_chunk_nan_names_the_frame_in_the_whole_file(tmp_path):
    frames, _ = _animation(n_frames=10)
    frames[7, 3, 1] = np.inf
    (tmp_path / "a.pc2").write_bytes(
        struct.pack("<12siiffi", b"POINTCACHE2\0", 1, 7, 0, 1, 10) + frames.tobytes()
    )
    chunks = apca.iter_animation_chunks(tmp_path / "a.pc2", 3)
    assert next(chunks).shape == (3, 7, 3)
    _error(["a.pc2", "frame 7", "vertex 3"], list, chunks)


def test_chunk_frames_must_be_positive(tmp_path):
    with pytest.raises(ValueError, match="chunk_frames"):
        next(apca.iter_animation_chunks(tmp_path / "a.pc2", 0))


# -- errors -------------------------------------------------------------------------------


def test_missing_file_and_unknown_format(tmp_path):
    _error(["nope.pc2", "no such file"], apca.read_animation, tmp_path / "nope.pc2")
    _error(["nope", "no such file"], apca.read_animation, tmp_path / "nope")
    _error(["*.obj", "no .obj files"], apca.read_animation, tmp_path / "*.obj")
    (tmp_path / "a.abc").write_bytes(b"x")
    _error(
        ["a.abc", "'.abc'", ".npz", ".pc2", ".mdd", ".obj"], apca.read_animation, tmp_path / "a.abc"
    )
    _error(
        ["a.abc", "'.abc'", ".pc2"], apca.write_animation, tmp_path / "a.abc", np.zeros((1, 1, 3))
    )
    with pytest.raises(TypeError, match="path"):
        apca.read_animation(3)


def test_wrong_magic_and_version(tmp_path):
    (tmp_path / "a.pc2").write_bytes(b"POINTCACHE3\0" + bytes(20))
    _error(["a.pc2", "magic", "POINTCACHE2"], apca.read_animation, tmp_path / "a.pc2")
    (tmp_path / "b.pc2").write_bytes(
        struct.pack("<12siiffi", b"POINTCACHE2\0", 2, 1, 0, 1, 1) + bytes(12)
    )
    _error(["b.pc2", "version 2"], apca.read_animation, tmp_path / "b.pc2")
    (tmp_path / "c.npz").write_bytes(b"\x93NUMPY not a zip")
    _error(["c.npz", "magic"], apca.read_animation, tmp_path / "c.npz")


@pytest.mark.parametrize(
    "name, cut", [("a.pc2", 32 + 12 * 7 * 5 - 1), ("a.mdd", 8 + 20 + 100), ("a.pc2", 20)]
)
def test_truncated_cache_reports_expected_and_actual_bytes(tmp_path, name, cut):
    frames, _ = _animation()
    apca.write_animation(tmp_path / name, frames)
    data = (tmp_path / name).read_bytes()
    (tmp_path / name).write_bytes(data[:cut])
    expected = len(data) if cut > 32 else 32
    _error(
        [name, "truncated", f"expected {expected} bytes", f"got {cut}"],
        apca.read_animation,
        tmp_path / name,
    )
    (tmp_path / name).write_bytes(data + b"\0")
    _error([name, "trailing", f"got {len(data) + 1}"], apca.read_animation, tmp_path / name)


def test_truncated_and_corrupt_npz(tmp_path):
    frames, faces = _animation()
    apca.write_animation(tmp_path / "a.npz", frames, faces=faces)
    data = (tmp_path / "a.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    err = _error(["cut.npz", "corrupt"], apca.read_animation, tmp_path / "cut.npz")
    assert isinstance(err.__cause__, zipfile.BadZipFile)
    with zipfile.ZipFile(tmp_path / "short.npz", "w") as zf:  # header says 5 frames, data holds 4
        zf.writestr("vertices.npy", data_of_npy(frames)[: -7 * 3 * 4])
    _error(
        ["short.npz", "truncated", f"expected {frames.nbytes} bytes", f"got {frames.nbytes - 84}"],
        apca.read_animation,
        tmp_path / "short.npz",
    )


def data_of_npy(array):
    import io

    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def test_npz_content_errors(tmp_path):
    frames, faces = _animation()
    cases = {
        "novertices.npz": (dict(points=frames), ["no array 'vertices'", "points"]),
        "shape.npz": (dict(vertices=frames[..., :2]), ["shape [F, V, 3]", "[5, 7, 2]"]),
        "dtype.npz": (dict(vertices=frames.astype(complex)), ["real numbers", "complex"]),
        "empty.npz": (dict(vertices=frames[:0]), ["empty", "0 frames"]),
        "novert.npz": (dict(vertices=frames[:, :0]), ["empty", "0 vertices"]),
        "faces.npz": (dict(vertices=frames, faces=faces + 1), ["face", "outside the 7 vertices"]),
        "ffaces.npz": (
            dict(vertices=frames, faces=faces.astype(float)),
            ["faces must be integers"],
        ),
        "fps.npz": (dict(vertices=frames, fps=np.float64(-1)), ["'fps'"]),
        "object.npz": (dict(vertices=frames, faces=np.array([None, 1], dtype=object)), ["'faces'"]),
    }
    for name, (arrays, parts) in cases.items():
        np.savez(tmp_path / name, **arrays)
        _error([name, *parts], apca.read_animation, tmp_path / name)


def test_nan_and_inf_name_the_frame(tmp_path):
    frames, faces = _animation()
    frames[3, 2, 0] = np.nan
    for name in ("a.npz", "a.pc2", "a.mdd"):
        if name == "a.npz":
            np.savez(tmp_path / name, vertices=frames)
        else:
            header = (
                struct.pack("<12siiffi", b"POINTCACHE2\0", 1, 7, 0, 1, 5)
                if name == "a.pc2"
                else struct.pack(">ii5f", 5, 7, 0, 1, 2, 3, 4)
            )
            (tmp_path / name).write_bytes(
                header + frames.astype("<f4" if name == "a.pc2" else ">f4").tobytes()
            )
        _error([name, "frame 3", "NaN/Inf", "vertex 2"], apca.read_animation, tmp_path / name)
    _error(["frame 3", "NaN/Inf"], apca.write_animation, tmp_path / "w.pc2", frames)
    assert not (tmp_path / "w.pc2").exists()
    (tmp_path / "objs").mkdir()
    (tmp_path / "objs" / "1.obj").write_text(_obj(frames[0], faces))
    (tmp_path / "objs" / "2.obj").write_text(_obj(frames[0], faces).replace("v ", "v inf ", 1))
    _error(["2.obj", "frame 1", "NaN/Inf"], apca.read_animation, tmp_path / "objs")


def test_empty_caches(tmp_path):
    (tmp_path / "a.pc2").write_bytes(struct.pack("<12siiffi", b"POINTCACHE2\0", 1, 10, 0, 1, 0))
    _error(["a.pc2", "empty", "0 frames"], apca.read_animation, tmp_path / "a.pc2")
    (tmp_path / "a.mdd").write_bytes(struct.pack(">ii3f", 3, 0, 0, 1, 2))
    _error(["a.mdd", "empty", "0 vertices"], apca.read_animation, tmp_path / "a.mdd")
    (tmp_path / "b.mdd").write_bytes(struct.pack(">ii", -1, 5))
    _error(["b.mdd", "-1 frames"], apca.read_animation, tmp_path / "b.mdd")
    _error(["0 frames"], apca.write_animation, tmp_path / "c.pc2", np.zeros((0, 4, 3)))


def test_obj_frames_must_share_vertices_and_faces(tmp_path):
    frames, faces = _animation(n_frames=3)
    folder = tmp_path / "seq"
    folder.mkdir()
    (folder / "1.obj").write_text(_obj(frames[0], faces))
    (folder / "2.obj").write_text(_obj(frames[1], faces))
    (folder / "10.obj").write_text(_obj(frames[2, :6], faces[:1] % 6))
    _error(["10.obj", "6 vertices", "1.obj has 7"], apca.read_animation, folder)
    changed = faces.copy()
    changed[4] = changed[4, ::-1]
    (folder / "10.obj").write_text(_obj(frames[2], changed))
    _error(["10.obj", "faces differ", "face 4"], apca.read_animation, folder)
    (folder / "10.obj").write_text(_obj(frames[2], faces[:-1]))
    _error(
        ["10.obj", "faces differ", f"{len(faces) - 1} faces against {len(faces)}"],
        apca.read_animation,
        folder,
    )
    (folder / "10.obj").write_text(_obj(frames[2]))
    _error(["10.obj", "faces differ"], apca.read_animation, folder)


def test_obj_file_errors_name_file_and_line(tmp_path):
    cases = {
        "short.obj": ("v 0 0 0\nv 1 2\n", ["line 2", "'v 1 2'", "x y z"]),
        "text.obj": ("v 0 0 0\nv 1 2 abc\n", ["line 2", "cannot parse"]),
        "range.obj": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 4\n", ["line 4", "outside the 3 vertices"]),
        "zero.obj": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 0 1 2\n", ["line 4", "outside"]),
        "negative.obj": ("v 0 0 0\nf -1 -2 -3\nv 1 0 0\nv 1 1 0\n", ["line 2", "outside"]),
        "corners.obj": ("v 0 0 0\nv 1 0 0\nf 1 2\n", ["line 3", "3 or more corners"]),
        "badface.obj": (
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 x\n",
            ["line 4", "cannot parse the face"],
        ),
        "huge.obj": (
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nf 1 2 99999999999999999999\n",
            ["line 5", "cannot parse"],
        ),
        "empty.obj": ("# nothing\n", ["empty", "0 vertices"]),
    }
    for name, (text, parts) in cases.items():
        (tmp_path / name).write_text(text)
        _error([name, *parts], apca.read_animation, tmp_path / name)


def test_obj_names_without_or_with_equal_numbers(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "1.obj").write_text(_obj([[0, 0, 0]]))
    (tmp_path / "a" / "rest.obj").write_text(_obj([[0, 0, 0]]))
    _error(["rest.obj", "no frame number"], apca.read_animation, tmp_path / "a")
    (tmp_path / "a" / "rest.obj").rename(tmp_path / "a" / "01.obj")
    _error(["1.obj", "same frame number 1"], apca.read_animation, tmp_path / "a")


def test_write_argument_errors(tmp_path):
    # Under pytest the jaxtyping hook (a TypeError) rejects a wrong rank before our ValueError.
    with pytest.raises((ValueError, TypeError), match="frames"):
        apca.write_animation(tmp_path / "a.pc2", np.zeros((3, 4)))
    with pytest.raises(ValueError, match="fps"):
        apca.write_animation(tmp_path / "a.mdd", np.zeros((1, 1, 3)), fps=float("nan"))
    _error(
        ["a.npz", "outside the 1 vertices"],
        apca.write_animation,
        tmp_path / "a.npz",
        np.zeros((1, 1, 3)),
        faces=np.array([[0, 0, 1]]),
    )


# -- atomic writes --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["a.pc2", "a.mdd", "a.npz"])
def test_failed_write_leaves_no_file(tmp_path, monkeypatch, name):
    frames, faces = _animation()

    def fail_midway(f, *args, **kwargs):
        f.write(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(_io_cache, "write_blocks", fail_midway)
    monkeypatch.setattr(_io_npz, "write_npz", fail_midway)
    _error([name, "No space left"], apca.write_animation, tmp_path / name, frames, faces=faces)
    assert os.listdir(tmp_path) == []
    (tmp_path / name).write_bytes(b"old")
    _error([name], apca.write_animation, tmp_path / name, frames, faces=faces)
    assert os.listdir(tmp_path) == [name] and (tmp_path / name).read_bytes() == b"old"


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    def interrupt(f, *args):
        f.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(_io_cache, "write_blocks", interrupt)
    with pytest.raises(KeyboardInterrupt):
        apca.write_animation(tmp_path / "a.pc2", np.zeros((2, 2, 3)))
    assert os.listdir(tmp_path) == []


def test_failed_obj_folder_write_leaves_nothing(tmp_path, monkeypatch):
    frames, faces = _animation(n_frames=6)
    opened = []

    def failing_open(path, mode="r", *args, **kwargs):
        opened.append(path)
        if len(opened) == 4:
            raise OSError(errno.EDQUOT, "Disk quota exceeded")
        return open(path, mode, *args, **kwargs)

    monkeypatch.setattr(_io_obj, "open", failing_open, raising=False)
    _error(["out", "quota"], apca.write_animation, tmp_path / "out", frames, faces=faces)
    assert len(opened) == 4 and os.listdir(tmp_path) == []
    monkeypatch.undo()
    apca.write_animation(tmp_path / "out", frames, faces=faces)
    monkeypatch.setattr(_io_obj, "open", failing_open, raising=False)
    opened.clear()
    _error(["out"], apca.write_animation, tmp_path / "out", frames + 1, faces=faces)
    assert os.listdir(tmp_path) == ["out"]  # the earlier folder is kept whole
    np.testing.assert_array_equal(apca.read_animation(tmp_path / "out").frames, frames)


# -- real data ------------------------------------------------------------------------------


def test_reads_the_shared_horse_gallop(data_dir, tmp_path):
    path = data_dir / "anim" / "horse-gallop.npz"
    anim = apca.read_animation(path)
    raw = np.load(path)
    assert (
        anim.frames.shape == (48, 8431, 3) and anim.faces.shape == (16843, 3) and anim.fps is None
    )
    np.testing.assert_array_equal(anim.frames, raw["vertices"])
    np.testing.assert_array_equal(anim.faces, raw["faces"])
    np.testing.assert_array_equal(
        np.concatenate(list(apca.iter_animation_chunks(path, 20))), anim.frames
    )
    # One gallop cycle played twice (shared/data/README.md): these 0-based pairs are bit-identical.
    same = [i for i in range(24) if np.array_equal(anim.frames[i], anim.frames[i + 24])]
    assert same == [3, 11, 12, 17, 23]
    apca.write_animation(tmp_path / "h.mdd", anim.frames, fps=24)
    back = apca.read_animation(tmp_path / "h.mdd")
    np.testing.assert_array_equal(back.frames, anim.frames)
    assert back.fps == 24.0


# -- hostile input --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["a.pc2", "a.mdd", "a.npz", "o/"])
def test_every_truncation_and_random_flips_give_apca_errors(tmp_path, name):
    """Damaged files either still read as a valid animation or raise ApcaError; nothing else."""
    frames, faces = _animation(n_frames=2, n_vertices=3)
    apca.write_animation(tmp_path / name, frames, faces=faces[:2])
    source = tmp_path / name / "frame_0002.obj" if name == "o/" else tmp_path / name
    data = source.read_bytes()
    bad = tmp_path / ("bad.obj" if name == "o/" else f"bad{source.suffix}")
    rng = np.random.default_rng(2)
    damaged = [data[:cut] for cut in range(len(data))]
    for _ in range(200):
        flipped = bytearray(data)
        flipped[rng.integers(len(data))] ^= 1 << int(rng.integers(8))
        damaged.append(bytes(flipped))
    errors = 0
    for blob in damaged:
        bad.write_bytes(blob)
        try:
            anim = apca.read_animation(bad)
        except apca.ApcaError as err:
            errors += 1
            assert "\n" not in str(err) and str(bad) in str(err)
        else:
            assert anim.frames.dtype == np.float32 and np.isfinite(anim.frames).all()
    assert (
        errors >= len(data) - 4
    )  # every truncation (bar OBJ cuts inside trailing text) is refused


# -- temporaries: named for the target, removed when their writer died ------------------------

ROOT = pathlib.Path(__file__).parents[1]

# Writes TARGET through the given writer, stopping midway: prints its pid, then sleeps.
_SLOW_WRITER = """
import os, sys, time, pathlib
import numpy as np
import apca
from apca import _io_obj
from jaxsimp.internal import atomic_write
target = pathlib.Path(sys.argv[2])
def stop(*args, **kwargs):
    print(os.getpid(), flush=True)
    time.sleep(120)
if sys.argv[1] == "file":
    atomic_write(target, lambda f: (f.write(b"x" * 4096), stop()))
else:
    _io_obj.open = lambda *a, **k: stop()
    apca.write_animation(target, np.zeros((2, 3, 3)), faces=np.array([[0, 1, 2]]))
"""


def _killed_midway(kind: str, target: pathlib.Path) -> int:
    """Run a writer of target in a subprocess, SIGKILL it midway; return its pid."""
    import signal
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "codec")]))
    env.pop("EAGER_IMPORT", None)
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_WRITER, kind, str(target)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        pid = int(proc.stdout.readline())
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        proc.stdout.close()
    return pid


@pytest.mark.parametrize("kind, name", [("file", "t.npz"), ("folder", "frames")])
def test_the_next_write_removes_what_a_killed_writer_left(tmp_path, kind, name):
    target = tmp_path / name
    pid = _killed_midway(kind, target)
    left = _leftovers(tmp_path)
    assert len(left) == 1 and left[0].startswith(f".{name}.{pid}-"), left
    # A live writer's temporary of the same target (this process's own) must survive.
    live = tmp_path / f".{name}.{os.getpid()}-0123456789ab.tmp"
    live.write_bytes(b"in progress")
    frames, faces = _animation()
    apca.write_animation(target, frames, faces=faces)
    assert _leftovers(tmp_path) == [live.name]
    np.testing.assert_array_equal(apca.read_animation(target).frames, frames)


def test_temporaries_of_live_processes_and_other_targets_are_kept(tmp_path):
    import subprocess
    import sys

    from jaxsimp.internal import atomic_write, remove_stale_temporaries

    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        kept = [
            f".t.npz.{sleeper.pid}-0123456789ab.tmp",  # a live writer
            f".u.npz.{2**22 + 1}-0123456789ab.tmp",  # another target
            ".t.npz.0123456789ab.tmp",  # not our pattern
        ]
        for name in kept:
            (tmp_path / name).write_bytes(b"")
        dead = tmp_path / f".t.npz.{2**22 + 1}-0123456789ab.tmp.usdc"  # above pid_max
        dead.write_bytes(b"")
        assert remove_stale_temporaries(tmp_path / "t.npz") == [dead]
        atomic_write(tmp_path / "t.npz", lambda f: f.write(b"new"))
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(kept + ["t.npz"])
    finally:
        sleeper.kill()
        sleeper.wait()


@pytest.mark.parametrize("name", ["a.npz", "a.mdd", "frames/", "a.usdc"])
def test_a_failed_rename_names_the_target_not_the_temporary(tmp_path, monkeypatch, name):
    frames, faces = _animation()

    def refuse(src, dst, *args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", os.fspath(src))

    record = apca.decode(apca.encode(frames, faces=faces, bases=(2, 2, 2)))
    monkeypatch.setattr(os, "replace", refuse)
    if name.endswith(".usdc"):
        err = _error([name, "Permission denied"], apca.to_usd, record, tmp_path / name)
    else:
        err = _error(
            [name.rstrip("/"), "Permission denied"],
            apca.write_animation,
            tmp_path / name,
            frames,
            faces=faces,
        )
    assert ".tmp" not in str(err) and not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_jaxsimp_writers_name_the_target_not_the_temporary(tmp_path, monkeypatch):
    import jaxsimp

    def refuse(src, dst, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", os.fspath(src), None, os.fspath(dst))

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OSError) as info:
        jaxsimp.write_points(tmp_path / "p.ply", np.zeros((4, 3)))
    assert info.value.filename == str(tmp_path / "p.ply") and ".tmp" not in str(info.value)
    assert info.value.errno == errno.EROFS and _leftovers(tmp_path) == []


def test_mdd_and_pc2_of_a_later_range_keep_its_frame_times(tmp_path):
    apca.write_animation(tmp_path / "p.mdd", GOLDEN_FRAMES, fps=24, start_frame=10)
    times = np.fromfile(tmp_path / "p.mdd", dtype=">f4", count=2, offset=8)
    np.testing.assert_allclose(times, [10 / 24, 11 / 24], rtol=1e-7)
    assert apca.read_animation(tmp_path / "p.mdd").fps == 24.0
    apca.write_animation(tmp_path / "p.pc2", GOLDEN_FRAMES, start_frame=10)
    head = struct.unpack("<12siiffi", (tmp_path / "p.pc2").read_bytes()[:32])
    assert head[3:5] == (10.0, 1.0)
    with pytest.raises(ValueError, match="start_frame"):
        apca.write_animation(tmp_path / "q.mdd", GOLDEN_FRAMES, start_frame=float("nan"))


def test_a_read_only_file_system_is_reported_for_the_target(tmp_path, monkeypatch):
    # There even unlinking a missing name fails with EROFS: the cleanup must not mask the error.
    from jaxsimp.internal import atomic_write

    def read_only(path, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", os.fspath(path))

    monkeypatch.setattr(os, "open", read_only)
    monkeypatch.setattr(pathlib.Path, "unlink", read_only)
    with pytest.raises(OSError) as info:
        atomic_write(tmp_path / "r.json", lambda f: f.write(b"{}"))
    assert info.value.errno == errno.EROFS and info.value.filename == str(tmp_path / "r.json")
    _error(
        ["a.npz: cannot write: Read-only file system"],
        apca.write_animation,
        tmp_path / "a.npz",
        np.zeros((1, 3, 3)),
    )


def test_malformed_ply_elements_are_a_point_file_error(tmp_path):
    # Found by benchmarks/fuzz.py: a face element without its list property (trimesh's parser
    # then fails with UnboundLocalError) and a face list without its types.
    header = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
    rows = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
    bad = {
        "face_without_list.ply": header
        + "property float z\nelement face 1\nend_header\n"
        + rows
        + "3 0 1 2\n",
        "face_list_without_types.ply": header + "property float z\nelement face 1\n"
        "property list vertex_indices\nend_header\n" + rows + "3 0 1 2\n",
    }
    for name, text in bad.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(jaxsimp.PointFileError, match=f"{name}: not a valid PLY file"):
            jaxsimp.read_points(path)

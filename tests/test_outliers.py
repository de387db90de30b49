"""Data that a single point can make lie: far points warn (jaxsimp.OutlierWarning), coordinates
beyond the encoder's range and far vertices that leave the rest of a clip under one quantisation
step are refused, and malformed point files are named with what is wrong with them."""

import warnings

import numpy as np
import pytest

import apca
import jaxsimp
from apca._cli import main as apca_main
from jaxsimp._cli import main as jaxsimp_main
from jaxsimp.internal import far_points


def _clip(value=None, *, frame=5, vertex=17):
    frames, faces = jaxsimp.procedural_animation(n_frames=24)
    if value is not None:
        frames[frame, vertex, 0] = value
    return frames, faces


def _sphere(n=2000, seed=0):
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def test_far_points_of_a_cloud_and_of_frames():
    x = _sphere(500)
    assert far_points(x).index.shape == (0, 1)
    x[123] = (1e4, 0, 0)
    far = far_points(x)
    assert far.index.tolist() == [[123]] and 5e3 < far.ratio[0] < 2e4
    frames = np.stack([_sphere(300, seed) for seed in range(4)])
    frames[2, 45] *= 500
    far = far_points(frames)
    assert far.index.tolist() == [[2, 45]] and far.median.shape == (4,)
    with pytest.raises(ValueError, match="factor must be > 1, got 1.0"):
        far_points(x, factor=1.0)


def test_a_coordinate_beyond_the_range_is_refused_naming_vertex_frame_and_value():
    frames, faces = _clip(3e38)
    with pytest.raises(apca.ApcaError, match=r"vertex 17 at frame 5 has x = 3e\+38"):
        apca.encode(frames, faces=faces)
    with pytest.raises(apca.ApcaError, match=r"vertex 17 at frame 5 has x = 3e\+38"):
        apca.encode_chunks(lambda: (frames[s : s + 7] for s in range(0, 24, 7)), faces=faces)
    with pytest.raises(apca.ApcaError, match="vertex 17 at frame 5"):
        apca.encode(frames, bases=(2, 2, 2))


def test_a_vertex_that_flattens_the_rest_of_the_clip_is_refused():
    frames, faces = _clip(1e20)
    with (
        pytest.warns(jaxsimp.OutlierWarning),
        pytest.raises(apca.ApcaError, match="vertex 17 at frame 5 .* would decode to a point"),
    ):
        apca.encode(frames, faces=faces)
    with (
        pytest.warns(jaxsimp.OutlierWarning),
        pytest.raises(apca.ApcaError, match="vertex 17 at frame 5 .* would decode to a point"),
    ):
        apca.encode_chunks(lambda: iter([frames]), faces=faces)


def test_a_far_vertex_warns_with_its_vertex_frame_and_distance():
    # 1e5 on a clip of radius 0.5: the step the KG target allows is ~100, the rest decodes to a
    # point (before: exit 0, KG 0.4 %, every other vertex 2.9 off on a 2.8-wide clip).
    frames, faces = _clip(1e5)
    with pytest.warns(jaxsimp.OutlierWarning, match=r"vertex 17 at frame 5 \(100000, .*\) lies"):
        with pytest.raises(apca.ApcaError, match="vertex 17 at frame 5 .* decode to a point"):
            apca.encode(frames, faces=faces, kg=0.5)
    # 300: coded, with the warning; the file meets its target on the extent it inflates.
    frames, faces = _clip(300.0)
    with pytest.warns(
        jaxsimp.OutlierWarning, match=r"vertex 17 at frame 5 \(300, .*\) lies 5\d\d×"
    ):
        data = apca.encode(frames, faces=faces, kg=0.5)
    assert jaxsimp.kg_error(frames, apca.decode_frames(apca.decode(data))) <= 0.5
    with pytest.warns(jaxsimp.OutlierWarning, match="vertex 17 at frame 5"):
        assert apca.encode_chunks(lambda: iter([frames]), faces=faces, kg=0.5) == data
    clean, _ = _clip()
    with warnings.catch_warnings():
        warnings.simplefilter("error", jaxsimp.OutlierWarning)
        apca.encode(clean, faces=faces, kg=0.5)


def test_apca_cli_prints_the_warning_as_one_line_and_refuses_garbage(tmp_path, capsys):
    frames, faces = _clip(300.0)
    src, out = tmp_path / "far.npz", tmp_path / "far.apca"
    apca.write_animation(src, frames, faces=faces)
    assert apca_main(["encode", str(src), "-o", str(out)]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(lines) == 1 and lines[0].startswith("apca encode: warning: frames: vertex 17 at")
    frames[5, 17, 0] = 3e38
    apca.write_animation(src, frames, faces=faces)
    bad = tmp_path / "bad.apca"
    assert apca_main(["encode", str(src), "-o", str(bad)]) == 1
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert lines == [
        "apca encode: frames: vertex 17 at frame 5 has x = 3e+38, beyond the encoder's range ±1e+30"
    ]
    assert not bad.exists()


def test_simplify_warns_of_a_far_point(tmp_path, capsys):
    x = _sphere(2000)
    x[77] = (300.0, 0.0, 0.0)
    with pytest.warns(jaxsimp.OutlierWarning, match=r"point 77 \(300 0 0\) lies 3\d\d× .*isolated"):
        jaxsimp.simplify(x, flatness=0.01)
    with pytest.warns(jaxsimp.OutlierWarning, match="point 77 .* kept"):
        jaxsimp.simplify(x, flatness=0.01, isolation=None)
    src = tmp_path / "far.xyz"
    np.savetxt(src, x)
    assert jaxsimp_main(["simplify", str(src), "-o", str(tmp_path / "s.ply"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.startswith("jaxsimp simplify: warning: points: point 77") and err.count("\n") == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", jaxsimp.OutlierWarning)
        jaxsimp.simplify(_sphere(2000), flatness=0.01)


def test_identical_points_coincide():
    with pytest.raises(jaxsimp.PointCloudError, match="all 5000 points coincide"):
        jaxsimp.simplify(np.tile([[0.1, 0.7, 3.3]], (5000, 1)), ratio=0.1)
    with pytest.raises(jaxsimp.PointCloudError, match="all 5000 points coincide"):
        jaxsimp.simplify(np.full((5000, 3), 1e6) + np.arange(5000)[:, None] % 2 * 1e-3)


def test_a_non_finite_point_names_the_file(tmp_path, capsys):
    bad = tmp_path / "bad.xyz"
    bad.write_text("0 0 0\n1 0 0\nnan 1 0\n0 0 1\n1 1 1\n")
    with pytest.raises(jaxsimp.PointFileError, match=r"bad.xyz: 1 point is not finite \(point 2"):
        jaxsimp.read_points(bad)
    assert jaxsimp_main(["simplify", str(bad), "-o", str(tmp_path / "o.ply")]) == 1
    err = capsys.readouterr().err
    assert err == f"jaxsimp simplify: {bad}: 1 point is not finite (point 2: nan 1 0)\n"


_HEADER = b"ply\nformat binary_little_endian 1.0\nelement vertex 100\n" + b"".join(
    b"property float %s\n" % c for c in (b"x", b"y", b"z")
)


@pytest.mark.parametrize(
    "content, reason",
    [
        (np.random.default_rng(0).bytes(4000), "does not start with the line 'ply'"),
        (b"ply\n" + np.random.default_rng(1).bytes(4000), "not a valid PLY file"),
        (_HEADER[:-9], "no end_header"),
        (_HEADER + b"end_header\n" + bytes(12 * 40), r"promises 100 vertex .*1200 bytes.* 480"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
            b"property float z\nend_header\n0 0 0\n1 0 0\n",
            "promises 5 vertex .*2 rows",
        ),
        (b"ply\nformat ascii 1.0\nelement vertex five\nend_header\n", "header line 3"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            b"property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
            b"end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
            r"face indices span \[0, 7\]",
        ),
    ],
)
def test_a_garbage_ply_is_not_a_valid_ply_file(tmp_path, content, reason):
    path = tmp_path / "garbage.ply"
    path.write_bytes(content)
    with pytest.raises(jaxsimp.PointFileError, match=rf"garbage.ply: .*{reason}"):
        jaxsimp.read_points(path)


def test_an_ascii_ply_with_normals_reads(tmp_path):
    # trimesh gives an ASCII PLY's columns as a dict, a binary one's as a structured array.
    path = tmp_path / "a.ply"
    path.write_bytes(
        b"ply\nformat ascii 1.0\nelement vertex 2\n"
        + b"".join(b"property float %s\n" % c for c in (b"x", b"y", b"z", b"nx", b"ny", b"nz"))
        + b"end_header\n0 0 0 0 0 1\n1 2 3 1 0 0\n"
    )
    data = jaxsimp.read_points(path)
    assert data.points.tolist() == [[0, 0, 0], [1, 2, 3]]
    assert data.normals.tolist() == [[0, 0, 1], [1, 0, 0]]

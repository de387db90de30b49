"""FACES codec 4 (format 1.5): the vertex sweep of the triangle list (spec §6.6.1)."""

import numpy as np
import pytest
from test_connectivity import MESHES, TETRA, _grid, _strip

import apca
from apca import _sweep_kernel as k
from apca._connectivity import (
    _floor_bytes,
    _kernel,
    _read_sweep_blocks,
    _traversal_symbols,
    canonical_faces,
    decode_faces_sweep,
    encode_faces,
    encode_faces_sweep,
    narrow_streams,
)
from apca._container import pack, unpack
from apca._encode import _faces_payload
from apca._payloads import face_chain
from apca._rans import BlockReader
from apca._zstd_planes import encode_ints


def _symbols(faces, n: int) -> dict[str, list]:
    sid, val = k.encode_faces(np.asarray(faces, np.int64), n)

    def of(lo: int, hi: int) -> list:
        return val[(sid >= lo) & (sid < hi)].tolist()

    bd = [(int(s - k.S_BD), int(v)) for s, v in zip(sid, val) if k.S_BD <= s < k.S_FAR]
    return {
        "count": of(k.S_COUNT, k.S_BD),
        "bd": bd,
        "far": of(k.S_FAR, k.S_MORE),
        "more": of(k.S_MORE, k.S_CSEL),
        "csel": of(k.S_CSEL, k.S_A),
        "a": of(k.S_A, k.S_B),
        "b": of(k.S_B, k.S_C),
        "c": of(k.S_C, k.S_MANT),
    }


def _scan_numbered_grid(n: int) -> np.ndarray:
    """The triangles of an n × n grid numbered row by row, every other row backwards."""
    new = np.arange(n * n)
    for i in range(1, n, 2):
        new[i * n : (i + 1) * n] = new[i * n : (i + 1) * n][::-1]
    return new[_grid(n)]


@pytest.mark.parametrize("name", sorted(MESHES))
def test_round_trip_keeps_the_oriented_triangles_in_sweep_order(name):
    faces, n = MESHES[name]
    back = decode_faces_sweep(
        encode_faces_sweep(faces, n), n_faces=len(faces), n_vertices=n, offset=0
    )
    assert back.dtype == np.int32 and back.shape == faces.shape
    np.testing.assert_array_equal(canonical_faces(back), canonical_faces(faces))
    # vertex by vertex, each triangle starting at its largest index
    assert (back[:, 0] == back.max(axis=1)).all() and (np.diff(back[:, 0]) >= 0).all()


def test_canonical_faces_is_one_form_per_oriented_triangle():
    # a repeated index: (5, 5, 6) and (5, 6, 5) are rotations of one triangle; (5, 6, 6) is not
    np.testing.assert_array_equal(canonical_faces([[5, 6, 5], [6, 5, 5]]), [[5, 5, 6]] * 2)
    assert not np.array_equal(canonical_faces([[5, 6, 6]]), canonical_faces([[5, 5, 6]]))
    np.testing.assert_array_equal(canonical_faces([[2, 0, 1], [3, 2, 1]]), [[0, 1, 2], [1, 3, 2]])


def test_random_soups_round_trip():
    # triangle soups over few vertices: repeated corners, duplicates, unreferenced vertices
    rng = np.random.default_rng(1)
    for size in range(1, 60, 3):
        n = int(rng.integers(1, 12))
        faces = rng.integers(0, n, size=(size, 3))
        faces = np.concatenate([faces, faces[: size // 3]])
        data = encode_faces_sweep(faces, n)
        back = decode_faces_sweep(data, n_faces=len(faces), n_vertices=n, offset=0)
        np.testing.assert_array_equal(canonical_faces(back), canonical_faces(faces))


def test_symbol_counts_on_hand_built_meshes():
    # tetrahedron: vertex 2 opens with an escape (nothing decoded yet: four BD 1s, FAR 0,
    # a = 2 − 2, b = a + 1), vertex 3 closes it with one fan of three triangles at rank 2,
    # each turn on the latest open edge
    tet = _symbols(TETRA, 4)
    assert tet["count"] == [0, 0, 1, 2]  # n[v] − n[v − 1]
    assert tet["bd"] == [(0, 1), (3, 1), (6, 1), (9, 1), (2, 1), (5, 1), (8, 0)]
    assert tet["far"] == [0] and tet["a"] == [2] and tet["b"] == [1]
    assert tet["more"] == [0, 0] and tet["csel"] == [0, 0] and tet["c"] == []
    # a strip: one escape, then each vertex's single triangle on the boundary near v − 1
    strip = _symbols(_strip(9), 11)
    assert strip["count"] == [0, 0, 1] + [0] * 8 and strip["far"] == [0]
    assert [v for _, v in strip["bd"]].count(0) == 8 and strip["more"] == []
    # a closed fan of six: vertex 6 closes it with a fan of two triangles
    fan = _symbols(*MESHES["closed fan"])
    assert fan["count"] == [0, 0, 1, 0, 0, 0, 1] and fan["more"] == [0] and fan["csel"] == [0]
    assert fan["far"] == [0] and fan["c"] == []
    # two components: the second opens with an escape of its own
    two = _symbols(*MESHES["two components, isolated vertices"])
    assert two["far"].count(0) == 2 and len(two["a"]) == 2


def test_payload_states_only_the_counts_no_earlier_block_implies():
    faces, n = MESHES["non-manifold"]
    data = encode_faces_sweep(faces, n)
    pos, stated = 0, []
    for _ in range(k.N_STATED):
        value, shift = 0, 0
        while data[pos] & 0x80:
            value, shift, pos = value | (data[pos] & 0x7F) << shift, shift + 7, pos + 1
        stated.append(value | data[pos] << shift)
        pos += 1
    assert k.N_STATED == 22 and sum(stated[: k.N_COUNT]) == n
    reader = BlockReader(data[pos:], what="FACES", offset=0, skew=True)
    blocks = _read_sweep_blocks(reader, stated, k)
    reader.finish()
    sid, val = k.encode_faces(faces, n)
    assert len(blocks) == k.N_STREAMS == 63
    np.testing.assert_array_equal(np.concatenate(blocks), val[np.argsort(sid, kind="stable")])


def test_every_truncation_and_corruption_is_refused_or_valid():
    faces = _scan_numbered_grid(6)
    data = encode_faces_sweep(faces, 36)
    for cut in range(len(data)):
        with pytest.raises(apca.ApcaFormatError):
            decode_faces_sweep(data[:cut], n_faces=len(faces), n_vertices=36, offset=0)
    rng = np.random.default_rng(0)
    for i in range(len(data)):
        bad = bytearray(data)
        bad[i] ^= 1 << int(rng.integers(8))
        try:
            out = decode_faces_sweep(bytes(bad), n_faces=len(faces), n_vertices=36, offset=0)
        except apca.ApcaFormatError:
            continue
        assert out.shape == faces.shape and out.min() >= 0 and out.max() < 36
    with pytest.raises(apca.ApcaFormatError, match="vertex counts"):
        decode_faces_sweep(data, n_faces=len(faces), n_vertices=37, offset=0)
    with pytest.raises(apca.ApcaFormatError, match="add up to T"):
        decode_faces_sweep(data, n_faces=len(faces) + 1, n_vertices=36, offset=0)


def test_encoder_writes_the_sweep_where_smaller_and_labels_the_file_1_5():
    faces = _scan_numbered_grid(12)
    assert len(encode_faces_sweep(faces, 144)) < 0.8 * len(encode_faces(faces, 144))
    t = np.arange(6)[:, None, None]
    gx, gy = np.divmod(np.argsort(np.unique(faces)), 12)  # any smooth positions will do
    rest = np.stack([gx, gy, np.zeros(144)], 1).astype(float)
    frames = (rest[None] + 0.1 * np.sin(0.5 * t + rest[None, :, :1])).astype(np.float32)
    data = apca.encode(frames, faces=faces, kg=1.0)
    info = apca.info(data)
    assert info["faces_codec"] == 4 and info["version"] == "1.5" and not info["reordered"]
    back = apca.decode(data).faces
    np.testing.assert_array_equal(canonical_faces(back), canonical_faces(faces))
    # the same file labelled 1.4 is refused: FACES codec 4 needs 1.5
    _, chunks = unpack(data)
    with pytest.raises(apca.ApcaFormatError, match="needs format 1.5"):
        apca.decode(pack(chunks, minor=4))


@pytest.mark.data
def test_scan_numbered_clip_costs_under_five_bits_per_vertex(data_dir):
    clip = np.load(data_dir / "anim" / "pcow.npz")
    faces, n = clip["faces"], clip["vertices"].shape[1]
    data = encode_faces_sweep(faces, n)
    assert 8 * len(data) / n < 5.0 and len(data) < 0.75 * len(encode_faces(faces, n))
    back = decode_faces_sweep(data, n_faces=len(faces), n_vertices=n, offset=0)
    np.testing.assert_array_equal(canonical_faces(back), canonical_faces(faces))


def test_default_choice_is_the_smallest_of_the_three_codecs_coded_in_full():
    rng = np.random.default_rng(3)
    grid = _grid(30)  # 1682 triangles: past CHAIN_TRY, so the level-1 bound is what decides
    meshes = dict(MESHES)
    meshes |= {"grid30": (grid, 900), "shuffled30": (rng.permutation(900)[grid], 900)}
    meshes |= {
        "scan30": (_scan_numbered_grid(30), 900),
        "soup": (rng.integers(0, 40, (1500, 3)), 40),
    }
    chosen = set()
    for faces, n in meshes.values():
        full = [
            (1, encode_ints(face_chain(faces))),
            (2, encode_faces(faces, n)),
            (4, encode_faces_sweep(faces, n)),
        ]
        assert _faces_payload(faces, n, False) == min(full, key=lambda t: (len(t[1]), t[0]))
        chosen.add(_faces_payload(faces, n, False)[0])
        trav = _traversal_symbols(faces, n, False)
        narrow = narrow_streams(trav[3], _kernel())[trav[0]]
        assert _floor_bytes(narrow, trav[1]) <= len(full[1][1])
        sid, val = k.encode_faces(np.asarray(faces, np.int64), n)
        assert _floor_bytes(sid, val) <= len(full[2][1])
    assert chosen == {1, 2, 4}

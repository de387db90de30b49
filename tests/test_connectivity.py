"""FACES codecs 2 and 3 (format 1.3): the gate traversal of the triangle list (spec §6.6)."""

import numpy as np
import pytest

import apca
import jaxsimp
from apca import _connectivity_kernel
from apca._connectivity import canonical_faces, decode_faces, encode_faces, traversal_order
from apca._container import unpack


def _strip(n: int) -> np.ndarray:
    """n triangles of a consistently oriented strip over vertices 0..n + 1."""
    return np.array([(i, i + 1, i + 2) if i % 2 == 0 else (i + 1, i, i + 2) for i in range(n)])


def _grid(n: int, holes=()) -> np.ndarray:
    quads = [
        (n * i + j, n * (i + 1) + j, n * (i + 1) + j + 1, n * i + j + 1)
        for i in range(n - 1)
        for j in range(n - 1)
        if (i, j) not in holes
    ]
    return np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])


TETRA = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])


def _icosphere() -> np.ndarray:
    import trimesh

    return np.asarray(trimesh.creation.icosphere(subdivisions=2).faces)


def _meshes() -> dict[str, tuple[np.ndarray, int]]:
    rng = np.random.default_rng(5)
    ico = _icosphere()
    perm = rng.permutation(ico.max() + 1)
    two = np.concatenate([TETRA, _strip(6) + 10])  # vertices 4..9 and 18..19 unreferenced
    fin = np.array([[0, 1, 2], [1, 0, 3], [1, 0, 4], [0, 1, 5], [5, 5, 6], [0, 1, 2]])
    _, tube = jaxsimp.procedural_animation(n_frames=2, rings=6, segments=5)
    return {
        "strip": (_strip(9), 11),
        "open fan": (np.array([(0, i, i + 1) for i in range(1, 7)]), 8),
        "closed fan": (np.array([(0, i, i % 6 + 1) for i in range(1, 7)]), 7),
        "tetrahedron": (TETRA, 4),
        "icosphere": (ico, 162),
        "icosphere, random numbering": (perm[ico], 162),
        "grid with a hole": (_grid(6, holes=((2, 2),)), 36),
        "two components, isolated vertices": (two, 20),
        # an edge in four triangles (two each way), a degenerate triangle, a duplicate
        "non-manifold": (fin, 7),
        "procedural tube": (np.asarray(tube), int(np.asarray(tube).max()) + 1),
    }


MESHES = _meshes()


@pytest.mark.parametrize("name", sorted(MESHES))
def test_round_trip_keeps_the_oriented_triangles(name):
    faces, n = MESHES[name]
    data = encode_faces(faces, n)
    back = decode_faces(data, n_faces=len(faces), n_vertices=n, implicit=False, offset=0)
    assert back.dtype == np.int32 and back.shape == faces.shape
    np.testing.assert_array_equal(canonical_faces(back), canonical_faces(faces))


@pytest.mark.parametrize("name", sorted(MESHES))
def test_traversal_numbering_round_trips_and_is_a_permutation(name):
    faces, n = MESHES[name]
    order = traversal_order(faces, n)
    assert sorted(order.tolist()) == list(range(n))
    new = np.empty(n, np.int64)
    new[order] = np.arange(n)
    data = encode_faces(new[faces], n, implicit=True)
    back = decode_faces(data, n_faces=len(faces), n_vertices=n, implicit=True, offset=0)
    np.testing.assert_array_equal(canonical_faces(back), canonical_faces(new[faces]))
    # vertices are reached in index order: the first corner of each triangle never jumps ahead
    reached = np.maximum.accumulate(back.max(axis=1))
    assert np.all(np.diff(reached) <= 3) and reached[-1] == new[faces].max()


def _symbols(faces, n):
    k = _connectivity_kernel
    sid, val, _ = k.encode_faces(np.asarray(faces, np.int64), n, False, 0)
    return {name: val[sid == s] for name, s in (("seed", k.S_SEED), ("rank", k.S_RANK))} | {
        "boundary": int(np.sum(val[sid < k.N_CTX] == 1))
    }


def test_symbol_counts_on_hand_built_meshes():
    # one seed of three new corners each; a closed mesh has no boundary gate
    tet = _symbols(TETRA, 4)
    assert tet["seed"].tolist() == [0, 0, 0] and tet["boundary"] == 0
    assert _symbols(_icosphere(), 162)["boundary"] == 0
    # coherent numberings are predicted: no new index of a strip or a fan is coded by rank
    strip = _symbols(_strip(9), 11)
    assert strip["rank"].size == 3 and _symbols(MESHES["open fan"][0], 8)["rank"].size == 3
    # an open strip of 9 triangles has 11 boundary edges; the traversal ends at the last triangle
    assert 0 < strip["boundary"] <= 11
    # two components: two seeds
    assert _symbols(MESHES["two components, isolated vertices"][0], 20)["seed"].size == 6
    # the strip is already in traversal order
    np.testing.assert_array_equal(traversal_order(_strip(9), 11), np.arange(11))


def test_payload_states_only_the_counts_no_earlier_block_implies():
    from apca._connectivity import _counted, narrow_streams

    k = _connectivity_kernel
    for cap in range(k.MAX_CAP + 1):
        remap = narrow_streams(cap, k)
        n_ctx = (cap + 1) * (cap + 2) // 2
        assert int(remap[k.S_NEW]) == n_ctx and len(_counted(remap, k)) == n_ctx + 8
        # unordered pairs: (nf[u], nf[v]) and (nf[v], nf[u]) share a context
        a, b = np.divmod(np.arange(k.N_CTX), k.MAX_CAP + 1)
        np.testing.assert_array_equal(
            remap[a * (k.MAX_CAP + 1) + b], remap[b * (k.MAX_CAP + 1) + a]
        )
        assert set(remap[: k.N_CTX].tolist()) == set(range(n_ctx))
    # K + 8 varints, then a block area that the derived counts read to its end, holding every
    # symbol of the traversal
    from apca._connectivity import _read_blocks
    from apca._rans import BlockReader

    faces, n = MESHES["two components, isolated vertices"]
    data = encode_faces(faces, n)
    remap = narrow_streams(data[1], k)
    pos, stated = 2, []
    for _ in range(len(_counted(remap, k))):
        value, shift = 0, 0
        while data[pos] & 0x80:
            value, shift, pos = value | (data[pos] & 0x7F) << shift, shift + 7, pos + 1
        stated.append(value | data[pos] << shift)
        pos += 1
    reader = BlockReader(data[pos:], what="FACES", offset=0, skew=True)
    blocks = _read_blocks(reader, stated, remap, k)
    reader.finish()
    sid, val, _ = k.encode_faces(faces, n, False, data[0])
    assert sum(map(len, blocks)) == len(val)
    np.testing.assert_array_equal(
        np.concatenate(blocks), val[np.argsort(remap[sid], kind="stable")]
    )
    # the decoder's compiled reader takes the same blocks, and stops where the Python one did
    reader = BlockReader(data[pos:], what="FACES", offset=0, skew=True)
    values, starts = reader.run(k.read_streams, np.array(stated, np.int64), remap)
    reader.finish()
    np.testing.assert_array_equal(values, np.concatenate(blocks))
    np.testing.assert_array_equal(starts, np.cumsum([0] + [len(b) for b in blocks]))


def test_coherent_and_traversal_numberings_cost_far_less_than_a_random_one():
    grid = _grid(20)  # 400 vertices, 722 triangles, numbered row by row
    perm = np.random.default_rng(1).permutation(400)
    coherent, shuffled = len(encode_faces(grid, 400)), len(encode_faces(perm[grid], 400))
    order = traversal_order(grid, 400)
    new = np.empty(400, np.int64)
    new[order] = np.arange(400)
    own = len(encode_faces(new[grid], 400, implicit=True))
    # (the row-by-row sweep of visiting order 1 beats the spiral of the traversal's own
    # numbering on a grid: 148 against 197 bytes)
    assert coherent < 0.25 * shuffled and own < 0.3 * shuffled
    assert own < 0.1 * 4 * 3 * len(grid)  # under a tenth of 32-bit indices


def test_every_truncation_and_corruption_is_refused_or_valid():
    faces, n = MESHES["grid with a hole"]
    data = encode_faces(faces, n)
    for cut in range(len(data)):
        with pytest.raises(apca.ApcaFormatError):
            decode_faces(data[:cut], n_faces=len(faces), n_vertices=n, implicit=False, offset=0)
    rng = np.random.default_rng(0)
    for i in range(len(data)):
        bad = bytearray(data)
        bad[i] ^= 1 << int(rng.integers(8))
        try:
            out = decode_faces(
                bytes(bad), n_faces=len(faces), n_vertices=n, implicit=False, offset=0
            )
        except apca.ApcaFormatError:
            continue
        assert out.shape == faces.shape and out.min() >= 0 and out.max() < n


def test_decoder_refuses_reordered_payload_with_priority_order_and_bad_cap():
    faces, n = MESHES["icosphere"]
    data = bytearray(encode_faces(faces, n, implicit=True))
    for head in (b"\x01", b"\x02"):  # order 1 is not allowed with faces 3; order 2 never
        with pytest.raises(apca.ApcaFormatError, match="visiting order"):
            decode_faces(
                head + bytes(data[1:]), n_faces=len(faces), n_vertices=n, implicit=True, offset=7
            )
    data[1] = 6
    with pytest.raises(apca.ApcaFormatError, match="context cap"):
        decode_faces(bytes(data), n_faces=len(faces), n_vertices=n, implicit=True, offset=7)


def _clip():
    frames, faces = jaxsimp.procedural_animation(n_frames=12, rings=6, segments=5, shear=0.1)
    frames, faces = np.asarray(frames, np.float32), np.asarray(faces)
    perm = np.random.default_rng(3).permutation(frames.shape[1])  # incoherent numbering
    new = np.empty_like(perm)
    new[perm] = np.arange(perm.size)
    return frames[:, perm], new[faces]


def test_reorder_decodes_to_the_input_permuted_as_the_file_says():
    frames, faces = _clip()
    plain = apca.encode(frames, faces=faces, kg=0.5)
    data = apca.encode(frames, faces=faces, kg=0.5, reorder=True)
    info = apca.info(data)
    assert info["reordered"] and info["faces_codec"] == 3 and info["version"] == "1.3"
    assert apca.info(plain)["faces_codec"] == 2 and not apca.info(plain)["reordered"]
    assert len(data) < len(plain)
    order = apca.traversal_order(faces, frames.shape[1])
    new = np.empty_like(order)
    new[order] = np.arange(order.size)
    rec = apca.decode(data)
    np.testing.assert_array_equal(canonical_faces(rec.faces), canonical_faces(new[faces]))
    assert jaxsimp.kg_error(frames[:, order], apca.decode_frames(rec)) <= 0.5
    # the same file from the streaming encoder, chunk sizes notwithstanding
    chunks = apca.encode_chunks(
        lambda: iter([frames[:5], frames[5:]]), faces=faces, kg=0.5, reorder=True
    )
    assert chunks == apca.encode_chunks(lambda: iter([frames]), faces=faces, kg=0.5, reorder=True)
    assert apca.info(chunks)["reordered"]


def test_cli_encode_reorder_and_info(tmp_path, capsys):
    from apca._cli import main

    frames, faces = _clip()
    src, out = tmp_path / "clip.npz", tmp_path / "clip.apca"
    apca.write_animation(src, frames, faces=faces, fps=24.0)
    assert main(["encode", str(src), "-o", str(out), "--kg", "0.5", "--reorder"]) == 0
    assert "KG 0.4" in capsys.readouterr().out  # errors measured against the reordered input
    assert main(["info", str(out)]) == 0
    assert "faces codec 3 (vertices in traversal order, --reorder)" in capsys.readouterr().out
    assert main(["encode", str(src), "-o", str(out), "--kg", "0.5", "--reorder", "--no-faces"]) != 0


def test_reorder_misuse_is_refused():
    frames, faces = _clip()
    with pytest.raises(ValueError, match="needs faces"):
        apca.encode(frames, kg=0.5, reorder=True)
    with pytest.raises(ValueError, match="not bases"):
        apca.encode(frames, faces=faces, bases=(1, 1, 1), reorder=True)


def test_head_faces_codec_is_checked():
    frames, faces = _clip()
    data = apca.encode(frames, faces=faces, kg=0.5)
    minor, chunks = unpack(data)
    assert minor == 3
    # the same file labelled 1.2 is refused: FACES codec 2 needs 1.3
    from apca._container import pack

    with pytest.raises(apca.ApcaFormatError, match="needs format 1.3"):
        apca.decode(pack(chunks, minor=2))


def test_chain_codec_is_kept_where_smaller_and_still_decodes():
    # the regular tube numbering suits the chain differences: the encoder writes FACES codec 1
    frames, faces = jaxsimp.procedural_animation(n_frames=8, rings=6, segments=5)
    data = apca.encode(np.asarray(frames), faces=np.asarray(faces), kg=0.5)
    assert apca.info(data)["faces_codec"] == 1 and apca.info(data)["version"] == "1.1"
    np.testing.assert_array_equal(apca.decode(data).faces, np.asarray(faces))


def test_empty_face_list_encodes_without_mesh_prediction_and_round_trips():
    # an empty list is no mesh: the search must not pick mesh prediction (HEAD predict 1
    # needs T > 0); the file says T = 0 and decodes to an empty list, as in format 1.0
    frames, _ = _clip()
    empty = np.zeros((0, 3), int)
    for options in ({"kg": 0.5}, {"bases": (1, 1, 1)}):
        data = apca.encode(frames, faces=empty, **options)
        info = apca.info(data)
        assert info["faces"] == 0 and info["faces_codec"] is None
        rec = apca.decode(data)
        assert rec.faces.shape == (0, 3)
        if "kg" in options:
            assert jaxsimp.kg_error(frames, apca.decode_frames(rec)) <= 0.5
    assert apca.decode(apca.encode(frames, kg=0.5)).faces is None  # no list stays no list
    streamed = apca.encode_chunks(lambda: iter([frames[:5], frames[5:]]), faces=empty, kg=0.5)
    assert apca.decode(streamed).faces.shape == (0, 3)

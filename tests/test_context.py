"""Entropy codec 3 (format 1.2): sign-skewed models and parent-context basis rows."""

import pathlib

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import apca
import jaxsimp
from apca import _container, _contexts, _prediction, _rans, _search
from apca._container import Chunk, pack, unpack

DATA = pathlib.Path(__file__).parents[2] / "shared" / "data" / "anim"


def _strip():
    """Levels of a 2 × 6 triangle strip: seeds 0, then levels of 1–3 vertices."""
    faces = np.array(
        [
            [0, 1, 2],
            [1, 3, 2],
            [2, 3, 4],
            [3, 5, 4],
            [4, 5, 6],
            [5, 7, 6],
            [6, 7, 8],
            [7, 9, 8],
            [8, 9, 10],
            [9, 11, 10],
        ]
    )
    return _prediction.mesh_levels(faces, 12)


def _round_trip(rows, levels):
    table = _contexts.parent_table(levels)
    writer = _rans.BlockWriter(skew=True)
    activity = np.zeros(levels.order.size, np.int64)
    for r in rows:
        _contexts.write_row(writer, r, activity, levels, table)
        activity[levels.order] = (activity[levels.order] >> 1) + np.abs(r)
    data = writer.finish()
    reader = _rans.BlockReader(data, what="BASES", offset=0, skew=True)
    activity = np.zeros(levels.order.size, np.int64)
    out = []
    for _ in rows:
        out.append(
            _contexts.read_row(reader, activity, levels, _contexts.level_plan(levels, table))
        )
        activity[levels.order] = (activity[levels.order] >> 1) + np.abs(out[-1])
    reader.finish()
    return out


def test_parent_table_lists_each_vertex_parents_by_rows():
    levels = _strip()
    start, index = _contexts.parent_table(levels)
    assert start.shape == (13,) and start[-1] == index.size

    def parents(v):
        return sorted(index[start[v] : start[v + 1]])

    # Vertex 0 is the seed (only the pad 12); 1 and 2 are its neighbours (level 1); 3 and 4
    # touch only 1 and 2.
    assert parents(0) == [12] and parents(1) == [0] and parents(2) == [0]
    assert parents(3) == [1, 2]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.lists(st.integers(-40000, 40000), min_size=12, max_size=12), min_size=1, max_size=5
    ),
    st.integers(0, 3),
)
def test_context_rows_round_trip_exactly(rows, scale):
    # Scaled down mostly into the model range; a few rows keep values beyond 2^14 (the escape).
    levels = _strip()
    rows = [np.asarray(r, np.int64) >> (4 * scale) for r in rows]
    for a, b in zip(rows, _round_trip(rows, levels)):
        np.testing.assert_array_equal(a, b)


def test_zero_and_escaped_rows_round_trip():
    levels = _strip()
    rows = [np.zeros(12, np.int64), np.arange(12) * 3000 - 17000, np.r_[np.zeros(11, np.int64), 5]]
    for a, b in zip(rows, _round_trip(rows, levels)):
        np.testing.assert_array_equal(a, b)


def test_skewed_model_follows_the_spec_formula():
    p = _rans.probabilities(1000, 20, 6, s=50)
    assert p.size == 13 and abs(p.sum() - 1.0) < 1e-12 and p[6] == (1000 + 0.5) / 4096
    np.testing.assert_allclose(p[7:] / p[5::-1], (2 * 50 + 1) / (127 - 2 * 50))
    assert np.all(np.diff(p[7:]) <= 0)
    # s = 32 is nearly symmetric, and codec 2's model word decodes the same as before.
    np.testing.assert_allclose(
        _rans.probabilities(1000, 20, 6, s=32)[7:], _rans.probabilities(1000, 20, 6)[7:] * 65 / 64
    )


def _grid(n):
    """Levels of an n × n grid of vertices, two triangles per cell."""
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    return _prediction.mesh_levels(
        np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)]), n * n
    )


def test_contexts_save_bits_where_detail_is_local_and_signed():
    # Residuals whose scale varies smoothly over the mesh, with a locally persistent sign:
    # what parent contexts and sign skew are for. Codec 2 sees only the earlier rows' activity.
    n = 40
    levels = _grid(n)
    rng = np.random.default_rng(3)
    y, x = np.mgrid[0:n, 0:n] / n
    rows = []
    for cx, cy, phase in rng.uniform(0, 1, (12, 3)):  # each row's detail lies elsewhere
        scale = (0.2 + 6 * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / 0.02)).ravel()[levels.order]
        sign = np.where(np.sin(6 * x + 3 * y + 6 * phase).ravel()[levels.order] > 0, 1, -1)
        rows.append(
            np.rint(
                sign * np.abs(rng.laplace(size=n * n)) * scale * rng.choice([1, 1, 1, -1], n * n)
            ).astype(np.int64)
        )
    table = _contexts.parent_table(levels)
    writer = _rans.BlockWriter(skew=True)
    activity = np.zeros(n * n, np.int64)
    blocks, act2 = [], np.zeros(n * n, np.int64)
    for r in rows:
        _contexts.write_row(writer, r, activity, levels, table)
        activity[levels.order] = (activity[levels.order] >> 1) + np.abs(r)
        cls = np.searchsorted([1, 3, 8, 20], act2, side="right")
        blocks += [r[cls == k] for k in range(5)]
        act2 = (act2 >> 1) + np.abs(r)
    assert len(writer.finish()) < 0.95 * len(_rans.encode_blocks(blocks))


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=300), st.integers(1, 4))
def test_hostile_context_payloads_raise_format_errors(data, k):
    levels = _strip()
    try:
        reader = _rans.BlockReader(data, what="BASES", offset=0, skew=True)
        plan = _contexts.level_plan(levels, _contexts.parent_table(levels))
        rows = [_contexts.read_row(reader, np.zeros(12, np.int64), levels, plan) for _ in range(k)]
        reader.finish()
    except apca.ApcaFormatError:
        return
    assert all(r.shape == (12,) for r in rows)


@pytest.fixture(scope="module")
def clip():
    return jaxsimp.procedural_animation(n_frames=20, rings=10, segments=8, shear=0.1)


def _pinned(monkeypatch, entropy, frames, **options):
    monkeypatch.setattr(_search, "CODECS", (entropy,))
    return apca.encode(frames, **options)


def test_codec_3_file_is_version_1_2_and_decodes_like_codec_2(clip, monkeypatch):
    frames, faces = clip
    two = _pinned(monkeypatch, 2, frames, faces=faces, kg=0.3)
    three = _pinned(monkeypatch, 3, frames, faces=faces, kg=0.3)
    assert unpack(two)[0] == 1 and unpack(three)[0] == 2 and apca.info(three)["version"] == "1.2"
    a, b = apca.decode(two), apca.decode(three)
    for x, y in zip((a.mean, *a.bases, *a.coeffs), (b.mean, *b.bases, *b.coeffs)):
        np.testing.assert_array_equal(x, y)
    assert jaxsimp.kg_error(frames, apca.decode_frames(b)) <= 0.3


def test_default_encoder_writes_the_smaller_codec(clip, monkeypatch):
    frames, faces = clip
    sizes = {e: len(_pinned(monkeypatch, e, frames, faces=faces, kg=0.3)) for e in (2, 3)}
    monkeypatch.setattr(_search, "CODECS", (2, 3))
    assert len(apca.encode(frames, faces=faces, kg=0.3)) == min(sizes.values())


def test_codec_3_without_mesh_prediction_is_refused(clip, monkeypatch):
    frames, faces = clip
    minor, chunks = unpack(_pinned(monkeypatch, 3, frames, faces=faces, kg=0.3))
    head = msgpack.unpackb(chunks[0].payload)
    head["predict"] = 0
    bad = pack([Chunk(_container.HEAD, msgpack.packb(head))] + list(chunks[1:]), minor=minor)
    with pytest.raises(apca.ApcaFormatError, match="entropy 3 needs predict 1"):
        apca.decode(bad)


@pytest.mark.skipif(not DATA.exists(), reason="needs ../shared/data/anim")
def test_codec_3_wins_on_horse_gallop():
    d = np.load(DATA / "horse-gallop.npz")
    frames, faces = d["vertices"], d["faces"]
    data = apca.encode(frames, faces=faces, kg=0.5)
    head = msgpack.unpackb(unpack(data)[1][0].payload)
    assert (
        head["entropy"] == 3
        and jaxsimp.kg_error(frames, apca.decode_frames(apca.decode(data))) <= 0.5
    )

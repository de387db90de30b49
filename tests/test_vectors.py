"""Conformance vectors of spec/vectors/: frozen bytes that every decoder version must read."""

import hashlib
import importlib.util
import json
import pathlib

import numpy as np
import pytest

import apca
import jaxsimp
from apca import _decode, _payloads, _prediction

VECTORS = pathlib.Path(__file__).parents[1] / "spec" / "vectors"
INDEX = json.loads((VECTORS / "vectors.json").read_text())
_spec = importlib.util.spec_from_file_location("vector_maker", VECTORS / "make.py")
make = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make)


def _data(name: str) -> bytes:
    return (VECTORS / INDEX[name]["file"]).read_bytes()


@pytest.mark.parametrize("name", sorted(INDEX))
def test_vector_decodes_to_expected_frames(name):
    entry = INDEX[name]
    data = _data(name)
    assert hashlib.sha256(data).hexdigest() == entry["sha256"] and len(data) == entry["bytes"]
    expected = np.load(VECTORS / f"{name}.npz")
    rec = apca.decode(data)
    frames = apca.decode_frames(rec)
    diag = jaxsimp.bbox_diagonal(expected["frames"])
    assert np.abs(frames - expected["frames"]).max() <= 1e-6 * diag
    np.testing.assert_array_equal(rec.mean, expected["mean"])
    np.testing.assert_array_equal(rec.affine, expected["affine"])
    for i, a in enumerate("xyz"):
        np.testing.assert_array_equal(rec.bases[i], expected[f"bases_{a}"])
        np.testing.assert_array_equal(rec.coeffs[i], expected[f"coeffs_{a}"])
    if "faces" in expected:  # since 1.3 the decoded triangle list is pinned too
        np.testing.assert_array_equal(rec.faces, expected["faces"])
    assert (rec.skin is None) == ("skin_weights" not in expected)
    if rec.skin is not None:  # since 1.4 the dequantised skin is pinned too
        for field in ("indices", "weights", "rotations", "translations"):
            np.testing.assert_array_equal(getattr(rec.skin, field), expected[f"skin_{field}"])
        np.testing.assert_array_equal(rec.skin.weights.sum(1), 1.0)


@pytest.mark.parametrize("name", sorted(INDEX))
def test_expected_frames_are_the_exact_model_rounded_once(name):
    """Spec §5: the vectors' frames are the formula's exact value rounded once to float32 (not a
    float32 evaluation, which differs in the last bits of about half the values)."""
    expected = np.load(VECTORS / f"{name}.npz")["frames"]
    np.testing.assert_array_equal(make.exact_frames(apca.decode(_data(name))), expected)


def test_built_vectors_are_what_make_py_writes():
    built = make.built()
    assert built.keys() <= INDEX.keys() and make.ENCODED | built.keys() == INDEX.keys() - {
        "procedural"  # written by the 1.0 encoder, before make.py kept its recipe
    }
    for name, data in built.items():
        assert data == _data(name), name


def test_vectors_cover_the_format_features():
    recs = {name: apca.decode(_data(name)) for name in INDEX}
    info = {name: apca.info(_data(name)) for name in INDEX}
    assert recs["tiny"].faces is not None and recs["tiny"].fps == 30.0
    assert 0 in recs["no_affine"].n_bases and np.array_equal(recs["no_affine"].affine[0], np.eye(4))
    assert recs["procedural"].metadata == {"name": "tube", "take": 3}
    assert any(c["type"].startswith("unknown") for c in info["unknown_chunk"]["chunks"])
    assert info["faces_mixed"]["faces_codec"] == 2 and not info["faces_mixed"]["reordered"]
    assert info["faces_reorder"]["faces_codec"] == 3 and info["faces_reorder"]["reordered"]
    sweep = info["faces_vertex_order"]
    assert sweep["faces_codec"] == 4 and not sweep["reordered"] and sweep["version"] == "1.5"
    for name, entropy in (("affine_2", 2), ("affine_3", 3)):
        assert info[name]["entropy"] == entropy and info[name]["affine"]
        assert not np.array_equal(recs[name].affine[1:, :3], recs[name].affine[:-1, :3])
    chunks = [(c["type"], c["required"]) for c in info["all_chunks"]["chunks"]]
    assert chunks == [
        ("HEAD", True),
        ("MEAN", True),
        ("unknown(200)", False),
        ("BASES", True),
        ("COEFFS", True),
        ("AFFINE", True),
        ("FACES", False),
        ("META", False),
    ]
    assert recs["all_chunks"].metadata == {"name": "all chunks", "take": 2, "tags": ["a", "b"]}
    assert info["all_chunks"]["entropy"] == 2 and len(recs["all_chunks"].faces) == 30
    rigid, corrective = recs["skin_rigid"], recs["skin_corrective"]
    assert info["skin_rigid"]["version"] == "1.4" and rigid.n_bases == (0, 0, 0)
    assert not info["skin_rigid"]["affine"] and info["skin_rigid"]["skin"]["order"] == 1
    assert info["skin_corrective"]["skin"]["order"] == 2 and info["skin_corrective"]["affine"]
    assert info["skin_corrective"]["entropy"] == 3 and min(corrective.n_bases) > 0
    assert (corrective.skin.weights == 0).any()  # unused influence slots
    assert info["skin_hierarchy"]["skin"]["tree"] == 1 and info["skin_hinges"]["skin"]["tree"] == 2
    assert info["skin_hinges"]["version"] == "1.5" and recs["skin_hinges"].skin.parents is not None
    keyed = info["skin_keys"]
    assert keyed["version"] == "1.6" and keyed["skin"]["keys"] == 3 and keyed["skin"]["order"] == 3
    assert keyed["skin"]["tree"] == 2 and recs["skin_keys"].skin.rotations.shape[0] == 12


def _codes(name: str):
    """(HEAD, mesh levels or None, integer codes of `_payloads.unpack_streams`) of a vector."""
    head, _, levels, parts = _decode.ans_codes(_data(name))
    return head, levels, parts


@pytest.mark.parametrize("name", ["escape_2", "escape_3"])
def test_escape_vectors_hold_escaped_and_coded_blocks(name):
    """Spec §6.3–6.5: the escape (L > 16384, values as varints in the header area) next to
    model-coded blocks, with COEFFS columns at exactly 16384 (coded) and 16385 (escaped)."""
    head, levels, (q_mean, q_bases, _, q_coeffs, _) = _codes(name)
    tops = [int(np.abs(b).max()) for b in _payloads.mean_blocks(q_mean, levels, head["predict_w"])]
    assert tops[1] > 16384 and 0 < tops[3] <= 16384 and 0 < tops[5] <= 16384  # x, y, z
    # Basis row 0 of axis x escapes whatever its extrapolation weight; axis z's rows do not.
    for w in range(5):
        r = _payloads.basis_residuals(q_bases[0], q_mean, levels, np.full(3, w))
        assert np.abs(r[0]).max() > 16384 and np.abs(r[1:]).max() <= 16384
        assert np.abs(_payloads.basis_residuals(q_bases[2], q_mean, levels, [w] * 2)).max() < 16384
    columns = np.abs(np.diff(q_coeffs[0], axis=0, prepend=0)).max(0)
    assert columns[0] == 16384 and columns[1] == 16385


def _alternative_mortons():
    """Morton orders a decoder might wrongly use (spec §6.4 fixes the first: truncation of
    (q − lo) / (hi − lo) · 1023 in binary64 on the mean's integer codes, ties by index)."""

    def grid(points, quantise):
        p = np.asarray(points, np.float64)
        lo, hi = p.min(0), p.max(0)
        g = np.clip(quantise((p - lo) / np.where(hi > lo, hi - lo, 1.0)), 0, 1023).astype(np.int64)
        code = np.zeros(len(p), np.int64)
        for bit in range(10):
            for a in range(3):
                code |= ((g[:, a] >> bit) & 1) << (3 * bit + a)
        return code

    def order(quantise, ties=1):
        return lambda points: np.lexsort((ties * np.arange(len(points)), grid(points, quantise)))

    return {
        "floor(1023 t)": order(lambda t: np.floor(t * 1023.0)),
        "rint(1023 t)": order(lambda t: np.rint(t * 1023.0)),
        "floor(1024 t)": order(lambda t: np.floor(t * 1024.0)),
        "ties by descending index": order(lambda t: np.floor(t * 1023.0), ties=-1),
    }


@pytest.mark.parametrize("variant", list(_alternative_mortons()))
def test_morton_vector_pins_the_quantisation(variant, monkeypatch):
    head, _, (q_mean, *_) = _codes("morton_flat")
    assert head["predict"] == 0 and np.ptp(q_mean[:, 2]) == 0  # a zero-extent axis
    expected = np.load(VECTORS / "morton_flat.npz")
    monkeypatch.setattr(_prediction, "morton_order", _alternative_mortons()[variant])
    rec = apca.decode(_data("morton_flat"))
    same = all(np.array_equal(rec.bases[i], expected[f"bases_{a}"]) for i, a in enumerate("xyz"))
    assert same == (variant == "floor(1023 t)")


@pytest.mark.parametrize("name", ["components_2", "components_3"])
def test_components_vector_seeds_every_component_and_lone_vertex(name):
    """Spec §6.4: level 0 holds each component's lowest index; a vertex in no face is its own
    component (level 0, predicted by nothing)."""
    head, levels, _ = _codes(name)
    seeds = sorted(levels.order[: levels.bounds[1]].tolist())
    assert seeds == [0, 1, 2, 3, 9, 22, 37]  # 3 grids (lowest 1, 2, 3) and 4 lone vertices
    faces = apca.decode(_data(name)).faces
    assert not np.isin([0, 9, 22, 37], faces).any() and levels.bounds.size > 3

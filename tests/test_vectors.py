"""Conformance vectors of spec/vectors/: frozen bytes that every decoder version must read."""

import hashlib
import json
import pathlib

import numpy as np
import pytest

import apca
import jaxsimp

VECTORS = pathlib.Path(__file__).parents[1] / "spec" / "vectors"
INDEX = json.loads((VECTORS / "vectors.json").read_text())


@pytest.mark.parametrize("name", sorted(INDEX))
def test_vector_decodes_to_expected_frames(name):
    entry = INDEX[name]
    data = (VECTORS / entry["file"]).read_bytes()
    assert hashlib.sha256(data).hexdigest() == entry["sha256"] and len(data) == entry["bytes"]
    expected = np.load(VECTORS / f"{name}.npz")
    rec = apca.decode(data)
    frames = apca.decode_frames(rec)
    diag = jaxsimp.bbox_diagonal(expected["frames"])
    assert np.abs(frames - expected["frames"]).max() <= 1e-6 * diag
    np.testing.assert_array_equal(rec.mean, expected["mean"])
    for i, a in enumerate("xyz"):
        np.testing.assert_array_equal(rec.bases[i], expected[f"bases_{a}"])
        np.testing.assert_array_equal(rec.coeffs[i], expected[f"coeffs_{a}"])
    if "faces" in expected:  # since 1.3 the decoded triangle list is pinned too
        np.testing.assert_array_equal(rec.faces, expected["faces"])


def test_vectors_cover_the_format_features():
    recs = {name: apca.decode((VECTORS / e["file"]).read_bytes()) for name, e in INDEX.items()}
    assert recs["tiny"].faces is not None and recs["tiny"].fps == 30.0
    assert 0 in recs["no_affine"].n_bases and np.array_equal(recs["no_affine"].affine[0], np.eye(4))
    assert recs["procedural"].metadata == {"name": "tube", "take": 3}
    summaries = {name: apca.info((VECTORS / e["file"]).read_bytes()) for name, e in INDEX.items()}
    assert (
        summaries["faces_mixed"]["faces_codec"] == 2 and not summaries["faces_mixed"]["reordered"]
    )
    assert (
        summaries["faces_reorder"]["faces_codec"] == 3 and summaries["faces_reorder"]["reordered"]
    )
    assert any(
        c["type"].startswith("unknown")
        for c in apca.info((VECTORS / "unknown_chunk.apca").read_bytes())["chunks"]
    )

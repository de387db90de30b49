"""glTF 2.0 assets (apca.to_gltf): the Khronos validator finds no error, and three.js in a real
headless Chromium, playing the animation to frame t and evaluating morph targets and skinning on
the CPU, gives the decoder's frame t."""

import json
import pathlib
import shutil
import struct
import subprocess

import numpy as np
import pytest
from test_js import CHROMIUM, _serve
from test_usd import hand_record
from test_usd_skin import character_record, skinned_record

import apca
import jaxsimp

ROOT = pathlib.Path(__file__).parents[1]
JS = ROOT / "codec" / "js"
TOL = 1e-5  # of the bounding-box diagonal


@pytest.fixture(scope="module")
def node() -> str:
    """node, with codec/js's npm dependencies (`npm ci` when gltf-validator is absent)."""
    exe = shutil.which("node")
    if exe is None:
        pytest.skip("node is not installed (CI installs Node 20)")
    if not (JS / "node_modules" / "gltf-validator").is_dir():
        npm = shutil.which("npm")
        assert npm is not None, "node without npm: cannot install codec/js's dependencies"
        run = subprocess.run(
            [npm, "ci", "--no-audit", "--no-fund"], cwd=JS, capture_output=True, text=True
        )
        assert run.returncode == 0, f"npm ci failed in {JS}:\n{run.stdout}\n{run.stderr}"
    return exe


def _json_chunk(path: pathlib.Path) -> dict:
    data = path.read_bytes()
    assert data[:4] == b"glTF" and struct.unpack_from("<I", data, 8)[0] == len(data)
    length, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20 : 20 + length])


def character_tree_record() -> apca.Record:
    """`character_record` with the biped's hierarchy (format 1.5: parents, pivots at joints)."""
    import dataclasses

    from jaxsimp.internal import skinned_character

    c = skinned_character(n_frames=8)
    record = character_record()
    skin = dataclasses.replace(
        record.skin, parents=c.parents, pivots=np.asarray(c.joints, np.float64)
    )
    return dataclasses.replace(record, skin=skin)


RECORDS = {
    "skin4": lambda: skinned_record(),
    "skin8": lambda: skinned_record(influences=8, n_bones=10, ks=(1, 1, 1)),
    "skin2-points": lambda: skinned_record(faces=False, shear=False, ks=(0, 0, 0), influences=2),
    "character": character_record,
    "character-tree": character_tree_record,
    "blend-shapes": lambda: hand_record(),
}


@pytest.mark.parametrize("name", list(RECORDS))
@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_khronos_validator_reports_no_error(node, tmp_path, name, suffix):
    record = RECORDS[name]()
    path = tmp_path / f"{name}{suffix}"
    apca.to_gltf(record, path)
    run = subprocess.run(
        [node, str(JS / "validate_gltf.mjs"), str(path)], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(run.stdout)
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]


def test_skin_layout_joints_and_weights(tmp_path):
    record = skinned_record(influences=8, n_bones=10, ks=(1, 1, 1))
    path = tmp_path / "skin.glb"
    apca.to_gltf(record, path)
    doc = _json_chunk(path)
    (skin,) = doc["skins"]
    assert len(skin["joints"]) == 10
    attributes = doc["meshes"][0]["primitives"][0]["attributes"]
    assert {"JOINTS_0", "WEIGHTS_0", "JOINTS_1", "WEIGHTS_1"} <= set(attributes)
    assert doc["accessors"][attributes["JOINTS_0"]]["componentType"] == 5121  # unsigned byte
    assert len(doc["meshes"][0]["primitives"][0]["targets"]) == 3
    channels = doc["animations"][0]["channels"]
    paths = [(c["target"]["node"], c["target"]["path"]) for c in channels]
    for j in skin["joints"]:
        assert (j, "translation") in paths and (j, "rotation") in paths
    # The affine chain is animated (it shears): T and U, S, then Vᵀ.
    assert {(0, "translation"), (0, "rotation"), (1, "scale"), (2, "rotation")} <= set(paths)
    assert doc["nodes"][2]["children"] == skin["joints"]


def test_hierarchy_is_a_node_tree_with_local_tracks(tmp_path):
    record = character_tree_record()
    path = tmp_path / "tree.glb"
    apca.to_gltf(record, path)
    doc = _json_chunk(path)
    (skin,) = doc["skins"]
    joints, parents = skin["joints"], record.skin.parents
    for j, node in enumerate(joints):
        kids = doc["nodes"][node].get("children", [])
        assert kids == [joints[c] for c in np.flatnonzero(parents == j)]
    assert doc["nodes"][2]["children"] == [joints[j] for j in np.flatnonzero(parents < 0)]
    # A child's translation is its offset from its parent's joint: constant for rigid bones.
    channels = doc["animations"][0]["channels"]
    sampler = {(c["target"]["node"], c["target"]["path"]): c["sampler"] for c in channels}
    data = path.read_bytes()
    start = 20 + struct.unpack_from("<I", data, 12)[0] + 8
    acc = doc["accessors"][
        doc["animations"][0]["samplers"][sampler[(joints[8], "translation")]]["output"]
    ]
    view = doc["bufferViews"][acc["bufferView"]]
    at = start + view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    shin = np.frombuffer(data, np.float32, acc["count"] * 3, at).reshape(-1, 3)
    pivots = record.skin.pivots
    np.testing.assert_allclose(shin, np.broadcast_to(pivots[8] - pivots[6], shin.shape), atol=1e-5)


def test_constant_affine_is_unanimated(tmp_path):
    record = skinned_record(shear=False)
    path = tmp_path / "skin.glb"
    apca.to_gltf(record, path)
    doc = _json_chunk(path)
    animated = {c["target"]["node"] for c in doc["animations"][0]["channels"]}
    assert not animated & {0, 1, 2}


def test_influences_merge_repeats_and_sum_to_one():
    from apca._gltf_export import _influence_sets

    indices = np.array([[3, 1, 3], [2, 2, 2], [0, 5, 4]], np.int32)
    weights = np.array([[0.2, 0.3, 0.5], [0.1, 0.2, 0.7], [0.0, 0.6, 0.4]])
    idx, w = _influence_sets(indices, weights)
    assert idx.shape == w.shape == (3, 4)
    np.testing.assert_array_equal(idx, [[3, 1, 0, 0], [2, 0, 0, 0], [5, 4, 0, 0]])
    np.testing.assert_allclose(w, [[0.7, 0.3, 0, 0], [1, 0, 0, 0], [0.6, 0.4, 0, 0]], atol=1e-7)
    assert np.all(w.sum(axis=1, dtype=np.float32) == np.float32(1.0))


def test_rejects_other_suffixes(tmp_path):
    with pytest.raises(ValueError, match=r"\.glb or \.gltf"):
        apca.to_gltf(hand_record(), tmp_path / "x.obj")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("name", ["character", "character-tree", "blend-shapes"])
def test_three_js_plays_the_decoder_frames(node, tmp_path, name):
    """GLTFLoader + AnimationMixer.setTime(key t) + getVertexPosition per vertex, in world space,
    within 1e-5 of the diagonal of the decoder's frames (three.js skins with 4 influences)."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is absent (Debian package chromium; .ci/run installs it)")
    record = RECORDS[name]()
    want = apca.decode_frames(record).astype(np.float64)
    frames = [0, 3, record.n_frames - 1]
    # A site of its own: the page, three.js from codec/js/node_modules, and the asset.
    site = tmp_path / "site"
    (site / "browser").mkdir(parents=True)
    (site / "node_modules").symlink_to(JS / "node_modules")
    shutil.copy(JS / "browser" / "gltf.html", site / "browser")
    apca.to_gltf(record, site / "browser" / "asset.glb")
    out = tmp_path / "three.json"
    with _serve(site) as base:
        url = f"{base}/browser/gltf.html?file=asset.glb&frames={','.join(map(str, frames))}"
        run = subprocess.run(
            [node, str(JS / "browser" / "check_gltf.mjs"), "--url", url, "--out", str(out)]
            + ["--chromium", str(CHROMIUM)],
            capture_output=True,
            text=True,
            timeout=180,
        )
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads(out.read_text())
    assert not result["console"], result["console"]
    skinned = record.skin is not None
    assert result["type"] == ("SkinnedMesh" if skinned else "Mesh")
    assert result["bones"] == (record.skin.n_bones if skinned else 0)
    assert result["keys"] == record.n_frames
    diag = jaxsimp.bbox_diagonal(want)
    for t in frames:
        got = np.asarray(result["positions"][str(t)], np.float64).reshape(want.shape[1:])
        assert np.abs(got - want[t]).max() <= TOL * diag, t


def test_cli_decodes_to_glb_and_gltf(tmp_path, capsys):
    from apca._cli import main

    frames, faces = jaxsimp.procedural_animation(n_frames=20, rings=8, segments=8, shear=0.3)
    src = tmp_path / "clip.apca"
    apca.write(src, apca.encode(frames, faces=faces, fps=30.0, bases=(4, 4, 4)))
    glb, gltf = tmp_path / "clip.glb", tmp_path / "clip.gltf"
    assert main(["decode", str(src), "-o", str(glb), "--frames", "2:10"]) == 0
    assert main(["decode", str(src), "-o", str(gltf)]) == 0
    doc = _json_chunk(glb)
    sampler = doc["animations"][0]["samplers"][0]
    assert doc["accessors"][sampler["input"]]["count"] == 8
    assert doc["accessors"][sampler["input"]]["max"][0] == pytest.approx(7 / 30.0)
    text = json.loads(gltf.read_text())
    assert text["buffers"][0]["uri"].startswith("data:application/octet-stream;base64,")
    assert text["accessors"][text["animations"][0]["samplers"][0]["input"]]["count"] == 20
    assert "clip.glb: 8 frames" in capsys.readouterr().out

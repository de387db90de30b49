"""apca.read_usd_skinning: a UsdSkel stage's own skeleton, weights and joint tracks as the
encoder's skin (no decomposition), checked against UsdSkel's bake of the same stage; the fallback
for joints the codec cannot hold; `apca encode --skin keep`."""

import re

import numpy as np
import pytest
from test_usd_skin import character_record, skinned_record

import apca
import jaxsimp
from apca._cli import main

TOL = 1e-6  # of the bounding-box diagonal


def _rigid_track(n_frames: int) -> np.ndarray:
    """A turning, travelling SkelRoot transform: rigid, so the skin still holds it."""
    affine = np.broadcast_to(np.eye(4), (n_frames, 4, 4)).copy()
    for f, s in enumerate(np.linspace(0.0, 1.0, n_frames)):
        c, e = np.cos(1.5 * s), np.sin(1.5 * s)
        affine[f, :3, :3] = [[c, 0, e], [0, 1, 0], [-e, 0, c]]
        affine[f, :3, 3] = [0.5 * s, 0.1, -s]
    return affine


@pytest.fixture(scope="module")
def character(tmp_path_factory):
    record = character_record(n_frames=8)
    record = apca.Record(**{**record.__dict__, "affine": _rigid_track(record.n_frames)})
    path = tmp_path_factory.mktemp("skel") / "character.usdc"
    apca.to_usd(record, path)
    return path, record


def test_skinning_reproduces_the_bake(character):
    path, record = character
    baked = apca.read_usd_animation(path).frames.astype(np.float64)
    skin = apca.read_usd_skinning(path)
    assert skin.rotations.shape == (8, 20, 3, 3) and skin.indices.shape == (len(record.mean), 4)
    assert skin.joints == tuple(f"joint_{j:03d}" for j in range(20)) and not skin.blend_shapes
    np.testing.assert_array_equal(skin.times, np.arange(8.0))
    np.testing.assert_allclose(skin.weights.sum(axis=1), 1.0, atol=1e-12)
    r = skin.rotations
    np.testing.assert_allclose(
        r @ r.swapaxes(-1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-5
    )
    diag = jaxsimp.bbox_diagonal(baked)
    assert np.abs(skin.frames() - baked).max() < TOL * diag
    # The SkelRoot's turn is in the joints: without it the frames would be far off.
    assert np.abs(apca.decode_frames(record) - baked).max() < 1e-5 * diag
    part = apca.read_usd_skinning(path, frames=(2, 5))
    np.testing.assert_array_equal(part.rotations, skin.rotations[2:5])


def test_mesh_joint_order_and_transforms_follow_usdskel(tmp_path):
    """A mesh with its own skel:joints order (reversed) and transform, under a turned Skeleton:
    UsdSkel skins in skeleton space and places the result by the skeleton's world matrix."""
    from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

    path = tmp_path / "remapped.usda"
    apca.to_usd(character_record(n_frames=4), path)
    stage = Usd.Stage.Open(str(path))
    mesh = stage.GetPrimAtPath("/Anim/Root/Mesh")
    UsdGeom.Xformable(mesh).AddTranslateOp().Set(Gf.Vec3d(1.0, 2.0, 3.0))
    binding = UsdSkel.BindingAPI(mesh)
    binding.CreateJointsAttr(Vt.TokenArray([f"joint_{j:03d}" for j in range(20)][::-1]))
    indices = np.asarray(binding.GetJointIndicesPrimvar().Get())
    binding.GetJointIndicesPrimvar().Set(Vt.IntArray.FromNumpy((19 - indices).astype(np.int32)))
    UsdGeom.Xformable(stage.GetPrimAtPath("/Anim/Root/Skeleton")).AddRotateYOp().Set(30.0)
    stage.GetRootLayer().Save()
    baked = apca.read_usd_animation(path).frames.astype(np.float64)
    skin = apca.read_usd_skinning(path)
    np.testing.assert_array_equal(skin.indices, indices.reshape(-1, 4))
    assert np.abs(skin.frames() - baked).max() < TOL * jaxsimp.bbox_diagonal(baked)


def test_encode_keeps_the_stage_skeleton(character):
    path, _ = character
    anim = apca.read_usd_animation(path)
    skin = apca.read_usd_skinning(path)
    data = apca.encode(anim.frames, faces=anim.faces, fps=anim.fps, kg=0.3, skin=skin)
    info = apca.info(data)
    # The stage's 20 joints; its K = 4 influences, or fewer where the search finds that smaller.
    assert info["skin"] is not None and info["skin"]["B"] == 20 and 2 <= info["skin"]["K"] <= 4
    errors = jaxsimp.animation_errors(anim.frames, apca.decode_frames(apca.decode(data)))
    assert errors["kg"] <= 0.3
    plain = apca.encode(anim.frames, faces=anim.faces, fps=anim.fps, kg=0.3, skin=False)
    assert len(data) < len(plain)


def test_scaled_or_sheared_joints_are_refused(tmp_path):
    path = tmp_path / "shear.usda"
    apca.to_usd(skinned_record(), path)  # a sheared, scaled SkelRoot track
    with pytest.raises(apca.ApcaError, match=r"joint 'joint_000' at time code 0 is not rigid"):
        apca.read_usd_skinning(path)
    cache = tmp_path / "cache.usda"
    frames, faces = jaxsimp.procedural_animation(n_frames=4)
    apca.to_usd(apca.decode(apca.encode(frames, faces=faces, kg=1.0)), cache)
    with pytest.raises(apca.ApcaError, match="no joint influences|not bound"):
        apca.read_usd_skinning(cache)
    with pytest.raises(ValueError, match="tolerance"):
        apca.read_usd_skinning(path, tolerance=0.0)


def test_cli_skin_keep(character, tmp_path, capsys):
    path, _ = character
    out = tmp_path / "kept.apca"
    assert main(["encode", str(path), "-o", str(out), "--kg", "0.3", "--skin", "keep"]) == 0
    assert apca.info(out.read_bytes())["skin"]["B"] == 20
    assert re.search("skin 20 bones × [234] influences", capsys.readouterr().out)
    sheared = tmp_path / "shear.usdc"
    apca.to_usd(skinned_record(), sheared)
    assert main(["encode", str(sheared), "-o", str(out), "--kg", "1", "--skin", "keep"]) == 0
    assert apca.info(out.read_bytes())["skin"] is None
    err = capsys.readouterr().err
    assert "is not rigid" in err and "encoding the baked frames with blend shapes" in err
    npz = tmp_path / "clip.npz"
    frames, faces = jaxsimp.procedural_animation(n_frames=4)
    np.savez(npz, vertices=frames, faces=faces)
    assert main(["encode", str(npz), "-o", str(out), "--kg", "1", "--skin", "keep"]) == 2
    assert "--skin keep needs a USD input" in capsys.readouterr().err
    argv = ["encode-many", str(path), "-o", str(tmp_path / "lib"), "--kg", "1", "--skin", "keep"]
    assert main(argv) == 2 and not (tmp_path / "lib").exists()
    assert "not encode-many" in capsys.readouterr().err

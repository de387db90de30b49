"""UsdSkel assets of skinned records: Pixar's evaluator (UsdSkel.BakeSkinning) must reproduce
the decoder, joints sit at their vertices' centroids, and corrective shapes go sparse only when
that is smaller."""

import numpy as np
import pytest
from pxr import Usd, UsdSkel
from test_usd import baked_world_points, relative_max_error

import apca
import jaxsimp

TOL = 1e-5  # of the bounding-box diagonal (issue 14)


def skinned_record(
    *,
    n_frames=10,
    n_bones=6,
    influences=4,
    ks=(2, 0, 1),
    shear=True,
    faces=True,
    sparse_basis=False,
    seed=0,
) -> apca.Record:
    """A tube bent by a chain of bones along its axis (weights falling off with the distance to
    each bone's centre, `influences` per vertex, the smallest dropped and the rest renormalised),
    joints rotating smoothly, small corrective bases, and an affine track with shear and a
    reflection-free scale (or the identity)."""
    frames, tube_faces = jaxsimp.procedural_animation(
        n_frames=1, rings=10, segments=8, rigid_motion=False
    )
    rest = frames[0].astype(np.float64)
    rng = np.random.default_rng(seed)
    n_vertices = len(rest)
    axis = int(np.argmax(np.ptp(rest, axis=0)))
    lo, hi = rest[:, axis].min(), rest[:, axis].max()
    centres = np.linspace(lo, hi, n_bones)
    d = np.abs(rest[:, axis, None] - centres[None])
    score = np.exp(-((d / (0.6 * (hi - lo) / n_bones)) ** 2)) + 1e-3 * rng.random(d.shape)
    order = np.argsort(-score, axis=1)[:, :influences]
    weights = np.take_along_axis(score, order, axis=1)
    weights /= weights.sum(axis=1, keepdims=True)
    t = np.linspace(0.0, 1.0, n_frames)
    angles = 0.6 * np.sin(2 * np.pi * (t[:, None] + np.arange(n_bones) / n_bones))
    axes = rng.normal(size=(n_bones, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    rotations = np.concatenate(
        [np.cos(angles / 2)[..., None], np.sin(angles / 2)[..., None] * axes[None]], axis=-1
    )
    # Not unit length on purpose: the decoder normalises, so must the asset.
    rotations *= rng.uniform(0.5, 2.0, (n_frames, n_bones, 1))
    translations = 0.1 * rng.normal(size=(n_frames, n_bones, 3))
    bases, coeffs = [], []
    for k in ks:
        b = 0.02 * rng.normal(size=(k, n_vertices))
        if sparse_basis and k:
            b[0, n_vertices // 8 :] = 0.0
        bases.append(b)
        coeffs.append(np.sin(2 * np.pi * np.outer(t, np.arange(1, k + 1))) + 0.5)
    affine = np.broadcast_to(np.eye(4), (n_frames, 4, 4)).copy()
    if shear:
        for f, s in enumerate(t):
            c, e = np.cos(1.2 * s), np.sin(1.2 * s)
            rot = np.array([[c, -e, 0], [e, c, 0], [0, 0, 1]])
            sh = np.array([[1, 0.3 * s, 0], [0, 1, 0], [-0.2 * s, 0, 1]])
            affine[f, :3, :3] = rot @ sh @ np.diag([1.0 + s, 0.7, 1.2])
            affine[f, :3, 3] = [2.0 * s, -0.5, 0.3 + s]
    return apca.Record(
        mean=rest,
        bases=tuple(bases),
        coeffs=tuple(coeffs),
        affine=affine,
        faces=tube_faces if faces else None,
        fps=30.0,
        skin=apca.Skin(
            indices=np.take_along_axis(
                np.broadcast_to(np.arange(n_bones), d.shape), order, axis=1
            ).astype(np.int32),
            weights=weights,
            rotations=rotations,
            translations=translations,
        ),
    )


def character_record(*, n_frames=8) -> apca.Record:
    """`jaxsimp.internal.skinned_character` (a walking biped: 20 joints, K = 4) with its
    ground-truth skin as the record's, no corrective shape and no affine track."""
    from apca._assets import matrix_quaternions
    from jaxsimp.internal import skinned_character

    c = skinned_character(n_frames=n_frames)
    return apca.Record(
        mean=c.rest.astype(np.float64),
        bases=(np.zeros((0, len(c.rest))),) * 3,
        coeffs=(np.zeros((n_frames, 0)),) * 3,
        affine=np.broadcast_to(np.eye(4), (n_frames, 4, 4)).copy(),
        faces=c.faces,
        fps=24.0,
        skin=apca.Skin(
            indices=c.indices,
            weights=c.weights.astype(np.float64),
            rotations=matrix_quaternions(c.rotations),
            translations=c.translations.astype(np.float64),
        ),
    )


def test_character_record_reproduces_its_bake():
    from jaxsimp.internal import skinned_character

    want = skinned_character(n_frames=8).frames
    got = apca.decode_frames(character_record())
    assert np.abs(got - want).max() < 1e-5 * jaxsimp.bbox_diagonal(want)


def decode(record: apca.Record) -> np.ndarray:
    return apca.decode_frames(record).astype(np.float64)


@pytest.mark.parametrize(
    ("suffix", "options"),
    [
        (".usdc", {}),
        (".usda", {"shear": False, "ks": (0, 0, 0)}),
        (".usdc", {"influences": 8, "n_bones": 10, "ks": (1, 1, 1)}),
        (".usdc", None),
    ],
)
def test_bake_skinning_reproduces_the_skinned_decoder(tmp_path, suffix, options):
    record = character_record() if options is None else skinned_record(**options)
    path = tmp_path / f"skin{suffix}"
    apca.to_usd(record, path)
    stage = Usd.Stage.Open(str(path))
    baked = baked_world_points(stage, np.arange(record.n_frames))
    assert relative_max_error(baked, decode(record)) < TOL
    # The re-import path bakes the same way and keeps the faces.
    back = apca.read_usd_animation(path)
    assert relative_max_error(back.frames, decode(record)) < TOL
    assert back.fps == record.fps and back.faces.shape == record.faces.shape


def test_skeleton_joints_weights_and_tracks(tmp_path):
    record = skinned_record(ks=(2, 0, 1))
    path = tmp_path / "skin.usda"
    apca.to_usd(record, path)
    stage = Usd.Stage.Open(str(path))
    skeleton = UsdSkel.Skeleton(stage.GetPrimAtPath("/Anim/Root/Skeleton"))
    names = list(skeleton.GetJointsAttr().Get())
    assert names == [f"joint_{j:03d}" for j in range(6)]
    bind = np.asarray(skeleton.GetBindTransformsAttr().Get())
    np.testing.assert_array_equal(bind[:, :3, :3], np.broadcast_to(np.eye(3), (6, 3, 3)))
    # Each joint at the weighted centroid of its vertices in the rest pose.
    skin = record.skin
    for j in range(6):
        w = np.where(skin.indices == j, skin.weights, 0.0).sum(axis=1)
        np.testing.assert_allclose(bind[j, 3, :3], w @ record.mean / w.sum(), atol=1e-12)
    assert np.array_equal(np.asarray(skeleton.GetRestTransformsAttr().Get()), bind)
    mesh = UsdSkel.BindingAPI(stage.GetPrimAtPath("/Anim/Root/Mesh"))
    indices, weights = mesh.GetJointIndicesPrimvar(), mesh.GetJointWeightsPrimvar()
    assert indices.GetElementSize() == weights.GetElementSize() == 4
    assert indices.GetInterpolation() == "vertex"
    np.testing.assert_array_equal(np.asarray(indices.Get()).reshape(-1, 4), skin.indices)
    animation = UsdSkel.Animation(stage.GetPrimAtPath("/Anim/Root/Skeleton/Animation"))
    assert animation.GetTranslationsAttr().GetNumTimeSamples() == record.n_frames
    assert animation.GetRotationsAttr().GetNumTimeSamples() == record.n_frames
    assert animation.GetScalesAttr().GetNumTimeSamples() == 0  # one value: scale 1
    assert list(animation.GetBlendShapesAttr().Get()) == ["x000", "x001", "z000"]
    assert list(mesh.GetBlendShapesAttr().Get()) == ["x000", "x001", "z000"]
    # Joint 2's world position at frame 4: R c + τ with R of the normalised quaternion.
    t, j = 4, 2
    got = np.asarray(animation.GetTranslationsAttr().Get(t))[j]
    r = apca.quaternion_matrices(skin.rotations[t, j])
    np.testing.assert_allclose(got, r @ bind[j, 3, :3] + skin.translations[t, j], atol=1e-6)
    q = animation.GetRotationsAttr().Get(t)[j]
    want = skin.rotations[t, j] / np.linalg.norm(skin.rotations[t, j])
    got_q = np.array([q.GetReal(), *q.GetImaginary()])
    np.testing.assert_allclose(got_q * np.sign(got_q @ want), want, atol=1e-6)


def test_identity_affine_is_one_value_and_sparse_shapes_when_smaller(tmp_path):
    record = skinned_record(shear=False, ks=(2, 0, 0), sparse_basis=True)
    path = tmp_path / "skin.usda"
    apca.to_usd(record, path)
    stage = Usd.Stage.Open(str(path))
    root = stage.GetPrimAtPath("/Anim/Root")
    assert root.GetAttribute("xformOp:transform").GetNumTimeSamples() == 0
    sparse = UsdSkel.BlendShape(stage.GetPrimAtPath("/Anim/Root/Mesh/x000"))
    dense = UsdSkel.BlendShape(stage.GetPrimAtPath("/Anim/Root/Mesh/x001"))
    n = record.n_vertices
    assert len(sparse.GetPointIndicesAttr().Get()) == n // 8
    assert len(sparse.GetOffsetsAttr().Get()) == n // 8
    assert not dense.GetPointIndicesAttr().HasAuthoredValue()
    assert len(dense.GetOffsetsAttr().Get()) == n
    baked = baked_world_points(stage, np.arange(record.n_frames))
    assert relative_max_error(baked, decode(record)) < TOL


def test_cli_clip_slices_the_joint_tracks(tmp_path):
    from apca._cli import _clip_record

    record = skinned_record()
    clip = _clip_record(record, 3, 8)
    assert clip.skin.rotations.shape[0] == clip.n_frames == 5
    path = tmp_path / "clip.usdc"
    apca.to_usd(clip, path)
    baked = baked_world_points(Usd.Stage.Open(str(path)), np.arange(5))
    assert relative_max_error(baked, decode(record)[3:8]) < TOL


def test_pixar_validators_find_nothing(tmp_path):
    """USD's own validation framework (UsdSkel binding rules, attribute types, metadata)."""
    from pxr import UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert any(v.GetMetadata().name.startswith("usdSkelValidators:") for v in validators)
    path = tmp_path / "skin.usdc"
    apca.to_usd(skinned_record(), path)
    errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(path)))
    assert [e.GetMessage() for e in errors] == []

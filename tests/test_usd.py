"""USD export/import: Pixar's own evaluator (UsdSkel.BakeSkinning) must reproduce the decoder."""

import os
import pathlib

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

import apca
import jaxsimp

TOL = 1e-5  # of the bounding-box diagonal (issue 4)


def decode(record: apca.Record) -> np.ndarray:
    return apca.decode_frames(record).astype(np.float64)


def hand_record(*, n_frames=12, ks=(3, 0, 2), faces=True, fps=30.0, seed=0) -> apca.Record:
    """A tube rest shape, orthonormal random bases, smooth tracks, and an affine track with
    rotation, non-uniform scale, shear and translation. The last x basis has a constant
    coefficient, which the fold must absorb into the rest shape."""
    frames, tube_faces = jaxsimp.procedural_animation(
        n_frames=1, rings=6, segments=8, rigid_motion=False
    )
    rng = np.random.default_rng(seed)
    n_vertices = frames.shape[1]
    t = np.linspace(0.0, 1.0, n_frames)
    bases, coeffs = [], []
    for k in ks:
        q, _ = np.linalg.qr(rng.standard_normal((n_vertices, max(k, 1))))
        bases.append(np.ascontiguousarray(q[:, :k].T))
        track = np.sin(
            2 * np.pi * np.outer(t, np.arange(1, k + 1)) + rng.uniform(0, 6, k)
        ) * rng.uniform(0.5, 2, k)
        coeffs.append(track + 0.1 * rng.standard_normal((n_frames, k)))
    if ks[0]:
        coeffs[0][:, -1] = -0.7
    affine = np.zeros((n_frames, 4, 4))
    affine[:, 3, 3] = 1.0
    for f, s in enumerate(t):
        c, d = np.cos(1.5 * s), np.sin(1.5 * s)
        rotation = np.array([[c, -d, 0], [d, c, 0], [0, 0, 1]])
        shear = np.array([[1, 0.4 * s, 0], [0, 1, 0], [-0.3 * s, 0, 1]])
        affine[f, :3, :3] = rotation @ shear @ np.diag([1.0 + s, 0.6, 1.3 - 0.5 * s])
        affine[f, :3, 3] = [3.0 * s, -1.0, 0.5 + s]
    return apca.Record(
        mean=frames[0].astype(np.float64),
        bases=tuple(bases),
        coeffs=tuple(coeffs),
        affine=affine,
        faces=tube_faces if faces else None,
        fps=fps,
    )


def baked_world_points(stage: Usd.Stage, times) -> np.ndarray:
    """BakeSkinning on the session layer, then every Mesh point in world space per time code."""
    # BakeSkinning writes at times scaled by session/root timeCodesPerSecond: make that ratio 1.
    stage.GetSessionLayer().timeCodesPerSecond = stage.GetTimeCodesPerSecond()
    stage.SetEditTarget(stage.GetSessionLayer())
    roots = [UsdSkel.Root(p) for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    assert len(roots) == 1
    assert UsdSkel.BakeSkinning(roots[0], Gf.Interval(float(times[0]), float(times[-1])))
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1
    out = []
    for time in map(float, times):
        points = np.asarray(meshes[0].GetPointsAttr().Get(time), dtype=np.float64)
        matrix = np.asarray(meshes[0].ComputeLocalToWorldTransform(time))
        h = points @ matrix[:3] + matrix[3]  # full 4x4 with the divide, as Gf transforms points
        out.append(h[:, :3] / h[:, 3:])
    return np.stack(out)


def relative_max_error(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.abs(got - want).max() / jaxsimp.bbox_diagonal(want))


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_bake_skinning_reproduces_decoder(tmp_path, suffix):
    record = hand_record()
    path = tmp_path / f"anim{suffix}"
    apca.to_usd(record, path)
    before = path.read_bytes()
    baked = baked_world_points(Usd.Stage.Open(str(path)), np.arange(record.n_frames))
    assert relative_max_error(baked, decode(record)) < TOL
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == [path.name]  # no temporary file left behind


def test_weights_fold_each_range_onto_unit_interval(tmp_path):
    record = hand_record(ks=(3, 0, 2))
    path = tmp_path / "anim.usda"
    apca.to_usd(record, path)
    stage = Usd.Stage.Open(str(path))
    animation = UsdSkel.Animation(stage.GetPrimAtPath("/Anim/Root/Skeleton/Animation"))
    names = list(animation.GetBlendShapesAttr().Get())
    # x002 has a constant coefficient (folded into the rest shape); y has no basis.
    assert names == ["x000", "x001", "z000", "z001"]
    weights = np.stack(
        [np.asarray(animation.GetBlendShapeWeightsAttr().Get(t)) for t in range(record.n_frames)]
    )
    assert weights.min() >= 0.0 and weights.max() <= 1.0
    np.testing.assert_allclose(weights.min(axis=0), 0.0, atol=1e-7)
    np.testing.assert_allclose(weights.max(axis=0), 1.0, atol=1e-7)
    mesh = UsdSkel.BindingAPI(stage.GetPrimAtPath("/Anim/Root/Mesh"))
    assert list(mesh.GetBlendShapesAttr().Get()) == names
    offsets = np.asarray(
        UsdSkel.BlendShape(stage.GetPrimAtPath("/Anim/Root/Mesh/z001")).GetOffsetsAttr().Get()
    )
    span = np.ptp(record.coeffs[2][:, 1])
    np.testing.assert_allclose(offsets[:, 2], span * record.bases[2][1], rtol=1e-6, atol=1e-7)
    assert not offsets[:, :2].any()


def test_stage_metadata_and_extent(tmp_path):
    record = hand_record(fps=30.0)
    path = tmp_path / "anim.usdc"
    apca.to_usd(record, path, up_axis="z", meters_per_unit=0.01, time_code_start=1001)
    stage = Usd.Stage.Open(str(path))
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Anim")
    assert stage.GetDefaultPrim().GetTypeName() == "Xform"
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == 30.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1001, 1001 + record.n_frames - 1)
    assert UsdGeom.GetStageUpAxis(stage) == "Z" and UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Anim/Root/Mesh"))
    np.testing.assert_array_equal(
        np.asarray(mesh.GetFaceVertexIndicesAttr().Get()), record.faces.reshape(-1)
    )
    assert mesh.GetSubdivisionSchemeAttr().Get() == "none"
    # The mesh lives in the normalised space (before A_t): its extent bounds Y_t over all frames.
    y = decode(
        apca.Record(**{**vars(record), "affine": np.repeat(np.eye(4)[None], record.n_frames, 0)})
    )
    extent = np.asarray(mesh.GetExtentAttr().Get())
    np.testing.assert_allclose(extent, [y.min(axis=(0, 1)), y.max(axis=(0, 1))], rtol=1e-6)
    baked = baked_world_points(stage, 1001 + np.arange(record.n_frames))
    assert relative_max_error(baked, decode(record)) < TOL


def test_no_affine_no_bases_is_a_static_mesh(tmp_path):
    record = hand_record(ks=(0, 0, 0), n_frames=3)
    path = tmp_path / "anim.usda"
    apca.to_usd(record, path)
    baked = baked_world_points(Usd.Stage.Open(str(path)), np.arange(3))
    assert relative_max_error(baked, decode(record)) < TOL


def test_points_cache_without_faces(tmp_path):
    record = hand_record(faces=False)
    path = tmp_path / "anim.usdc"
    apca.to_usd(record, path)
    stage = Usd.Stage.Open(str(path))
    assert not [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) or p.IsA(UsdSkel.Root)]
    points = UsdGeom.Points(stage.GetPrimAtPath("/Anim/Points"))
    got = np.stack([np.asarray(points.GetPointsAttr().Get(t)) for t in range(record.n_frames)])
    want = decode(record)
    assert relative_max_error(got, want) < TOL
    np.testing.assert_allclose(
        np.asarray(points.GetExtentAttr().Get()), [want.min((0, 1)), want.max((0, 1))], rtol=1e-6
    )
    assert points.GetWidthsAttr().Get()[0] > 0
    anim = apca.read_usd_animation(path)
    assert isinstance(anim, apca.Animation) and anim.faces is None and anim.fps == record.fps
    assert relative_max_error(anim.frames, want) < TOL


@pytest.mark.parametrize(
    ("data_up", "stage_up", "turn"),
    [
        ("Y", "Z", lambda x: np.stack([x[..., 0], -x[..., 2], x[..., 1]], -1)),
        ("Z", "Y", lambda x: np.stack([x[..., 0], x[..., 2], -x[..., 1]], -1)),
        ("Y", "Y", lambda x: x),
    ],
)
def test_into_existing_stage_converts_axis_units_and_rate(data_up, stage_up, turn):
    record = hand_record(fps=24.0)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, stage_up)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(48.0)
    UsdGeom.Xform.Define(stage, "/World")
    apca.to_usd(
        record,
        stage,
        prim_path="/World/Hero",
        up_axis=data_up,
        meters_per_unit=0.01,
        time_code_start=100,
    )
    assert stage.GetTimeCodesPerSecond() == 48.0 and UsdGeom.GetStageUpAxis(stage) == stage_up
    baked = baked_world_points(stage, 100 + 2 * np.arange(record.n_frames))
    # Centimetres into metres, and the up axis turned onto the stage's.
    assert relative_max_error(baked, 0.01 * turn(decode(record))) < TOL


def test_reference_into_shot_at_another_rate(tmp_path):
    record = hand_record(fps=24.0)
    shot = Usd.Stage.CreateNew(str(tmp_path / "shot.usda"))
    shot.SetTimeCodesPerSecond(48.0)
    UsdGeom.SetStageMetersPerUnit(shot, 1.0)  # unauthored, USD's fallback is centimetres
    prim = apca.reference_usd(
        record, shot, tmp_path / "hero.usdc", prim_path="/World/Hero", time_code_start=1001
    )
    shot.Save()
    assert prim.GetPath() == Sdf.Path("/World/Hero")
    assert "./hero.usdc" in shot.GetRootLayer().ExportToString()
    assert Usd.Stage.Open(str(tmp_path / "hero.usdc")).GetDefaultPrim().GetName() == "Hero"
    stage = Usd.Stage.Open(str(tmp_path / "shot.usda"))
    # USD maps the asset's 24 time codes per second onto the shot's 48 by itself.
    baked = baked_world_points(stage, 1001 + 2 * np.arange(record.n_frames))
    assert relative_max_error(baked, decode(record)) < TOL


def test_rewrite_is_seen_by_a_stage_opened_before(tmp_path):
    path = tmp_path / "anim.usdc"
    apca.to_usd(hand_record(seed=0), path)
    first = Usd.Stage.Open(str(path))
    record = hand_record(seed=1)
    apca.to_usd(record, path)
    assert relative_max_error(apca.read_usd_animation(path).frames, decode(record)) < TOL
    baked = baked_world_points(first, np.arange(record.n_frames))
    assert relative_max_error(baked, decode(record)) < TOL


def test_nested_prim_path_in_a_file(tmp_path):
    path = tmp_path / "anim.usda"
    apca.to_usd(hand_record(), path, prim_path="/World/Chars/Hero")
    stage = Usd.Stage.Open(str(path))
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")
    assert [stage.GetPrimAtPath(p).GetTypeName() for p in ("/World", "/World/Chars")] == [
        "Xform",
        "Xform",
    ]
    assert stage.GetPrimAtPath("/World/Chars/Hero/Root").IsA(UsdSkel.Root)


@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
def test_read_usd_animation_round_trip(tmp_path, suffix):
    record = hand_record()
    path = tmp_path / f"anim{suffix}"
    apca.to_usd(record, path, time_code_start=10)
    anim = apca.read_usd_animation(path)
    frames, faces, fps = anim.frames, anim.faces, anim.fps
    want = decode(record)
    assert frames.dtype == np.float32 and frames.shape == want.shape
    assert relative_max_error(frames, want) < TOL
    np.testing.assert_array_equal(faces, record.faces)
    assert fps == record.fps
    part = apca.read_usd_animation(path, prim="/Anim/Root/Mesh", frames=(12, 15)).frames
    np.testing.assert_allclose(part, frames[2:5], atol=1e-6)
    tail = apca.read_usd_animation(path, frames=(15, None)).frames
    np.testing.assert_allclose(tail, frames[5:], atol=1e-6)
    with pytest.raises(apca.ApcaError, match=r"frames 0:5 lie outside the time range 10..21"):
        apca.read_usd_animation(path, frames=(0, 5))


def test_usd_re_encodes_at_the_cost_of_one_more_quantisation(tmp_path):
    frames, faces = jaxsimp.procedural_animation(n_frames=40, shear=0.3)
    first = apca.decode(apca.encode(frames, faces=faces, bases=(6, 6, 6)))
    apca.to_usd(first, tmp_path / "anim.usdc")
    again = apca.read_usd_animation(tmp_path / "anim.usdc")
    once = apca.decode_frames(first)
    assert relative_max_error(again.frames, once) < TOL
    twice = apca.decode_frames(
        apca.decode(apca.encode(again.frames, faces=again.faces, fps=again.fps, bases=(6, 6, 6)))
    )
    # Measured: KG 0.033 % after one pass, 0.036 % after two; the second pass adds 0.015 %.
    assert jaxsimp.kg_error(once, twice) < jaxsimp.kg_error(frames, once)
    assert jaxsimp.kg_error(frames, twice) < 1.25 * jaxsimp.kg_error(frames, once)


def point_cache(path: pathlib.Path, counts=(4, 4, 4)) -> np.ndarray:
    """A quad strip point cache under a translated Xform; returns its world frames."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(25.0)
    UsdGeom.Xform.Define(stage, "/Shot").AddTranslateOp().Set(Gf.Vec3d(1.0, 2.0, 3.0))
    mesh = UsdGeom.Mesh.Define(stage, "/Shot/Cloth")
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4, 3]))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3, 1, 0, 2]))
    rng = np.random.default_rng(1)
    world = []
    for t, n in enumerate(counts):
        p = rng.standard_normal((n, 3)).astype(np.float32)
        mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(p), t)
        world.append(p + np.float32([1, 2, 3]))
    stage.Save()
    return np.stack(world) if len(set(counts)) == 1 else None


def test_read_point_cache_triangulates_and_uses_world_space(tmp_path):
    path = tmp_path / "cache.usda"
    want = point_cache(path)
    anim = apca.read_usd_animation(path)
    np.testing.assert_allclose(anim.frames, want, atol=1e-6)
    np.testing.assert_array_equal(anim.faces, [[0, 1, 2], [0, 2, 3], [1, 0, 2]])
    assert anim.fps == 25.0


def test_read_joint_skinned_mesh_matches_hand_linear_blend_skinning(tmp_path):
    """Two joints (root translates, tip turns about z at y = 1), two influences per point."""
    path = tmp_path / "skinned.usda"
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(24.0)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(4)
    root = UsdSkel.Root.Define(stage, "/Char")
    root.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, 5.0))
    skeleton = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    joints = ["root", "root/tip"]
    skeleton.CreateJointsAttr(joints)
    tip = np.eye(4)
    tip[3, :3] = [0.0, 1.0, 0.0]
    skeleton.CreateBindTransformsAttr(
        Vt.Matrix4dArray([Gf.Matrix4d(1.0), Gf.Matrix4d(tip.tolist())])
    )
    skeleton.CreateRestTransformsAttr(
        Vt.Matrix4dArray([Gf.Matrix4d(1.0), Gf.Matrix4d(tip.tolist())])
    )
    animation = UsdSkel.Animation.Define(stage, "/Char/Skel/Anim")
    animation.CreateJointsAttr(joints)
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets(
        [animation.GetPath()]
    )
    rng = np.random.default_rng(2)
    points = rng.uniform(-1, 2, (6, 3)).astype(np.float32)
    weights = rng.uniform(0.1, 1.0, (6, 2)).astype(np.float32)
    weights /= weights.sum(axis=1, keepdims=True)
    mesh = UsdGeom.Mesh.Define(stage, "/Char/Body")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3, 3]))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3, 4, 5]))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
    binding.CreateJointIndicesPrimvar(False, 2).Set(
        Vt.IntArray.FromNumpy(np.tile(np.int32([0, 1]), 6))
    )
    binding.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray.FromNumpy(weights.reshape(-1)))
    want = []
    for t in range(5):
        move, angle = np.array([0.3 * t, 0.0, 0.0]), 0.4 * t
        turn = Gf.Rotation(Gf.Vec3d(0, 0, 1), np.degrees(angle)).GetQuat()
        animation.CreateTranslationsAttr().Set(
            Vt.Vec3fArray.FromNumpy(np.float32([move, [0, 1, 0]])), t
        )
        animation.CreateRotationsAttr().Set(Vt.QuatfArray([Gf.Quatf(1.0), Gf.Quatf(turn)]), t)
        animation.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * 2), t)
        # Row vectors: skel_root = T(move); skel_tip = R(angle) T(0, 1, 0) skel_root.
        c, d = np.cos(angle), np.sin(angle)
        spin = np.array([[c, d, 0, 0], [-d, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        skel_root = np.eye(4)
        skel_root[3, :3] = move
        skel_tip = spin @ tip @ skel_root
        h = np.c_[points, np.ones(6)]
        skinned = weights[:, :1] * (h @ skel_root) + weights[:, 1:] * (
            h @ np.linalg.inv(tip) @ skel_tip
        )
        want.append(skinned[:, :3] + [0.0, 0.0, 5.0])
    stage.Save()
    assert np.abs(want[4] - want[0]).max() > 1.0
    anim = apca.read_usd_animation(path)
    np.testing.assert_allclose(anim.frames, np.stack(want), atol=1e-5)
    np.testing.assert_array_equal(anim.faces, [[0, 1, 2], [3, 4, 5]])
    assert path.read_text().count("points.timeSamples") == 0  # baked on the session layer only


def test_read_errors_name_the_problem(tmp_path):
    path = tmp_path / "cache.usda"
    point_cache(path, counts=(4, 4, 5))
    with pytest.raises(apca.ApcaError, match=r"5 points at time code 2.*4 at time code 0"):
        apca.read_usd_animation(path)
    with pytest.raises(
        apca.ApcaError, match=r"no prim '/Shot/Nope'.*mesh prims found: /Shot/Cloth"
    ):
        apca.read_usd_animation(path, prim="/Shot/Nope")
    with pytest.raises(
        apca.ApcaError, match=r"'/Shot' .* is a Xform, not a Mesh.*found: /Shot/Cloth"
    ):
        apca.read_usd_animation(path, prim="/Shot")
    with pytest.raises(ValueError, match="frames"):
        apca.read_usd_animation(path, frames=(3, 3))
    with pytest.raises(FileNotFoundError):
        apca.read_usd_animation(tmp_path / "absent.usda")
    two = tmp_path / "two.usda"
    record = hand_record()
    stage = Usd.Stage.CreateNew(str(two))
    apca.to_usd(record, stage, prim_path="/A")
    apca.to_usd(record, stage, prim_path="/B")
    stage.Save()
    with pytest.raises(apca.ApcaError, match=r"2 mesh prims \(/A/Root/Mesh, /B/Root/Mesh\)"):
        apca.read_usd_animation(two)


def test_write_options_are_checked(tmp_path):
    record = hand_record()
    with pytest.raises(ValueError, match="up_axis"):
        apca.to_usd(record, tmp_path / "a.usda", up_axis="X")
    with pytest.raises(ValueError, match="meters_per_unit"):
        apca.to_usd(record, tmp_path / "a.usda", meters_per_unit=0.0)
    with pytest.raises(ValueError, match="prim_path"):
        apca.to_usd(record, tmp_path / "a.usda", prim_path="Anim")
    with pytest.raises(ValueError, match=r"\.usda, \.usdc or \.usd"):
        apca.to_usd(record, tmp_path / "a.abc")
    assert not list(tmp_path.iterdir())
    (tmp_path / "taken.usdc").mkdir()
    with pytest.raises(apca.ApcaError, match="taken.usdc: cannot write"):
        apca.to_usd(record, tmp_path / "taken.usdc")
    assert [p.name for p in tmp_path.iterdir()] == ["taken.usdc"]  # no temporary file left


@pytest.mark.data
def test_shared_sequences_bake_to_decoder(data_dir, tmp_path):
    paths = sorted((data_dir / "anim").glob("*.npz"))
    assert paths
    for npz in paths:
        with np.load(npz) as data:
            # 48 frames and fixed bases keep the encoder to a few seconds per sequence.
            frames, faces = data["vertices"][:48], data["faces"]
        record = apca.decode(apca.encode(frames, faces=faces, bases=(8, 8, 8)))
        path = tmp_path / f"{npz.stem}.usdc"
        apca.to_usd(record, path)
        want = decode(record)
        baked = baked_world_points(Usd.Stage.Open(str(path)), np.arange(record.n_frames))
        assert relative_max_error(baked, want) < TOL, npz.name
        again = apca.read_usd_animation(path)
        assert relative_max_error(again.frames, want) < TOL, npz.name
        np.testing.assert_array_equal(again.faces, faces)


def test_cli_decodes_to_usd_and_encodes_from_it(tmp_path, capsys):
    from apca._cli import main

    frames, faces = jaxsimp.procedural_animation(n_frames=20, shear=0.3)
    src = tmp_path / "clip.apca"
    apca.write(src, apca.encode(frames, faces=faces, fps=30.0, bases=(4, 4, 4)))
    usd = tmp_path / "clip.usdc"
    args = [
        "decode",
        str(src),
        "-o",
        str(usd),
        "--frames",
        "2:10",
        "--up-axis",
        "Z",
        "--meters-per-unit",
        "0.01",
    ]
    assert main(args) == 0
    stage = Usd.Stage.Open(str(usd))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode(), stage.GetTimeCodesPerSecond()) == (
        2,
        9,
        30.0,
    )
    assert UsdGeom.GetStageUpAxis(stage) == "Z" and UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    baked = baked_world_points(stage, np.arange(2, 10))
    assert relative_max_error(baked, decode(apca.read(src))[2:10]) < TOL
    out = tmp_path / "again.apca"
    assert (
        main(
            [
                "encode",
                str(usd),
                "--prim",
                "/Anim/Root/Mesh",
                "--frames",
                "4:",
                "--bases",
                "4,4,4",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    again = apca.read(out)
    assert again.n_frames == 6 and again.fps == 30.0
    np.testing.assert_array_equal(again.faces, faces)
    capsys.readouterr()
    assert main(["encode", str(usd), "--prim", "/Nope", "-o", str(out)]) == 1
    assert "mesh prims found: /Anim/Root/Mesh" in " ".join(capsys.readouterr().err.split())
    assert main(["encode", str(src), "--prim", "/Nope", "-o", str(out)]) == 2

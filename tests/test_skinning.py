"""Skinning decomposition (`skin_decompose`), linear blend skinning (`skin_frames`) and the
quaternion track: recovery of a procedural character baked with LBS, the weight constraints,
rigid rotations, degenerate clips, argument errors. (The x64 gradient check of `skin_frames`
is a case of tests/test_contract.py.)

Every decomposition here has the same shapes and options, so the program compiles once."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import apca
import jaxsimp
from jaxsimp import internal
from jaxsimp._anim import _skinning_weights

CHAR = internal.skinned_character(n_frames=16, n_joints=8, n_vertices=160, seed=1)
BONES = len(CHAR.names)
OPTIONS = dict(faces=CHAR.faces, n_bones=BONES, influences=4, iterations=8)


def _truth() -> jaxsimp.Skinning:
    return jaxsimp.Skinning(
        rest=CHAR.rest,
        indices=CHAR.indices,
        weights=CHAR.weights,
        rotations=CHAR.rotations,
        translations=CHAR.translations,
    )


@pytest.fixture(scope="module")
def fitted() -> jaxsimp.Skinning:
    return jaxsimp.skin_decompose(CHAR.frames, **OPTIONS)


def test_skin_frames_reproduces_the_baked_character():
    np.testing.assert_allclose(jaxsimp.skin_frames(_truth()), CHAR.frames, atol=2e-6)


def test_decomposition_recovers_the_character_at_its_bone_count(fitted):
    errors = jaxsimp.animation_errors(CHAR.frames, np.asarray(jaxsimp.skin_frames(fitted)))
    # Measured KG 0.28 %, max 0.19 %; the rigid-clustering start alone (iterations=0, every
    # vertex on one bone) is at KG 1.45 %, max 1.39 %.
    assert errors["kg"] < 0.5, errors
    assert errors["max"] < 0.4, errors
    assert fitted.rest.shape == CHAR.rest.shape and fitted.rotations.shape == (16, BONES, 3, 3)


def test_weights_are_sparse_convex_and_rotations_rigid(fitted):
    w, idx = np.asarray(fitted.weights), np.asarray(fitted.indices)
    assert w.shape == idx.shape == (CHAR.rest.shape[0], 4) and idx.dtype == np.int32
    assert w.min() >= 0.0
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-5)
    assert 0 <= idx.min() and idx.max() < BONES
    assert np.all(np.diff(w, axis=1) <= 0)  # sorted by decreasing weight
    for row_i, row_w in zip(idx, w):  # an influence slot in use names a distinct bone
        used = row_i[row_w > 0]
        assert len(np.unique(used)) == len(used)
    r = np.asarray(fitted.rotations, np.float64)
    np.testing.assert_allclose(
        r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-5
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-5)


def test_quaternions_follow_apca_convention_and_time():
    q = np.asarray(_truth().quaternions(), np.float64)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(apca.quaternion_matrices(q), CHAR.rotations, atol=2e-6)
    assert np.all(q[0, :, 0] >= 0)
    assert np.all(np.sum(q[1:] * q[:-1], -1) >= 0)  # no ±q jump between frames
    # A half turn about x (trace −1, the branch where w = 0) and identity.
    half = np.diag([1.0, -1.0, -1.0])
    got = np.asarray(jaxsimp.rotation_quaternions(np.stack([half, np.eye(3)])[None]))
    np.testing.assert_allclose(np.abs(got[0]), [[0, 1, 0, 0], [1, 0, 0, 0]], atol=1e-7)


def test_weight_solve_recovers_true_weights_from_true_transforms():
    transforms = jnp.asarray(np.concatenate([CHAR.rotations, CHAR.translations[..., None]], -1))
    start = jnp.full((CHAR.rest.shape[0], BONES), 1.0 / BONES)
    errors, cand, gram, power = _skinning_weights.vertex_problems(
        transforms, jnp.asarray(CHAR.rest), jnp.asarray(CHAR.frames), start, candidates=BONES
    )
    got = _skinning_weights.solve_weights(
        cand, gram, power, start, start, jnp.float32(0.0), influences=4, maxiter=100
    )
    w = np.asarray(got)
    assert np.all((w > 0).sum(1) <= 4) and w.min() >= 0
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-5)
    rest = np.c_[CHAR.rest, np.ones(len(CHAR.rest))]
    rec = np.einsum("vb,fbij,vj->fvi", w, np.asarray(transforms), rest)
    hard = np.eye(BONES)[np.argmin(np.asarray(errors), 1)]
    rigid = np.einsum("vb,fbij,vj->fvi", hard, np.asarray(transforms), rest)
    # The true weights fit exactly; what is left is their smallest influences, which a
    # 100-step projected gradient may drop. Following the best bone alone is ~8x worse.
    got_rms = jaxsimp.vertex_errors(CHAR.frames, rec)["rms"]
    assert got_rms < 0.04
    assert jaxsimp.vertex_errors(CHAR.frames, rigid)["rms"] > 5 * got_rms


@pytest.mark.parametrize("case", ["static", "planar", "one rigid part"])
def test_degenerate_clips_give_finite_exact_fits(case):
    frames = CHAR.frames.copy()
    if case == "static":
        frames = np.repeat(CHAR.frames[:1], len(frames), 0)
    elif case == "planar":
        frames[..., 2] = 0.0
    else:  # every vertex rigidly follows the pelvis: seven bones have nothing to explain
        frames = (
            np.einsum("fij,vj->fvi", CHAR.rotations[:, 0], CHAR.rest) + CHAR.translations[:, :1]
        )
        frames = frames.astype(np.float32)
    s = jaxsimp.skin_decompose(frames, **OPTIONS)
    for leaf in (s.rest, s.weights, s.rotations, s.translations):
        assert np.all(np.isfinite(leaf))
    rec = np.asarray(jaxsimp.skin_frames(s))
    if case != "planar":
        assert jaxsimp.vertex_errors(frames, rec)["max"] < 0.02  # float32 level
    else:
        assert jaxsimp.vertex_errors(frames, rec)["max"] < 2.0


def test_empty_bone_keeps_its_transform():
    dense = jnp.asarray(np.eye(3, dtype=np.float32)[np.arange(30) % 2])  # bone 2 unused
    rest = jnp.asarray(np.random.default_rng(0).normal(size=(30, 3)), jnp.float32)
    frames = jnp.stack([rest, rest + 1.0])
    eye = jnp.concatenate([jnp.eye(3), jnp.zeros((3, 1))], 1)
    previous = jnp.broadcast_to(eye, (2, 3, 3, 4)).at[:, 2, :, 3].set(5.0)
    from jaxsimp._anim import _skinning

    for hard in (True, False):
        m = _skinning._fit_transforms(
            dense, rest, frames, previous, affine=False, sweeps=2, refine_steps=0, hard=hard
        )
        assert np.all(np.isfinite(np.asarray(m)))
        np.testing.assert_allclose(m[:, 2], previous[:, 2], atol=1e-5)
        np.testing.assert_allclose(m[1, 0, :, 3], [1.0, 1.0, 1.0], atol=1e-4)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(n_bones=0), "n_bones"),
        (dict(n_bones=10_000), "n_bones"),
        (dict(n_bones=4, influences=9), "influences"),
        (dict(n_bones=4, influences=0), "influences"),
        (dict(n_bones=4, transforms="similarity"), "transforms"),
        (dict(n_bones=4, iterations=-1), "iterations"),
        (dict(n_bones=4, smoothness=-1.0), "smoothness"),
        (dict(n_bones=4, faces=np.array([[0, 1, 10_000]])), "faces"),
        (dict(n_bones=4, rest=np.zeros((3, 3))), "rest"),
    ],
)
def test_argument_errors_name_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jaxsimp.skin_decompose(CHAR.frames, **kwargs)


def test_frames_errors_name_the_argument():
    with pytest.raises(ValueError, match="frames"):
        jaxsimp.skin_decompose(CHAR.frames[0], n_bones=2)
    bad = CHAR.frames.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="frames"):
        jaxsimp.skin_decompose(bad, n_bones=2)


def test_skinning_is_a_pytree_with_static_indices():
    s = _truth()
    leaves, tree = jax.tree_util.tree_flatten(s)
    assert len(leaves) == 4 and all(leaf.dtype == np.float32 for leaf in leaves)
    back = jax.tree_util.tree_unflatten(tree, leaves)
    assert back.indices is s.indices and back.n_bones == BONES and back.influences == 4

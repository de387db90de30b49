"""Skinned records (apca.Skin): the NumPy and JAX decoders against linear blend skinning
computed here directly, pytree behaviour, and the quaternion convention."""

import numpy as np
import pytest

import apca


def _skinned_record(seed=0, *, f=7, v=50, b=5, k=3, with_affine=True):
    rng = np.random.default_rng(seed)
    indices = np.stack([rng.choice(b, k, replace=False) for _ in range(v)]).astype(np.int32)
    weights = rng.random((v, k))
    weights /= weights.sum(1, keepdims=True)
    rotations = rng.normal(size=(f, b, 4)) * rng.uniform(0.5, 2.0, (f, b, 1))
    translations = rng.normal(size=(f, b, 3))
    affine = np.broadcast_to(np.eye(4), (f, 4, 4)).copy()
    if with_affine:
        affine[:, :3, :3] += 0.1 * rng.normal(size=(f, 3, 3))
        affine[:, :3, 3] = rng.normal(size=(f, 3))
    kb = (2, 0, 1)
    return apca.Record(
        mean=rng.normal(size=(v, 3)),
        bases=tuple(rng.normal(size=(n, v)) for n in kb),
        coeffs=tuple(0.1 * rng.normal(size=(f, n)) for n in kb),
        affine=affine,
        skin=apca.Skin(
            indices=indices, weights=weights, rotations=rotations, translations=translations
        ),
    )


def _reference(record):
    """Frames in float64, loop by loop, from the module docstring's equations."""
    skin = record.skin
    out = []
    for t in range(record.n_frames):
        y = record.mean.copy()
        for a in range(3):
            y[:, a] += record.coeffs[a][t] @ record.bases[a]
        s = np.zeros_like(y)
        for v in range(record.n_vertices):
            for k in range(skin.influences):
                bone = skin.indices[v, k]
                q = skin.rotations[t, bone] / np.linalg.norm(skin.rotations[t, bone])
                r = apca.quaternion_matrices(q)
                s[v] += skin.weights[v, k] * (r @ y[v] + skin.translations[t, bone])
        out.append(s @ record.affine[t, :3, :3].T + record.affine[t, :3, 3])
    return np.stack(out)


def test_quaternion_matrices_are_rotations_whatever_the_norm():
    q = np.random.default_rng(1).normal(size=(20, 4)) * 3.0
    r = apca.quaternion_matrices(q)
    np.testing.assert_allclose(
        r @ r.swapaxes(-1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    # 90° about z: (cos 45°, 0, 0, sin 45°) takes x to y.
    rz = apca.quaternion_matrices(np.array([1.0, 0.0, 0.0, 1.0]))
    np.testing.assert_allclose(rz @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_array_equal(apca.quaternion_matrices(np.zeros(4)), np.eye(3))


@pytest.mark.parametrize("with_affine", [True, False])
def test_numpy_decoder_skins_between_pca_and_affine(with_affine):
    record = _skinned_record(with_affine=with_affine)
    want = _reference(record)
    got = apca.decode_frames(record)
    scale = np.abs(want).max()
    np.testing.assert_allclose(got, want, atol=2e-6 * scale)
    np.testing.assert_array_equal(apca.decode_frames(record, 2, 5), got[2:5])


def test_jax_decoder_matches_and_differentiates_the_skin():
    import jax
    import jax.numpy as jnp

    record = _skinned_record(2)
    with jax.enable_x64(True):
        want = _reference(record)
        got = np.asarray(jax.jit(apca.jax_frames)(record))
        np.testing.assert_allclose(got, want, atol=1e-10)

        leaves, treedef = jax.tree_util.tree_flatten(record)
        at = next(i for i, leaf in enumerate(leaves) if leaf is record.skin.weights)

        def loss(weights):
            r = jax.tree_util.tree_unflatten(treedef, leaves[:at] + [weights] + leaves[at + 1 :])
            return jnp.sum(apca.jax_frames(r) ** 2)

        w = jnp.asarray(record.skin.weights)
        g = jax.grad(loss)(w)
        e = np.zeros(w.shape)
        e[3, 1] = 1e-6
        fd = (loss(w + e) - loss(w - e)) / 2e-6
        np.testing.assert_allclose(g[3, 1], fd, rtol=1e-6)


def test_skinned_record_is_a_pytree_with_static_indices():
    import jax

    record = _skinned_record(3)
    leaves, treedef = jax.tree_util.tree_flatten(record)
    # mean, 3 bases, 3 coeffs, affine, and the skin's weights, rotations, translations.
    assert len(leaves) == 11
    assert all(leaf.dtype.kind == "f" for leaf in leaves)
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    np.testing.assert_array_equal(back.skin.indices, record.skin.indices)
    np.testing.assert_array_equal(apca.decode_frames(back), apca.decode_frames(record))
    other = _skinned_record(4)
    assert jax.tree_util.tree_structure(other) != treedef  # other indices: another compile


def test_skin_rejects_bad_shapes_naming_the_field():
    r = _skinned_record().skin
    with pytest.raises(ValueError, match="translations"):
        apca.Skin(
            indices=r.indices,
            weights=r.weights,
            rotations=r.rotations,
            translations=r.translations[:, :2],
        )
    with pytest.raises(ValueError, match="indices"):
        apca.Skin(
            indices=r.indices + 5,
            weights=r.weights,
            rotations=r.rotations,
            translations=r.translations,
        )


def test_jax_decoder_vmaps_over_skinned_records_with_shared_indices():
    import jax
    import jax.numpy as jnp

    a = _skinned_record(5, f=20)
    leaves, treedef = jax.tree_util.tree_flatten(a)
    rng = np.random.default_rng(6)
    other = jax.tree_util.tree_unflatten(
        treedef, [leaf + 0.01 * rng.normal(size=np.shape(leaf)) for leaf in leaves]
    )
    batch = jax.tree_util.tree_map(lambda x, y: jnp.stack([x, y]), a, other)
    got = jax.jit(jax.vmap(apca.jax_frames))(batch)
    for i, record in enumerate((a, other)):
        want = apca.decode_frames(record)
        np.testing.assert_allclose(got[i], want, atol=2e-5 * np.abs(want).max())

"""The rate-aware refit of the basis rows (`apca._basis_refit`): its residual operator is the
codec's mesh predictor, the refit lowers the predicted-residual energy at a bounded error, and
the search's files with it decode within the target with today's decoder."""

import numpy as np
import pytest

import apca
import jaxsimp
from apca import _basis_refit, _search
from apca._prediction import mesh_levels, spatial_residual, spatial_residuals


def _grid(n):
    """Faces [2(n−1)², 3] of an n × n vertex grid."""
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)])


@pytest.fixture(scope="module")
def rows():
    """Three σ-scaled rows in code units on a 20 × 20 grid: smooth fields of 40–200 steps plus
    vertex noise of 0.3–2 steps (the detail the predictor cannot foresee), and their levels."""
    n = 20
    levels = mesh_levels(_grid(n), n * n)
    rng = np.random.default_rng(3)
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    smooth = np.stack(
        [200 * np.sin(3 * x.ravel()) * y.ravel(), 80 * np.cos(4 * y.ravel()), 40 * x.ravel() ** 2]
    )
    noise = rng.normal(size=smooth.shape) * np.array([2.0, 0.8, 0.3])[:, None]
    return smooth + noise, levels


@pytest.mark.parametrize("w", [0, 1, 2, 3, 4])
def test_residual_operator_is_the_codecs_predictor_on_integers(rows, w):
    t, levels = rows
    q = np.rint(1000.0 * t).astype(np.int64)  # large codes: the rounding is a small part
    exact = np.zeros(q.shape[::-1])
    exact[levels.order] = spatial_residual(q.T, levels, w)
    approx = _basis_refit.prediction_residual(q.T.astype(np.float64), levels, np.full(3, w))
    seeds = levels.order[: levels.bounds[1]]
    rest = np.setdiff1d(np.arange(q.shape[1]), seeds)
    # π1 rounds once (≤ ½), π2 rounds the rounded π1 (≤ 1), the extrapolation floors (≤ ½):
    # at most ½ + (w/4)·(½ + 1) + ½ apart; the residuals themselves are thousands of steps.
    assert np.abs(approx[rest] - exact[rest]).max() <= 0.5 + w / 4 * 1.5 + 0.5
    assert np.abs(exact[rest]).max() > 1000
    np.testing.assert_array_equal(approx[seeds], 0.0)


def test_normal_operator_is_one_plus_the_adjoint_product(rows):
    # float_normal(x, W) = x + Rᵀ W R x: ⟨normal(x) − x, y⟩ = ⟨W R x, R y⟩ for any fields x, y.
    from apca._prediction_kernel import float_normal

    t, levels = rows
    rng = np.random.default_rng(5)
    x, y = rng.normal(size=(2, t.shape[1], 3))
    weight = rng.uniform(0.1, 2.0, size=x.shape)
    w = np.array([0, 2, 4])
    got = float_normal(x, weight, w / 4.0, levels.order, levels.bounds, levels.ptr, levels.index)
    rx = _basis_refit.prediction_residual(x, levels, w)
    ry = _basis_refit.prediction_residual(y, levels, w)
    np.testing.assert_allclose(((got - x) * y).sum(0), (weight * rx * ry).sum(0), rtol=1e-10)


def test_residual_sums_are_those_of_the_codecs_residuals(rows):
    # The compiled Σ |r| per weight that picks the loop's weights (`_search._loop_weights`).
    from apca._prediction_kernel import residual_sums

    t, levels = rows
    q = np.rint(np.vstack([t, 10 * t, -t[:1]])).astype(np.int64)
    got = residual_sums(q, levels.order, levels.bounds, levels.ptr, levels.index, 5)
    want = [np.abs(r).sum(0) for r in spatial_residuals(q.T, levels, range(5))]
    np.testing.assert_array_equal(got, np.stack(want))


@pytest.mark.parametrize("strength", [0.05, 0.15, 0.5])
def test_refit_lowers_the_residual_energy_at_a_bounded_error(rows, strength):
    t, levels = rows
    w = np.array([2, 3, 0])
    b = _basis_refit.refit_rows(t, levels, w, strength=strength)
    r0 = _basis_refit.prediction_residual(t.T, levels, w)
    r = _basis_refit.prediction_residual(b.T, levels, w)
    weight = strength / np.maximum(r0 * r0, _basis_refit.EPSILON)
    moved = ((b - t) ** 2).sum(1)
    # Each row's objective ‖b − t‖² + Σ W r² falls below its value at t (CG from t descends) ...
    assert np.all(moved + (weight * r * r).sum(0) < (weight * r0 * r0).sum(0))
    # ... so the row moves by at most strength per vertex with a residual, in squared steps ...
    n_rest = t.shape[1] - levels.bounds[1]
    assert np.all(moved <= strength * n_rest)
    # ... and the mesh predictor's residual energy drops: a little in squares (large residuals
    # keep their weight-free values), more in the log-rate penalty, and more residuals round to 0.
    assert np.all((r * r).sum(0) < (r0 * r0).sum(0))
    assert np.all((weight * r * r).sum(0) < 0.95 * (weight * r0 * r0).sum(0))
    assert np.all(np.log2(r * r + 0.25).sum(0) < np.log2(r0 * r0 + 0.25).sum(0) - 10)
    assert np.all((np.abs(r) < 0.5).sum(0) > (np.abs(r0) < 0.5).sum(0))


def test_refit_in_chunks_is_the_refit_of_all_rows(rows, monkeypatch):
    t, levels = rows
    w = np.array([1, 0, 4])
    whole = _basis_refit.refit_rows(t, levels, w, strength=0.15)
    monkeypatch.setattr(_basis_refit, "CHUNK", 2)
    np.testing.assert_allclose(_basis_refit.refit_rows(t, levels, w, strength=0.15), whole)


def test_refit_of_strength_zero_is_the_identity(rows):
    t, levels = rows
    np.testing.assert_array_equal(_basis_refit.refit_rows(t, levels, np.zeros(3), strength=0), t)
    with pytest.raises(ValueError, match="strength"):
        _basis_refit.refit_rows(t, levels, np.zeros(3), strength=-1.0)


def test_refit_codes_noisy_rows_in_fewer_bits(rows):
    # The same rows quantised in the prediction loop (dead zone, then RDOQ) with and without
    # the refit: the refit's codec-3 payload is smaller, for less than the strength in squared
    # steps per vertex more error.
    from apca._payloads import context_bases

    t, levels = rows
    w = _search._loop_weights(t, levels)

    def coded(rows_in):
        _, mag = _search._deadzone_levels(rows_in, levels, 0.1, magnitudes=True, w=w)
        q = _search._rdoq_rows(rows_in, mag, levels, lam=_search.RDOQ_LAMBDA, w=w)
        q = q.astype(np.int64)
        payload = context_bases([q], [np.zeros(len(q), np.int64)], [w], t.T, levels)
        return float(((q - t) ** 2).sum()), 8.0 * len(payload)

    (d0, r0), (d1, r1) = coded(t), coded(_basis_refit.refit_rows(t, levels, w, strength=0.15))
    assert r1 < 0.95 * r0
    assert d1 < d0 + 0.15 * t.size


@pytest.fixture(scope="module")
def clip():
    return jaxsimp.procedural_animation(n_frames=40, rings=24, segments=16, shear=0.1)


@pytest.mark.parametrize("target", [0.5, 0.1])
def test_refit_files_decode_within_the_target(clip, target, monkeypatch):
    frames, faces = clip
    assert _search.REFIT > 0  # the default encoder refits
    data = apca.encode(frames, faces=faces, kg=target)
    kg = jaxsimp.kg_error(frames, apca.decode_frames(apca.decode(data)))
    assert 0.97 * target <= kg <= target
    monkeypatch.setattr(_search, "REFIT", 0.0)
    assert apca.encode(frames, faces=faces, kg=target) != data  # the refit moved codes

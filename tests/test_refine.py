"""The encoder's `refine` tool: world-space least squares over track, mean, bases and
coefficients (`jaxsimp.internal.refine_pca`), its use by the rate–distortion search
(`apca.encode(refine=True)`) and the CLI's --refine."""

import dataclasses

import numpy as np
import pytest

import apca
import jaxsimp
from apca._analysis import analyse, kg_quality, normalise
from apca._cli import main
from apca._refine import REFINE_STEPS, refined_analysis
from apca._search import quantise_plan, search
from jaxsimp.internal import refine_pca


@pytest.fixture(scope="module")
def clip():
    return jaxsimp.procedural_animation(n_frames=16, rings=6, segments=6, shear=0.2)


def _start(x, ks, noise, seed=0):
    """A closed-form model of x (PCA of the raw frames, identity track), perturbed."""
    rng = np.random.default_rng(seed)
    f, v, _ = x.shape
    mean = x.mean(0)
    bases, coeffs = [], []
    for a in range(3):
        d = x[:, :, a] - mean[:, a]
        vt = np.linalg.svd(d, full_matrices=False)[2][: ks[a]]
        bases.append(vt + noise * rng.normal(size=vt.shape))
        coeffs.append(d @ vt.T)
    affine = np.broadcast_to(np.eye(4), (f, 4, 4)).copy()
    affine[:, :3, :3] += noise * rng.normal(size=(f, 3, 3))
    return mean, tuple(bases), tuple(coeffs), affine


def _loss(x, mean, bases, coeffs, affine):
    p = np.asarray(jaxsimp.pca_frames(mean, bases, coeffs, affine), np.float64)
    return 0.5 * float(((p - x) ** 2).sum())


def test_refinement_lowers_the_world_space_error(clip):
    x = np.float32(clip[0] - clip[0].mean((0, 1)))
    start = _start(x, (2, 2, 1), noise=0.05)
    out = refine_pca(x, *start, max_steps=REFINE_STEPS)
    begin, end = _loss(x, *start), _loss(x, out.mean, out.bases, out.coeffs, out.affine)
    # The solver's own figures agree with an independent evaluation of the same loss ...
    np.testing.assert_allclose(float(out.loss_start), begin, rtol=1e-4)
    np.testing.assert_allclose(float(out.loss_end), end, rtol=1e-4)
    # ... and a perturbed start is improved by a clear margin, never made worse.
    assert end < 0.8 * begin
    assert out.affine.shape == start[3].shape and np.allclose(out.affine[:, 3], [0, 0, 0, 1])
    assert [b.shape for b in out.bases] == [b.shape for b in start[1]]


def test_refinement_never_raises_the_error(clip):
    # From the closed form itself (the encoder's start), where there is little to gain.
    x = np.float32(clip[0] - clip[0].mean((0, 1)))
    out = refine_pca(x, *_start(x, (2, 2, 1), noise=0.0), max_steps=REFINE_STEPS)
    assert float(out.loss_end) <= float(out.loss_start)


def test_refine_pca_names_a_bad_argument(clip):
    x = np.float32(clip[0])
    start = _start(x, (1, 1, 1), noise=0.0)
    with pytest.raises(ValueError, match="solver"):
        refine_pca(x, *start, solver="adam")
    with pytest.raises(ValueError, match="max_steps"):
        refine_pca(x, *start, max_steps=0)


def test_refined_analysis_lowers_the_float_model_error(clip):
    x = np.asarray(clip[0], np.float64)
    an = analyse(x, clip[1], affine="similarity")
    ks = (2, 2, 1)

    def float_error(a):
        y = normalise(x, a.affine)
        model = np.empty_like(y)
        for i in range(3):
            vt = a.svd[i][1][: ks[i]]
            d = y[:, :, i] - a.mean[:, i]
            model[:, :, i] = a.mean[:, i] + d @ vt.T @ vt
        world = np.einsum("fij,fvj->fvi", a.affine[:, :, :3], model) + a.affine[:, None, :, 3]
        return float(((world - x) ** 2).sum())

    better = refined_analysis(an, x, ks)
    assert better is not None and better.track == "refined"
    assert float_error(better) < float_error(an)
    # Every axis keeps a full set of orthonormal directions for the search to choose from.
    for s, vt in better.svd:
        assert np.all(np.diff(s) <= 0) and len(s) == len(vt)
        np.testing.assert_allclose(vt @ vt.T, np.eye(len(vt)), atol=1e-3)  # Gram-route SVD
    plan, _ = search(better, kg_quality(0.5))
    assert plan.q_affine is not None


def test_pruned_rows_lie_above_the_floor(clip):
    x = np.asarray(clip[0], np.float64)
    an = analyse(x, clip[1], affine="similarity")
    step = float(an.svd[0][0][2]) / 2.0  # rows from the third on are near or below the floor
    plain, _ = quantise_plan(an, step=step)
    pruned, err = quantise_plan(dataclasses.replace(an, prune=2.0), step=step)
    floor = 2.0 * step * np.sqrt((an.n_vertices + an.n_frames) / 12.0)
    counts = [
        (len(a), len(b), int(np.sum(s >= floor)))
        for a, b, (s, _) in zip(plain.q_bases, pruned.q_bases, an.svd)
    ]
    assert all(k <= min(k0, live) for k0, k, live in counts)
    assert sum(k for _, k, _ in counts) < sum(k0 for k0, _, _ in counts)
    assert np.isfinite(err.sse)


def test_encode_with_refine_meets_the_target_and_is_deterministic(clip):
    frames, faces = clip
    first = apca.encode(frames, faces=faces, kg=0.5, refine=True)
    assert apca.encode(frames, faces=faces, kg=0.5, refine=True) == first
    kg = jaxsimp.kg_error(frames, apca.decode_frames(apca.decode(first)))
    assert 0.9 * 0.5 <= kg <= 0.5
    # Candidates are compared by whole-file size: never larger than without the tool.
    assert len(first) <= len(apca.encode(frames, faces=faces, kg=0.5))


def test_encode_refine_needs_a_target_and_a_bool(clip):
    with pytest.raises(ValueError, match="refine"):
        apca.encode(clip[0], bases=(1, 1, 1), refine=True)
    with pytest.raises(TypeError, match="refine"):
        apca.encode(clip[0], kg=0.5, refine="yes")


def test_cli_refine_option(tmp_path, clip, capsys):
    src = tmp_path / "clip.npz"
    np.savez(src, vertices=clip[0], faces=clip[1])
    with pytest.raises(SystemExit):
        main(["encode", "--help"])
    assert "--refine, --no-refine" in capsys.readouterr().out.replace("\n", " ")
    out = tmp_path / "r.apca"
    assert main(["encode", str(src), "-o", str(out), "--kg", "0.5", "--refine"]) == 0
    assert out.read_bytes() == apca.encode(clip[0], faces=clip[1], kg=0.5, refine=True)
    plain = tmp_path / "p.apca"
    assert main(["encode", str(src), "-o", str(plain), "--kg", "0.5", "--no-refine"]) == 0
    assert plain.read_bytes() == apca.encode(clip[0], faces=clip[1], kg=0.5)
    capsys.readouterr()
    bad = tmp_path / "b.apca"
    assert main(["encode", str(src), "-o", str(bad), "--refine", "--stream"]) != 0
    assert "--refine" in capsys.readouterr().err and not bad.exists()

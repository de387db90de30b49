import numpy as np
import pytest

import jaxsimp


def test_kg_matches_hand_computation():
    x = np.zeros((2, 2, 3))
    x[0, 1] = [2.0, 0.0, 0.0]  # frame 0 centroid (1,0,0): deviations ±1 along x
    x[1, 0] = [0.0, 4.0, 0.0]  # frame 1 centroid (0,2,0): deviations ±2 along y
    y = x.copy()
    y[1, 1, 2] += 1.0
    # ‖X − E(X)‖ = sqrt(1 + 1 + 4 + 4) = sqrt(10); ‖X − X̂‖ = 1.
    assert jaxsimp.kg_error(x, y) == pytest.approx(100.0 / np.sqrt(10.0))


def test_vertex_errors_and_bpvf():
    x = np.zeros((1, 2, 3))
    x[0, 1] = [3.0, 4.0, 0.0]  # bbox diagonal 5
    y = x.copy()
    y[0, 0] = [0.0, 0.0, 0.5]
    err = jaxsimp.vertex_errors(x, y)
    assert err["max"] == pytest.approx(10.0)
    assert err["rms"] == pytest.approx(100.0 * np.sqrt(0.125) / 5.0)
    assert jaxsimp.bpvf(12 * 10 * 7, 10, 7) == pytest.approx(96.0)


def test_shape_mismatch_names_both_shapes():
    with pytest.raises(ValueError, match=r"\(1, 2, 3\).*\(1, 3, 3\)"):
        jaxsimp.kg_error(np.zeros((1, 3, 3)), np.zeros((1, 2, 3)))


def test_procedural_animation_shapes_and_motion():
    frames, faces = jaxsimp.procedural_animation(n_frames=10, rings=6, segments=5)
    assert frames.shape == (10, 30, 3) and frames.dtype == np.float32
    assert faces.shape == (2 * 5 * 5, 3) and faces.max() == 29
    assert np.linalg.norm(frames[-1].mean(0) - frames[0].mean(0)) > 1.0


def test_error_sums_over_chunks_equal_the_whole_clip():
    rng = np.random.default_rng(7)
    x = rng.normal(size=(10, 30, 3)) * [1.0, 2.0, 3.0] + 5.0
    y = x + rng.normal(scale=0.01, size=x.shape)
    whole = jaxsimp.animation_errors(x, y)
    sums = jaxsimp.internal.ErrorSums()
    for a, b in ((0, 3), (3, 4), (4, 10)):
        sums.add(x[a:b], y[a:b])
    streamed = sums.errors()
    assert streamed.keys() == whole.keys()
    for key in whole:
        assert streamed[key] == pytest.approx(whole[key], rel=1e-12)
    # By hand: KG = 100 ‖x − y‖ / ‖x − per-frame centroid‖.
    centred = x - x.mean(axis=1, keepdims=True)
    assert whole["kg"] == pytest.approx(100 * np.linalg.norm(x - y) / np.linalg.norm(centred))


def test_error_sums_of_a_static_clip():
    x = np.ones((4, 5, 3))
    assert jaxsimp.kg_error(x, x) == 0.0
    assert jaxsimp.kg_error(x, x + 1e-3) == float("inf")
    assert jaxsimp.vertex_errors(x, x) == {"rms": 0.0, "max": 0.0}

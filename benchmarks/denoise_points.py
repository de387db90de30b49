"""Denoise a noisy point cloud of a sphere with a point-to-plane loss and Adam, all in JAX.

    OPENBLAS_NUM_THREADS=1 python benchmarks/denoise_points.py [--n 2000 --noise 0.02 --steps 100]

Each step is one jitted function of the points: neighbourhoods (`knn_points`, tiled on the
device, so they follow the moving points), PCA normals (`pca_normals`), the loss
mean_i ((p_i − c_i) · n_i)², c_i the centroid of i's neighbours, plus a small pull to the
input (weight --fidelity) that keeps the cloud from shrinking, and an Adam update written
out in a few lines (no optax). Prints the loss and the error against the true surface
(| ‖p‖ − 1 |, RMS and max, in units of the radius) before and after.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
import jaxsimp  # noqa: E402


def fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--noise", type=float, default=0.02, help="σ of the Gaussian noise")
    ap.add_argument("--k", type=int, default=16)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--fidelity", type=float, default=0.02)
    args = ap.parse_args()

    rng = np.random.default_rng(0)
    clean = fibonacci_sphere(args.n)
    noisy = jnp.asarray(clean + args.noise * rng.normal(size=clean.shape), jnp.float32)

    def plane_loss(p):
        nb, _ = jaxsimp.knn_points(p, k=args.k)
        nrm, _ = jaxsimp.pca_normals(p, nb)
        centre = jnp.mean(p[nb], axis=1)
        return jnp.mean(jnp.sum((p - centre) * nrm, -1) ** 2)

    def total(p):
        return plane_loss(p) + args.fidelity * jnp.mean(jnp.sum((p - noisy) ** 2, -1))

    @jax.jit
    def step(state, t):
        p, m, v = state
        g = jax.grad(total)(p)
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g * g
        mh, vh = m / (1 - 0.9**t), v / (1 - 0.999**t)
        return (p - args.lr * mh / (jnp.sqrt(vh) + 1e-8), m, v)

    def surface_error(p):
        r = np.abs(np.linalg.norm(np.asarray(p, np.float64), axis=1) - 1.0)
        return np.sqrt(np.mean(r * r)), r.max()

    loss0 = float(jax.jit(plane_loss)(noisy))
    rms0, max0 = surface_error(noisy)
    state = (noisy, jnp.zeros_like(noisy), jnp.zeros_like(noisy))
    t0 = time.perf_counter()
    state = jax.block_until_ready(step(state, 1.0))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for t in range(2, args.steps + 1):
        state = step(state, float(t))
    jax.block_until_ready(state)
    steady = (time.perf_counter() - t0) / max(args.steps - 1, 1)
    out = state[0]
    loss1 = float(jax.jit(plane_loss)(out))
    rms1, max1 = surface_error(out)
    print(
        f"sphere, {args.n} points, noise σ = {args.noise}, k = {args.k}, {args.steps} Adam steps "
        f"(lr {args.lr}, fidelity {args.fidelity}); first step {compile_s:.1f} s (compile), "
        f"then {1e3 * steady:.0f} ms/step"
    )
    print("|        | point-to-plane loss | surface error RMS | surface error max |")
    print("|--------|---------------------|-------------------|-------------------|")
    print(f"| before | {loss0:19.3e} | {rms0:17.5f} | {max0:17.5f} |")
    print(f"| after  | {loss1:19.3e} | {rms1:17.5f} | {max1:17.5f} |")
    print(f"surface RMS error reduced {rms0 / rms1:.2f}x")


if __name__ == "__main__":
    main()

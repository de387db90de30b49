"""The vertex side of the skinning decomposition: initial bones and sparse convex weights.

Le & Deng 2012, "Smooth Skinning Decomposition with Rigid Bones" (SSDR), ACM TOG 31(6):199,
§4: with the bone transforms fixed, each vertex's weights are a small least-squares problem
under w ≥ 0, Σ w = 1 and at most K non-zeros; Dem Bones (Le & Hodgins, Electronic Arts 2019,
github.com/electronicarts/dem-bones) adds the Laplacian smoothness term used here.

Per vertex, the error of bone b alone over the frames, Σ_t ‖M_tb p̃ − x_t‖² (p̃ = (p, 1), M_tb
the 3×4 transform of bone b at frame t; two GEMMs through Σ_t M_tbᵀ M_tb, enough to rank),
picks the best C bones (and keeps those the vertex already uses) as its candidates. Because
the weights sum to one, the fit ‖Σ_b w_b M_tb p̃ − x_t‖² is wᵀ G' w with
G'_cd = Σ_t e_tc · e_td, e_tc = M_tc p̃ − x_t, formed from the candidates' residuals (expanding it
through Σ_t M_tcᵀ M_td is cheaper but loses the fit to float32 cancellation). The convex QP on
the probability simplex is solved in two stages: projected gradient (`jaxopt`, FISTA with
`projection_simplex`, warm-started from the previous weights) over the C candidates picks the
support, then the exact optimum on the K largest comes from enumerating the faces of the
K-simplex (each face's equality-constrained optimum in closed form; the best feasible one is
the QP's minimum).

Initial bones (SSDR §4.1): k-means on vertex trajectories, then rigid clustering — fit each
cluster's rigid transform per frame, move each vertex to the bone that reproduces it best,
re-seed empty bones at the worst-fitting vertices.
"""

from __future__ import annotations

import functools
import itertools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int


def _jaxopt():
    # jaxopt warns on import that it is no longer developed; it is pinned and works.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import jaxopt
    return jaxopt


def homogeneous(points: Float[Array, "V 3"]) -> Float[Array, "V 4"]:
    return jnp.concatenate([points, jnp.ones_like(points[:, :1])], axis=1)


@jax.jit
def bone_errors(
    transforms: Float[Array, "F B 3 4"], rest: Float[Array, "V 3"], frames: Float[Array, "F V 3"]
) -> Float[Array, "V B"]:
    """Σ_t ‖M_tb p̃ − x_t‖² [V, B] through Σ_t M_tbᵀ M_tb and Σ_t M_tbᵀ x_t (two GEMMs, no
    [F, V, B] residual): float32 cancellation blurs near-ties, enough to label clusters."""
    p = homogeneous(rest)
    q = jnp.einsum("fbij,fbik->bjk", transforms, transforms)  # [B, 4, 4]
    n_frames, n_bones = transforms.shape[:2]
    flat = transforms.transpose(0, 2, 1, 3).reshape(3 * n_frames, 4 * n_bones)
    h = (frames.transpose(1, 0, 2).reshape(-1, 3 * n_frames) @ flat).reshape(-1, n_bones, 4)
    quad = jnp.einsum("vj,bjk,vk->vb", p, q, p)
    return jnp.maximum(
        quad - 2.0 * jnp.einsum("vbj,vj->vb", h, p) + jnp.sum(frames**2, (0, 2))[:, None], 0.0
    )


def _chunk_problems(
    flat: Float[Array, "4 B G"],
    p: Float[Array, "N 4"],
    x: Float[Array, "N G"],
    previous: Float[Array, "N B"],
    errors: Float[Array, "N B"],
    c: int,
) -> tuple[Int[Array, "N C"], Float[Array, "N C C"], Float[Array, " N"]]:
    # Candidates: the bones the vertex already uses, then the best single-bone fits.
    top = jnp.maximum(errors.max(1, keepdims=True), 1e-30)
    _, cand = jax.lax.top_k(-jnp.where(previous > 0, -1.0, errors / top), c)
    # Every bone's prediction as one GEMM, then whole contiguous [3F] rows gathered: cheaper
    # than gathering each vertex's candidate transforms [F, C, 3, 4] and contracting them.
    every = jnp.einsum("nj,jbg->nbg", p, flat)  # [N, B, 3F]
    pred = jnp.take_along_axis(every, cand[:, :, None], 1)  # [N, C, 3F]
    ec = pred - x[:, None, :]
    gram = jnp.einsum("ncg,ndg->ncd", ec, ec)
    return cand, gram, jnp.mean(jnp.sum(pred**2, axis=2), 1)


@functools.partial(jax.jit, static_argnames=("candidates", "chunk"))
def vertex_problems(
    transforms: Float[Array, "F B 3 4"],
    rest: Float[Array, "V 3"],
    frames: Float[Array, "F V 3"],
    previous: Float[Array, "V B"],
    *,
    candidates: int,
    chunk: int | None = None,
) -> tuple[Float[Array, "V B"], Int[Array, "V C"], Float[Array, "V C C"], Float[Array, " V"]]:
    """Per vertex: single-bone errors [V, B] (`bone_errors`), candidate bones [V, C] (those it
    uses, then the best single-bone fits), their Gram matrices
    G'_cd = Σ_t (M_tc p̃ − x_t)·(M_td p̃ − x_t) [V, C, C], formed from the candidates'
    residuals themselves (the expansion through Σ_t M_tcᵀ M_td loses the fit to float32
    cancellation), and Dem Bones' smoothness scale tr(AᵀA)/C [V] of the uncentred design
    matrix A; `chunk` vertices at a time (default: equal chunks whose [chunk, B, 3F]
    predictions stay near 2^20 floats, in cache)."""
    n_vertices = rest.shape[0]
    n_frames, n_bones = transforms.shape[:2]
    c = min(candidates, n_bones)
    errors = bone_errors(transforms, rest, frames)
    if chunk is None:
        fit = min(1024, max(16, 2**20 // (n_bones * 3 * n_frames)))
        chunk = -(-n_vertices // -(-n_vertices // fit))  # equal chunks, little padding
    size = min(chunk, n_vertices)
    pad = -n_vertices % size

    def blocks(a):
        a = jnp.concatenate([a, jnp.zeros((pad,) + a.shape[1:], a.dtype)])
        return a.reshape((-1, size) + a.shape[1:])

    flat = transforms.transpose(3, 1, 0, 2).reshape(4, n_bones, 3 * n_frames)
    x = frames.transpose(1, 0, 2).reshape(n_vertices, 3 * n_frames)
    args = (homogeneous(rest), x, previous, errors)
    out = jax.lax.map(lambda a: _chunk_problems(flat, *a, c), tuple(map(blocks, args)))
    return (errors,) + tuple(o.reshape((-1,) + o.shape[2:])[:n_vertices] for o in out)


def mesh_edges(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Unique undirected edges int32 [E, 2] of a triangle list (host)."""
    faces = np.asarray(faces, np.int64)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    key = np.unique(e[:, 0] * n_vertices + e[:, 1])
    return np.stack([key // n_vertices, key % n_vertices], 1).astype(np.int32)


@functools.partial(jax.jit, static_argnames=("steps",))
def smooth_weights(
    weights: Float[Array, "V B"], edges: Int[Array, "E 2"], step: Float[Array, ""], steps: int = 10
) -> Float[Array, "V B"]:
    """Dem Bones' smoothed target w̃ = (I + step·L)⁻¹ w, L = I − D⁻¹A (Jacobi iterations)."""
    n = weights.shape[0]
    i, j = edges[:, 0], edges[:, 1]
    degree = jax.ops.segment_sum(jnp.ones_like(i, weights.dtype), i, n) + jax.ops.segment_sum(
        jnp.ones_like(j, weights.dtype), j, n
    )
    # An isolated vertex (degree 0) has L = 0 there: its target is its own weights.
    inv = jnp.where(degree > 0, 1.0 / jnp.maximum(degree, 1.0), 0.0)[:, None]
    has = (degree > 0)[:, None]

    def body(_, ws):
        mean = inv * (jax.ops.segment_sum(ws[j], i, n) + jax.ops.segment_sum(ws[i], j, n))
        return jnp.where(has, (weights + step * mean) / (1.0 + step), weights)

    return jax.lax.fori_loop(0, steps, body, weights)


def _faces_of_simplex(k: int) -> np.ndarray:
    """All non-empty subsets of k slots as masks [2^k − 1, k]."""
    masks = [m for r in range(1, k + 1) for m in itertools.combinations(range(k), r)]
    out = np.zeros((len(masks), k), bool)
    for row, m in enumerate(masks):
        out[row, list(m)] = True
    return out


def _spd_solve(a: Float[Array, "... K K"], b: Float[Array, "... K R"]) -> Float[Array, "... K R"]:
    """a⁻¹b for small symmetric positive-definite a: Cholesky unrolled over the K static rows,
    elementwise over the batch (a batch of tiny LAPACK solves costs a call per matrix)."""
    k = a.shape[-1]
    low = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1):
            acc = a[..., i, j] - sum(low[i][m] * low[j][m] for m in range(j))
            if i == j:
                low[i][i] = jnp.sqrt(jnp.maximum(acc, jnp.finfo(a.dtype).tiny))
            else:
                low[i][j] = acc / low[j][j]
    y = [None] * k
    for i in range(k):
        y[i] = (b[..., i, :] - sum(low[i][m][..., None] * y[m] for m in range(i))) / low[i][i][
            ..., None
        ]
    x = [None] * k
    for i in reversed(range(k)):
        x[i] = (y[i] - sum(low[m][i][..., None] * x[m] for m in range(i + 1, k))) / low[i][i][
            ..., None
        ]
    return jnp.stack(x, -2)


def _exact_simplex_qp(
    g: Float[Array, "K K"], lin: Float[Array, " K"], masks: np.ndarray
) -> Float[Array, " K"]:
    """argmin ½wᵀgw − linᵀw over the probability simplex of K variables, exactly."""
    k = g.shape[0]
    scale = jnp.maximum(jnp.trace(g), jnp.finfo(g.dtype).tiny)
    ridge = 1e-6 * scale / k
    eye = jnp.eye(k, dtype=g.dtype)

    # Every face at once (one batched solve, not a scan of 2^K − 1 small ones).
    m = jnp.asarray(masks, g.dtype)  # [M, K]
    gm = (
        g[None] * m[:, :, None] * m[:, None, :]
        + eye[None] * (1.0 - m)[:, None, :]
        + ridge * eye[None] * m[:, None, :]
    )
    a = _spd_solve(gm, jnp.stack([lin[None] * m, m], 2))  # [M, K, 2]
    ga, g1 = a[..., 0], a[..., 1]
    den = jnp.sum(g1 * m, 1)
    mu = (jnp.sum(ga * m, 1) - 1.0) / jnp.where(den > 0, den, 1.0)
    w = (ga - mu[:, None] * g1) * m
    feasible = jnp.all(w >= -1e-6, 1) & jnp.all(jnp.isfinite(w), 1)
    value = 0.5 * jnp.einsum("mi,ij,mj->m", w, g, w) - w @ lin
    value = jnp.where(feasible, value, jnp.inf)
    best = jnp.argmin(value)  # the first of equal minima, as the scan kept
    w = jnp.where(jnp.isfinite(value[best]), w[best], jnp.zeros(k, g.dtype).at[0].set(1.0))
    w = jnp.maximum(w, 0.0)
    return w / jnp.sum(w)


@functools.partial(jax.jit, static_argnames=("influences", "maxiter"))
def solve_weights(
    cand: Int[Array, "V C"],
    gram: Float[Array, "V C C"],
    power: Float[Array, " V"],
    previous: Float[Array, "V B"],
    target: Float[Array, "V B"],
    smoothness: Float[Array, ""],
    *,
    influences: int,
    maxiter: int = 30,
) -> Float[Array, "V B"]:
    """Sparse convex weights [V, B]: min wᵀG'w + λ‖w − w̃‖² s.t. w ≥ 0, Σw = 1, ≤ K non-zeros,
    over each vertex's candidate bones (`vertex_problems`).

    λ = smoothness · tr(AᵀA)/C per vertex (`power`, Dem Bones' scaling, in the normalised
    frame); `target` is w̃ (the smoothed weights, or `previous` when there is no mesh).
    """
    n_vertices, n_bones = previous.shape
    c = cand.shape[1]
    k = min(influences, c)
    g = gram
    lam = smoothness * power
    eye = jnp.eye(c, dtype=g.dtype)
    g = 2.0 * (g + lam[:, None, None] * eye)
    lin = 2.0 * lam[:, None] * jnp.take_along_axis(target, cand, 1)
    w0 = jnp.take_along_axis(previous, cand, 1)
    w0 = jnp.where(jnp.sum(w0, 1, keepdims=True) > 0, w0, 1.0 / c)
    w0 = w0 / jnp.sum(w0, 1, keepdims=True)

    # Step 1/L with L ≥ λ_max(g) (Gershgorin): the QP rescaled so a unit step is safe.
    bound = jnp.maximum(jnp.max(jnp.sum(jnp.abs(g), 2), 1), jnp.finfo(g.dtype).tiny)

    def objective(w, gs, ls):
        return 0.5 * w @ gs @ w - ls @ w

    jaxopt = _jaxopt()
    solver = jaxopt.ProjectedGradient(
        fun=objective,
        projection=jaxopt.projection.projection_simplex,
        stepsize=1.0,
        maxiter=maxiter,
        tol=1e-5,
        acceleration=True,
        implicit_diff=False,
        jit=True,
    )
    dense = jax.vmap(lambda w, gs, ls: solver.run(w, gs=gs, ls=ls).params)(
        w0, g / bound[:, None, None], lin / bound[:, None]
    )
    _, keep = jax.lax.top_k(dense, k)  # [V, K] slots into the candidates
    gk = jnp.take_along_axis(jnp.take_along_axis(g, keep[:, :, None], 1), keep[:, None, :], 2)
    lk = jnp.take_along_axis(lin, keep, 1)
    wk = jax.vmap(functools.partial(_exact_simplex_qp, masks=_faces_of_simplex(k)))(gk, lk)
    bones = jnp.take_along_axis(cand, keep, 1)
    out = jnp.zeros((n_vertices, n_bones), previous.dtype)
    return out.at[jnp.arange(n_vertices)[:, None], bones].add(wk)


@functools.partial(jax.jit, static_argnames=("n_clusters", "iterations"))
def kmeans(
    features: Float[Array, "V D"], key: Array, *, n_clusters: int, iterations: int = 10
) -> Int[Array, " V"]:
    """Labels [V] of Lloyd's k-means with k-means++ seeding (Arthur & Vassilvitskii 2007)."""
    n = features.shape[0]
    first = jax.random.randint(key, (), 0, n)

    def seed(i, state):
        centres, d2, k = state
        k, sub = jax.random.split(k)
        total = jnp.sum(d2)
        p = jnp.where(total > 0, d2 / jnp.where(total > 0, total, 1.0), 1.0 / n)
        pick = jax.random.choice(sub, n, p=p)
        centres = centres.at[i].set(features[pick])
        d2 = jnp.minimum(d2, jnp.sum((features - features[pick]) ** 2, 1))
        return centres, d2, k

    centres = jnp.zeros((n_clusters, features.shape[1]), features.dtype).at[0].set(features[first])
    d2 = jnp.sum((features - features[first]) ** 2, 1)
    centres, _, _ = jax.lax.fori_loop(1, n_clusters, seed, (centres, d2, key))

    def assign(c):
        d = jnp.sum(features**2, 1)[:, None] - 2.0 * features @ c.T + jnp.sum(c**2, 1)[None, :]
        return jnp.argmin(d, 1), jnp.min(d, 1)

    def lloyd(_, c):
        labels, d = assign(c)
        one = jax.nn.one_hot(labels, n_clusters, dtype=features.dtype)
        count = one.sum(0)
        mean = (one.T @ features) / jnp.maximum(count, 1.0)[:, None]
        # An empty cluster restarts at the points farthest from their centres.
        far = jnp.argsort(-d)[:n_clusters]
        order = jnp.cumsum(count == 0) - 1
        return jnp.where((count > 0)[:, None], mean, features[far[order]])

    centres = jax.lax.fori_loop(0, iterations, lloyd, centres)
    return assign(centres)[0]


def reseed_empty(labels: Int[Array, " V"], errors: Float[Array, " V"], n: int) -> Int[Array, " V"]:
    """Give each bone without vertices one of the worst-fitting vertices (distinct ones)."""
    count = jnp.zeros(n, jnp.int32).at[labels].add(1)
    empty = count == 0
    worst = jnp.argsort(-errors)[:n]
    slot = jnp.cumsum(empty) - 1
    target = jnp.where(empty, worst[jnp.clip(slot, 0, n - 1)], -1)
    out = labels.at[jnp.where(empty, target, labels.shape[0])].set(jnp.arange(n), mode="drop")
    return out

"""The chunked encoder: the analysis of ``_analysis`` in sweeps over an input streamed in chunks.

Peak memory is O((k + l)·V + F·l + chunk) instead of the in-memory encoder's few float64 copies
of [F, V, 3]: every stage is a sequential sweep ("pass") over a re-iterable source of chunks,
re-blocked into blocks that start at multiples of ``_analysis.BLOCK`` frames, so the arithmetic, and
the file, do not depend on the chunk sizes.

Passes: (1) count, check, sum (reference shape), bounding box, KG denominator; (2) with the
similarity track, its per-frame fit against the reference (Umeyama 1991) and the mean of the
normalised frames; (3) the per-axis PCA, a randomized subspace iteration (Halko, Martinsson &
Tropp 2011, alg. 4.4) with l = rank + 8 columns, one pass per iteration: W = Y Z and
G = Yᵀ W are accumulated together, and Yᵀ Q = G V_W Σ_W⁻¹ follows from the SVD of W without a
second sweep; when l ≥ min(F, V) one pass is exact (Y Ω spans Y's column space); (4) one pass
per candidate step of ``_search.search`` (coefficient refit and error per block). The searched k
follows from the step; when it uses every computed triplet, ``_search.search_target`` redoes the PCA
with twice the rank.

based on: Halko, Martinsson & Tropp, "Finding structure with randomness: probabilistic
algorithms for constructing approximate matrix decompositions", SIAM Review 53(2), 2011.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np

from ._analysis import (
    BLOCK,
    Analysis,
    Blocks,
    FarVertices,
    canonical_signs,
    check_range,
    fit_similarity,
    frame_spread,
    kg_denominator,
    normalise,
    ref_radius,
    stable_track,
)
from ._prediction import Levels

OVERSAMPLE = 8  # extra columns of the range finder (Halko et al. §4.2: 5–10)
DEFAULT_RANK = 96  # first rank per axis; doubled while the search uses all of it
DEFAULT_POWER_ITERS = 2  # subspace iterations after the first pass (Halko et al. §4.5)

Chunks = Callable[[], Iterable[np.ndarray]]
Progress = Callable[[str, int, int], None]


class Source:
    """Sweeps over `open_chunks()`: checked, counted, re-blocked to ``_analysis.BLOCK`` frames."""

    def __init__(self, open_chunks: Chunks, *, n_frames: int | None, progress: Progress | None):
        if not callable(open_chunks):
            raise TypeError(
                "open_chunks must be a callable returning an iterable of [f, V, 3] chunks, got "
                f"{type(open_chunks).__name__}"
            )
        self._open = open_chunks
        self.n_frames = n_frames
        self.n_vertices: int | None = None
        self.passes = 0
        self._say = progress or (lambda name, done, total: None)

    def sweep(self, name: str) -> Iterator[tuple[int, np.ndarray]]:
        """(first frame, float64 [b, V, 3]) blocks of one pass, every chunk checked."""
        self.passes += 1
        label = f"pass {self.passes}: {name}"
        total = self.n_frames or 0
        self._say(label, 0, total)
        pending, first, seen = [], 0, 0
        for index, chunk in enumerate(self._open()):
            pending.append(self._check(chunk, index, seen))
            seen += len(pending[-1])
            while seen - first >= BLOCK:
                block, pending = _take(pending, BLOCK)
                yield first, block
                first += BLOCK
                self._say(label, first, total)
        if seen == 0:
            again = (
                f" on pass {self.passes} (it must return a fresh iterator on every call)"
                if self.passes > 1
                else ""
            )
            raise ValueError(f"open_chunks() yielded no frames{again}")
        if pending:
            yield first, np.concatenate(pending) if len(pending) > 1 else pending[0]
        if self.n_frames is not None and seen != self.n_frames:
            raise ValueError(
                f"open_chunks() yielded {seen} frames on pass {self.passes}, expected "
                f"{self.n_frames} "
                "(it must return the same frames on every call)"
            )
        self.n_frames = seen
        self._say(label, seen, seen)

    def blocks(self, name: str) -> Blocks:
        return lambda: self.sweep(name)

    def _check(self, chunk, index: int, first: int) -> np.ndarray:
        where = f"chunk {index} (frames from {first})"
        if not isinstance(chunk, np.ndarray):
            raise TypeError(
                f"{where}: expected a NumPy array [f, V, 3], got {type(chunk).__name__}"
            )
        if chunk.ndim != 3 or chunk.shape[2] != 3:
            raise ValueError(f"{where}: expected shape [f, V, 3], got {chunk.shape}")
        if not np.issubdtype(chunk.dtype, np.number):
            raise TypeError(f"{where}: expected numbers, got dtype {chunk.dtype}")
        if chunk.shape[0] == 0:
            raise ValueError(f"{where}: empty chunk (0 frames)")
        if self.n_vertices is None:
            if chunk.shape[1] < 1:
                raise ValueError(
                    f"{where}: frames must hold at least one vertex, got shape {chunk.shape}"
                )
            self.n_vertices = chunk.shape[1]
        elif chunk.shape[1] != self.n_vertices:
            raise ValueError(
                f"{where}: {chunk.shape[1]} vertices, but the first chunk has {self.n_vertices}"
            )
        x, bad = float_frames(chunk)
        if bad is not None:
            raise ValueError(f"{where}: NaN or Inf at frame {first + bad}")
        check_range(x, first)
        return x


def float_frames(x: np.ndarray) -> tuple[np.ndarray, int | None]:
    """x [f, V, 3] as float64, and its first frame holding NaN or Inf (None when all finite)."""
    x = x.astype(np.float64)
    bad = ~np.isfinite(x).all(axis=(1, 2))
    return x, int(np.argmax(bad)) if bad.any() else None


def _take(pending: list[np.ndarray], n: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """The first n frames of the pending chunks, and what is left."""
    out, left, need = [], [], n
    for i, c in enumerate(pending):
        if need == 0:
            left = pending[i:]
            break
        out.append(c[:need])
        if len(c) > need:
            left = [c[need:], *pending[i + 1 :]]
            need = 0
            break
        need -= len(c)
    return (np.concatenate(out) if len(out) > 1 else out[0]), left


class Stats:
    """What the first pass learns: frame count, reference shape, extent, KG's denominator, far
    vertices."""

    def __init__(self, source: Source):
        total, lo, hi, spread = None, None, None, 0.0
        self.far = FarVertices()
        for first, block in source.sweep("mean and extent"):
            self.far.add(first, block)
            total = block.sum(0) if total is None else total + block.sum(0)
            b_lo, b_hi = block.min((0, 1)), block.max((0, 1))
            lo = b_lo if lo is None else np.minimum(lo, b_lo)
            hi = b_hi if hi is None else np.maximum(hi, b_hi)
            spread += frame_spread(block)
        self.n_frames, self.n_vertices = source.n_frames, source.n_vertices
        self.ref = total / self.n_frames
        self.diag = float(np.linalg.norm(hi - lo)) or 1.0
        self.denom = kg_denominator(spread, (self.n_frames, self.n_vertices, 3), self.diag)


def fit_track(
    source: Source, stats: Stats, affine: str | None
) -> tuple[np.ndarray | None, np.ndarray] | None:
    """(track [F, 3, 4] or None, mean [V, 3] of the normalised frames) of ``_analysis.analyse``,
    in one
    sweep with the similarity track (none without); None when the track is unstable."""
    if affine is None:
        return None, stats.ref
    if affine != "similarity":
        raise ValueError(f"streaming supports affine None or 'similarity', got {affine!r}")
    a = np.empty((stats.n_frames, 3, 4))
    total = np.zeros((stats.n_vertices, 3))
    for first, block in source.sweep("similarity track"):
        rows = slice(first, first + len(block))
        a[rows] = fit_similarity(block, stats.ref)
        if stable_track(a[rows]):
            total += normalise(block, a[rows]).sum(0)
    return (a, total / stats.n_frames) if stable_track(a) else None


def analyse(
    source: Source,
    stats: Stats,
    fit: tuple[np.ndarray | None, np.ndarray],
    levels: Levels | None,
    *,
    rank: int | None,
    power_iters: int = DEFAULT_POWER_ITERS,
) -> Analysis:
    """The analysis of ``_analysis.analyse`` in sweeps over the source, under the track `fit` of
    `fit_track`, with `rank` singular triplets per axis (None: DEFAULT_RANK)."""
    f, v = stats.n_frames, stats.n_vertices
    a, mean = fit
    full = min(f, v)
    rank = min(full, DEFAULT_RANK if rank is None else rank)
    cols = min(full, rank + OVERSAMPLE)
    svd = range_svd(
        _centred_planes(source, a, mean),
        f,
        v,
        cols=cols,
        passes=1 if cols >= full else 1 + power_iters,
    )
    svd = tuple((s[:rank], vt[:rank]) for s, vt in svd)
    truncated = tuple(rank < full and len(s) == rank for s, _ in svd)
    return Analysis(
        source.blocks("quantise"),
        f,
        v,
        stats.diag,
        a,
        ref_radius(stats.ref),
        mean,
        svd,
        levels,
        stats.denom,
        None if a is None else "similarity",
        truncated,
    )


def _centred_planes(source: Source, a: np.ndarray | None, mean: np.ndarray):
    """Sweeps of (first frame, per-axis [b, V] planes of the normalised frames minus their mean)."""

    def sweep(name):
        for first, block in source.sweep(name):
            y = block if a is None else normalise(block, a[first : first + len(block)])
            yield first, [y[:, :, i] - mean[:, i] for i in range(3)]

    return sweep


def range_svd(planes, f: int, v: int, *, cols: int, passes: int, seed: int = 0) -> tuple:
    """Per axis (σ [r], Vᵀ [r, V]) of the leading singular triplets of the [F, V] planes that
    `planes(name)` sweeps, by `passes` sweeps of randomized subspace iteration with `cols`
    columns."""
    rng = np.random.default_rng(seed)
    z = [rng.standard_normal((v, cols)) for _ in range(3)]
    out = None
    for p in range(passes):
        w = [np.empty((f, cols)) for _ in range(3)]
        g = [np.zeros((v, cols)) for _ in range(3)]
        for first, axes in planes(f"PCA, sweep {p + 1}/{passes}"):
            for i, y in enumerate(axes):
                wb = y @ z[i]
                w[i][first : first + len(y)] = wb
                g[i] += y.T @ wb
        del z  # V × cols per axis: the peak of this stage is g, the test matrix and Yᵀ Q
        yq = []
        for i in range(3):
            _, sw, vwt = np.linalg.svd(w[i], full_matrices=False)
            keep = sw > max(sw[0] * 1e-13, 1e-300) if sw.size else sw > 0
            yq.append(g[i] @ (vwt[keep].T / sw[keep]))  # Yᵀ Q, Q the orthonormal basis of W
            g[i] = w[i] = None
        if p + 1 < passes:
            z = [np.linalg.qr(m)[0] if m.shape[1] else m for m in yq]  # noqa: F841 (next pass)
            del yq
            continue
        out = []
        for m in yq:
            _, s, vt = np.linalg.svd(m.T, full_matrices=False)  # B = Qᵀ Y = Ũ Σ Vᵀ
            keep = s > max(s[0] * 1e-10, 1e-300) if s.size else s > 0
            out.append((s[keep], canonical_signs(vt[keep])))
    return tuple(out)

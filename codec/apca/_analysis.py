"""The analysis half of the lossy stage: what the rate–distortion search reuses across steps.

Per axis a, Y_a = M_a + Σ_i c_{a,i} B_{a,i} in the frames normalised by a per-frame track A_t
(none, or a similarity fit), with the leading singular triplets of Y_a − M_a; plus the
bounding-box diagonal and KG's denominator, for the search's quality targets. Every use of the
frames after the analysis is a sweep over blocks of frames (`Analysis.blocks`), so the same
search runs over an array in memory and over a stream of chunks (`_streaming`).

based on: Lee, Kao, Tseng, Jong & Lin, "3D Animation Compression Using Affine Transformation
Matrix and Principal Component Analysis", IEICE Trans. Inf. & Syst. E90-D(7), 2007 (per-axis
PCA of affinely normalised frames);
Umeyama, "Least-squares estimation of transformation parameters between two point patterns",
IEEE TPAMI 13(4), 1991 (the similarity track);
Karni & Gotsman, "Compression of soft-body animation sequences", Computers & Graphics 28(1),
2004 (the KG error).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

from ._errors import ApcaError
from ._prediction import Levels, mesh_levels
from ._record import Record

# Frames per block of every sweep over the input: blocks start at multiples of it, so that the
# arithmetic (and so the file) does not depend on how a streamed input is chunked.
BLOCK = 32
# Largest |coordinate| encoded. Decoded frames are float32 (max 3.4e38), and the encoder sums
# squares of coordinates and errors in float64 (max 1.8e308): within ±1e30 neither overflows.
MAX_COORD = 1e30
# Distance from the frame's centre, over the median, beyond which a vertex warns (`FarVertices`).
FAR = 100.0


Blocks = Callable[[], Iterator[tuple[int, np.ndarray]]]


@dataclasses.dataclass(frozen=True, eq=False)
class Analysis:
    """Everything the search reuses across step sizes."""

    blocks: Blocks  # a fresh sweep over the input: (first frame, float64 [b, V, 3]) in frame order
    n_frames: int
    n_vertices: int
    diag: float  # bounding-box diagonal of all frames
    affine: np.ndarray | None  # float64 [F, 3, 4] unquantised
    radius: float
    mean: np.ndarray  # [V, 3]
    svd: tuple  # per axis (s [r], Vt [r, V]): the leading singular triplets of Y_a − M_a
    levels: Levels | None
    denom: float  # ‖X − E(X)‖_F
    track: str | None
    truncated: tuple = (False, False, False)  # per axis: svd holds only the leading triplets
    # Rows of σ < prune · Δ · √((V + F)/12) are left out at coefficient step Δ (`_search`).
    prune: float = 0.0
    skin: SkinTrack | None = None  # format 1.4: the PCA models the rest-space residual


@dataclasses.dataclass(frozen=True, eq=False)
class SkinTrack:
    """A quantised skin and the rest-space residual of the frames under it (`_skin_codec`)."""

    coded: Any  # _skin_codec.CodedSkin: the integer codes the file stores
    skin: Any  # apca.Skin: its dequantised values, as the decoder computes them
    residual: np.ndarray  # float64 [F, V, 3], r_t(v) = M_t(v)⁻¹ X_t(v)
    bits: float  # the SKIN and JOINTS payloads (entropy codec 2) in bits


def analyse_skinned(
    frames: np.ndarray,
    faces: np.ndarray | None,
    skinning,
    *,
    noise: Callable,
    weight_shift: int = 0,
    keys: int = 0,
    influences: int | None = None,
) -> Analysis:
    """PCA of the rest-space residual of the frames under `skinning` (rest [V, 3], indices and
    weights [V, K], rotations [F, B, 3, 3] or quaternions [F, B, 4], translations [F, B, 3])
    quantised first; `noise(denom, diag)` gives the RMS error per coordinate the skin's
    quantisation may add; `weight_shift` moves the weight bits from `quantise_skin`'s rule, `keys`
    and `influences` are its key spacing and influence count."""
    from ._skin_codec import quantise_skin, rest_residual

    x = np.asarray(frames, dtype=np.float64)
    f, v, _ = x.shape
    blocks = array_blocks(x)
    import jaxsimp

    diag = jaxsimp.bbox_diagonal(x) or 1.0
    denom = kg_denominator(sum(frame_spread(b) for _, b in blocks()), x.shape, diag)
    rest = np.asarray(skinning.rest, np.float64)
    coded = quantise_skin(
        skinning,
        n_frames=f,
        error=noise(denom, diag),
        rest=rest,
        weight_shift=weight_shift,
        keys=keys,
        influences=influences,
    )
    skin = coded.skin()
    r = rest_residual(x, skin, rest, BLOCK)
    mean = r.mean(0)
    svd = tuple(leading_svd(r[:, :, i] - mean[:, i]) for i in range(3))
    levels = mesh_levels(faces, v) if faces is not None and len(faces) else None
    bits = 8.0 * sum(len(b) for b in coded.payloads(2).values())
    track = SkinTrack(coded, skin, r, bits)
    return Analysis(
        blocks, f, v, diag, None, ref_radius(rest), mean, svd, levels, denom, "skin", skin=track
    )


def analyse(frames: np.ndarray, faces: np.ndarray | None, *, affine: str | None) -> Analysis | None:
    """PCA of the frames normalised by the track `affine`: None, "similarity" (rotation, uniform
    scale, translation: Umeyama 1991); None when the track has no stable inverse (a flat or
    collapsing shape)."""
    x = np.asarray(frames, dtype=np.float64)
    f, v, _ = x.shape
    ref = x.mean(0)
    if affine not in (None, "similarity"):
        raise ValueError(f"affine must be None or 'similarity', got {affine!r}")
    a = fit_similarity(x, ref) if affine else None
    if affine and not stable_track(a):
        return None
    y = normalise(x, a) if affine else x
    mean = y.mean(0)
    svd = tuple(leading_svd(y[:, :, i] - mean[:, i]) for i in range(3))
    del y
    blocks = array_blocks(x)
    import jaxsimp  # its math, on first use: `import apca` stays light

    diag = jaxsimp.bbox_diagonal(x) or 1.0
    denom = kg_denominator(sum(frame_spread(b) for _, b in blocks()), x.shape, diag)
    levels = mesh_levels(faces, v) if faces is not None and len(faces) else None
    return Analysis(blocks, f, v, diag, a, ref_radius(ref), mean, svd, levels, denom, affine)


def check_range(x: np.ndarray, first: int = 0) -> None:
    """ApcaError naming the first coordinate of the frames x [b, V, 3] (frame `first` on)
    beyond ±MAX_COORD."""
    big = np.abs(x) > MAX_COORD
    if big.any():
        f, v, a = (int(i) for i in np.argwhere(big)[0])
        raise ApcaError(
            f"frames: vertex {v} at frame {first + f} has {'xyz'[a]} = {x[f, v, a]:g}, beyond "
            f"the encoder's range ±{MAX_COORD:g}"
        )


class FarVertices:
    """The vertices over FAR × the median distance from their frame's centre
    (`jaxsimp.internal.far_points`), gathered block by block in a sweep over the frames."""

    def __init__(self) -> None:
        self.count = 0
        self.worst = None  # (ratio, frame, vertex, position [3], median distance of the frame)

    def add(self, first: int, block: np.ndarray) -> None:
        from jaxsimp.internal import far_points

        far = far_points(block, factor=FAR)
        self.count += len(far.ratio)
        if far.ratio.size and (self.worst is None or far.ratio[0] > self.worst[0]):
            f, v = (int(i) for i in far.index[0])
            self.worst = (float(far.ratio[0]), first + f, v, block[f, v].copy(), far.median[f])

    def _where(self) -> str:
        ratio, f, v, p, _ = self.worst
        xyz = ", ".join(f"{float(c):g}" for c in p)
        return (
            f"vertex {v} at frame {f} ({xyz}) lies {ratio:.3g}× the median distance from the "
            "frame's centre"
        )

    def warn(self) -> None:
        """OutlierWarning naming the farthest vertex, if any is over FAR×."""
        if self.worst is None:
            return
        from jaxsimp import OutlierWarning

        more = f" ({self.count - 1} more vertex-frames over {FAR:g}×)" if self.count > 1 else ""
        warnings.warn(
            f"frames: {self._where()}{more}: the error targets and the KG, RMS and max errors "
            "are relative to the extent it sets, so the rest of the shape may be coded far more "
            "coarsely than they suggest",
            OutlierWarning,
            stacklevel=3,
        )

    def check_step(self, step: float) -> None:
        """ApcaError where the mean shape's quantisation step reaches the median distance of the
        farthest vertex's frame: the rest of the shape would decode to a point."""
        if self.worst is not None and step >= self.worst[4]:
            raise ApcaError(
                f"frames: {self._where()}: the mean shape's quantisation step ({step:.3g}) is "
                f"over the rest of the shape's median radius ({self.worst[4]:.3g}), which would "
                "decode to a point; remove that vertex or encode it apart"
            )


def array_blocks(x: np.ndarray) -> Blocks:
    """The sweeps over an in-memory float64 [F, V, 3] array: views, no copies."""
    return lambda: ((s, x[s : s + BLOCK]) for s in range(0, len(x), BLOCK))


def stable_track(a: np.ndarray | None) -> bool:
    return a is not None and bool(np.isfinite(a).all() and np.linalg.cond(a[:, :, :3]).max() < 1e6)


def ref_radius(ref: np.ndarray) -> float:
    """RMS radius of the reference shape [V, 3] about its centroid (1 when it is a point)."""
    return float(np.sqrt(((ref - ref.mean(0)) ** 2).sum(1).mean())) or 1.0


def frame_spread(block: np.ndarray) -> float:
    """Σ ‖x_v − x̄‖² of a block of frames [b, V, 3] about each frame's centroid (KG's
    denominator)."""
    c = block - block.mean(1, keepdims=True)
    return float(np.vdot(c, c))


def kg_denominator(spread: float, shape, diag: float) -> float:
    """‖X − E(X)‖ from the summed spread; a static clip has 0: aim then at 1e-6 of the diagonal
    per vertex instead."""
    f, v, _ = shape
    return max(float(np.sqrt(spread)), 1e-6 * diag * np.sqrt(f * v))


def axis_plane(x, a, inv, i):
    """Axis i of a block of normalised frames, [b, V] (x itself without a track): row i of
    inv = L_t⁻¹ [b, 3, 3] gives y_i = (x − t) · inv_i."""
    if a is None:
        return x[:, :, i].copy()
    return np.einsum("fvj,fj->fv", x - a[:, None, :, 3], inv[:, i, :])


def fit_similarity(x, ref):
    """Per-frame s·R, t minimising ‖X_t − (s R ref + t)‖ (Umeyama 1991), as [F, 3, 4]."""
    c = ref.mean(0)
    r0 = ref - c
    xc = x.mean(1)
    # Σ_v r0_v (x_v − x̄)ᵀ without the centred [F, V, 3] copy.
    u, sv, vt = np.linalg.svd(
        np.einsum("vi,fvj->fji", r0, x) - r0.sum(0)[None, None, :] * xc[:, :, None]
    )
    d = np.ones((len(x), 3))
    d[:, 2] = np.sign(np.linalg.det(u @ vt))
    lin = (
        u
        @ (d[:, :, None] * vt)
        * ((sv * d).sum(1) / max(float((r0**2).sum()), 1e-300))[:, None, None]
    )
    return np.concatenate([lin, (xc - lin @ c)[:, :, None]], 2)


def normalise(x, a):
    """Y_t = (X_t − t_t) L_t⁻ᵀ (row-vector form), one 3×3 inverse per frame; in blocks of frames,
    so that the output is the only [F, V, 3] array made."""
    inv_t = np.linalg.inv(a[:, :, :3]).transpose(0, 2, 1)
    out = np.empty(x.shape)
    for s in range(0, len(x), BLOCK):
        np.matmul(
            x[s : s + BLOCK] - a[s : s + BLOCK, None, :, 3],
            inv_t[s : s + BLOCK],
            out=out[s : s + BLOCK],
        )
    return out


def canonical_signs(vt: np.ndarray) -> np.ndarray:
    """Vᵀ [r, V] with each row's largest-magnitude entry positive (in place): singular vectors
    have no sign of their own, and the file should not depend on which one LAPACK returns."""
    if vt.size:
        peak = np.abs(vt).argmax(1)
        vt *= np.where(vt[np.arange(len(vt)), peak] < 0, -1.0, 1.0)[:, None]
    return vt


def leading_svd(yc):
    """(σ [r], Vᵀ [r, V]) of yc [F, V], singular values below 1e-10 σ_max dropped."""
    f, v = yc.shape
    if f <= v:
        w, u = np.linalg.eigh(yc @ yc.T)
        w, u = w[::-1], u[:, ::-1]
        s = np.sqrt(np.clip(w, 0, None))
        keep = s > max(s[0] * 1e-10, 1e-300) if s.size else s > 0
        u, s = u[:, keep], s[keep]
        vt = u.T @ yc
        vt /= s[:, None]
        return s, canonical_signs(vt)
    else:
        u, s, vt = np.linalg.svd(yc, full_matrices=False)
        keep = s > max(s[0] * 1e-10, 1e-300) if s.size else s > 0
        return s[keep], canonical_signs(vt[keep])


@dataclasses.dataclass(frozen=True)
class Error:
    """Distortion of one quantisation against the input."""

    sse: float  # Σ over frames and vertices of ‖x̂ − x‖²
    max_sq: float  # the largest ‖x̂_v − x_v‖² of any vertex in any frame


def kg_quality(target: float) -> Callable[[Analysis, Error], float]:
    """KG (percent; Karni & Gotsman 2004) over `target`."""
    return lambda an, err: 100.0 * np.sqrt(err.sse) / (an.denom * target)


def max_error_quality(bound: float) -> Callable[[Analysis, Error], float]:
    """Largest vertex error over `bound` times the bounding-box diagonal."""
    return lambda an, err: float(np.sqrt(err.max_sq)) / (bound * an.diag)


def streamed_errors(chunks: Iterable[np.ndarray], record: Record) -> dict[str, float]:
    """The errors of `jaxsimp.animation_errors` (KG, RMS, max, each in percent) of a decoded
    `record` against the original frames, in one sweep over them.

    Args:
        chunks: the original float [f_i, V, 3] frames in frame order, e.g.
            ``apca.iter_animation_chunks("clip.pc2", 64)``; only one chunk is held at a time.
        record: the decoded file (`apca.read` / `apca.decode`) of those frames.

    Returns:
        {"kg": KG (Karni & Gotsman 2004), "rms": RMS vertex error, "max": largest vertex
        error}, the last two as percentages of the bounding-box diagonal of all frames.
    """
    from jaxsimp.internal import ErrorSums

    from ._decode import decode_frames

    sums, start = ErrorSums(), 0
    for block in chunks:
        sums.add(block, decode_frames(record, start, start + len(block)))
        start += len(block)
    return sums.errors()

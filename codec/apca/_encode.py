"""The encoder policies, as entry points. Quality or size targets (`kg`, `bpvf`, `max_error`) go
to the rate–distortion search (`_analysis`, `_search`), in memory or over chunks of frames
(`encode_chunks`, `_streaming`), and make format-1.1/1.2 files; explicit `bases` keep the
fixed-precision policy of format 1.0 below. Either way the policy yields integer codes and
this module frames them (`_container.file_bytes`).

Pipeline of the fixed-precision policy (thesis ch. 5): fit the affine track → normalise the
frames → per-axis PCA → keep the requested bases → quantise closed-loop (each stage sees the
dequantised output of the one before, so quantisation errors are corrected downstream, not
accumulated) → predict on the integers → entropy-code (codec 1). The same input and options
always give the same bytes.

based on: Lee, Kao, Tseng, Jong & Lin, "3D Animation Compression Using Affine Transformation
Matrix and Principal Component Analysis", IEICE Trans. Inf. & Syst. E90-D(7), 2007.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from typing import Any

import msgpack
import numpy as np

from . import _streaming
from ._analysis import FarVertices, analyse, analyse_skinned, array_blocks, check_range
from ._container import (
    ENTROPY_ZSTD_PLANES,
    FACES_CHAIN,
    FACES_REORDERED,
    MAX_FACES,
    MAX_FRAMES,
    MAX_VERTICES,
    Envelope,
    file_bytes,
)
from ._payloads import face_chain
from ._prediction import mesh_levels
from ._quantisation import delta, dequantise, quantise
from ._search import search_target
from ._skin_codec import SKIN_BONES
from ._zstd_planes import encode_ints

DEFAULT_BITS = 12
_MAX_BITS = 20
_LIN_STEP = 2.0**-18  # linear part of A_t (dimensionless), times its power-of-two scale
_TRANS_BITS = 20  # translation step = diagonal · 2^-20
_MEAN_BITS = 16  # mean-shape step = diagonal · 2^-16
_MAX_COND = 1e6  # frames whose linear part is worse conditioned fall back to translation only

Progress = Callable[[str], None]


@dataclasses.dataclass(frozen=True)
class _Fit:
    """The quantised content of one encode, before entropy coding."""

    qmean: np.ndarray
    qbases: list[np.ndarray]
    qcoeffs: list[np.ndarray]
    qaffine: np.ndarray | None
    steps: dict[str, Any]


def encode(
    frames,
    *,
    faces=None,
    fps: float = 24.0,
    bases: tuple[int, int, int] | None = None,
    kg: float | None = None,
    bpvf: float | None = None,
    max_error: float | None = None,
    bits: int = DEFAULT_BITS,
    affine: bool = True,
    metadata: dict[str, Any] | None = None,
    reorder: bool = False,
    refine: bool = False,
    skin: Any = None,
    progress: Progress | None = None,
    note: Callable[[str], None] | None = None,
) -> bytes:
    """Compress an animation into the bytes of a .apca file.

    Args:
        frames: float [F, V, 3] vertex positions, e.g. a float32 array from `apca.read_animation`;
            finite, within ±1e30 (ApcaError beyond). A vertex over 100× the median distance
            from its frame's centre warns (`jaxsimp.OutlierWarning`: the targets are relative
            to the extent it sets), and ApcaError where it leaves the rest of the shape under
            one quantisation step (it would decode to a point).
        faces: optional int [T, 3] triangles (stored losslessly; needed for OBJ and USD meshes).
        fps: playback rate in frames per second, e.g. 24.0 (> 0).
        bases: (k_x, k_y, k_z) PCA bases per axis, each in [0, min(F, V)]; exclusive with `kg`.
        kg: target KG error in percent, e.g. 0.5 (> 0): the rate–distortion encoder (format 1.2)
            writes the smallest file it finds with KG ≤ kg. Default 0.5 when no other target or
            `bases` is given.
        bpvf: size budget in bits per vertex per frame, e.g. 2.0 (> 0): the least-error file
            whose whole size is ≤ bpvf · V · F / 8 bytes (format 1.2).
        max_error: bound on every vertex's error as a fraction of the bounding-box diagonal of
            all frames, e.g. 0.001 (> 0), at the fewest bytes (format 1.2).
        bits: with `bases` (format 1.0 fixed-precision encoder): precision of bases and
            coefficients in bits, 4..20 (default 12).
        affine: remove a per-frame affine motion before the PCA (default True).
        metadata: user metadata stored verbatim (msgpack types: str keys, numbers, str, lists,
            maps).
        reorder: renumber the vertices in the order the connectivity coder's traversal reaches
            them (`apca.traversal_order(faces, V)`: decoded vertex i is input vertex order[i]),
            so the faces cost about a third of the bits; the decoder returns vertices and faces
            in that order and `apca.info` says `reordered`. Needs faces and a quality or size
            target (default False: the input's vertex order is kept).
        refine: the refine tool, chosen by rate–distortion: on the chosen track, after the
            search with the basis rows pruned that cost more than they save (σ under
            2·Δ·√((V + F)/12) at coefficient step Δ, which every quality-target encode now
            tries), the search runs again, with a track, on the model refitted at the cheaper
            plan's basis counts by world-space least squares over track (as a full affine map),
            mean, bases and coefficients (`apca._refine`: optimistix Gauss–Newton; a JAX
            compile per clip shape), and the smallest file is kept. Needs a quality or size
            target. Default False: the refit alone gave −0.01 % on the shared clips
            (benchmarks/results/refine.txt).
        skin: the skinned mode (format 1.4: bones, weights and joint tracks, the PCA coding the
            corrective shapes in rest space); needs a quality or size target. None: the default
            policy (`DEFAULT_SKIN`); False or 0: blend shapes only; an int N >= 1: skinned with
            N bones (`jaxsimp.skin_decompose`, K = 4), forced; "auto": the rate–distortion
            choice between blend shapes and skinning with each of `SKIN_BONES` bones; a skinning
            (an object with rest [V, 3], indices and weights [V, K], rotations [F, B, 3, 3]
            matrices or [F, B, 4] quaternions (w, x, y, z) and translations [F, B, 3], e.g.
            `jaxsimp.Skinning`, whose frame is Σ_k w (R rest + τ)): that skin as one candidate
            beside blend shapes, the smaller file kept; a list of skinnings: each a candidate.
        progress: optional callback that receives the name of each pipeline step.
        note: optional callback that receives a one-line status of each candidate step of the
            rate–distortion search (kg, bpvf, max_error; a dozen to a few dozen, each a sweep
            over the frames), e.g. for a progress display.
    """
    x = _check_frames(frames)
    tri = _check_faces(faces, x.shape[1])
    check_targets(fps=fps, bases=bases, kg=kg, bpvf=bpvf, max_error=max_error)
    _check_reorder(reorder, tri, bases)
    if not isinstance(refine, (bool, np.bool_)):
        raise TypeError(f"refine must be a bool, got {refine!r}")
    if refine and bases is not None:
        raise ValueError(
            "refine=True needs a quality or size target (kg, bpvf, max_error), not bases"
        )
    skin_tracks = _skin_tracks(skin, bases, x.shape)
    far = FarVertices()
    for first, block in array_blocks(x)():
        far.add(first, block)
    far.warn()
    if reorder:
        perm, tri = _reordered(tri, x.shape[1])
        x = x[:, perm]
        skin_tracks = {k: _permuted_skinning(v, perm) for k, v in skin_tracks.items()}
    if not 4 <= bits <= _MAX_BITS:
        raise ValueError(f"bits must be in [4, {_MAX_BITS}], got {bits}")
    meta = _pack_metadata(metadata)
    say = progress or (lambda step: None)
    n_frames, n_vertices, _ = x.shape
    rank = min(n_frames, n_vertices)
    if bases is not None:
        bases = tuple(int(k) for k in bases)
        if len(bases) != 3 or any(not 0 <= k <= rank for k in bases):
            raise ValueError(
                f"bases must be three integers in [0, min(F, V)] = [0, {rank}], got {bases}"
            )
    if bases is None:
        say("rate-distortion search")
        tree = {
            name: getattr(source, "parents", None) is not None
            for name, source in skin_tracks.items()
        }
        labels = {
            _skin_label(name, *params): (name, *params)
            for name in skin_tracks
            for fraction in SKIN_NOISE
            # A hierarchy (1.5) also tries coarser weights: the PCA's mean absorbs part of
            # their error (the biped at KG 0.5 %: 2951 → 2718 B with 2 bits fewer).
            for params in [
                (fraction, shift, 0, 0) for shift in (SKIN_WEIGHT_SHIFTS if tree[name] else (0,))
            ]
        }
        analysed: dict[Any, Any] = {}  # the staged search's best analysis (`_skin_score`)

        def analyse_frames(track, rank):
            if track in labels:
                if rank is None and track in analysed:
                    return analysed.pop(track)
                name, fraction, shift, spacing, cut = labels[track]
                source = skin_tracks[name]
                if isinstance(source, int):
                    say(f"skinning decomposition ({source} bones)")
                    source = skin_tracks[name] = _decompose(x, tri, source)
                say(f"skinned analysis ({track})")
                noise = _skin_noise(kg, max_error, x.shape, fraction)
                k = np.asarray(source.weights).shape[1]
                return analyse_skinned(
                    x,
                    tri,
                    source,
                    noise=noise,
                    weight_shift=shift,
                    keys=spacing,
                    influences=k - cut if cut else None,
                )
            return analyse(x, tri, affine=track)

        if bpvf is None:
            # With a hierarchy (1.6) also keyframed tracks and fewer influences, chosen by a
            # staged search on the estimated bits at the target (`_staged_skin`) whose winner
            # alone goes on to the whole-file comparison.
            for name in [n for n in skin_tracks if tree[n]]:
                scratch: dict[Any, Any] = {}
                best = _staged_skin(
                    name,
                    skin_tracks[name],
                    n_frames,
                    lambda label, params: _skin_score(
                        analyse_frames, labels, scratch, label, params, kg, max_error
                    ),
                )
                keep = _skin_label(name, *best)
                for label in [key for key, value in labels.items() if value[0] == name]:
                    if label != keep:
                        del labels[label]
                if keep in scratch:
                    analysed[keep] = scratch[keep]

        def refined(an, plan):
            from ._refine import refined_analysis  # JAX and optimistix, on first use

            say("refine")
            return refined_analysis(an, x, [len(q) for q in plan.q_bases])

        return _searched_file(
            analyse_frames,
            n_frames,
            tri,
            fps,
            meta,
            kg,
            bpvf,
            max_error,
            affine,
            far,
            note=note,
            n_vertices=n_vertices,
            reorder=reorder,
            refine=refined if refine else None,
            skins=tuple(labels),
            forced=isinstance(skin, (int, np.integer))
            and not isinstance(skin, (bool, np.bool_))
            and skin > 0,
        )
    import jaxsimp  # the fixed-precision policy's affine fit and PCA, on first use

    diag = jaxsimp.bbox_diagonal(x) or 1.0

    say("fit affine track")
    qaffine, track, lin_step, trans_step, affine_mode = (
        _fit_track(x, diag) if affine else (None, None, 0.0, 0.0, "none")
    )
    say("normalise frames")
    y = (
        np.asarray(
            jaxsimp.normalise_frames(x.astype(np.float32), track.astype(np.float32)), np.float64
        )
        if track is not None
        else x
    )
    say("mean shape")
    # The decoder multiplies the mean's error by L_t: size its step for the output, not for Y.
    gain = (
        max(float(np.linalg.norm(track[:, :3, :3], ord=2, axis=(1, 2)).max()), 1.0)
        if track is not None
        else 1.0
    )
    mean_step = _pow2_step(diag / gain, _MEAN_BITS)
    far.check_step(mean_step)
    qmean = quantise(y.mean(axis=0), mean_step, what="mean")
    d = y - dequantise(qmean, mean_step)
    say("per-axis PCA")
    pcas = [
        tuple(np.asarray(v, np.float64) for v in jaxsimp.axis_pca(d[:, :, a].astype(np.float32)))
        for a in range(3)
    ]

    def fit(ks: tuple[int, int, int], nbits: int) -> _Fit:
        qb, qc, bsteps, csteps = [], [], [], []
        for a in range(3):
            q, s, c, cs = _quantise_axis(pcas[a][2][: ks[a]], d[:, :, a], nbits)
            qb.append(q), bsteps.append(s), qc.append(c), csteps.append(cs)
        steps = {
            "mean": mean_step,
            "bases": bsteps,
            "coeffs": csteps,
            "lin": lin_step,
            "trans": trans_step,
        }
        return _Fit(qmean, qb, qc, qaffine, steps)

    result = fit(bases, bits)
    params = {"bits": bits, "affine": affine_mode, "target_kg": None, "reference": "temporal mean"}
    say("entropy coding")
    return _zstd_file(
        result,
        n_frames=n_frames,
        n_vertices=n_vertices,
        faces=tri,
        fps=float(fps),
        meta=meta,
        params=params,
    )


def encode_chunks(
    open_chunks: Callable[[], Iterable[np.ndarray]],
    *,
    n_frames: int | None = None,
    faces=None,
    fps: float = 24.0,
    kg: float | None = None,
    bpvf: float | None = None,
    max_error: float | None = None,
    affine: bool = True,
    metadata: dict[str, Any] | None = None,
    rank: int | None = None,
    power_iters: int = _streaming.DEFAULT_POWER_ITERS,
    reorder: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
) -> bytes:
    """Compress an animation streamed in chunks of frames, for inputs larger than memory.

    The same rate–distortion encoder as `encode` with a quality or size target, in sequential
    passes over the chunks: peak memory O((k + 8)·(V + F) + chunk) for k bases per axis, against
    a few float64 copies of [F, V, 3] in memory (so noise-like content that needs k near
    min(F, V) bases per axis costs O(F·V) here too). The file is an ordinary format-1.2 file and
    does not depend on the chunk sizes; the per-axis PCA is exact when min(F, V) ≤ rank + 8,
    else a randomized subspace iteration (within a fraction of a percent of `encode`'s bytes).

    Args:
        open_chunks: a callable that returns a fresh iterable of float [f_i, V, 3] chunks in
            frame order, the same frames on every call (it is called once per pass), e.g.
            ``lambda: apca.iter_animation_chunks("clip.pc2", 64)``; coordinates and far
            vertices are checked as `encode` checks its frames.
        n_frames: the total frame count when known (checked on every pass; shows progress).
        faces, fps, kg, bpvf, max_error, affine, metadata: as in `encode` (affine True tries the
            similarity track and none, and keeps the smaller file). Default target KG 0.5 %.
        rank: first number of singular triplets per axis, e.g. 96 (>= 1; doubled while the
            search uses all of them); None: 96.
        power_iters: subspace iterations of the randomized PCA after its first pass, 0..10
            (default 2: one extra pass each).
        reorder: as in `encode` (the chunks' vertices are permuted on every pass).
        progress: optional callback (pass name, frames done, total frames or 0 when unknown).

    Each pass is one sweep: 1 for the extent, 1 for the similarity track, 1 + power_iters for
    the PCA (1 when exact), then one per candidate step of the search (about 3–12 per track;
    about 45 with bpvf).
    """
    check_targets(fps=fps, bases=None, kg=kg, bpvf=bpvf, max_error=max_error)
    if n_frames is not None and (
        isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1
    ):
        raise ValueError(f"n_frames must be an integer >= 1 or None, got {n_frames!r}")
    if rank is not None and (
        isinstance(rank, bool) or not isinstance(rank, (int, np.integer)) or rank < 1
    ):
        raise ValueError(f"rank must be an integer >= 1 or None, got {rank!r}")
    if (
        isinstance(power_iters, bool)
        or not isinstance(power_iters, (int, np.integer))
        or not 0 <= power_iters <= 10
    ):
        raise ValueError(f"power_iters must be an integer in [0, 10], got {power_iters!r}")
    meta = _pack_metadata(metadata)
    source = _streaming.Source(
        open_chunks, n_frames=None if n_frames is None else int(n_frames), progress=progress
    )
    stats = _streaming.Stats(source)
    if stats.n_frames > MAX_FRAMES or stats.n_vertices > MAX_VERTICES:
        raise ValueError(
            f"frames shape {(stats.n_frames, stats.n_vertices, 3)} exceeds the limits F <= "
            f"{MAX_FRAMES}, V <= {MAX_VERTICES}"
        )
    tri = _check_faces(faces, stats.n_vertices)
    _check_reorder(reorder, tri, None)
    stats.far.warn()
    if reorder:
        perm, tri = _reordered(tri, stats.n_vertices)
        permuted = _streaming.Source(
            lambda: (np.asarray(c)[:, perm] for c in open_chunks()),
            n_frames=stats.n_frames,
            progress=progress,
        )
        permuted.n_vertices, permuted.passes = source.n_vertices, source.passes
        source = permuted
        stats.ref = stats.ref[perm]  # the other statistics do not depend on the vertex order
    # No triangle, no mesh levels: HEAD.predict 1 needs T > 0 (spec §4).
    levels = mesh_levels(tri, stats.n_vertices) if tri is not None and len(tri) else None

    fits = {}  # per track: a larger rank redoes only the PCA

    def analyse_stream(track, at_least):
        if track not in fits:
            fits[track] = _streaming.fit_track(source, stats, track)
        if fits[track] is None:
            return None
        return _streaming.analyse(
            source, stats, fits[track], levels, rank=at_least or rank, power_iters=power_iters
        )

    return _searched_file(
        analyse_stream,
        stats.n_frames,
        tri,
        fps,
        meta,
        kg,
        bpvf,
        max_error,
        affine,
        stats.far,
        n_vertices=stats.n_vertices,
        reorder=reorder,
    )


def check_targets(*, fps, bases, kg, bpvf, max_error) -> None:
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive finite number, got {fps}")
    given = [
        n
        for n, v in (("bases", bases), ("kg", kg), ("bpvf", bpvf), ("max_error", max_error))
        if v is not None
    ]
    if len(given) > 1:
        raise ValueError(f"give at most one of bases, kg, bpvf, max_error; got {', '.join(given)}")
    for name, value in (("bpvf", bpvf), ("max_error", max_error)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value}")
    if kg is not None and not (np.isfinite(kg) and kg > 0):
        raise ValueError(f"kg must be a positive finite percentage, got {kg}")


def _searched_file(
    analyse_track,
    n_frames,
    tri,
    fps,
    meta,
    kg,
    bpvf,
    max_error,
    affine,
    far: FarVertices,
    *,
    n_vertices: int,
    reorder: bool = False,
    note=None,
    refine=None,
    skins: tuple = (),
    forced: bool = False,
) -> bytes:
    """The rate-distortion search over `analyse_track(track, rank)`, coded as a whole file;
    ApcaError where a far vertex (`far`) left the rest of the shape under one step. note:
    called with a line of text per candidate step (progress); refine: `search_target`'s."""
    envelope = _rd_envelope(tri, n_vertices, reorder, fps, meta, kg, bpvf, max_error)
    coded = search_target(
        analyse_track,
        n_frames,
        kg=None if kg is None else float(kg),
        bpvf=bpvf,
        max_error=max_error,
        affine=affine,
        envelope=envelope,
        note=note,
        refine=refine,
        skins=skins,
        forced=forced,
    )
    far.check_step(coded.plan.steps["mean"])
    return coded.file(envelope)


def _rd_envelope(faces, n_vertices, reorder, fps, meta, kg, bpvf, max_error) -> Envelope:
    """Rate, faces, metadata and the one target given, as a format-1.2/1.3 file stores them."""
    target = None if kg is None else float(kg)
    # Only the target that was given: header bytes count on small clips.
    targets = {
        k: v
        for k, v in (("target_kg", target), ("target_bpvf", bpvf), ("target_max_error", max_error))
        if v is not None
    }
    codec, payload = _faces_payload(faces, n_vertices, reorder)
    return Envelope(
        fps=float(fps),
        n_faces=0 if faces is None else len(faces),
        # Mesh prediction needs the connectivity: FACES is then required.
        faces=payload,
        faces_required=faces is not None,
        faces_codec=codec,
        meta=meta,
        params=targets,
    )


def _faces_payload(faces, n_vertices: int, reorder: bool) -> tuple[int, bytes | None]:
    """(HEAD.faces, FACES payload): with `reorder` the traversal (codec 3); else the smallest of
    the traversal (codec 2), the vertex sweep (codec 4, format 1.5) and the chain differences of
    format 1.1 (a triangle soup), the older codec on a tie."""
    if faces is None:
        return FACES_CHAIN, None
    if not len(faces):
        return FACES_CHAIN, encode_ints(face_chain(faces))
    from ._connectivity import encode_faces, encode_faces_kept  # numba on first use

    if reorder:
        return FACES_REORDERED, encode_faces(faces, n_vertices, implicit=True)
    codec, kept = encode_faces_kept(faces, n_vertices)
    chain = face_chain(faces)
    # zstd at level 19 took 90 ms of horse-gallop's 170 (17k triangles) and lost by 3.5x; its
    # output was never below 0.73x level 1's (the shared clips, grids, tubes, soups), so it is
    # run only where half of level 1's could still win, and on small meshes.
    if len(faces) > CHAIN_TRY and len(encode_ints(chain, level=1)) // 2 > len(kept):
        return codec, kept
    return min([(FACES_CHAIN, encode_ints(chain)), (codec, kept)], key=lambda t: (len(t[1]), t[0]))


CHAIN_TRY = 1024  # most triangles for which the chain differences are always coded in full


# The policy of skin=None: blend shapes. On the shared clips skin="auto" gave 1.27–2.24× smaller
# files at KG 0.5 % (never larger), but its decompositions took 130–175 s and the search 30–80 s
# against 2–6 s for blend shapes (benchmarks/results/rd_skin.txt): too slow for a default.
DEFAULT_SKIN = False
SKIN_INFLUENCES = 4
# The skin's quantisation noise as fractions of the target's RMS error, each a candidate (the
# residual absorbs it: on the procedural character 1.0 gave the smallest files, 0.3 +28 %).
SKIN_NOISE = (1.0, 0.5)
SKIN_WEIGHT_SHIFTS = (0, -1, -2)  # weight bits against quantise_skin's rule, with a hierarchy
# Joint-track key spacings tried with a hierarchy (1.6; 0: the 1.5 layout).
SKIN_KEYS = (0, 2, 3, 4, 6)


SKIN_CUTS = (0, 1, 2)  # influences per vertex left out, with a hierarchy, down to 2


def _skin_label(name: str, fraction: float, shift: int, spacing: int, cut: int) -> str:
    return (
        f"{name}, noise {fraction:g}"
        + (f", weights {shift:+d} bits" if shift else "")
        + (f", keys every {spacing}" if spacing else "")
        + (f", {cut} influences fewer" if cut else "")
    )


def _skin_score(analyse_frames, labels, analysed, label, params, kg, max_error) -> float:
    """The estimated bits of the best plan of one skinned candidate at the quality target
    (inf where none meets it). `analysed` keeps the analysis of the cheapest candidate so far
    alone (for the whole-file search; the others' residuals would pile up in memory), under
    its label, with its cost under None."""
    from ._search import DEFAULT_KG, _pruned, kg_quality, max_error_quality, search

    labels[label] = params
    an = analyse_frames(label, None)
    quality = (
        max_error_quality(max_error)
        if max_error is not None
        else kg_quality(kg if kg is not None else DEFAULT_KG)
    )
    found = search(_pruned(an), quality)
    cost = float("inf") if found is None else float(found[1])
    if cost < analysed.get(None, float("inf")):
        analysed.clear()
        analysed[label], analysed[None] = an, cost
    return cost


def _staged_skin(name, source, n_frames, score) -> tuple:
    """(noise fraction, weight shift, key spacing, influence cut) of a hierarchy's skin by
    coordinate descent on `score(label, (name, …))`: noise × weight shift with the 1.5
    layout, then the key spacing, the influence cut, the weight shift and the noise each in
    turn, the others held (on the biped 15 candidates instead of the product's 90, the same
    winner at KG 0.5 % and 0.1 %)."""
    seen: dict[tuple, float] = {}

    def cost(params):
        if params not in seen:
            seen[params] = score(_skin_label(name, *params), (name, *params))
        return seen[params]

    best = min([(f, s, 0, 0) for f in SKIN_NOISE for s in SKIN_WEIGHT_SHIFTS], key=cost)
    axes = (
        (2, _skin_keys(n_frames)),
        (3, _skin_cuts(source)),
        (1, SKIN_WEIGHT_SHIFTS),
        (0, SKIN_NOISE),
    )
    for axis, values in axes:
        best = min(
            [best[:axis] + (v,) + best[axis + 1 :] for v in values], key=lambda p: (cost(p), p)
        )
    return best


def _skin_cuts(source) -> tuple[int, ...]:
    k = np.asarray(source.weights).shape[1]
    return tuple(c for c in SKIN_CUTS if c == 0 or k - c >= 2)


def _skin_keys(n_frames: int) -> tuple[int, ...]:
    """The key spacings the search tries on F frames (s ≤ F − 1, spec §5.3)."""
    return tuple(s for s in SKIN_KEYS if s <= max(n_frames - 1, 0))


def _skin_tracks(skin, bases, shape) -> dict[str, Any]:
    """The skinned candidates of the search: {track label: bone count or skinning}."""
    if skin is None:
        skin = DEFAULT_SKIN
    if skin is False or (isinstance(skin, (int, np.integer)) and not isinstance(skin, bool)):
        n = int(skin)
        if n < 0:
            raise ValueError(f"skin must be >= 0 bones, got {skin}")
        tracks = {} if n == 0 else {f"skin {n} bones": n}
    elif isinstance(skin, str):
        if skin != "auto":
            raise ValueError(
                f"skin must be None, False, an int, 'auto' or a skinning, got {skin!r}"
            )
        tracks = {f"skin {n} bones": n for n in SKIN_BONES if n < shape[1]}
    elif isinstance(skin, (list, tuple)) and not hasattr(skin, "rest"):  # not a NamedTuple
        tracks = {f"skin {i}": _check_skinning(one, shape) for i, one in enumerate(skin)}
    else:
        tracks = {"skin given": _check_skinning(skin, shape)}
    if tracks and bases is not None:
        raise ValueError(
            "skin needs a quality or size target (kg, bpvf, max_error), not bases: the skinned "
            "mode is format 1.4 (entropy codec 2 or 3); pass skin=False"
        )
    return tracks


def _check_skinning(skin, shape):
    f, v, _ = shape
    missing = [
        n
        for n in ("rest", "indices", "weights", "rotations", "translations")
        if not hasattr(skin, n)
    ]
    if missing:
        raise TypeError(f"skin: a skinning needs {', '.join(missing)}; got {type(skin).__name__}")
    rest, idx, w = np.asarray(skin.rest), np.asarray(skin.indices), np.asarray(skin.weights)
    rot, tr = np.asarray(skin.rotations), np.asarray(skin.translations)
    if rest.shape != (v, 3) or idx.ndim != 2 or idx.shape != w.shape or len(idx) != v:
        raise ValueError(
            f"skin: rest {rest.shape}, indices {idx.shape}, weights {w.shape} must be [V, 3], "
            f"[V, K], [V, K] with V = {v}"
        )
    b = tr.shape[1] if tr.ndim == 3 else 0
    if tr.shape != (f, b, 3) or rot.shape not in ((f, b, 3, 3), (f, b, 4)) or b < 1:
        raise ValueError(
            f"skin: rotations {rot.shape} and translations {tr.shape} must be [F, B, 3, 3] (or "
            f"[F, B, 4]) and [F, B, 3] with F = {f}"
        )
    if idx.size and (idx.min() < 0 or idx.max() >= b):
        raise ValueError(f"skin: indices must lie in [0, {b - 1}]")
    if not all(np.isfinite(a).all() for a in (rest, w, rot, tr)):
        raise ValueError("skin: rest, weights, rotations and translations must be finite")
    parents = getattr(skin, "parents", None)
    if parents is not None:
        par = np.asarray(parents)
        if par.shape != (b,) or not np.issubdtype(par.dtype, np.integer):
            raise ValueError(f"skin.parents must be {b} integers (one per bone), got {par.shape}")
        bad = np.flatnonzero((par < -1) | (par >= np.arange(b)))
        if len(bad):
            raise ValueError(
                f"skin.parents: bone {bad[0]}'s parent {par[bad[0]]} must lie in "
                f"[-1, {bad[0] - 1}] (-1 a root, parents before children)"
            )
    return skin


@dataclasses.dataclass(frozen=True)
class _Skinning:
    rest: np.ndarray
    indices: np.ndarray
    weights: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    parents: np.ndarray | None = None  # a joint hierarchy (1.5), bones are not permuted


def _permuted_skinning(source, perm):
    """The skinning's vertex rows in the new vertex order (a bone count stays as it is)."""
    if isinstance(source, int):
        return source
    return _Skinning(
        np.asarray(source.rest)[perm],
        np.asarray(source.indices)[perm],
        np.asarray(source.weights)[perm],
        np.asarray(source.rotations),
        np.asarray(source.translations),
        getattr(source, "parents", None),
    )


def _decompose(x, tri, n_bones: int):
    import jaxsimp  # the skinning decomposition, on first use

    return jaxsimp.skin_decompose(
        x.astype(np.float32), faces=tri, n_bones=n_bones, influences=SKIN_INFLUENCES
    )


def _skin_noise(kg, max_error, shape, fraction: float):
    """noise(denom, diag): the RMS error per coordinate the skin's quantisation may add, a
    fraction of the target's (bpvf: that of KG 0.5 %)."""
    f, v, _ = shape
    if max_error is not None:
        return lambda denom, diag: fraction * max_error * diag / 3.0
    target = (kg if kg is not None else 0.5) / 100.0
    return lambda denom, diag: fraction * target * denom / np.sqrt(3.0 * f * v)


def _check_reorder(reorder, tri, bases) -> None:
    if not isinstance(reorder, (bool, np.bool_)):
        raise TypeError(f"reorder must be a bool, got {reorder!r}")
    if reorder and (tri is None or not len(tri)):
        raise ValueError("reorder=True needs faces (the traversal order comes from them)")
    if reorder and bases is not None:
        raise ValueError(
            "reorder=True needs a quality or size target (kg, bpvf, max_error), not bases: "
            "format 1.0 has no field for it"
        )


def _reordered(tri: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """(order, faces renumbered): new vertex i is old vertex order[i]."""
    from ._connectivity import traversal_order

    order = traversal_order(tri, n_vertices)
    new = np.empty(n_vertices, np.int64)
    new[order] = np.arange(n_vertices)
    return order, new[tri]


def _check_frames(frames) -> np.ndarray:
    x = np.asarray(frames)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"frames must have shape [F, V, 3], got {x.shape}")
    if x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"frames must hold at least one frame and one vertex, got shape {x.shape}")
    if x.shape[0] > MAX_FRAMES or x.shape[1] > MAX_VERTICES:
        raise ValueError(
            f"frames shape {x.shape} exceeds the limits F <= {MAX_FRAMES}, V <= {MAX_VERTICES}"
        )
    if not np.issubdtype(x.dtype, np.number):
        raise TypeError(f"frames must be numeric, got dtype {x.dtype}")
    x, bad = _streaming.float_frames(x)
    if bad is not None:
        raise ValueError(f"frames contain NaN or Inf (first at frame {bad})")
    check_range(x)
    return x


def _check_faces(faces, n_vertices: int) -> np.ndarray | None:
    if faces is None:
        return None
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must be an integer array of shape [T, 3], got {f.dtype} {f.shape}")
    if f.size and (f.min() < 0 or f.max() >= n_vertices):
        raise ValueError(
            f"face indices must lie in [0, {n_vertices - 1}], got range [{f.min()}, {f.max()}]"
        )
    if len(f) > MAX_FACES:
        raise ValueError(f"at most {MAX_FACES} faces, got {len(f)}")
    return f.astype(np.int64)


def _pack_metadata(metadata) -> bytes | None:
    if metadata is None:
        return None
    if not isinstance(metadata, dict) or not all(isinstance(k, str) for k in metadata):
        raise TypeError("metadata must be a dict with str keys")
    try:
        return msgpack.packb(metadata, use_bin_type=True)
    except (TypeError, ValueError, OverflowError) as err:
        raise TypeError(f"metadata is not msgpack-representable: {err}") from err


def _pow2_step(scale: float, bits: int) -> float:
    """scale · 2^-bits rounded up to a power of two (exact in binary, stable under float32)."""
    return float(2.0 ** np.ceil(np.log2(scale * 2.0**-bits)))


def _fit_track(x: np.ndarray, diag: float):
    """Quantised affine track: (codes [F, 12], dequantised [F, 4, 4], steps, mode)."""
    import jaxsimp  # its least-squares affine fit, on first use

    track = np.asarray(
        jaxsimp.fit_affine(x.astype(np.float32), x.mean(axis=0).astype(np.float32)), np.float64
    )
    lin = track[:, :3, :3]
    mode = "full"
    if not np.isfinite(track).all() or np.linalg.cond(lin).max() > _MAX_COND:
        # A flat or collapsing shape has no stable inverse: keep only the translation.
        mode = "translation"
        lin = np.broadcast_to(np.eye(3), lin.shape)
        track = np.concatenate(
            [np.broadcast_to(np.eye(3), (len(x), 3, 3)), (x.mean(1) - x.mean((0, 1)))[:, :, None]],
            2,
        )
    lin_step = _LIN_STEP * float(2.0 ** np.ceil(np.log2(max(np.abs(lin).max(), 1e-30))))
    trans_step = _pow2_step(diag, _TRANS_BITS)
    q = np.concatenate(
        [
            quantise(lin.reshape(-1, 9), lin_step, what="affine"),
            quantise(track[:, :3, 3], trans_step, what="affine"),
        ],
        1,
    )
    return q, _track_from_codes(q, lin_step, trans_step), lin_step, trans_step, mode


def _track_from_codes(q: np.ndarray, lin_step: float, trans_step: float) -> np.ndarray:
    out = np.zeros((len(q), 4, 4))
    out[:, :3, :3] = dequantise(q[:, :9], lin_step).reshape(-1, 3, 3)
    out[:, :3, 3] = dequantise(q[:, 9:], trans_step)
    out[:, 3, 3] = 1.0
    return out


def _quantise_axis(basis: np.ndarray, d: np.ndarray, bits: int):
    """Quantise one axis' bases, then fit and quantise its coefficients against them (closed
    loop)."""
    if len(basis) == 0:
        return np.zeros((0, d.shape[1]), np.int64), 1.0, np.zeros((len(d), 0), np.int64), 1.0
    bstep = _pow2_step(np.abs(basis).max() or 1.0, bits - 1)
    qb = quantise(basis, bstep, what="bases")
    b = dequantise(qb, bstep)
    # Normal equations: the dequantised bases are near-orthonormal, so b bᵀ is well conditioned.
    coeffs = np.linalg.solve(b @ b.T + 1e-12 * np.eye(len(b)), b @ d.T).T
    cstep = _pow2_step(np.abs(coeffs).max() or 1.0, bits - 1)
    return qb, bstep, quantise(coeffs, cstep, what="coeffs"), cstep


def _zstd_file(
    f: _Fit, *, n_frames: int, n_vertices: int, faces, fps: float, meta, params
) -> bytes:
    """A format-1.0 file (entropy codec 1, spec/apca.md §6.1): a 1.0 decoder reads it."""
    envelope = Envelope(
        fps=fps,
        n_faces=0 if faces is None else len(faces),
        faces=None if faces is None else encode_ints(faces),
        meta=meta,
    )
    streams = {
        "MEAN": encode_ints(delta(f.qmean)),
        "BASES": encode_ints(np.concatenate([b.ravel() for b in f.qbases])),
        "COEFFS": encode_ints(delta(np.concatenate(f.qcoeffs, axis=1))),
    }
    if f.qaffine is not None:
        streams["AFFINE"] = encode_ints(delta(f.qaffine))
    return file_bytes(
        envelope,
        streams=streams,
        n_frames=n_frames,
        n_vertices=n_vertices,
        ks=[len(b) for b in f.qbases],
        affine=f.qaffine is not None,
        entropy=ENTROPY_ZSTD_PLANES,
        steps=f.steps,
        params=params,
    )

"""What the USD and glTF writers share: the record's animation rearranged for playback assets.

Both formats evaluate X_t = A_t Σ_k w (R Y_t + τ) the same way once Y_t's corrective shapes are
blend shapes (morph targets) and the skin is joints with bind transforms: a joint j sits at the
weighted centroid c_j of its vertices in the rest pose (bind transform = translation by c_j, so a
DCC draws its bone among its vertices), and its animated transform W_t = [R_t | R_t c_j + τ_t]
gives the skinning matrix W_t B_j⁻¹ = [R_t | τ_t] of the record (Kavan et al., "Skinning with
dual quaternions", I3D 2007, §2 for the bind-pose convention; UsdSkel and glTF 2.0 §3.7.3 both
compute joint matrices this way). NumPy only: no pxr, no pygltflib.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._decode import decode_frames
from ._record import AXES, Record, continuous_hemisphere, matrix_quaternions, quaternion_matrices

# Frames decoded at once while scanning extents: bounds memory at _CHUNK * V * 3 float32.
_CHUNK = 64


def fold_ranges(
    record: Record,
) -> tuple[np.ndarray, dict[str, tuple[int, np.ndarray]], np.ndarray]:
    """Fold every coefficient's range into the shapes so that each weight lies in [0, 1].

    M' = M + Σ_i cmin_i B_i, B'_i = (cmax_i − cmin_i) B_i, w_{t,i} = (c_{t,i} − cmin_i) / span_i;
    a basis whose coefficient is constant folds into M' whole and emits no shape. Blender clamps
    shape-key values to [0, 1]; the fold is exact, so every format gets it.

    Returns the rest points M' [V, 3]; by shape name (axis order x, y, z, then basis order) the
    axis a and the scaled basis B'_i [V], so that the shape's offsets are e_a B'_i; and the
    weights [F, n_shapes].
    """
    rest = np.array(record.mean, dtype=np.float64)
    shapes: dict[str, tuple[int, np.ndarray]] = {}
    weights = []
    for a, axis in enumerate(AXES):
        coeffs = np.asarray(record.coeffs[a], dtype=np.float64)
        bases = np.asarray(record.bases[a], dtype=np.float64)
        if bases.shape[0] == 0:
            continue
        cmin, cmax = coeffs.min(axis=0), coeffs.max(axis=0)
        rest[:, a] += cmin @ bases
        span = cmax - cmin
        for i in np.flatnonzero(span > 0):
            shapes[f"{axis}{i:03d}"] = (a, span[i] * bases[i])
            weights.append(np.clip((coeffs[:, i] - cmin[i]) / span[i], 0.0, 1.0))
    weights = np.stack(weights, axis=1) if weights else np.zeros((record.n_frames, 0))
    return rest, shapes, weights


@dataclasses.dataclass(frozen=True)
class Joints:
    """A record's skin as animated joints of a flat skeleton (all joints children of one root).

    Attributes:
        centres: float64 [B, 3], joint j's bind position c_j (its bind transform translates by it).
        rotations: float64 [F, B, 4], unit quaternions (w, x, y, z), consecutive frames on the
            same hemisphere (so that slerp between frames takes the short way).
        translations: float64 [F, B, 3], joint j's position at frame t: R_t c_j + τ_t.
        parents: int32 [B], the skin's hierarchy (-1 a root; format 1.5), or None (flat).
    """

    centres: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    parents: np.ndarray | None = None

    def local(self) -> tuple[np.ndarray, np.ndarray]:
        """(rotations [F, B, 4], translations [F, B, 3]) relative to each joint's parent (a
        root's as they are): q_p⁻¹ ⊗ q_j and R_pᵀ (o_j − o_p), the TRS a joint tree animates."""
        if self.parents is None:
            return self.rotations, self.translations
        from ._skin_codec import quaternion_product

        q, o = self.rotations.copy(), self.translations.copy()
        for j, p in enumerate(self.parents):
            if p >= 0:
                inverse = self.rotations[:, p] * np.array([1.0, -1.0, -1.0, -1.0])
                q[:, j] = quaternion_product(inverse, self.rotations[:, j])
                turn = quaternion_matrices(self.rotations[:, p])
                gap = self.translations[:, j] - self.translations[:, p]
                o[:, j] = np.einsum("fji,fj->fi", turn, gap)
        return continuous_hemisphere(q), o

    def names(self) -> list[str]:
        """Joint paths: "joint_000", and under a hierarchy each below its parent's
        ("joint_000/joint_006/joint_008", UsdSkel's topology)."""
        out: list[str] = []
        for j in range(len(self.centres)):
            p = -1 if self.parents is None else int(self.parents[j])
            out.append(f"joint_{j:03d}" if p < 0 else f"{out[p]}/joint_{j:03d}")
        return out


def skin_joints(record: Record) -> Joints:
    """The joints of `record.skin` (which must be set) with their bind positions and tracks."""
    skin = record.skin
    if skin is None:
        raise ValueError("record has no skin")
    n_bones = skin.n_bones
    mass = np.zeros(n_bones)
    moment = np.zeros((n_bones, 3))
    mean = np.asarray(record.mean, np.float64)
    weights = np.asarray(skin.weights, np.float64)
    for k in range(skin.influences):
        np.add.at(mass, skin.indices[:, k], weights[:, k])
        np.add.at(moment, skin.indices[:, k], weights[:, k, None] * mean)
    # A bone no vertex follows still needs a bind pose: the centroid of the whole rest shape.
    centres = np.where(
        mass[:, None] > 0,
        moment / np.where(mass > 0, mass, 1.0)[:, None],
        mean.mean(axis=0) if len(mean) else np.zeros(3),
    )
    if skin.pivots is not None:  # a hierarchy's joints sit at its pivots (format 1.5)
        centres = np.asarray(skin.pivots, np.float64)
    q = np.asarray(skin.rotations, np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    # quaternion_matrices maps q = 0 to the identity; so does (1, 0, 0, 0).
    q = np.where(norm > 0, q / np.where(norm > 0, norm, 1.0), np.array([1.0, 0.0, 0.0, 0.0]))
    q = continuous_hemisphere(q)
    rot = quaternion_matrices(q)
    translations = np.einsum("fbij,bj->fbi", rot, centres) + np.asarray(skin.translations)
    parents = None if skin.parents is None else np.asarray(skin.parents, np.int32)
    return Joints(centres=centres, rotations=q, translations=translations, parents=parents)


@dataclasses.dataclass(frozen=True)
class AffineTRS:
    """A_t = T_t U_t S_t V_tᵀ per frame (the SVD with U, V proper rotations): three nested TRS
    nodes hold any affine map, shear and reflection included, exactly at every frame.

    Attributes:
        translation: float64 [F, 3], T_t.
        outer: float64 [F, 4], U_t as unit quaternions (w, x, y, z).
        scale: float64 [F, 3], the singular values, the last negated where det A_t < 0.
        inner: float64 [F, 4], V_tᵀ as unit quaternions (w, x, y, z).
    """

    translation: np.ndarray
    outer: np.ndarray
    scale: np.ndarray
    inner: np.ndarray


def affine_trs(affine: np.ndarray) -> AffineTRS:
    """Decompose the affine track [F, 4, 4] (column vectors) into `AffineTRS`."""
    linear = np.asarray(affine, np.float64)[:, :3, :3]
    u, s, vt = np.linalg.svd(linear)
    # A reflection moves into the scale: negate U's last column (or Vᵀ's last row) and the last
    # singular value; where both are reflections the two negations cancel in S.
    bad_u, bad_v = np.linalg.det(u) < 0, np.linalg.det(vt) < 0
    u[bad_u, :, 2] *= -1.0
    vt[bad_v, 2, :] *= -1.0
    s[bad_u ^ bad_v, 2] *= -1.0
    return AffineTRS(
        translation=np.asarray(affine, np.float64)[:, :3, 3].copy(),
        outer=continuous_hemisphere(matrix_quaternions(u)),
        scale=s,
        inner=continuous_hemisphere(matrix_quaternions(vt)),
    )


def skinned_chunks(record: Record):
    """Yield skinned frames S_t [n, V, 3] (float32, no affine track), _CHUNK frames at a time."""
    bare = dataclasses.replace(record, affine=np.broadcast_to(np.eye(4), record.affine.shape))
    for t0 in range(0, record.n_frames, _CHUNK):
        yield decode_frames(bare, t0, min(t0 + _CHUNK, record.n_frames))


def skinned_extent(record: Record) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (lo, hi) [3] of the skinned frames S_t over the clip, before the affine track."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for x in skinned_chunks(record):
        lo, hi = np.minimum(lo, x.min(axis=(0, 1))), np.maximum(hi, x.max(axis=(0, 1)))
    return lo, hi

"""The skinned mode of format 1.4 (spec/apca.md §6.7): skeleton, weights and joint tracks.

A skinned file stores linear blend skinning (Magnenat-Thalmann et al. 1988; the record's
equation, `apca.Skin`) besides the per-axis PCA model, which then holds the rest pose and the
corrective shapes in rest space. Two chunks, both ANS block payloads of the file's entropy
codec (§6.3, §6.5):
- SKIN: per influence slot the bone indices, then per slot but the last the weights as integers
  of q bits, each as differences along the vertex index; the last slot's weight is 2^q minus
  the others, so every vertex's weights sum to exactly one after the decoder's division;
- JOINTS: per frame and bone a quaternion (w, x, y, z) and a translation on uniform grids, frame
  0 as is, later frames as residuals of a first- or second-order predictor along time, one
  block per bone and kind (bones move by different amounts).

Format 1.5 adds a joint hierarchy (HEAD.skin.tree): JOINTS then opens with a parent per bone
and holds each bone's motion relative to its parent, its rotation as modified Rodrigues
parameters (3 values, a rational map to the unit quaternion: no transcendental function, so
every decoder composes the same binary64 tree) and its pivot's displacement from where the
parent carries it. A skeleton animated by joint rotations then has near-constant local tracks
(bone offsets cost nothing after frame 0). The encoder quantises root to leaf in closed loop:
each bone's local target is taken against its parent's *decoded* world transform, so the error
does not accumulate down chains.

Format 1.6 adds keyframed local tracks (HEAD.skin.keys = s): JOINTS holds the hierarchy's codes
at key frames every s frames only, and the decoder interpolates them to every frame by uniform
Catmull-Rom (binary64, +, −, ×, / only, the keys extended linearly at the ends) before the
composition; a walk's joints swing smoothly, so keys every 2–6 frames cost a fraction of the
per-frame codes, and the residual blend shapes absorb what the interpolation misses. The
encoder fits the keys in least squares to each bone's local target inside the same closed loop.

The encoder quantises the skin first (`quantise_skin`: weights by largest remainders, the
quaternions' signs made continuous in time) and computes the residual in rest space with the
quantised skin (`rest_residual`), so the PCA codes what the skin misses, its own quantisation
error included.

based on: Le & Deng, "Smooth Skinning Decomposition with Rigid Bones", ACM TOG 31(6), 2012 (a
vertex cache as bones, weights and per-frame transforms); Magnenat-Thalmann, Laperrière &
Thalmann, "Joint-dependent local deformations for hand animation and object grasping",
Graphics Interface 1988 (linear blend skinning); Schaub & Junkins, "Stereographic orientation
parameters for attitude dynamics", J. Astronautical Sciences 44(1), 1996 (modified Rodrigues
parameters); Catmull & Rom, "A class of local interpolating splines", Computer Aided
Geometric Design, 1974 (the key interpolation).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ._errors import ApcaFormatError
from ._rans import decode_blocks, encode_blocks
from ._record import Skin, continuous_hemisphere, matrix_quaternions, quaternion_matrices

MAX_BONES = 1 << 16
MAX_INFLUENCES = 16
MAX_WEIGHT_BITS = 24
ORDERS = (1, 2)  # JOINTS time predictors: previous frame, linear extrapolation
KEY_ORDERS = (1, 2, 3)  # with keys (1.6) also quadratic extrapolation along the keys
SKIN_BONES = (8, 16, 24, 32)  # the bone counts the encoder's skin="auto" tries


@dataclasses.dataclass(frozen=True, eq=False)
class CodedSkin:
    """The integer codes and steps of a skin (what SKIN, JOINTS and HEAD.skin store)."""

    indices: np.ndarray  # int64 [V, K], bones in [0, B)
    weights: np.ndarray  # int64 [V, K], >= 0, rows summing to 2^bits
    rotations: np.ndarray  # int64 [F, B, 4] quaternion codes
    translations: np.ndarray  # int64 [F, B, 3] codes of each pivot's displacement τ'
    pivots: np.ndarray  # int64 [B, 3] codes of the bones' pivots c
    bits: int  # HEAD.skin.q
    rot_step: float  # HEAD.skin.rot
    trans_step: float  # HEAD.skin.trans
    order: int = 1  # HEAD.skin.order
    # HEAD.skin.tree (1.5): parent per bone (−1 root, parents first); rotations then hold the
    # local modified Rodrigues codes [F, B, 3], translations the local displacements.
    parents: np.ndarray | None = None
    # HEAD.skin.tree = 2 (1.5): per bone the modified Rodrigues codes [B, 3] of its hinge frame
    # H_b; its rotation codes are then local turns in that frame (a hinge varies in one).
    hinges: np.ndarray | None = None
    # HEAD.skin.keys (1.6, with a hierarchy; 0: absent): the key spacing s ≥ 1; rotations and
    # translations then hold the codes of the key frames `key_frames(F, s)` only, and JOINTS
    # their residuals one block per component.
    keys: int = 0
    frames: int = 0  # F (with keys the key codes alone do not give it)

    @property
    def n_bones(self) -> int:
        return int(self.rotations.shape[1])

    def head(self) -> dict[str, Any]:
        """HEAD.skin (key order fixed: part of the bytes)."""
        return {
            "B": self.n_bones,
            "K": int(self.indices.shape[1]),
            "q": int(self.bits),
            "rot": float(self.rot_step),
            "trans": float(self.trans_step),
            "order": int(self.order),
            **({} if self.parents is None else {"tree": 1 if self.hinges is None else 2}),
            **({"keys": int(self.keys)} if self.keys else {}),
        }

    def skin(self) -> Skin:
        """The dequantised skin, exactly as a decoder computes it (spec §5.2, §5.3)."""
        if self.parents is not None:
            return tree_from_codes(
                self.indices,
                self.weights,
                self.rotations,
                self.translations,
                self.pivots,
                self.parents,
                self.head(),
                self.hinges,
                n_frames=self.n_frames,
            )
        return skin_from_codes(
            self.indices, self.weights, self.rotations, self.translations, self.pivots, self.head()
        )

    def payloads(self, entropy: int) -> dict[str, bytes]:
        skew = entropy == 3
        return {
            "SKIN": encode_blocks(skin_blocks(self.indices, self.weights), skew=skew),
            "JOINTS": encode_blocks(
                joint_blocks(
                    self.pivots,
                    self.rotations,
                    self.translations,
                    self.order,
                    self.parents,
                    self.hinges,
                    split=bool(self.keys),
                ),
                skew=skew,
            ),
        }

    @property
    def n_frames(self) -> int:
        """F: the frames the key codes are interpolated over."""
        return self.frames if self.keys else int(self.rotations.shape[0])

    def with_order(self, order: int) -> CodedSkin:
        return dataclasses.replace(self, order=order)


def skin_from_codes(indices, weights, rotations, displacements, pivots, head) -> Skin:
    """spec §5.2, in binary64 and this order: w = code · 2^−q, Q = code · rot, c = code · trans,
    τ' = code · trans, R = R(Q) (`quaternion_matrices`), then
    τ_i = (τ'_i + c_i) − ((R_i0 c_0 + R_i1 c_1) + R_i2 c_2): bone b moves its pivot c by τ' and
    turns about it."""
    step = float(head["trans"])
    q = np.asarray(rotations, np.float64) * float(head["rot"])
    c = np.asarray(pivots, np.float64) * step
    r = quaternion_matrices(q)
    # Elementwise, left to right (a matrix product may fuse or reorder the sums).
    rc = r[..., 0] * c[None, :, None, 0] + r[..., 1] * c[None, :, None, 1]
    rc += r[..., 2] * c[None, :, None, 2]
    tau = (np.asarray(displacements, np.float64) * step + c[None]) - rc
    return Skin(
        indices=np.asarray(indices, np.int32),
        weights=np.asarray(weights, np.float64) * 2.0 ** -int(head["q"]),
        rotations=q,
        translations=tau,
    )


def quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ⊗ b [..., 4] (Hamilton, (w, x, y, z)), in spec §5.3's operation order."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, np.float64), -1, 0)
    return np.stack(
        [
            ((aw * bw - ax * bx) - ay * by) - az * bz,
            ((aw * bx + ax * bw) + ay * bz) - az * by,
            ((aw * by - ax * bz) + ay * bw) + az * bx,
            ((aw * bz + ax * by) - ay * bx) + az * bw,
        ],
        -1,
    )


def mrp_quaternions(p: np.ndarray) -> np.ndarray:
    """Unit quaternions [..., 4] of modified Rodrigues parameters p [..., 3] (spec §5.3):
    n = (p_x² + p_y²) + p_z², e = 1 + n, q = ((1 − n)/e, 2p_x/e, 2p_y/e, 2p_z/e)."""
    p = np.asarray(p, np.float64)
    n = (p[..., 0] * p[..., 0] + p[..., 1] * p[..., 1]) + p[..., 2] * p[..., 2]
    e = 1.0 + n
    return np.concatenate([((1.0 - n) / e)[..., None], (2.0 * p) / e[..., None]], -1)


def _turn(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """r v for matrices [..., 3, 3] and vectors [..., 3], each row left to right."""
    return (r[..., 0] * v[..., None, 0] + r[..., 1] * v[..., None, 1]) + r[..., 2] * v[..., None, 2]


def tree_world(parents, local, displacement, pivots):
    """World quaternions [F, B, 4] and pivot positions [F, B, 3] of a hierarchy's local tracks
    (binary64, spec §5.3): root to leaf, Q_b = Q_parent ⊗ q(local_b) (a root: q(local_b)) and
    p_b = p_parent + R(Q_parent) ((c_b − c_parent) + displacement_b) (a root: c_b + its
    displacement), bone by bone in index order (parents come first)."""
    lq = mrp_quaternions(local)
    c = np.asarray(pivots, np.float64)
    d = np.asarray(displacement, np.float64)
    world, where = np.empty(lq.shape), np.empty(d.shape)
    for b, parent in enumerate(np.asarray(parents, np.int64)):
        if parent < 0:
            world[:, b], where[:, b] = lq[:, b], c[b] + d[:, b]
            continue
        world[:, b] = quaternion_product(world[:, parent], lq[:, b])
        offset = (c[b] - c[parent]) + d[:, b]
        where[:, b] = where[:, parent] + _turn(quaternion_matrices(world[:, parent]), offset)
    return world, where


def hinge_turns(hinges: np.ndarray, rot: float) -> np.ndarray:
    """The hinge frames' matrices [B, 3, 3] (spec §5.3): R(l(h · rot)) of §5.2."""
    return quaternion_matrices(mrp_quaternions(np.asarray(hinges, np.float64) * rot))


def key_frames(n_frames: int, spacing: int) -> np.ndarray:
    """The key frames int64 [n] of spacing s over F frames (spec §5.4): 0, s, 2s, … below
    F − 1, then F − 1 (F = 1: frame 0 alone)."""
    if n_frames <= 1:
        return np.zeros(min(n_frames, 1), np.int64)
    inner = np.arange(0, n_frames - 1, spacing, dtype=np.int64)
    return np.append(inner, n_frames - 1)


def _key_stencils(n_frames: int, spacing: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame the four keys (int64 [F, 4], into the keys extended by one at each end) and
    weights (float64 [F, 4]) of its uniform Catmull-Rom interpolation (spec §5.4): between keys
    j and j + 1 (frames k_j and k_{j+1}, L = k_{j+1} − k_j apart) frame k_j + i has u = i / L,
    u2 = u · u, u3 = u2 · u and weights a0 = ((2 u2 − u) − u3) · 0.5,
    a1 = ((3 u3 − 5 u2) + 2) · 0.5, a2 = ((4 u2 + u) − 3 u3) · 0.5, a3 = (u3 − u2) · 0.5 of
    keys j − 1, j, j + 1, j + 2."""
    keys = key_frames(n_frames, spacing)
    n = len(keys)
    t = np.arange(n_frames)
    j = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, max(n - 2, 0))
    length = (keys[np.minimum(j + 1, n - 1)] - keys[j]).astype(np.float64)
    u = (t - keys[j]) / np.where(length > 0, length, 1.0)
    u2 = u * u
    u3 = u2 * u
    weights = np.stack(
        [
            ((2.0 * u2 - u) - u3) * 0.5,
            ((3.0 * u3 - 5.0 * u2) + 2.0) * 0.5,
            ((4.0 * u2 + u) - 3.0 * u3) * 0.5,
            (u3 - u2) * 0.5,
        ],
        -1,
    )
    return j[:, None] + np.arange(4), weights


def interpolate_keys(codes: np.ndarray, n_frames: int, spacing: int) -> np.ndarray:
    """Per-frame values float64 [F, ...] of key codes [n, ...] (spec §5.4): at a key frame its
    code, between keys ((a0 x_{j−1} + a1 x_j) + a2 x_{j+1}) + a3 x_{j+2} of `_key_stencils`,
    the keys extended linearly at the ends (x_{−1} = 2 x_0 − x_1, x_n = 2 x_{n−1} − x_{n−2}:
    a clamped end bends the track towards a standstill it does not have)."""
    c = np.asarray(codes, np.float64)
    if spacing == 1 or len(c) < 2:
        return c
    ext = np.concatenate([(2.0 * c[0] - c[1])[None], c, (2.0 * c[-1] - c[-2])[None]])
    which, a = _key_stencils(n_frames, spacing)
    shape = (n_frames,) + (1,) * (c.ndim - 1)
    out = a[:, 0].reshape(shape) * ext[which[:, 0]] + a[:, 1].reshape(shape) * ext[which[:, 1]]
    out = out + a[:, 2].reshape(shape) * ext[which[:, 2]]
    out = out + a[:, 3].reshape(shape) * ext[which[:, 3]]
    out[key_frames(n_frames, spacing)] = c
    return out


def key_matrix(n_frames: int, spacing: int) -> np.ndarray:
    """A float64 [F, n]: interpolate_keys(k) = A k (the encoder's least-squares fit of keys)."""
    n = len(key_frames(n_frames, spacing))
    return interpolate_keys(np.eye(n), n_frames, spacing)


def tree_from_codes(
    indices, weights, local, displacements, pivots, parents, head, hinges=None, *, n_frames=None
) -> Skin:
    """spec §5.3: the Skin of a hierarchy's codes. With keys (s = HEAD.skin.keys > 1) the codes
    are first interpolated to every frame (`interpolate_keys`); then P = code · rot,
    c = code · trans, D = code · trans, with hinge frames (tree 2) P ← A_b P (A_b =
    `hinge_turns`, each row left to right), then `tree_world`, and τ_b = p_b − R(Q_b) c_b (each
    row left to right)."""
    step = float(head["trans"])
    spacing = max(int(head.get("keys", 1)), 1)
    f = len(local) if n_frames is None else n_frames
    c = np.asarray(pivots, np.float64) * step
    turns = interpolate_keys(local, f, spacing) * float(head["rot"])
    if hinges is not None:
        turns = _turn(hinge_turns(hinges, float(head["rot"]))[None], turns)
    shift = interpolate_keys(displacements, f, spacing) * step
    world, where = tree_world(parents, turns, shift, c)
    tau = where - _turn(quaternion_matrices(world), np.broadcast_to(c, where.shape))
    return Skin(
        indices=np.asarray(indices, np.int32),
        weights=np.asarray(weights, np.float64) * 2.0 ** -int(head["q"]),
        rotations=world,
        translations=tau,
        parents=np.asarray(parents, np.int32),
        pivots=c,
    )


def _vertex_delta(a: np.ndarray) -> np.ndarray:
    return np.diff(a, axis=0, prepend=np.zeros_like(a[:1])) if len(a) else a


def skin_blocks(indices: np.ndarray, weights: np.ndarray) -> list[np.ndarray]:
    """SKIN's blocks (spec §6.7): K index blocks, then K − 1 weight blocks, each V differences
    along the vertex index (vertex −1 counts as 0)."""
    k = indices.shape[1]
    di, dw = _vertex_delta(indices), _vertex_delta(weights)
    return [di[:, s] for s in range(k)] + [dw[:, s] for s in range(k - 1)]


def _prediction(q: np.ndarray, t: int, order: int) -> np.ndarray:
    """The time predictor of q_t from the codes before (spec §6.7), of order m = min(order, t):
    q_{t−1}; 2 q_{t−1} − q_{t−2}; 3 (q_{t−1} − q_{t−2}) + q_{t−3} (order 3: 1.6, with keys)."""
    m = min(order, t)
    if m == 3:
        return 3 * (q[t - 1] - q[t - 2]) + q[t - 3]
    return 2 * q[t - 1] - q[t - 2] if m == 2 else q[t - 1]


def _time_residual(q: np.ndarray, order: int) -> np.ndarray:
    """Residuals along axis 0 from t = 1: q_t − `_prediction`."""
    if order == 3:
        return (
            np.stack([q[t] - _prediction(q, t, 3) for t in range(1, len(q))]).reshape(
                (len(q) - 1,) + q.shape[1:]
            )
            if len(q) > 1
            else q[:0]
        )
    r = q[1:] - q[:-1]
    if order == 2 and len(q) > 2:
        r[1:] -= q[1:-1] - q[:-2]
    return r


def _time_reconstruct(first: np.ndarray, r: np.ndarray, order: int) -> np.ndarray:
    if order == 3:
        q = np.empty((len(r) + 1,) + first.shape, np.int64)
        q[0] = first
        for t in range(1, len(q)):
            q[t] = _prediction(q, t, 3) + r[t - 1]
        return q
    d = np.cumsum(r, axis=0) if order == 2 else r  # d_t = q_t − q_{t−1}
    return np.concatenate([first[None], first[None] + np.cumsum(d, axis=0)])


def joint_blocks(
    pivots: np.ndarray,
    qrot: np.ndarray,
    qtrans: np.ndarray,
    order: int,
    parents: np.ndarray | None = None,
    hinges: np.ndarray | None = None,
    *,
    split: bool = False,
) -> list[np.ndarray]:
    """JOINTS' blocks (spec §6.7): the pivots (3B), frame 0's rotations (4B) and displacements
    (3B), then per bone its rotation residuals (4(F − 1), frame by frame), then per bone its
    displacement residuals (3(F − 1)). With a hierarchy (1.5): parent + 1 per bone (B), the
    pivots (3B), frame 0's local rotations (3B) and displacements (3B), then all rotation
    residuals (3B(F − 1)) and all displacement residuals (3B(F − 1)), frame-major: local tracks
    move alike across bones (one code table each measures smaller than one per bone). With
    hinge frames (tree 2) their codes (3B) follow the pivots. With keys (1.6, `split`) the
    tracks hold key frames only, and the residuals are six blocks, one per kind and component
    (B(n − 1) each, key-major): a hinge's turn varies in its first component alone, and one
    table for all three spends bits on telling them apart; the parents are stored as
    (b − 1) − parent (0 along a chain), each pivot as its difference from its parent's, and
    the hinge frames as their y and z codes alone (2B: x is 0, `hinge_frame`)."""
    rr, rt = _time_residual(qrot, order), _time_residual(qtrans, order)
    if parents is not None:
        par = np.asarray(parents, np.int64)
        if split:
            b = len(par)
            offsets = np.asarray(pivots, np.int64) - np.where(
                (par >= 0)[:, None], np.asarray(pivots, np.int64)[np.maximum(par, 0)], 0
            )
            frames = [] if hinges is None else [np.asarray(hinges, np.int64)[:, 1:]]
            head = [np.arange(b) - 1 - par, offsets, *frames, qrot[0], qtrans[0]]
            return head + [rr[..., i] for i in range(3)] + [rt[..., i] for i in range(3)]
        frames = [] if hinges is None else [np.asarray(hinges, np.int64)]
        return [par + 1, pivots, *frames, qrot[0], qtrans[0], rr, rt]
    b = qrot.shape[1]
    return (
        [pivots, qrot[0], qtrans[0]] + [rr[:, j] for j in range(b)] + [rt[:, j] for j in range(b)]
    )


def unpack_skin(
    payloads: dict[str, tuple[bytes, int]], head: dict[str, Any], *, n_frames: int, skew: bool
) -> Skin:
    """The Skin of SKIN and JOINTS (spec §6.7), every code checked (§9.3)."""
    skin, n_vertices = head["skin"], head["V"]
    b, k, q, order = skin["B"], skin["K"], skin["q"], skin["order"]
    payload, at = payloads["SKIN"]
    blocks = decode_blocks(payload, [n_vertices] * (2 * k - 1), what="SKIN", offset=at, skew=skew)
    indices = np.cumsum(np.stack(blocks[:k], 1), axis=0)
    if indices.min() < 0 or indices.max() >= b:
        raise ApcaFormatError(
            f"SKIN: bone indices must lie in [0, {b - 1}], got [{indices.min()}, {indices.max()}]",
            offset=at,
        )
    weights = np.empty((n_vertices, k), np.int64)
    if k > 1:
        weights[:, :-1] = np.cumsum(np.stack(blocks[k:], 1), axis=0)
    weights[:, -1] = (1 << q) - weights[:, :-1].sum(1)
    if weights.min() < 0:
        v = int(np.argwhere(weights < 0)[0, 0])
        raise ApcaFormatError(
            f"SKIN: vertex {v}'s weight codes {weights[v].tolist()} must be >= 0 (the last is "
            f"2^{q} minus the others)",
            offset=at,
        )
    payload, at = payloads["JOINTS"]
    spacing = skin.get("keys", 1)
    f1 = len(key_frames(n_frames, spacing)) - 1
    split = "keys" in skin
    tree = skin.get("tree", 0)
    if tree:
        residuals = [b * f1] * 6 if split else [3 * b * f1] * 2
        jb = decode_blocks(
            payload,
            [b, 3 * b] + [(2 if split else 3) * b] * (tree == 2) + [3 * b, 3 * b] + residuals,
            what="JOINTS",
            offset=at,
            skew=skew,
        )
        hinges = None
        if tree == 2:
            hinges = jb.pop(2).reshape(b, 2 if split else 3)
            if split:  # (1.6) y and z codes, x = 0
                hinges = np.concatenate([np.zeros((b, 1), np.int64), hinges], 1)
        if split:  # (1.6) residuals per component back to [n − 1, B, 3]
            jb[4:] = [np.stack(jb[4:7], -1), np.stack(jb[7:10], -1)]
        parents = (np.arange(b) - 1) - jb[0] if split else jb[0] - 1
        bad = np.flatnonzero((parents < -1) | (parents >= np.arange(b)))
        if len(bad):
            raise ApcaFormatError(
                f"JOINTS: bone {bad[0]}'s parent {parents[bad[0]]} must lie in [-1, {bad[0] - 1}] "
                "(-1 a root, parents before children)",
                offset=at,
            )
        qrot = _time_reconstruct(jb[2].reshape(b, 3), jb[4].reshape(f1, b, 3), order)
        qtrans = _time_reconstruct(jb[3].reshape(b, 3), jb[5].reshape(f1, b, 3), order)
        pivots = jb[1].reshape(b, 3)
        if split:  # (1.6) each pivot after its parent's, parents first
            for j, parent in enumerate(parents):
                if parent >= 0:
                    pivots[j] += pivots[parent]
        return tree_from_codes(
            indices, weights, qrot, qtrans, pivots, parents, skin, hinges, n_frames=n_frames
        )
    jb = decode_blocks(
        payload,
        [3 * b, 4 * b, 3 * b] + [4 * f1] * b + [3 * f1] * b,
        what="JOINTS",
        offset=at,
        skew=skew,
    )
    rr = np.stack([x.reshape(f1, 4) for x in jb[3 : 3 + b]], 1)
    rt = np.stack([x.reshape(f1, 3) for x in jb[3 + b :]], 1)
    qrot = _time_reconstruct(jb[1].reshape(b, 4), rr, order)
    qtrans = _time_reconstruct(jb[2].reshape(b, 3), rt, order)
    return skin_from_codes(indices, weights, qrot, qtrans, jb[0].reshape(b, 3), skin)


# -- the encoder's side ----------------------------------------------------------------------


def quantise_weights(indices, weights, bits: int) -> tuple[np.ndarray, np.ndarray]:
    """(indices, weight codes) int64 [V, K]: the codes of each row are ⌊w · 2^q⌋ plus one for the
    2^q − Σ⌊·⌋ slots of largest remainder (ties: the lower slot), so they sum to exactly 2^q
    (w normalised to sum 1 first; negative weights count as 0). Used slots are ordered by bone
    index, unused ones (code 0) take the previous vertex's bone in that slot: neighbouring
    vertices share bones, and equal indices cost no bits as differences."""
    idx = np.asarray(indices, np.int64)
    w = np.clip(np.asarray(weights, np.float64), 0.0, None)
    total = w.sum(1, keepdims=True)
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / w.shape[1])
    scaled = w * float(1 << bits)
    codes = np.floor(scaled).astype(np.int64)
    short = (1 << bits) - codes.sum(1)
    rank = np.argsort(-(scaled - codes), axis=1, kind="stable")
    pos = np.argsort(rank, axis=1, kind="stable")
    codes += pos < short[:, None]
    # Order: used slots by bone index, unused ones last.
    key = np.where(codes > 0, idx, np.iinfo(np.int64).max)
    order = np.argsort(key, axis=1, kind="stable")
    idx, codes = np.take_along_axis(idx, order, 1), np.take_along_axis(codes, order, 1)
    for v in range(1, len(idx)):
        unused = codes[v] == 0
        if unused.any():
            idx[v, unused] = idx[v - 1, unused]
    return idx, codes


def continuous_signs(quats: np.ndarray) -> np.ndarray:
    """q and −q are one rotation: frame 0 (axis 0) with w ≥ 0, then each later frame on the
    previous one's hemisphere (`continuous_hemisphere`), so the time residuals stay small."""
    q = np.array(quats, np.float64)
    if len(q):
        q[0] *= np.where(q[0, ..., :1] < 0, -1.0, 1.0)
    return continuous_hemisphere(q)


def _pow2(x: float) -> float:
    """The power of two at or below x (> 0)."""
    return float(2.0 ** np.floor(np.log2(x)))


# Of a step, on the joint tracks' time residuals (`closed_loop_codes`): on the procedural
# character at KG 0.5 % the file is 7 % smaller with 0.25 than with 0 (plain rounding), and
# larger again with 0.5 (the residual must then correct the tracks' error).
TRACK_DEADZONE = 0.25
# Of a step, on the key codes of a turn's first component (1.6): keys lie s frames apart, so
# their residuals are rarely near 0 and the dead zone only adds error (the biped at KG 0.5 %:
# 1997 → 1961 B with 0.05 against 0.25).
KEY_DEADZONE = 0.05
_BLOCK = 16  # frames at a time of the encoder's [F, V, K, 3, 3] temporaries


def quantise_skin(
    skinning,
    *,
    n_frames: int,
    error: float,
    rest: np.ndarray | None = None,
    deadzone: float = TRACK_DEADZONE,
    weight_shift: int = 0,
    keys: int = 0,
    influences: int | None = None,
) -> CodedSkin:
    """The skin's codes for an allowed quantisation noise `error` (RMS per coordinate, in the
    frames' units). Each bone turns about a pivot c, the weighted centroid of its vertices at
    rest, so a rotation error moves its vertices by their distance to c, not to the origin:
    displacement step ≈ error · √12 (a uniform step's RMS error is Δ/√12), quaternion step that
    over 2·d (d the largest RMS distance of a bone's vertices to its pivot), weight bits so that
    2^−q times the spread of a vertex's bones' positions ≈ the displacement step (plus
    `weight_shift`, at least 2 bits); steps are powers of two. The time predictor is the one
    of fewer estimated bits. `keys`: the key spacing of a hierarchy's tracks (1.6, 0: the 1.5
    layout); `influences`: keep only that many of each vertex's largest weights (renormalised;
    the residual absorbs the rest)."""
    from ._search import _entropy_bits

    rest = np.asarray(skinning.rest if rest is None else rest, np.float64)
    quats = continuous_signs(matrix_quaternions(skinning.rotations))
    rot = quaternion_matrices(quats)
    tr = np.asarray(skinning.translations, np.float64)
    if len(quats) != n_frames:
        raise ValueError(f"skin has {len(quats)} frames of rotations, the frames {n_frames}")
    b = tr.shape[1]
    idx = np.asarray(skinning.indices, np.int64)
    w = np.clip(np.asarray(skinning.weights, np.float64), 0.0, None)
    if influences is not None and influences < w.shape[1]:
        if influences < 1:
            raise ValueError(f"influences must be >= 1, got {influences}")
        top = np.argsort(-w, axis=1, kind="stable")[:, :influences]
        idx, w = np.take_along_axis(idx, top, 1), np.take_along_axis(w, top, 1)
        total = w.sum(1, keepdims=True)
        w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / influences)
    mass = np.zeros(b)
    np.add.at(mass, idx, w)
    centre = np.zeros((b, 3))
    np.add.at(centre, idx, w[..., None] * rest[:, None])
    centre /= np.where(mass > 0, mass, 1.0)[:, None]
    spread_sq = np.zeros(b)
    np.add.at(spread_sq, idx, w * ((rest[:, None] - centre[idx]) ** 2).sum(-1))
    reach = float(np.sqrt(spread_sq / np.where(mass > 0, mass, 1.0)).max()) or 1.0
    # The spread of each vertex's bones' positions over the frames: what a weight error moves.
    spread = 0.0
    for s0 in range(0, n_frames, _BLOCK):
        rows = slice(s0, s0 + _BLOCK)
        moved = (rot[rows][:, idx] @ rest[None, :, None, :, None])[..., 0] + tr[rows][:, idx]
        blend = (w[None, :, :, None] * moved).sum(2)
        spread += float((w[None, :, :, None] * (moved - blend[:, :, None]) ** 2).sum())
    extent = float(np.sqrt(spread / w.size))

    trans_step = _pow2(max(error * np.sqrt(12.0), 1e-30))
    rot_step = _pow2(trans_step / (2.0 * reach))
    bits = int(np.clip(np.ceil(np.log2(max(extent, 1e-30) / trans_step)), 4, 16))
    bits = max(bits + int(weight_shift), 2) if weight_shift else bits
    idx, wcodes = quantise_weights(idx, w, bits)
    qpivot = np.rint(centre / trans_step).astype(np.int64)
    c = qpivot * trans_step
    # The pivot's displacement: bone b maps c to R c + τ.
    disp = np.einsum("fbij,bj->fbi", rot, c) + tr - c
    best = None
    for order in ORDERS:
        qrot = closed_loop_codes(quats / rot_step, order, deadzone)
        qtrans = closed_loop_codes(disp / trans_step, order, deadzone)
        bits_est = sum(_entropy_bits(x) for x in joint_blocks(qpivot, qrot, qtrans, order))
        if best is None or bits_est < best[0]:
            best = (bits_est, order, qrot, qtrans)
    _, order, qrot, qtrans = best
    coded = CodedSkin(idx, wcodes, qrot, qtrans, qpivot, bits, rot_step, trans_step, order)
    parents = getattr(skinning, "parents", None)
    if parents is None or b < 2:
        return coded
    # With a hierarchy, the smaller of world and local tracks (their errors are alike: each
    # bone within its own steps).
    options = [] if keys else [(best[0], coded)]
    for hinged in (False, True):
        options.append(
            _tree_coded(
                coded,
                quats,
                rot,
                tr,
                np.asarray(parents, np.int64),
                centre,
                rest,
                w,
                deadzone,
                hinged=hinged,
                keys=keys,
            )
        )
    return min(options, key=lambda o: o[0])[1]


def hinge_frame(m: np.ndarray, step: float) -> np.ndarray:
    """Modified Rodrigues parameters [3] of the frame whose x axis is the principal direction
    of a local rotation track m [F, 3] (its own modified Rodrigues parameters): the shortest
    turn from x to that axis ±a (a_x ≥ 0), so a hinge's track varies in its x code alone.
    Zero for a track that moves less than a step."""
    d = m - m.mean(0)
    if not len(m) or float(np.abs(d).max()) < step:
        return np.zeros(3)
    a = np.linalg.svd(d, full_matrices=False)[2][0]
    a = a if a[0] >= 0 else -a
    u = np.array([0.0, -a[2], a[1]])  # x × a
    s = float(np.linalg.norm(u))
    if s < 1e-12:
        return np.zeros(3)
    return u / s * np.tan(np.arctan2(s, a[0]) / 4.0)


def joint_centres(rot, tr, parents, centre, *, regulariser: float = 1e-6) -> np.ndarray:
    """Pivots [B, 3] for a hierarchy: per bone the point its own and its parent's transforms
    move alike over the frames, min Σ_t |(R_b − R_p) c − (τ_p − τ_b)|² + λ F |c − centre_b|²
    (its joint; λ ties it to the centroid `centre` along a hinge's axis, where any point will
    do). A root keeps its centroid. Then a bone's offset from its parent is the same in every
    frame, and its local translation track is constant."""
    out = np.array(centre, np.float64)
    f = len(rot)
    lam = regulariser * f
    for b, parent in enumerate(parents):
        if parent < 0:
            continue
        a = (rot[:, b] - rot[:, parent]).reshape(-1, 3)
        rhs = (tr[:, parent] - tr[:, b]).reshape(-1)
        out[b] = np.linalg.solve(a.T @ a + lam * np.eye(3), a.T @ rhs + lam * centre[b])
    return out


# Of a step, on a child's displacement track: a parent's rotation error moves the child's pivot
# by up to about a step, and following it costs more bits than the residual's PCA pays (the
# biped at KG 0.5 %: 3300 → 3151 B with 2.5 against 0.25; ≥ 2.5 alike).
CHILD_DEADZONE = 2.5
# Of a step, on the y and z codes of a turn in its hinge frame: they move by the decoded
# parent's error alone on a hinge (the biped at KG 0.5 %: 2674 → 2572 B, at 0.1 % 3817 → 3769;
# 240 frames: 4241 → 3909, 4750 → 4576; ≥ 1.5 alike), and stay within 2 steps elsewhere.
OFF_AXIS_DEADZONE = 1.5


def _tree_coded(world, quats, rot, tr, parents, centre, rest, w, deadzone, *, hinged=False, keys=0):
    """(estimated bits, CodedSkin) of the hierarchy's local tracks (1.5, spec §5.3), root to
    leaf in closed loop: each bone's local rotation (modified Rodrigues parameters, step
    `trans / (2 d)`: an angle θ is 4 tan(θ/4) ≈ θ of them, so the turn's step is twice the
    world quaternions' (the biped: 4051 → 3874 B at KG 0.1 %, 2960 → 2951 at 0.5 %);
    `hinged`: in the bone's hinge frame, `hinge_frame`) and displacement are the targets
    against its parent's decoded world transform, so each bone's rotation error stays within
    its own steps however deep the chain (a hinge frame's y and z codes within
    `OFF_AXIS_DEADZONE`); a child's displacement follows with a wide dead
    zone (`CHILD_DEADZONE`)."""
    from ._search import _entropy_bits

    step = world.trans_step
    pivots = joint_centres(rot, tr, parents, centre)
    qpivot = np.rint(pivots / step).astype(np.int64)
    c = qpivot * step
    idx = world.indices
    b = len(parents)
    mass, spread_sq = np.zeros(b), np.zeros(b)
    np.add.at(mass, idx, w)
    np.add.at(spread_sq, idx, w * ((rest[:, None] - c[idx]) ** 2).sum(-1))
    reach = float(np.sqrt(spread_sq / np.where(mass > 0, mass, 1.0)).max()) or 1.0
    rot_step = _pow2(step / (2.0 * reach))
    where = np.einsum("fbij,bj->fbi", rot, c) + tr  # each pivot's target position
    conj = np.array([1.0, -1.0, -1.0, -1.0])
    n_frames = len(quats)
    spacing = max(keys, 1)
    n_keys = len(key_frames(n_frames, spacing))
    track = _keyed_codes(n_frames, spacing)
    best = None
    for order in KEY_ORDERS if keys else ORDERS:
        # Per order: the frames follow the decoded parents, which differ between predictors.
        hinges = np.zeros((b, 3), np.int64) if hinged else None
        qrot = np.empty((n_keys, b, 3), np.int64)
        qdisp = np.empty((n_keys, b, 3), np.int64)
        got_q, got_p = np.empty(quats.shape), np.empty(tr.shape)
        for j, parent in enumerate(parents):
            if parent < 0:
                local, disp = quats[:, j], where[:, j] - c[j]
            else:
                local = quaternion_product(got_q[:, parent] * conj, quats[:, j])
                turn = quaternion_matrices(got_q[:, parent])
                gap = where[:, j] - got_p[:, parent]
                disp = np.einsum("fji,fj->fi", turn, gap) - (c[j] - c[parent])
            local = local / np.linalg.norm(local, axis=-1, keepdims=True)
            local = local * np.where(local[:, :1] < 0, -1.0, 1.0)
            m = local[:, 1:] / (1.0 + local[:, :1])
            if hinged:
                hinges[j] = np.rint(hinge_frame(m, rot_step) / rot_step)
                frame = hinge_turns(hinges[j], rot_step)
                m = m @ frame  # Aᵀ m per frame
            qrot[:, j, :1] = track(m[:, :1] / rot_step, order, KEY_DEADZONE if keys else deadzone)
            qrot[:, j, 1:] = track(
                m[:, 1:] / rot_step, order, OFF_AXIS_DEADZONE if hinged else deadzone
            )
            qdisp[:, j] = track(disp / step, order, deadzone if parent < 0 else CHILD_DEADZONE)
            p = interpolate_keys(qrot[:, j], n_frames, spacing) * rot_step
            lq = mrp_quaternions(_turn(frame[None], p) if hinged else p)
            d = interpolate_keys(qdisp[:, j], n_frames, spacing) * step
            if parent < 0:
                got_q[:, j], got_p[:, j] = lq, c[j] + d
            else:
                got_q[:, j] = quaternion_product(got_q[:, parent], lq)
                offset = (c[j] - c[parent]) + d
                got_p[:, j] = got_p[:, parent] + _turn(
                    quaternion_matrices(got_q[:, parent]), offset
                )
        blocks = joint_blocks(qpivot, qrot, qdisp, order, parents, hinges, split=bool(keys))
        bits_est = sum(_entropy_bits(x) for x in blocks)
        if best is None or bits_est < best[0]:
            best = (bits_est, order, qrot, qdisp, hinges)
    bits_est, order, qrot, qdisp, hinges = best
    coded = dataclasses.replace(
        world,
        rotations=qrot,
        translations=qdisp,
        pivots=qpivot,
        rot_step=rot_step,
        order=order,
        parents=np.asarray(parents, np.int64),
        hinges=hinges,
        keys=keys,
        frames=n_frames if keys else 0,
    )
    return bits_est, coded


def _keyed_codes(n_frames: int, spacing: int):
    """codes(x [F, ...] in steps, order, dead zone) -> key codes [n, ...]: `closed_loop_codes`
    of the keys whose interpolation (`interpolate_keys`) fits x in least squares (spacing 1:
    of x itself)."""
    if spacing == 1:
        return closed_loop_codes
    a = key_matrix(n_frames, spacing)
    fit = np.linalg.pinv(a)

    def codes(x, order, deadzone):
        k = np.tensordot(fit, x, axes=(1, 0))
        return closed_loop_codes(k, order, deadzone)

    return codes


def closed_loop_codes(x: np.ndarray, order: int, deadzone: float) -> np.ndarray:
    """Integer codes [F, ...] of the real tracks x [F, ...] (in steps) chosen in the decoder's
    prediction loop (§6.7): each code is its prediction from the codes before plus the residual
    x − prediction rounded with a dead zone θ (|residual| < 0.5 + θ gives 0). A smooth track
    sampled finely has second differences far below one step, where plain rounding leaves
    residuals of pure rounding noise (about 1.5 bits each); in the loop they are mostly 0, at a
    largest error of 0.5 + θ steps."""
    q = np.empty(x.shape, np.int64)
    if not len(x):
        return q
    q[0] = np.rint(x[0])
    for t in range(1, len(x)):
        pred = _prediction(q, t, order)
        d = x[t] - pred
        q[t] = pred + np.copysign(np.maximum(np.floor(np.abs(d) + (0.5 - deadzone)), 0.0), d)
    return q


def blended(skin: Skin, rows: slice) -> np.ndarray:
    """M_t(v) = Σ_k w_{v,k} [R_{t,b} | τ_{t,b}], float64 [b, V, 3, 4], frames `rows`."""
    m = np.concatenate(
        [
            quaternion_matrices(skin.rotations[rows]),
            np.asarray(skin.translations[rows], np.float64)[..., None],
        ],
        -1,
    )
    return np.einsum("vk,fvkij->fvij", skin.weights, m[:, skin.indices])


def skin_apply(skin: Skin, rows: slice, y: np.ndarray) -> np.ndarray:
    """S_t(v) = M_t(v) [Y_t(v); 1] for the frames `rows` of rest-space shapes y [b, V, 3]."""
    m = blended(skin, rows)
    # matmul, not einsum: einsum loops over this batched 3 × 3 product in C one term at a time
    # (4× slower; the search measures every candidate's error through here).
    return (m[..., :3] @ y[..., None])[..., 0] + m[..., 3]


REGULARISER = 1e-6  # Tikhonov weight towards the rest pose, relative to ‖M‖²


def rest_residual(frames: np.ndarray, skin: Skin, rest: np.ndarray, block: int) -> np.ndarray:
    """r_t(v) = M_t(v)⁻¹ X_t(v), float64 [F, V, 3]: the rest-space shapes whose skinning gives
    the frames. Blends of opposed rotations can be near singular, so each 3×3 solve is
    regularised towards the rest pose: (AᵀA + λI) r = Aᵀ(x − b) + λ·rest, λ = 1e-6 ‖A‖²_F."""
    x = np.asarray(frames, np.float64)
    out = np.empty(x.shape)
    for s in range(0, len(x), block):
        rows = slice(s, s + block)
        m = blended(skin, rows)
        a, b = m[..., :3], m[..., 3]
        lam = REGULARISER * (a * a).sum((-1, -2))[..., None, None]
        at = a.swapaxes(-1, -2)
        n = at @ a + lam * np.eye(3)
        rhs = (at @ (x[rows] - b)[..., None])[..., 0] + lam[..., 0] * rest
        out[rows] = np.linalg.solve(n, rhs[..., None])[..., 0]
    return out

"""Train through the .apca decoder on a batch of clips: `jax.vmap(apca.jax_frames)` over
padded records, a masked KG loss against the original frames, Adam, all clips at once.

    OPENBLAS_NUM_THREADS=1 python benchmarks/train_decoder.py [--steps 200 --lr 3e-3]
        [--shared pcow,horse-gallop --frames 24]    # add the first frames of shared clips

The clips (procedural tubes of different V and F, plus any --shared ones) are encoded with the
rate–distortion encoder at different KG targets, so they also differ in basis counts k;
`apca.pad_records` pads mean, bases, coefficients and affine track to one shape (zeros; an
identity affine on padded frames) with a mask [B, F, V]; the padded arrays form one batched
`apca.Record` (a pytree), which `jax.vmap(apca.jax_frames)` decodes in one call. What is
trained: every clip's dequantised parameters (mean, bases, coefficients, affine track),
starting from what the file stores, to lower the mean over clips of the masked KG (exactly
`jaxsimp.kg_error` of each unpadded clip: the check column). Padding stays zero by
construction: a padded basis row meets a zero coefficient column, a padded vertex or frame
is masked, so their gradients are zero and Adam leaves them. It is the refinement an encoder
could do before quantising (the KG the quantised closed form leaves on the table), written as
an ML engineer's batched training step; the Adam update is a few lines (no optax).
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
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "codec"))
import apca  # noqa: E402
import jaxsimp  # noqa: E402

DATA = pathlib.Path(
    os.environ.get(
        "JAXSIMP_DATA", pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
    )
)
if not DATA.is_dir():
    DATA = pathlib.Path("/work/shared/data")

# (name, rings, segments, frames, shear, KG target %): V = rings · segments.
TUBES = [
    ("tube 12x8", 12, 8, 40, 0.0, 1.0),
    ("tube 16x10", 16, 10, 48, 0.1, 0.5),
    ("tube 20x12", 20, 12, 32, 0.2, 1.0),
    ("tube 10x16", 10, 16, 56, 0.05, 2.0),
]


def clips(shared: list[str], frames: int):
    for name, rings, segments, n, shear, kg in TUBES:
        x, _ = jaxsimp.procedural_animation(
            n_frames=n, rings=rings, segments=segments, shear=shear, seed=rings
        )
        yield name, x, kg
    for name in shared:
        path = DATA / "anim" / f"{name}.npz"
        if path.is_file():
            yield name, np.load(path)["vertices"][:frames], 0.5
        else:
            print(f"{name}: {path} absent, skipped")


def masked_kg(original, decoded, mask):
    """KG in percent of one padded clip, over its real frames and vertices (`mask` [F, V])."""
    w = mask[..., None].astype(original.dtype)
    err = jnp.sum(w * (original - decoded) ** 2)
    counts = jnp.maximum(jnp.sum(w, axis=1, keepdims=True), 1.0)
    centroid = jnp.sum(w * original, axis=1, keepdims=True) / counts
    spread = jnp.sum(w * (original - centroid) ** 2)
    return 100.0 * jnp.sqrt(err / spread)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200, help="Adam steps, e.g. 200")
    ap.add_argument("--lr", type=float, default=3e-3, help="Adam step size, e.g. 3e-3")
    ap.add_argument("--shared", default="", help="shared clips to add, e.g. pcow,horse-gallop")
    ap.add_argument("--frames", type=int, default=24, help="frames taken of each shared clip")
    args = ap.parse_args()

    t0 = time.perf_counter()
    names, originals, records, sizes = [], [], [], []
    for name, x, kg in clips([s for s in args.shared.split(",") if s], args.frames):
        data = apca.encode(x, kg=kg)
        names.append(name)
        originals.append(np.asarray(x, np.float32))
        records.append(apca.decode(data))
        sizes.append(len(data))
    encode_s = time.perf_counter() - t0

    padded = apca.pad_records(records)
    mask = jnp.asarray(padded["mask"])
    target = jnp.asarray(jaxsimp.pad_stack(originals)[0], jnp.float32)
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    batch = apca.Record(
        mean=f32(padded["mean"]),
        bases=tuple(f32(b) for b in padded["bases"]),
        coeffs=tuple(f32(c) for c in padded["coeffs"]),
        affine=f32(padded["affine"]),
    )
    decode = jax.vmap(apca.jax_frames)

    # The frames and the mask are arguments, not closed-over constants (XLA would fold them).
    def per_clip(record, target, mask):
        return jax.vmap(masked_kg)(target, decode(record), mask)

    def loss(record, target, mask):
        return jnp.mean(per_clip(record, target, mask))

    @jax.jit
    def step(record, m, v, t, target, mask):
        value, g = jax.value_and_grad(loss)(record, target, mask)
        m = jax.tree_util.tree_map(lambda a, b: 0.9 * a + 0.1 * b, m, g)
        v = jax.tree_util.tree_map(lambda a, b: 0.999 * a + 0.001 * b * b, v, g)
        scale = args.lr * jnp.sqrt(1 - 0.999**t) / (1 - 0.9**t)
        record = jax.tree_util.tree_map(
            lambda p, a, b: p - scale * a / (jnp.sqrt(b) + 1e-8), record, m, v
        )
        return record, m, v, value

    before = np.asarray(jax.jit(per_clip)(batch, target, mask))
    zeros = jax.tree_util.tree_map(jnp.zeros_like, batch)
    state = (batch, zeros, zeros)
    t1 = time.perf_counter()
    *state, _ = jax.block_until_ready(step(*state, 1.0, target, mask))
    compile_s = time.perf_counter() - t1
    t1 = time.perf_counter()
    for t in range(2, args.steps + 1):
        *state, value = step(*state, float(t), target, mask)
    jax.block_until_ready(state)
    steps_per_s = (args.steps - 1) / (time.perf_counter() - t1)
    trained = state[0]
    after = np.asarray(jax.jit(per_clip)(trained, target, mask))

    # The masked loss is each clip's own KG: the host metric on the unpadded clips agrees.
    frames = np.asarray(decode(trained))
    check = [
        jaxsimp.kg_error(x, frames[b, : x.shape[0], : x.shape[1]]) for b, x in enumerate(originals)
    ]
    pad_ok = all(
        not np.asarray(trained.bases[a][b, r.bases[a].shape[0] :]).any()
        and not np.asarray(trained.coeffs[a][b, :, r.bases[a].shape[0] :]).any()
        for a in range(3)
        for b, r in enumerate(records)
    )

    print(
        f"{len(records)} clips padded to F = {mask.shape[1]}, V = {mask.shape[2]}, "
        f"k = {tuple(b.shape[1] for b in batch.bases)}; jax.vmap(apca.jax_frames), "
        f"{args.steps} Adam steps (lr {args.lr}), float32, {jax.default_backend()}"
    )
    print(
        f"encode {encode_s:.1f} s; first step {compile_s:.1f} s (compile); "
        f"then {steps_per_s:.1f} steps/s ({1e3 / steps_per_s:.1f} ms/step)"
    )
    print(
        "| clip | F | V | k (x, y, z) | bytes | bpvf | KG before % | KG after % | host KG after % |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for b, (name, x, r) in enumerate(zip(names, originals, records)):
        bpvf = jaxsimp.bpvf(sizes[b], n_vertices=x.shape[1], n_frames=x.shape[0])
        print(
            f"| {name} | {x.shape[0]} | {x.shape[1]} | {r.n_bases} | {sizes[b]} | {bpvf:.2f} | "
            f"{before[b]:.4f} | {after[b]:.4f} | {check[b]:.4f} |"
        )
    print(
        f"mean KG {before.mean():.4f} % -> {after.mean():.4f} % "
        f"({100 * (1 - after.mean() / before.mean()):.1f} % lower); padding still zero: {pad_ok}"
    )


if __name__ == "__main__":
    main()

"""A batched decode and a batched loss sharded over 4 CPU devices (jax.sharding) give the
results of one device. In a subprocess: the device count is fixed when JAX starts."""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
    import apca, jaxsimp

    assert len(jax.devices()) == 4, jax.devices()
    frames, _ = jaxsimp.procedural_animation(n_frames=6, rings=4, segments=4, shear=0.1)
    record = apca.decode(apca.encode(frames, bases=(2, 2, 1)))
    rng = np.random.default_rng(0)
    # 8 clips of equal shapes: the record's leaves, perturbed per clip, stacked leaf by leaf.
    clips = [
        jax.tree_util.tree_map(lambda a: a * (1 + 0.1 * rng.standard_normal(a.shape)), record)
        for _ in range(8)
    ]
    batch = jax.tree_util.tree_map(lambda *a: np.stack(a), *clips)
    target = jnp.asarray(rng.standard_normal((8,) + frames.shape), jnp.float32)

    decode = jax.jit(jax.vmap(apca.jax_frames))

    def loss(batch, target):
        err = jax.vmap(apca.jax_frames)(batch) - target
        return jnp.mean(jnp.sum(err * err, axis=-1))

    value_and_grad = jax.jit(jax.value_and_grad(loss))
    one = decode(batch), *value_and_grad(batch, target)

    mesh = Mesh(np.array(jax.devices()), ("clips",))
    shard = NamedSharding(mesh, P("clips"))
    batch_s = jax.device_put(batch, shard)
    target_s = jax.device_put(target, shard)
    assert len(batch_s.mean.sharding.device_set) == 4
    many = decode(batch_s), *value_and_grad(batch_s, target_s)
    assert len(many[0].sharding.device_set) == 4
    np.testing.assert_allclose(many[0], one[0], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(many[1], one[1], rtol=1e-5)
    for a, b in zip(jax.tree_util.tree_leaves(many[2]), jax.tree_util.tree_leaves(one[2])):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    for i in range(8):
        np.testing.assert_allclose(one[0][i], apca.jax_frames(clips[i]), rtol=1e-6, atol=1e-6)
    print("ok")
    """
)


def test_batched_decode_and_loss_sharded_over_four_cpu_devices_match_one_device():
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=4",
        JAX_PLATFORMS="cpu",
        OPENBLAS_NUM_THREADS="1",
    )
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "ok"

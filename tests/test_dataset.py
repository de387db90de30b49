"""apca.Dataset (indexing, windows, shuffling, collate masks, grain), jaxsimp.pad_stack and
apca.pad_records, on small .apca files encoded here."""

import pickle

import numpy as np
import pytest

import apca
import jaxsimp

# (frames, rings, segments): V = rings · segments vertices.
CLIPS = [(10, 4, 3), (7, 3, 4), (4, 5, 3)]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ds")
    paths = []
    for i, (f, r, s) in enumerate(CLIPS):
        frames, faces = jaxsimp.procedural_animation(n_frames=f, rings=r, segments=s, seed=i)
        paths.append(folder / f"c{i}.apca")
        apca.write(paths[-1], apca.encode(frames, faces=faces, bases=(2, 2, 2)))
    return paths


def test_pad_stack_on_hand_built_arrays():
    a = np.arange(6.0).reshape(2, 3)
    b = np.array([[7.0]])
    out, mask = jaxsimp.pad_stack([a, b], fill_value=-1)
    np.testing.assert_array_equal(out, [[[0, 1, 2], [3, 4, 5]], [[7, -1, -1], [-1, -1, -1]]])
    np.testing.assert_array_equal(mask, [[[1, 1, 1], [1, 1, 1]], [[1, 0, 0], [0, 0, 0]]])
    out, mask = jaxsimp.pad_stack([a, b], shape=(3, 4), mask_ndim=1)
    assert out.shape == (2, 3, 4) and mask.tolist() == [[True, True, False], [True, False, False]]
    with pytest.raises(ValueError, match="shape must have 2 axes each >= \\(2, 3\\)"):
        jaxsimp.pad_stack([a, b], shape=(1, 3))
    with pytest.raises(ValueError, match="one rank"):
        jaxsimp.pad_stack([a, np.zeros(3)])
    with pytest.raises(ValueError, match="at least one"):
        jaxsimp.pad_stack([])


def test_windows_index_the_clips_in_order(files):
    ds = apca.Dataset(files, frames=4)
    # ceil(10/4) + ceil(7/4) + ceil(4/4) windows, clip by clip.
    assert len(ds) == 3 + 2 + 1
    assert [(it["clip"], it["start"]) for it in (ds[i] for i in range(len(ds)))] == [
        (0, 0),
        (0, 4),
        (0, 8),
        (1, 0),
        (1, 4),
        (2, 0),
    ]
    whole = apca.decode_frames(apca.read(files[0]))
    np.testing.assert_array_equal(ds[2]["frames"], whole[8:10])
    np.testing.assert_array_equal(ds[-1]["frames"], apca.decode_frames(apca.read(files[2])))
    with pytest.raises(IndexError):
        ds[6]
    assert len(apca.Dataset(files)) == 3 and apca.Dataset(files)[1]["frames"].shape == (7, 12, 3)


def test_shuffling_is_deterministic_by_seed(files):
    plain = apca.Dataset(files, frames=2)
    a = apca.Dataset(files, frames=2, shuffle=True, seed=7)
    b = apca.Dataset(files, frames=2, shuffle=True, seed=7)
    assert sorted(a.order(0)) == list(range(len(plain)))
    np.testing.assert_array_equal(a.order(0), b.order(0))
    assert not np.array_equal(a.order(0), a.order(1))
    assert not np.array_equal(a.order(0), apca.Dataset(files, frames=2, shuffle=True).order(0))
    for i in range(len(a)):
        j = int(a.order(0)[i])
        np.testing.assert_array_equal(a[i]["frames"], plain[j]["frames"])
    # A copy for a worker process decodes the same items.
    c = pickle.loads(pickle.dumps(a))
    np.testing.assert_array_equal(c[3]["frames"], a[3]["frames"])


def test_collate_pads_to_one_shape_with_masks(files):
    ds = apca.Dataset(files, frames=4)
    assert (ds.max_frames, ds.max_vertices) == (4, 15)
    items = [ds[2], ds[3], ds[5]]  # 2 frames × 12 vertices, 4 × 12, 4 × 15
    batch = ds.collate(items)
    assert batch["frames"].shape == (3, 4, 15, 3) and batch["mask"].shape == (3, 4, 15)
    assert batch["n_frames"].tolist() == [2, 4, 4] and batch["n_vertices"].tolist() == [12, 12, 15]
    assert batch["clip"].tolist() == [0, 1, 2] and batch["start"].tolist() == [8, 0, 0]
    assert batch["mask"].sum(axis=(1, 2)).tolist() == [24, 48, 60]
    assert batch["mask"][0, :2, :12].all() and not batch["mask"][0, 2:].any()
    np.testing.assert_array_equal(batch["frames"][0, :2, :12], items[0]["frames"])
    assert not batch["frames"][~batch["mask"]].any()
    batches = list(ds.batches(4))
    assert [b["frames"].shape[0] for b in batches] == [4, 2]
    assert len(list(ds.batches(4, drop_remainder=True))) == 1


def test_dataset_from_a_manifest(tmp_path, files):
    import json

    entries = [
        {"input": f"/x/{p.stem}", "output": p.name, "status": "ok", "frames": f, "vertices": r * s}
        for p, (f, r, s) in zip(files, CLIPS)
    ]
    entries.append({"input": "/x/bad", "status": "failed", "error": "unreadable"})
    manifest = files[0].parent / "manifest.json"
    manifest.write_text(json.dumps({"apca_manifest": 1, "command": "encode", "clips": entries}))
    ds = apca.Dataset(files[0].parent, frames=4)
    assert ds.paths == files and len(ds) == 6
    manifest.unlink()


def test_grain_map_dataset_and_data_loader_give_the_plain_loop_batches(files):
    grain = pytest.importorskip("grain.python")
    ds = apca.Dataset(files, frames=3, shuffle=True, seed=1)
    plain = [
        ds.collate([ds[i] for i in range(b, min(b + 2, len(ds)))]) for b in range(0, len(ds), 2)
    ]
    mapped = list(grain.MapDataset.source(ds).batch(2, batch_fn=ds.collate))
    loader = grain.DataLoader(
        data_source=ds,
        sampler=grain.IndexSampler(
            num_records=len(ds), shard_options=grain.NoSharding(), shuffle=False, num_epochs=1
        ),
        operations=[grain.Batch(2, batch_fn=ds.collate)],
        worker_count=0,
    )
    loaded = list(loader)
    assert len(plain) == len(mapped) == len(loaded) == 5  # 9 windows of 3 frames
    for p, m, d in zip(plain, mapped, loaded):
        for key in p:
            np.testing.assert_array_equal(m[key], p[key])
            np.testing.assert_array_equal(d[key], p[key])


def test_pad_records_vmap_decodes_every_clip(files):
    import jax

    records = [apca.read(p) for p in files]
    padded = apca.pad_records(records)
    assert padded["mean"].shape == (3, 15, 3) and padded["affine"].shape == (3, 10, 4, 4)
    frames = jax.vmap(jaxsimp.pca_frames)(
        padded["mean"], padded["bases"], padded["coeffs"], padded["affine"]
    )
    for b, r in enumerate(records):
        want = apca.decode_frames(r)
        f, v = want.shape[:2]
        np.testing.assert_allclose(np.asarray(frames[b, :f, :v]), want, atol=1e-5)
        assert padded["mask"][b].sum() == f * v and padded["mask"][b, :f, :v].all()

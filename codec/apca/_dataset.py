"""A training data source over many .apca files: random access to clips or frame windows,
per-item decode, deterministic shuffling, and padded batches with masks for `jax.vmap`.

`Dataset` follows grain's `RandomAccessDataSource` protocol (`__len__`, `__getitem__` by
integer index, picklable, deterministic per index), so `grain.python.MapDataset.source(ds)` or
a `grain.python.DataLoader` takes it as it is; a plain loop over `ds.batches(8)` needs no
grain. An item decodes only its frames (`decode_frames` on a range); the decoded records of
the most recently used clips are kept (`cache` of them), since the entropy decoding of a whole
file costs more than the frames of one window.

`pad_records` stacks the dequantised parameters of clips with different vertex and basis
counts into zero-padded arrays for `jax.vmap(jaxsimp.pca_frames)`: a zero basis with a zero
coefficient adds nothing, so each clip's real frames decode exactly as alone.
"""

from __future__ import annotations

import collections
import os
import pathlib
import threading
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from ._errors import ApcaError
from ._record import Record


class Dataset:
    """Clips (or windows of `frames` frames) of .apca files, addressed by an integer index.

    Args:
        source: an `encode_many` manifest or its folder (its clips with status "ok"), or a
            sequence of .apca paths.
        frames: window length in frames, >= 1, e.g. 32: each clip gives the windows
            [0, W), [W, 2W), ... (the last may be shorter; `collate` pads and masks it);
            None: one item per whole clip.
        shuffle: visit the items in a permutation drawn from `seed` (the same seed gives the
            same order on every machine; `order(epoch)` gives a new one per epoch).
        seed: the shuffling seed, e.g. 0.
        cache: how many decoded clips to keep in memory, >= 0, e.g. 16.

    Items are dicts: "frames" float32 [f, V, 3], "clip" (index into `paths`), "start" (the
    window's first frame). `collate(items)` pads a list of them into one batch.
    """

    def __init__(
        self,
        source: str | os.PathLike | Sequence[str | os.PathLike],
        *,
        frames: int | None = None,
        shuffle: bool = False,
        seed: int = 0,
        cache: int = 16,
    ):
        if frames is not None and (
            isinstance(frames, bool) or not isinstance(frames, int) or frames < 1
        ):
            raise ValueError(f"frames must be an integer >= 1 or None, got {frames!r}")
        if isinstance(cache, bool) or not isinstance(cache, int) or cache < 0:
            raise ValueError(f"cache must be an integer >= 0, got {cache!r}")
        self.paths, self.shapes = _clips(source)
        self.window, self.seed, self.shuffle, self.cache = frames, int(seed), bool(shuffle), cache
        items = []
        for clip, (n_frames, _) in enumerate(self.shapes):
            w = n_frames if frames is None else frames
            items += [(clip, start) for start in range(0, n_frames, w)]
        self._items = np.array(items, np.int64).reshape(-1, 2)
        self._order = self.order(0)
        self._records: collections.OrderedDict[int, Record] = collections.OrderedDict()
        self._lock = threading.Lock()  # grain reads items from several threads

    @property
    def max_frames(self) -> int:
        """The frames axis of a collated batch: the window, or the longest clip."""
        longest = max(f for f, _ in self.shapes)
        return longest if self.window is None else min(self.window, longest)

    @property
    def max_vertices(self) -> int:
        return max(v for _, v in self.shapes)

    def __len__(self) -> int:
        return int(self._items.shape[0])

    def order(self, epoch: int = 0) -> np.ndarray:
        """The item order of `epoch`: 0..n-1, or with `shuffle` a permutation seeded by
        (seed, epoch)."""
        n = len(self)
        if not self.shuffle:
            return np.arange(n)
        return np.random.default_rng([self.seed, int(epoch)]).permutation(n)

    def __getitem__(self, index) -> dict[str, Any]:
        n = len(self)
        i = int(index)  # grain passes SupportsIndex; negative indices count from the end
        if not -n <= i < n:
            raise IndexError(f"index {index} out of range for a dataset of {n} items")
        return self._item(int(self._order[i % n]))

    def _item(self, j: int) -> dict[str, Any]:
        clip, start = (int(v) for v in self._items[j])
        record = self._record(clip)
        stop = record.n_frames if self.window is None else min(start + self.window, record.n_frames)
        from ._decode import decode_frames

        return {"frames": decode_frames(record, start, stop), "clip": clip, "start": start}

    def _record(self, clip: int) -> Record:
        with self._lock:
            record = self._records.get(clip)
            if record is not None:
                self._records.move_to_end(clip)
                return record
        from ._decode import read

        record = read(self.paths[clip])
        if (record.n_frames, record.n_vertices) != self.shapes[clip]:
            raise ApcaError(
                f"{self.paths[clip]}: holds {record.n_frames} frames × {record.n_vertices} "
                f"vertices, the manifest says {self.shapes[clip][0]} × {self.shapes[clip][1]}"
            )
        if self.cache:
            with self._lock:
                self._records[clip] = record
                while len(self._records) > self.cache:
                    self._records.popitem(last=False)
        return record

    def collate(self, items: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
        """Pad and stack items into one batch of the dataset's fixed shape (so one compile
        serves every batch).

        Returns:
            "frames" float32 [B, F, V, 3] (F = `max_frames`, V = `max_vertices`, zero padding),
            "mask" bool [B, F, V] (True on real vertices of real frames), "clip", "start",
            "n_frames", "n_vertices" int64 [B].
        """
        from jaxsimp import pad_stack

        frames, mask = pad_stack(
            [it["frames"] for it in items],
            shape=(self.max_frames, self.max_vertices, 3),
            mask_ndim=2,
        )
        return {
            "frames": frames,
            "mask": mask,
            "clip": np.array([it["clip"] for it in items], np.int64),
            "start": np.array([it["start"] for it in items], np.int64),
            "n_frames": np.array([it["frames"].shape[0] for it in items], np.int64),
            "n_vertices": np.array([it["frames"].shape[1] for it in items], np.int64),
        }

    def batches(
        self, batch_size: int, *, epoch: int = 0, drop_remainder: bool = False
    ) -> Iterator[dict[str, np.ndarray]]:
        """Collated batches of `batch_size` items, in the order of `epoch` (a plain loop)."""
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        order = self.order(epoch)
        for b in range(0, len(order), batch_size):
            index = order[b : b + batch_size]
            if drop_remainder and len(index) < batch_size:
                return
            yield self.collate([self._item(int(j)) for j in index])

    def __getstate__(self) -> dict[str, Any]:
        # Grain's worker processes get a copy: without the decoded records, which each refills.
        state = dict(self.__dict__)
        del state["_records"], state["_lock"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._records = collections.OrderedDict()
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return (
            f"Dataset({len(self.paths)} clips, {len(self)} items, frames={self.window}, "
            f"shuffle={self.shuffle}, seed={self.seed})"
        )


def _clips(
    source: str | os.PathLike | Sequence[str | os.PathLike],
) -> tuple[list[pathlib.Path], list[tuple[int, int]]]:
    """The .apca files of `source` and their (frames, vertices)."""
    from ._batch import MANIFEST, read_manifest

    if isinstance(source, (str, os.PathLike)):
        p = pathlib.Path(source)
        if p.is_dir() or p.name == MANIFEST or p.suffix == ".json":
            m = p / MANIFEST if p.is_dir() else p
            content = read_manifest(m)
            if content.get("command") != "encode":
                raise ApcaError(f"{m}: the manifest of {content.get('command')!r}, not of encode")
            ok = [c for c in content["clips"] if c.get("status") == "ok"]
            if not ok:
                raise ApcaError(f"{m}: no clip encoded")
            return [m.parent / c["output"] for c in ok], [(c["frames"], c["vertices"]) for c in ok]
        raise TypeError(
            f"source must be a manifest, its folder or a sequence of .apca paths, got {source!r}"
        )
    from ._decode import info

    paths = [pathlib.Path(s) for s in source]
    if not paths:
        raise ValueError("source must name at least one .apca file, got none")
    shapes = []
    for p in paths:
        try:
            s = info(p.read_bytes())
        except OSError as err:
            raise ApcaError(f"{p}: cannot read ({err.strerror or err})") from err
        except ApcaError as err:
            raise type(err)(f"{p}: {err}") from err
        shapes.append((s["frames"], s["vertices"]))
    return paths, shapes


def pad_records(
    records: Sequence[Record], *, n_frames: int | None = None, n_vertices: int | None = None
) -> dict[str, Any]:
    """Stack clips of different F, V and basis counts for `jax.vmap(jaxsimp.pca_frames)`.

    Args:
        records: B decoded clips (`apca.read`, `apca.decode`).
        n_frames, n_vertices: the padded sizes, each at least the largest (default: largest).

    Returns:
        "mean" [B, V, 3], "bases" per axis [B, K_a, V], "coeffs" per axis [B, F, K_a],
        "affine" [B, F, 4, 4] (identity on padded frames), float64 as in the records, and
        "mask" bool [B, F, V]. Padded bases and coefficients are zero, so
        `jax.vmap(jaxsimp.pca_frames)(mean, bases, coeffs, affine)[b, :F_b, :V_b]` is clip b.
    """
    from jaxsimp import pad_stack

    if not records:
        raise ValueError("records must hold at least one Record, got none")
    skinned = [i for i, r in enumerate(records) if r.skin is not None]
    if skinned:
        raise ValueError(
            f"records {skinned} are skinned (format 1.4): pad_records stacks the PCA model only, "
            "which is not their frames; decode them with apca.decode_frames or apca.jax_frames"
        )
    f = max(r.n_frames for r in records) if n_frames is None else n_frames
    v = max(r.n_vertices for r in records) if n_vertices is None else n_vertices
    mean, _ = pad_stack([r.mean for r in records], shape=(v, 3))
    bases, coeffs = [], []
    for a in range(3):
        k = max(r.bases[a].shape[0] for r in records)
        bases.append(pad_stack([r.bases[a] for r in records], shape=(k, v))[0])
        coeffs.append(pad_stack([r.coeffs[a] for r in records], shape=(f, k))[0])
    affine, _ = pad_stack([r.affine for r in records], shape=(f, 4, 4))
    frame_mask, _ = pad_stack(
        [np.ones((r.n_frames, r.n_vertices), bool) for r in records], shape=(f, v)
    )
    affine[~frame_mask.any(axis=2)] = np.eye(4)
    return {
        "mean": mean,
        "bases": tuple(bases),
        "coeffs": tuple(coeffs),
        "affine": affine,
        "mask": frame_mask,
    }

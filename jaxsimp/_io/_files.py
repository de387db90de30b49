"""Atomic output files: write beside the target under a hidden temporary name, then rename.

`os.replace` within one folder is atomic on POSIX and Windows, so a reader sees the old file or
the whole new one, and a failed or interrupted write leaves the target untouched and no
temporary behind (except after SIGKILL; the name `.TARGET.<hex>.tmp` says what it was). Every
writer of both packages goes through here: point and mesh files, USD layers, the `.apca` files
and point caches of `apca`, and the CLIs' JSON reports.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import secrets
from collections.abc import Callable, Iterator
from typing import IO, Any


def temporary_sibling(target: str | os.PathLike, *, suffix: str = "") -> pathlib.Path:
    """A fresh hidden name in the target's folder (same file system, so renaming is atomic).

    suffix: appended to the name, e.g. ".usdc" for writers that choose the format by suffix.
    """
    target = pathlib.Path(target)
    return target.parent / f".{target.name}.{secrets.token_hex(6)}.tmp{suffix}"


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, *, suffix: str = "") -> Iterator[pathlib.Path]:
    """Yield a temporary sibling path to write; on success it is renamed onto `target`.

    For libraries that write by path (NumPy, trimesh, USD). Raises what the writer raises, or
    `OSError` when the rename fails; the temporary is removed in every failing case.
    """
    target = pathlib.Path(target)
    tmp = temporary_sibling(target, suffix=suffix)
    done = False
    try:
        yield tmp
        os.replace(tmp, target)
        done = True
    finally:
        if not done:
            tmp.unlink(missing_ok=True)


def atomic_write(
    target: str | os.PathLike, write: Callable[[IO[bytes]], Any], *, mode: str = "wb"
) -> None:
    """Call `write(file)` on a new temporary sibling, flush it to disk, rename it onto `target`.

    mode: "wb" or "w" (text). Permissions follow the umask, as for a plain `open()`.
    """
    with atomic_path(target) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())


def export_usd_layer(layer: Any, target: str | os.PathLike) -> None:
    """Export an `Sdf.Layer` to `target` atomically (USD picks the format from the suffix).

    Raises `OSError` when USD cannot write the temporary or the rename fails.
    """
    from pxr import Sdf, Tf

    target = pathlib.Path(target)
    with atomic_path(target, suffix=target.suffix) as tmp:
        try:
            ok = layer.Export(str(tmp))
        except Tf.ErrorException as err:
            raise OSError(
                f"USD could not write {target.name}: {' '.join(str(err).split())}"
            ) from err
        if not ok:
            raise OSError(f"USD could not write {target.name}")
    # A stage that had the old file open would otherwise keep serving it from Sdf's layer cache.
    stale = Sdf.Layer.Find(str(target))
    if stale:
        stale.Reload()

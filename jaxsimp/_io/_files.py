"""Atomic output files: write beside the target under a hidden temporary name, then rename.

`os.replace` within one folder is atomic on POSIX and Windows, so a reader sees the old file or
the whole new one, and a failed or interrupted write leaves the target untouched and no
temporary behind. Every writer of both packages goes through here: point and mesh files, USD
layers, the `.apca` files and point caches of `apca`, and the CLIs' JSON reports.

A temporary is named `.TARGET.<pid>-<hex>.tmp[suffix]`. Only SIGKILL (or a power cut) leaves one
behind; the next write of TARGET removes those whose writer process is gone (`os.kill(pid, 0)`
finds no process), so a live concurrent writer of the same target is never disturbed. Errors
name the target, never the temporary.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import re
import secrets
import shutil
from collections.abc import Callable, Iterator
from typing import IO, Any


def temporary_sibling(target: str | os.PathLike, *, suffix: str = "") -> pathlib.Path:
    """A fresh hidden name in the target's folder (same file system, so renaming is atomic):
    `.TARGET.<pid>-<hex>.tmp[suffix]`, the pid being this process's.

    suffix: appended to the name, e.g. ".usdc" for writers that choose the format by suffix.
    """
    target = pathlib.Path(target)
    return target.parent / f".{target.name}.{os.getpid()}-{secrets.token_hex(6)}.tmp{suffix}"


def remove_stale_temporaries(target: str | os.PathLike) -> list[pathlib.Path]:
    """Remove the temporaries of `target` (files or folders) that a dead process left behind.

    A temporary whose pid is this process or a live one is kept. Returns the paths removed;
    an unreadable folder or a temporary that cannot be removed is skipped silently (the write
    that follows reports what is wrong with the folder).
    """
    target = pathlib.Path(target)
    folder = target.parent
    pattern = re.compile(re.escape(f".{target.name}.") + r"(\d+)-[0-9a-f]{12}\.tmp(\.\w+)?")
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match is None or _alive(int(match[1])):
            continue
        path = folder / entry.name
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                path.unlink()
        if not os.path.lexists(path):
            removed.append(path)
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid() or os.name == "nt":  # Windows' os.kill(pid, 0) would send Ctrl-C
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):  # PermissionError: it runs, as another user
        return True
    return True


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, *, suffix: str = "") -> Iterator[pathlib.Path]:
    """Yield a temporary sibling path to write; on success it is renamed onto `target`.

    For libraries that write by path (NumPy, trimesh, USD). Raises what the writer raises, or
    `OSError` when the rename fails; an `OSError` names `target`, never the temporary. The
    temporary is removed in every failing case; stale ones of dead writers first.
    """
    target = pathlib.Path(target)
    remove_stale_temporaries(target)
    tmp = temporary_sibling(target, suffix=suffix)
    done = False
    try:
        yield tmp
        os.replace(tmp, target)
        done = True
    except OSError as err:
        raise naming_target(err, tmp, target) from err
    finally:
        if not done:  # on a read-only file system even a missing name fails (EROFS): that
            with contextlib.suppress(OSError):  # would hide the error that matters
                tmp.unlink(missing_ok=True)


def naming_target(err: OSError, tmp: pathlib.Path, target: pathlib.Path) -> OSError:
    """`err` with the temporary `tmp` replaced by `target` in its file name and message."""
    if err.errno is not None and err.strerror:
        name = err.filename
        if name is None or _names(name, tmp):
            name = os.fspath(target)
        other = err.filename2  # os.replace(tmp, target) names both: keep the target once
        if other is not None and (_names(other, tmp) or _names(other, target)):
            other = None
        return OSError(err.errno, err.strerror, name, None, other)
    text = str(err).replace(os.fspath(tmp), os.fspath(target)).replace(tmp.name, target.name)
    return OSError(text)


def _names(name: Any, tmp: pathlib.Path) -> bool:
    text = os.fsdecode(name) if isinstance(name, (str, bytes, os.PathLike)) else str(name)
    return pathlib.Path(text).name == tmp.name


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

    Raises `OSError` naming `target` when USD cannot write the temporary or the rename fails.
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

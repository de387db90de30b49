"""The command-line core that the `jaxsimp` and `apca` tools share.

One help formatter (defaults shown where there are defaults), one `--debug` switch accepted
before or after the command, one mapping of failures to exit codes (0 success; 1 bad data or
a file that cannot be read or written, `JaxsimpError`/`OSError`; 2 bad usage, `ValueError`/
`TypeError` and argparse's own; 130 interrupted), one-line error messages, JSON reports
written atomically, and rich progress on stderr.

Every output path is checked by `check_output` before any work: one that is an input (or an
output folder that holds one), or has a format the command does not write, is bad usage (2);
one whose folder does not exist or cannot be written is refused (1). Folders are never
created, except the output folder itself of `apca decode -o DIR/` and `apca demo -o DIR`.

`configure_process` runs when the CLI package is imported, before NumPy or JAX load, because
both read their settings once at import:
- `OPENBLAS_NUM_THREADS=1` unless the caller set it: two OpenBLAS threads ran NumPy/SciPy
  linear algebra 20-40x slower than one on 2-core machines (benchmarks/results/points.txt is
  measured so).
- a persistent JAX compilation cache, so a second identical call does not compile again:
  `$JAXSIMP_CACHE_DIR/jax`, else `$XDG_CACHE_HOME/jaxsimp/jax`, else `~/.cache/jaxsimp/jax`;
  `JAXSIMP_CACHE_DIR=""` turns it off. Every compiled kernel is kept (JAX's defaults keep only
  those that took over a second to compile; ours take less, but there are hundreds).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import pathlib
import re
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any


def cache_dir() -> pathlib.Path | None:
    """Folder of the tools' persistent caches, or None when `JAXSIMP_CACHE_DIR` is empty."""
    explicit = os.environ.get("JAXSIMP_CACHE_DIR")
    if explicit is not None:
        return pathlib.Path(explicit).expanduser() if explicit else None
    base = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(base) / "jaxsimp"


def configure_process() -> None:
    """Thread count and JAX compilation cache, through the environment (see the module doc)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    folder = cache_dir()
    if folder is not None and "jax" not in sys.modules:
        os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(folder / "jax"))
        os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
        os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a default only where there is one (help texts state the computed ones)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default in (None, False, argparse.SUPPRESS):
            return action.help or ""
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors on one line (its own print the whole usage first)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see --help)\n")


def build_parser(prog: str, description: str) -> tuple[argparse.ArgumentParser, Any]:
    """A top-level parser with `--debug` and its subcommand table (`add_command` adds to it)."""
    parser = _Parser(prog=prog, description=description, formatter_class=HelpFormatter)
    parser.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    return parser, commands


def add_command(commands: Any, name: str, *, help: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A subcommand that also takes `--debug` after its name (`apca encode ... --debug`)."""
    sub = commands.add_parser(name, help=help, formatter_class=HelpFormatter, **kwargs)
    sub.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the full traceback of an error",
    )
    return sub


def cli_main(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse `argv`, run the chosen command's `run(args) -> int`, map failures to exit codes."""
    from .._errors import JaxsimpError

    argv = _joined_ranges(sys.argv[1:] if argv is None else list(argv))
    try:
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130
    name = f"{parser.prog} {args.command}"
    try:
        with warnings.catch_warnings():
            # A library warning (e.g. jaxsimp.OutlierWarning) as one line, like an error.
            warnings.showwarning = lambda message, *_, **__: print(
                f"{name}: warning: {_one_line(message)}", file=sys.stderr
            )
            return args.run(args)
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    except (ValueError, TypeError) as exc:
        if args.debug:
            raise
        print(f"{name}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except (JaxsimpError, OSError) as exc:
        if args.debug:
            raise
        print(f"{name}: {_one_line(exc)}", file=sys.stderr)
        return 1


_NEGATIVE_RANGE = re.compile(r"-\d+:-?\d*")


def _joined_ranges(argv: list[str]) -> list[str]:
    """`--frames -5:` as `--frames=-5:`: argparse takes a value that starts with '-' for an
    option, so the option's own check (not "expected one argument") reports it."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if (
            arg.startswith("--")
            and "=" not in arg
            and i + 1 < len(argv)
            and _NEGATIVE_RANGE.fullmatch(argv[i + 1])
        ):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
        else:
            out.append(arg)
            i += 1
    return out


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror and exc.filename is not None:
        where = " -> ".join(
            str(name) if isinstance(name, int) else os.fsdecode(name)
            for name in (exc.filename, exc.filename2)
            if name is not None
        )
        return " ".join(f"{where}: {exc.strerror}".split())
    return " ".join(str(exc).split()) or type(exc).__name__


def check_output(
    path: str | os.PathLike | None,
    *,
    inputs: Sequence[str | os.PathLike] = (),
    outputs: Sequence[str | os.PathLike] = (),
    suffixes: Sequence[str] | None = None,
    formats: str | None = None,
    folder: bool = False,
    what: str = "-o",
) -> pathlib.Path | None:
    """Refuse an output path before any work is done; None passes (an option not given).

    Args:
        path: the output file, or the output folder when `folder`.
        inputs: paths the command reads; the output must be none of them (nor, as a folder,
            hold one).
        outputs: the command's other outputs, which this one must not overwrite either.
        suffixes: the suffixes the command writes, e.g. (".apca",); None accepts any.
        formats: how the error lists what is supported (default: the suffixes).
        folder: the output is a folder, created by the command (its parent must exist), or an
            existing one that must be writable; not a file.
        what: the option's name in messages, e.g. "--report".

    Raises:
        ValueError: the output is an input or another output, or has an unsupported suffix
            (exit code 2).
        OSError: the folder the output goes into does not exist, is not a folder or cannot be
            written; or a file output names a folder (exit code 1).
    """
    if path is None:
        return None
    out = pathlib.Path(path)
    text = os.fspath(path)
    for role, others in (("the input", inputs), ("the output", outputs)):
        for other in others:
            if _same_file(out, pathlib.Path(other)):
                raise ValueError(
                    f"{what} {text} is the same file as {role} {os.fspath(other)}; "
                    "refusing to overwrite it"
                )
            if folder and _inside(pathlib.Path(other), out):
                raise ValueError(
                    f"{what} {text} is a folder that holds {role} {os.fspath(other)}; "
                    "give another folder"
                )
    suffix = out.suffix.lower()
    if not folder and suffixes is not None and suffix not in suffixes:
        raise ValueError(
            f"{what} {text}: unsupported output format {suffix or '(no suffix)'!r}; "
            f"supported: {formats or ', '.join(suffixes)}"
        )
    parent = out.absolute().parent
    if not parent.exists():
        raise FileNotFoundError(f"{text}: folder {parent} does not exist")
    if not parent.is_dir():
        raise NotADirectoryError(f"{text}: {parent} is not a folder")
    if not os.access(parent, os.W_OK):
        raise PermissionError(f"{text}: folder {parent} is not writable")
    if folder and out.exists() and not out.is_dir():
        raise FileExistsError(f"{text}: exists and is not a folder")
    if folder and out.is_dir() and not os.access(out, os.W_OK):
        raise PermissionError(f"{text}: folder {out.absolute()} is not writable")
    if not folder and out.is_dir():
        raise IsADirectoryError(f"{text}: is a folder; give a file name")
    return out


def _same_file(a: pathlib.Path, b: pathlib.Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):  # either is missing (or not a path the system takes)
        return False


def _inside(path: pathlib.Path, folder: pathlib.Path) -> bool:
    return folder.resolve() in path.resolve().parents


def write_report(path: str | os.PathLike | None, report: dict[str, Any]) -> None:
    """Write `report` as indented JSON to `path` (nothing when None), atomically."""
    if not path:
        return
    from .._io._files import atomic_write

    atomic_write(path, lambda fh: fh.write(json.dumps(report, indent=2) + "\n"), mode="w")


def console(*, quiet: bool = False, stderr: bool = True):
    """A rich console, on stderr by default (progress and summaries; stdout stays for data).

    Off a terminal (a pipe, a file) it neither wraps nor cuts lines at 80 columns, so that grep
    finds whole lines.
    """
    from rich.console import Console

    out = Console(stderr=stderr, quiet=quiet)
    if not out.is_terminal:
        out = Console(stderr=stderr, quiet=quiet, soft_wrap=True, width=1 << 16)
    return out


def _progress_console(*, quiet: bool):
    """The console of spinners and bars: silent off a terminal, where a bar cannot redraw (rich
    would leave a blank line on stderr, before the one-line result or error)."""
    out = console(quiet=quiet)
    out.quiet = out.quiet or not out.is_terminal
    return out


@contextlib.contextmanager
def status(message: str, *, quiet: bool = False) -> Iterator[Callable[[str], None]]:
    """A spinner with a changing message; yields `update(message)`."""
    with _progress_console(quiet=quiet).status(message) as spinner:
        yield lambda text: spinner.update(text)


@contextlib.contextmanager
def steps(total: int, *, quiet: bool = False) -> Iterator[Callable[..., None]]:
    """A bar of `total` named steps; yields `advance(name)`, called as each step starts
    (`advance(text, step=0)` only shows `text`: a status within the current step)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description:<22}"),
        BarColumn(),
        TimeElapsedColumn(),
        console=_progress_console(quiet=quiet),
        transient=True,
    ) as bar:
        task = bar.add_task("start", total=total)
        yield lambda name, step=1: bar.update(task, advance=step, description=name)

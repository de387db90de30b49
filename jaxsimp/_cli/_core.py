"""The command-line core that the `jaxsimp` and `apca` tools share.

One help formatter (defaults shown where there are defaults), one `--debug` switch accepted
before or after the command, one mapping of failures to exit codes (0 success; 1 bad data or
a file that cannot be read or written, `JaxsimpError`/`OSError`; 2 bad usage, `ValueError`/
`TypeError` and argparse's own; 130 interrupted), one-line error messages, JSON reports
written atomically, and rich progress on stderr.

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


def build_parser(prog: str, description: str) -> tuple[argparse.ArgumentParser, Any]:
    """A top-level parser with `--debug` and its subcommand table (`add_command` adds to it)."""
    parser = argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=HelpFormatter
    )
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

    args = parser.parse_args(argv)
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


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def write_report(path: str | os.PathLike | None, report: dict[str, Any]) -> None:
    """Write `report` as indented JSON to `path` (nothing when None), atomically."""
    if not path:
        return
    from .._io._files import atomic_write

    atomic_write(path, lambda fh: fh.write(json.dumps(report, indent=2) + "\n"), mode="w")


def console(*, quiet: bool = False):
    """A rich console on stderr (progress and summaries; stdout stays for data)."""
    from rich.console import Console

    return Console(stderr=True, quiet=quiet)


@contextlib.contextmanager
def status(message: str, *, quiet: bool = False) -> Iterator[Callable[[str], None]]:
    """A spinner with a changing message; yields `update(message)`."""
    with console(quiet=quiet).status(message) as spinner:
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
        console=console(quiet=quiet),
        transient=True,
    ) as bar:
        task = bar.add_task("start", total=total)
        yield lambda name, step=1: bar.update(task, advance=step, description=name)

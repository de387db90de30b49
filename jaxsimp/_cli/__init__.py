"""The `jaxsimp` command line (`jaxsimp simplify | reconstruct | lod`); uses only public names.

Importing this package sets the process up before NumPy or JAX load (`_core.configure_process`).
"""

from ._core import configure_process

configure_process()

from ._main import main  # noqa: E402  (after the environment is set)

__all__ = ["main"]

"""Shared fixtures. jaxtyping shape annotations are checked at runtime under pytest only."""

import os
import pathlib

# Two OpenBLAS threads ran 20-40x slower than one on these 2-core machines.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from jaxtyping import install_import_hook

# The packages load their modules lazily; EAGER_IMPORT (lazy_loader's switch) loads them all
# now, while the hook is installed, so every module is checked. Subprocesses stay lazy.
os.environ["EAGER_IMPORT"] = "1"
with install_import_hook(["jaxsimp", "apca"], "beartype.beartype"):
    import apca
    import jaxsimp
    import jaxsimp.internal

    for _package in (apca, jaxsimp, jaxsimp.internal):
        for _name in _package.__all__:
            getattr(_package, _name)
del os.environ["EAGER_IMPORT"]

import pytest

DATA = pathlib.Path(
    os.environ.get("JAXSIMP_DATA", pathlib.Path(__file__).parents[1] / ".." / "shared" / "data")
)


@pytest.fixture(scope="session")
def data_dir() -> pathlib.Path:
    """../shared/data, or a skip when it is absent (the core suite never needs it)."""
    if not DATA.is_dir():
        pytest.skip(f"shared data folder {DATA} is absent")
    return DATA

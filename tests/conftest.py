"""Shared fixtures. jaxtyping shape annotations are checked at runtime under pytest only."""

import os
import pathlib

# Two OpenBLAS threads ran 20-40x slower than one on these 2-core machines (DESIGN.md §5).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from jaxtyping import install_import_hook

with install_import_hook(["jaxsimp", "apca"], "beartype.beartype"):
    import apca
    import jaxsimp  # noqa: F401

    # apca imports its modules lazily: load them all under the hook, so they are checked too.
    for _name in apca.__all__:
        getattr(apca, _name)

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

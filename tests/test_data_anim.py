"""Data-backed: every shared animation round-trips through the CLI.

Skipped without ../shared/data.
"""

import json

import numpy as np
import pytest

import apca
from apca._cli import main
from apca._connectivity import canonical_faces

SEQUENCES = ["chickenCrossing", "horse-gallop", "pcow", "pdance"]


@pytest.mark.data
@pytest.mark.parametrize("name", SEQUENCES)
def test_cli_round_trip_and_eval(name, data_dir, tmp_path, capsys):
    src = data_dir / "anim" / f"{name}.npz"
    if not src.is_file():
        pytest.skip(f"{src} is absent")
    out, back = tmp_path / "a.apca", tmp_path / "back.npz"
    assert main(["encode", str(src), "-o", str(out), "--kg", "1.0"]) == 0
    assert main(["decode", str(out), "-o", str(back)]) == 0
    capsys.readouterr()
    assert main(["eval", str(src), str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    x = np.load(src)["vertices"].astype(np.float64)
    y = apca.read_animation(back).frames.astype(np.float64)
    kg = 100 * np.linalg.norm(x - y) / np.linalg.norm(x - x.mean(axis=1, keepdims=True))
    assert report["kg"] == pytest.approx(kg, rel=1e-9) and kg <= 1.0
    np.testing.assert_array_equal(  # the same oriented triangles (spec §6.6)
        canonical_faces(apca.read_animation(back).faces), canonical_faces(np.load(src)["faces"])
    )

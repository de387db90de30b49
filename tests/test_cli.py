"""The apca command line: exit codes, one-line errors, reports, and agreement with NumPy."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import apca
import jaxsimp
from apca._cli import main


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    frames, faces = jaxsimp.procedural_animation(n_frames=24, rings=8, segments=6, shear=0.1)
    path = tmp_path_factory.mktemp("clip") / "clip.npz"
    np.savez(path, vertices=frames, faces=faces)
    return path, frames, faces


def _independent_kg(x, y):
    x = x.astype(np.float64)
    centroid = x.mean(axis=1, keepdims=True)
    return 100 * np.sqrt(((x - y) ** 2).sum()) / np.sqrt(((x - centroid) ** 2).sum())


def test_encode_info_eval_decode(tmp_path, clip, capsys):
    src, frames, faces = clip
    out = tmp_path / "c.apca"
    assert (
        main(
            [
                "encode",
                str(src),
                "-o",
                str(out),
                "--kg",
                "0.4",
                "--report",
                str(tmp_path / "r.json"),
            ]
        )
        == 0
    )
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["bytes"] == out.stat().st_size and report["errors_percent"]["kg"] <= 0.4
    capsys.readouterr()
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 24 and info["vertices"] == 48 and info["faces"] == len(faces)
    assert main(["eval", str(src), str(out), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    decoded = apca.decode_frames(apca.read(out))
    assert ev["kg"] == pytest.approx(_independent_kg(frames, decoded.astype(np.float64)), rel=1e-9)
    assert ev["bpvf"] == pytest.approx(8 * out.stat().st_size / (24 * 48))
    for target in ("d.npz", "d.pc2", "d.mdd", "objs/"):
        assert main(["decode", str(out), "-o", str(tmp_path / target)]) == 0
        back = apca.read_animation(tmp_path / target).frames
        np.testing.assert_allclose(back, decoded, atol=1e-6)
    assert main(["decode", str(out), "-o", str(tmp_path / "part.npz"), "--frames", "5:9"]) == 0
    np.testing.assert_array_equal(apca.read_animation(tmp_path / "part.npz").frames, decoded[5:9])


def test_bases_and_no_affine_options(tmp_path, clip):
    src, _, _ = clip
    out = tmp_path / "b.apca"
    assert (
        main(["encode", str(src), "-o", str(out), "--bases", "3,0,2", "--no-affine", "--fps", "30"])
        == 0
    )
    rec = apca.read(out)
    assert rec.n_bases == (3, 0, 2) and rec.fps == 30.0 and np.array_equal(rec.affine[3], np.eye(4))


def test_no_faces_leaves_out_the_faces_and_still_meets_the_target(tmp_path, clip):
    src, frames, faces = clip
    for stream in ([], ["--stream"]):
        out = tmp_path / "n.apca"
        assert main(["encode", str(src), "-o", str(out), "--kg", "0.4", "--no-faces"] + stream) == 0
        rec = apca.read(out)
        assert apca.info(out.read_bytes())["faces"] == 0 and rec.faces is None
        assert (
            0.85 * 0.4 <= _independent_kg(frames, apca.decode_frames(rec).astype(np.float64)) <= 0.4
        )


@pytest.mark.parametrize(
    "argv, code, message",
    [
        (["encode", "missing.npz", "-o", "x.apca"], 1, "missing.npz"),
        (["info", "missing.apca"], 1, "missing.apca: cannot read"),
        (["encode", "CLIP", "-o", "OUT", "--bases", "1,2,999"], 2, "bases must be three integers"),
        (["decode", "BAD", "-o", "x.npz"], 1, "bad magic"),
    ],
)
def test_errors_are_one_line_with_exit_code(tmp_path, clip, capsys, argv, code, message):
    (tmp_path / "bad.apca").write_bytes(b"XXXX" + bytes(40))
    argv = [
        {
            "CLIP": str(clip[0]),
            "OUT": str(tmp_path / "o.apca"),
            "BAD": str(tmp_path / "bad.apca"),
        }.get(a, a)
        for a in argv
    ]
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "o.apca").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["encode", "a", "-o", "b", "--kg", "-1"],
        ["encode", "a", "-o", "b", "--kg", "1", "--bases", "1,1,1"],
        ["decode", "a", "-o", "b", "--frames", "x"],
        [],
    ],
)
def test_usage_errors_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


def test_demo_and_module_entry_point(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))

    def run(*a):
        return subprocess.run(
            [sys.executable, "-m", "apca", *a], capture_output=True, text=True, timeout=300, env=env
        )

    proc = run("demo", "--frames", "12", "-o", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "bpvf" in proc.stdout and (tmp_path / "kg0.5.apca").is_file()
    proc = run("--help")
    assert proc.returncode == 0 and "encode" in proc.stdout

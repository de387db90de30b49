"""The apca command line: exit codes, one-line errors, reports, and agreement with NumPy; the
output checks of both CLIs (apca and jaxsimp), made before any work."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import apca
import jaxsimp
from apca._cli import main
from jaxsimp._cli import main as jaxsimp_main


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


# -- outputs: refused before any work --------------------------------------------------------


def _no_work(monkeypatch):
    """Readers that fail the test: a command that starts its work before refusing fails."""

    def work(*args, **kwargs):
        raise AssertionError("the command started its work")

    for name in ("read_animation", "read_animation_header", "read", "read_usd_animation"):
        monkeypatch.setattr(apca, name, work)
    monkeypatch.setattr(jaxsimp, "read_points", work)
    monkeypatch.setattr(jaxsimp, "procedural_animation", work)


OUTPUT_CASES = [
    # the output is an input
    ("apca", ["encode", "IN.npz", "-o", "IN.npz"], 2, ["IN.npz is the same file as the input"]),
    ("apca", ["encode", "IN.pc2", "-o", "./IN.pc2"], 2, ["same file as the input", "IN.pc2"]),
    ("apca", ["encode", "LINK.npz", "-o", "IN.npz"], 2, ["same file as the input LINK.npz"]),
    ("apca", ["decode", "IN.apca", "-o", "IN.apca"], 2, ["same file as the input"]),
    ("apca", ["decode", "IN.apca", "-o", "TMP"], 2, ["folder that holds the input", "IN.apca"]),
    ("apca", ["encode", "IN.npz", "-o", "o.apca", "--report", "o.apca"], 2, ["as the output"]),
    ("apca", ["decode", "IN.apca", "-o", "o.npz", "--report", "IN.apca"], 2, ["--report"]),
    ("jaxsimp", ["simplify", "IN.npz", "-o", "IN.npz"], 2, ["same file as the input"]),
    ("jaxsimp", ["reconstruct", "m_lod1.ply", "-o", "m.ply", "--levels", "3"], 2, ["m_lod1"]),
    # formats the command does not write
    ("apca", ["encode", "IN.npz", "-o", "x.npz"], 2, ["'.npz'", "supported: .apca"]),
    ("apca", ["decode", "IN.apca", "-o", "x.stl"], 2, ["'.stl'", ".mdd", ".usdc", "folder"]),
    ("apca", ["decode", "IN.apca", "-o", "x.obj"], 2, ["'.obj'", "per-frame .obj files"]),
    ("jaxsimp", ["simplify", "IN.npz", "-o", "x.usda"], 2, ["'.usda'", ".ply"]),
    ("jaxsimp", ["reconstruct", "IN.npz", "-o", "x.stl"], 2, ["'.stl'", ".glb"]),
    # a folder that does not exist, is a file, or cannot be written
    ("apca", ["encode", "IN.npz", "-o", "nope/x.apca"], 1, ["nope/x.apca: folder", "nope"]),
    ("apca", ["encode", "IN.npz", "-o", "o.apca", "--report", "nope/r.json"], 1, ["nope"]),
    ("apca", ["decode", "IN.apca", "-o", "nope/x.mdd"], 1, ["does not exist"]),
    ("apca", ["decode", "IN.apca", "-o", "nope/frames/"], 1, ["does not exist"]),
    ("apca", ["decode", "IN.apca", "-o", "o.npz", "--report", "RO/r.json"], 1, ["not writable"]),
    ("apca", ["decode", "IN.apca", "-o", "RO/x.usdc"], 1, ["RO/x.usdc: folder", "not writable"]),
    ("apca", ["encode", "IN.npz", "-o", "IN.pc2/x.apca"], 1, ["IN.pc2 is not a folder"]),
    ("apca", ["demo", "-o", "nope/sub"], 1, ["does not exist"]),
    ("jaxsimp", ["simplify", "IN.npz", "-o", "nope/x.ply"], 1, ["does not exist"]),
    ("jaxsimp", ["simplify", "IN.npz", "-o", "x.ply", "--report", "RO/r.json"], 1, ["RO"]),
    ("jaxsimp", ["reconstruct", "IN.npz", "-o", "nope/x.glb"], 1, ["does not exist"]),
    ("jaxsimp", ["lod", "IN.npz", "-o", "nope/x.usda"], 1, ["does not exist"]),
    ("jaxsimp", ["lod", "IN.npz", "-o", "RO/x.usdc"], 1, ["not writable"]),
]


@pytest.mark.parametrize("tool, argv, code, message", OUTPUT_CASES)
def test_outputs_are_refused_before_any_work(
    tmp_path, monkeypatch, capsys, tool, argv, code, message
):
    for name in ("IN.npz", "IN.pc2", "IN.apca", "m_lod1.ply"):
        (tmp_path / name).write_bytes(b"input " + name.encode())
    (tmp_path / "LINK.npz").symlink_to(tmp_path / "IN.npz")
    read_only = tmp_path / "RO"
    read_only.mkdir(mode=0o555)
    if os.geteuid() == 0:  # root writes anyway: answer as the kernel answers other users
        access = os.access
        monkeypatch.setattr(
            os, "access", lambda p, m: access(p, m) and not (m & os.W_OK and p == read_only)
        )
    _no_work(monkeypatch)
    before = {p.name: os.stat(p, follow_symlinks=False) for p in tmp_path.iterdir()}
    monkeypatch.chdir(tmp_path)
    argv = [str(tmp_path) if a == "TMP" else a for a in argv]
    assert (main if tool == "apca" else jaxsimp_main)(argv) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for part in message:
        assert part in err, err
    after = {p.name: os.stat(p, follow_symlinks=False) for p in tmp_path.iterdir()}
    assert after == before  # nothing written, nothing replaced


def test_decoded_range_keeps_its_frame_times(tmp_path, clip):
    src = clip[0]
    out = tmp_path / "c.apca"
    assert main(["encode", str(src), "-o", str(out), "--bases", "2,2,2", "--fps", "30"]) == 0
    mdd = tmp_path / "part.mdd"
    assert main(["decode", str(out), "-o", str(mdd), "--frames", "10:20"]) == 0
    times = np.fromfile(mdd, dtype=">f4", count=10, offset=8)
    np.testing.assert_allclose(times, np.arange(10, 20) / 30, rtol=1e-6)


def test_an_unreachable_budget_is_a_data_error(tmp_path, clip, capsys):
    out = tmp_path / "c.apca"
    assert main(["encode", str(clip[0]), "-o", str(out), "--bpvf", "0.01"]) == 1
    err = capsys.readouterr().err
    assert "bpvf 0.01" in err and err.count("\n") == 1 and not out.exists()


def test_a_negative_frame_range_is_a_clear_usage_error(capsys):
    for argv in (["decode", "a.apca", "-o", "b.npz"], ["encode", "a.usda", "-o", "b.apca"]):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--frames", "-5:"])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert "non-negative integers" in err and "'-5:'" in err
        assert "expected one argument" not in err

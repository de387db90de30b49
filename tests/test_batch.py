"""Batches on a real Dask cluster (processes): encode_many / decode_many / eval_many, the
manifest's resume (a SIGKILLed `apca encode-many` re-run to the same bytes and entries), bad
clips, and the library summary."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import apca
import jaxsimp
from apca._cli import main

SHAPES = [(20, 8, 6), (30, 10, 8), (24, 6, 6), (16, 8, 6), (28, 8, 8), (18, 6, 8)]


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as c,
    ):
        yield c


def _clip(path, n_frames, rings, segments, seed):
    frames, faces = jaxsimp.procedural_animation(
        n_frames=n_frames, rings=rings, segments=segments, seed=seed
    )
    apca.write_animation(path, frames, faces=faces, fps=24.0)
    return frames, faces


def _library(folder, n, *, bad=False):
    folder.mkdir()
    paths = []
    for i in range(n):
        f, r, s = SHAPES[i % len(SHAPES)]
        sub = folder / ("a" if i % 2 else "b")
        sub.mkdir(exist_ok=True)
        paths.append(sub / f"clip{i:02d}.npz")
        _clip(paths[-1], f + i % 5, r, s, i)
    if bad:
        paths.append(folder / "b" / "broken.npz")
        paths[-1].write_bytes(b"not a zip archive")
    return paths


@pytest.fixture(scope="module")
def library(tmp_path_factory, client):
    """Six clips and a broken file, encoded once at KG 0.5 % (most tests read the result)."""
    root = tmp_path_factory.mktemp("lib")
    paths = _library(root / "in", 6, bad=True)
    result = apca.encode_many(paths, root / "out", client=client, kg=0.5)
    return paths, root / "out", result


def _entries(out):
    return {c["input"]: c for c in json.loads((out / "manifest.json").read_text())["clips"]}


def test_a_bad_file_is_reported_and_the_others_are_done(library):
    paths, out, result = library
    assert [c["status"] for c in result.clips] == ["ok"] * 6 + ["failed"]
    bad = result.failed
    assert len(bad) == 1 and bad[0]["input"] == os.fspath(paths[-1].absolute())
    assert "not an .npz (zip) archive" in bad[0]["error"] and "\n" not in bad[0]["error"]
    for path, entry in zip(paths[:6], result.clips):
        # Outputs keep the inputs' layout below their common folder.
        rel = path.relative_to(paths[0].parents[1]).with_suffix(".apca")
        assert entry["output"] == os.fspath(rel)
        data = (out / rel).read_bytes()
        assert entry["hash"] == hashlib.sha256(path.read_bytes()).hexdigest()
        assert entry["bytes"] == len(data)
        assert entry["bpvf"] == pytest.approx(8 * len(data) / (entry["frames"] * entry["vertices"]))
        assert entry["errors_percent"]["kg"] <= 0.5
    # A worker's file is the one the public encoder makes in this process.
    anim = apca.read_animation(paths[1])
    assert (out / result.clips[1]["output"]).read_bytes() == apca.encode(
        anim.frames, faces=anim.faces, fps=24.0, kg=0.5
    )
    assert _entries(out).keys() == {os.fspath(p.absolute()) for p in paths}


def test_a_rerun_skips_what_is_done_and_redoes_what_changed(tmp_path, client):
    paths = _library(tmp_path / "in", 3)
    out = tmp_path / "out"
    first = apca.encode_many(paths, out, client=client, kg=1.0)
    manifest = (out / "manifest.json").read_bytes()
    again = apca.encode_many(paths, out, client=client, kg=1.0)
    assert again.skipped == 3 and (out / "manifest.json").read_bytes() == manifest
    # New content in one input: that clip alone is redone.
    _clip(paths[1], 25, 8, 6, 99)
    changed = apca.encode_many(paths, out, client=client, kg=1.0)
    assert [bool(c.get("skipped")) for c in changed.clips] == [True, False, True]
    assert changed.clips[1]["hash"] != first.clips[1]["hash"]
    assert changed.clips[1]["frames"] == 25
    # A removed output is redone; other options redo every clip.
    (out / first.clips[0]["output"]).unlink()
    assert [
        bool(c.get("skipped")) for c in apca.encode_many(paths, out, client=client, kg=1.0).clips
    ] == [False, True, True]
    assert apca.encode_many(paths, out, client=client, kg=0.5).skipped == 0


def test_killed_run_resumes_to_the_same_bytes_and_manifest(tmp_path, client):
    paths = _library(tmp_path / "in", 14)
    paths.append(tmp_path / "in" / "b" / "zz-broken.npz")
    paths[-1].write_bytes(b"PK\x03\x04 but no archive")
    reference = apca.encode_many(paths, tmp_path / "ref", client=client, kg=0.5)
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "apca",
        "encode-many",
        os.fspath(tmp_path / "in" / "*" / "*.npz"),
    ]
    command += ["-o", os.fspath(out), "--kg", "0.5", "--scheduler", client.scheduler.address]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    seen = 0
    while proc.poll() is None and seen < 3:
        try:
            seen = len(json.loads((out / "manifest.json").read_text())["clips"])
        except (OSError, ValueError):
            pass
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL, proc.communicate()
    partial = _entries(out)
    assert 3 <= len(partial) < len(paths)
    for entry in partial.values():  # what the manifest says is done is whole
        if entry["status"] == "ok":
            assert (out / entry["output"]).read_bytes() == (
                tmp_path / "ref" / entry["output"]
            ).read_bytes()
    for f in out.rglob("*.apca"):  # any output there is whole (written atomically)
        assert f.read_bytes() == (tmp_path / "ref" / f.relative_to(out)).read_bytes()
    done = subprocess.run(command + ["--json"], capture_output=True, text=True)
    assert done.returncode == 1, done.stderr
    assert "zz-broken.npz" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    report = json.loads(done.stdout)
    assert report["skipped"] >= sum(e["status"] == "ok" for e in partial.values())
    assert report["failed"] == 1 and report["clips"] == len(paths)
    strip = lambda e: {k: v for k, v in e.items() if k != "seconds"}  # noqa: E731
    assert {k: strip(v) for k, v in _entries(out).items()} == {
        k: strip(v) for k, v in _entries(tmp_path / "ref").items()
    }
    for c in reference.clips[:-1]:
        assert (out / c["output"]).read_bytes() == (tmp_path / "ref" / c["output"]).read_bytes()
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]


def test_decode_many_and_eval_many_and_the_library_summary(tmp_path, library, client, capsys):
    paths, out, result = library
    ok = [c for c in result.clips if c["status"] == "ok"]
    decoded = apca.decode_many(
        [out / c["output"] for c in ok], tmp_path / "dec", frames=(2, 12), client=client
    )
    assert not decoded.failed
    for c, d in zip(ok, decoded.clips):
        want = apca.decode_frames(apca.read(out / c["output"]), 2, 12)
        got = apca.read_animation(tmp_path / "dec" / d["output"])
        np.testing.assert_array_equal(got.frames, want)
    assert apca.decode_many(
        [out / c["output"] for c in ok], tmp_path / "dec", frames=(2, 12), client=client
    ).skipped == len(ok)
    evaluated = apca.eval_many(out, client=client)
    ok = sorted(ok, key=lambda c: c["input"])  # the manifest's order
    assert [e["input"] for e in evaluated.clips] == [c["input"] for c in ok]
    for c, e in zip(ok, evaluated.clips):
        for k in ("kg", "rms", "max"):
            assert e["errors_percent"][k] == pytest.approx(c["errors_percent"][k], rel=1e-5)
    assert main(["info", os.fspath(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    vf = sum(c["frames"] * c["vertices"] for c in ok)
    size = sum(c["bytes"] for c in ok)
    assert (summary["clips"], summary["ok"], summary["failed"]) == (7, 6, 1)
    assert (summary["bytes"], summary["raw_float32_bytes"]) == (size, 12 * vf)
    assert summary["ratio"] == pytest.approx(12 * vf / size)
    assert summary["worst_errors_percent"]["kg"] == max(c["errors_percent"]["kg"] for c in ok)
    assert [c["output"] for c in summary["per_clip"]] == [c["output"] for c in ok]


def test_cli_usage_errors(tmp_path, capsys):
    assert (
        main(["encode-many", os.fspath(tmp_path / "*.pc2"), "-o", os.fspath(tmp_path / "o")]) == 2
    )
    assert "matches no file" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["encode-many", "a.npz", "-o", "o", "--workers", "0"])
    assert exit_.value.code == 2
    with pytest.raises(ValueError, match="stream"):
        apca.encode_many(["a.npz"], tmp_path / "o", bases=(2, 2, 2), stream=True)


def test_clips_above_stream_bytes_go_through_the_streaming_encoder(tmp_path, client):
    paths = _library(tmp_path / "in", 2)
    small = 12 * 20 * 48  # clip 0: 20 frames × 48 vertices; clip 1: 31 × 80
    result = apca.encode_many(paths, tmp_path / "out", client=client, stream_bytes=small, chunk=8)
    assert [c["streamed"] for c in result.clips] == [False, True]
    for path, c in zip(paths, result.clips):
        record = apca.read(tmp_path / "out" / c["output"])
        kg = jaxsimp.kg_error(apca.read_animation(path).frames, apca.decode_frames(record))
        assert kg == pytest.approx(c["errors_percent"]["kg"], rel=1e-6) and kg <= 0.5


def test_reorder_is_forwarded_and_errors_follow_the_traversal_order(tmp_path, client):
    paths = _library(tmp_path / "in", 2)
    small = 12 * 20 * 48  # clip 1 streams, clip 0 does not
    out = tmp_path / "out"
    result = apca.encode_many(paths, out, client=client, reorder=True, stream_bytes=small, chunk=8)
    assert [c["status"] for c in result.clips] == ["ok", "ok"]
    evaluated = {e["input"]: e for e in apca.eval_many(out, client=client).clips}
    for path, c in zip(paths, result.clips):
        e = evaluated[c["input"]]
        anim = apca.read_animation(path)
        record = apca.read(out / c["output"])
        assert apca.info((out / c["output"]).read_bytes())["reordered"]
        original = anim.frames[:, apca.traversal_order(anim.faces, anim.frames.shape[1])]
        kg = jaxsimp.kg_error(original, apca.decode_frames(record))
        assert kg == pytest.approx(c["errors_percent"]["kg"], rel=1e-6) and kg <= 0.5
        assert e["errors_percent"]["kg"] == pytest.approx(kg, rel=1e-6)
    with pytest.raises(ValueError, match="reorder"):
        apca.encode_many(paths, tmp_path / "o2", reorder=True, faces=False)

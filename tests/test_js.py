"""The independent JavaScript decoder (codec/js/) under Node: its own suite over every vector of
spec/vectors/, the same frames as the Python decoder on files encoded here, and the viewer page
in a real headless Chromium."""

import contextlib
import functools
import http.server
import json
import pathlib
import shutil
import subprocess
import threading

import numpy as np
import pytest

import apca
import jaxsimp

ROOT = pathlib.Path(__file__).parents[1]
JS = ROOT / "codec" / "js"


def _node_or_skip() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (CI installs Node 20; the JS decoder needs it)")
    return node


@pytest.fixture(scope="session")
def node() -> str:
    """The node executable, with codec/js's npm dependencies installed (`npm ci` when absent)."""
    exe = _node_or_skip()
    if not (JS / "node_modules" / "fzstd").is_dir():
        npm = shutil.which("npm")
        assert npm is not None, "node without npm: cannot install codec/js's dependencies"
        run = subprocess.run(
            [npm, "ci", "--no-audit", "--no-fund"], cwd=JS, capture_output=True, text=True
        )
        assert run.returncode == 0, f"npm ci failed in {JS}:\n{run.stdout}\n{run.stderr}"
    return exe


def test_node_suite_passes(node):
    """codec/js/test/: every vector exact, every truncation and byte flip refused."""
    run = subprocess.run(
        [node, "--test", "test/"], cwd=JS, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stdout[-6000:] + run.stderr[-3000:]
    assert "# fail 0" in run.stdout
    passed = int(run.stdout.split("# pass ")[1].split()[0])
    assert passed >= len(json.loads((ROOT / "spec/vectors/vectors.json").read_text())) + 4


def _js_frames(node: str, path: pathlib.Path, shape: tuple[int, ...]) -> np.ndarray:
    out = path.with_suffix(".f32")
    run = subprocess.run(
        [node, str(JS / "cli.mjs"), "decode", str(path), str(out)], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    return np.fromfile(out, np.float32).reshape(shape)


@pytest.fixture(scope="module")
def clip():
    return jaxsimp.procedural_animation(n_frames=16, rings=6, segments=5, shear=0.1)


@pytest.mark.parametrize(
    "options",
    [
        {"faces": True, "kg": 0.5},  # format 1.1/1.2, mesh levels
        {"kg": 0.2, "affine": False},  # Morton order
    ],
    ids=["mesh", "morton"],
)
def test_js_decodes_what_python_encodes(node, clip, options, tmp_path):
    frames, faces = clip
    opts = dict(options)
    if opts.pop("faces", False):
        opts["faces"] = faces
    data = apca.encode(frames, **opts)
    path = tmp_path / "clip.apca"
    path.write_bytes(data)
    rec = apca.decode(data)
    want = apca.decode_frames(rec)
    got = _js_frames(node, path, want.shape)
    assert np.abs(got - want).max() <= 1e-6 * jaxsimp.bbox_diagonal(want)
    info = json.loads(
        subprocess.run(
            [node, str(JS / "cli.mjs"), "info", str(path)], capture_output=True, text=True
        ).stdout
    )
    assert (info["F"], info["V"], info["T"]) == (16, 30, len(faces) if "faces" in opts else 0)
    assert info["bpvf"] == pytest.approx(8 * len(data) / (16 * 30))


def test_js_decodes_a_skinned_file_python_encodes(node, tmp_path):
    """Format 1.4 (skin, corrective shapes in rest space) from the encoder, not a vector."""
    from jaxsimp.internal import skinned_character

    c = skinned_character(n_frames=20, n_joints=6, n_vertices=120)
    data = apca.encode(c.frames, faces=c.faces, kg=0.1, skin=c)  # the skinned file is smaller
    assert apca.info(data)["skin"]["B"] == 6
    path = tmp_path / "skinned.apca"
    path.write_bytes(data)
    want = apca.decode_frames(apca.decode(data))
    got = _js_frames(node, path, want.shape)
    assert np.abs(got - want).max() <= 1e-6 * jaxsimp.bbox_diagonal(want)


def test_js_decodes_keyed_joint_tracks_python_encodes(node, tmp_path, monkeypatch):
    """Format 1.6 (keys every 4 frames, §5.4) from the encoder: the interpolated tracks agree."""
    from apca import _encode
    from jaxsimp.internal import skinned_character

    c = skinned_character(n_frames=22, n_joints=6, n_vertices=120)
    monkeypatch.setattr(_encode, "SKIN_KEYS", (4,))
    data = apca.encode(c.frames, faces=c.faces, kg=0.5, skin=c)
    assert apca.info(data)["skin"]["keys"] == 4
    path = tmp_path / "keyed.apca"
    path.write_bytes(data)
    want = apca.decode_frames(apca.decode(data))
    got = _js_frames(node, path, want.shape)
    assert np.abs(got - want).max() <= 1e-6 * jaxsimp.bbox_diagonal(want)


def test_js_refuses_a_damaged_file(node, tmp_path):
    data = bytearray((ROOT / "spec/vectors/rd_context.apca").read_bytes())
    data[-3] ^= 0x10
    path = tmp_path / "bad.apca"
    path.write_bytes(bytes(data))
    run = subprocess.run(
        [node, str(JS / "cli.mjs"), "decode", str(path), str(tmp_path / "out.f32")],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 1 and "CRC-32" in run.stderr
    assert not (tmp_path / "out.f32").exists()


CHROMIUM = pathlib.Path("/usr/bin/chromium")


@contextlib.contextmanager
def _serve(root: pathlib.Path):
    """A localhost HTTP server of `root` (ES modules as text/javascript); yields its base URL."""

    class Handler(http.server.SimpleHTTPRequestHandler):
        extensions_map = {
            **http.server.SimpleHTTPRequestHandler.extensions_map,
            ".mjs": "text/javascript",
            ".js": "text/javascript",
        }

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Handler, directory=str(root))
    )
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def test_viewer_shows_the_decoded_frame_in_chromium(node, tmp_path):
    """viewer.html loads a vector and its reference, reaches frame t, and the mesh's buffer holds
    the Python decoder's frame t (within 1e-6 of the diagonal); the canvas shows the mesh."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is absent (Debian package chromium; .ci/run installs it)")
    name, t = "rd_mesh", 11
    data = (ROOT / f"spec/vectors/{name}.apca").read_bytes()
    want = apca.decode_frames(apca.decode(data))
    shot = tmp_path / f"viewer_{name}_frame{t}.png"
    out = tmp_path / "viewer.json"
    with _serve(ROOT) as base:
        url = (
            f"{base}/codec/js/viewer.html?file=/spec/vectors/{name}.apca"
            f"&ref=/spec/vectors/{name}.npz"
        )
        run = subprocess.run(
            [node, str(JS / "browser" / "check_viewer.mjs"), "--url", url, "--frame", str(t)]
            + ["--out", str(out), "--screenshot", str(shot), "--chromium", str(CHROMIUM)],
            capture_output=True,
            text=True,
            timeout=240,
        )
    assert run.returncode == 0, run.stdout + run.stderr
    print(run.stdout.strip())
    result = json.loads(out.read_text())
    got = np.asarray(result["positions"], np.float32).reshape(want.shape[1:])
    assert np.abs(got - want[t]).max() <= 1e-6 * jaxsimp.bbox_diagonal(want)
    info = result["info"]
    assert (info["F"], info["V"], info["frame"]) == (want.shape[0], want.shape[1], t)
    assert info["bpvf"] == pytest.approx(8 * len(data) / (want.shape[0] * want.shape[1]))
    assert info["targetKg"] == 0.5 and info["kg"] == pytest.approx(0.0, abs=1e-4)
    assert result["played"] > 0, "play did not advance the frame"
    pixels = result["pixels"]  # the decoded mesh on the left half, the reference on the right
    assert min(pixels["left"], pixels["right"]) > 0.005 * pixels["total"], pixels
    assert shot.stat().st_size > 1000 and not result["console"], result["console"]


def _hostile_variants(clip) -> dict[str, bytes]:
    """Files at the edges of spec §3, §6.3, §6.5 and §6.6 that a decoder must accept or refuse."""
    from apca import _container, _contexts, _search
    from apca._container import Chunk, pack, unpack

    frames, faces = clip
    saved, _search.CODECS = _search.CODECS, (3,)
    try:
        data = apca.encode(frames, faces=faces, kg=0.2)
        # L written one below the row's true bound: its largest class's L_c is then above L.
        write_row, varint = _contexts.write_row, _contexts.BlockWriter.varint
        first = []

        def short_bound(self, n):
            if first and first.pop():
                n -= 1
            varint(self, n)

        def row(writer, r, *args):
            first.append(int(np.abs(r).max(initial=0)) > 1)
            write_row(writer, r, *args)

        _contexts.write_row, _contexts.BlockWriter.varint = row, short_bound
        try:
            lc_above_l = apca.encode(frames, faces=faces, kg=0.2)
        finally:
            _contexts.write_row, _contexts.BlockWriter.varint = write_row, varint
    finally:
        _search.CODECS = saved
    assert apca.info(data)["entropy"] == 3 and lc_above_l != data
    minor, chunks = unpack(data)

    def rebuilt(flags=None, payloads=None):
        return pack(
            [
                Chunk(
                    c.type,
                    (payloads or {}).get(c.type, c.payload),
                    (flags or {}).get(c.type, c.required),
                )
                for c in chunks
            ],
            minor=minor,
        )

    mean = next(c.payload for c in chunks if c.type == _container.MEAN)
    leb = lambda n, k: bytes([((n >> 7 * i) & 0x7F) | (0x80 * (i < k - 1)) for i in range(k)])  # noqa: E731
    # FACES codec 2 (the tube above keeps codec 1): its first stated count made 14·T + 17.
    minor_t, traversal = unpack((ROOT / "spec/vectors/faces_mixed.apca").read_bytes())
    head = apca.info((ROOT / "spec/vectors/faces_mixed.apca").read_bytes())
    at = next(i for i, c in enumerate(traversal) if c.type == _container.FACES)
    face = traversal[at].payload
    end = 2 + next(i for i, b in enumerate(face[2:]) if b < 0x80) + 1
    assert head["faces_codec"] == 2
    over = face[:2] + leb(14 * head["faces"] + 17, 5) + face[end:]
    traversal[at] = Chunk(_container.FACES, over, traversal[at].required)
    # FACES codec 4: one vertex count too many (the first stated count + 1), and a truncation
    minor_s, sweep = unpack((ROOT / "spec/vectors/faces_vertex_order.apca").read_bytes())
    at = next(i for i, c in enumerate(sweep) if c.type == _container.FACES)
    face, flag = sweep[at].payload, sweep[at].required
    assert face[0] < 0x7F  # one varint byte: COUNT[0]'s count
    more = [*sweep[:at], Chunk(_container.FACES, bytes([face[0] + 1]) + face[1:], flag)]
    cut = [*sweep[:at], Chunk(_container.FACES, face[:-5], flag)]
    size = 0
    while mean[size] & 0x80:
        size += 1
    rest = mean[size + 1 :]
    h = sum((mean[i] & 0x7F) << (7 * i) for i in range(size + 1))
    return {
        "valid": (data, True),
        "padded_varint": (rebuilt(payloads={_container.MEAN: leb(h, 6) + rest}), True),
        "meta_flag_set": (rebuilt(flags={_container.META: True}), True),
        "varint_7_bytes": (rebuilt(payloads={_container.MEAN: leb(h, 7) + rest}), False),
        "varint_2_32": (rebuilt(payloads={_container.MEAN: leb(h + 2**32, 5) + rest}), False),
        "mean_flag_clear": (rebuilt(flags={_container.MEAN: False}), False),
        "faces_flag_clear": (rebuilt(flags={_container.FACES: False}), False),
        "lc_above_l": (lc_above_l, False),
        "faces_counts_over_bound": (pack(traversal, minor=minor_t), False),
        "sweep_vertex_counts": (pack(more + sweep[at + 1 :], minor=minor_s), False),
        "sweep_truncated": (pack(cut + sweep[at + 1 :], minor=minor_s), False),
        "sweep_valid": (pack(sweep, minor=minor_s), True),
    }


# What each decoder says (Python's, JS's), where the reason is the point of the variant.
_WHY = {
    "lc_above_l": ("L_c above its row's bound L", "above the row's L"),
    "faces_counts_over_bound": ("at most", "14·T + 16"),
    "sweep_vertex_counts": ("vertex counts", "vertex counts (COUNT)"),
    "varint_2_32": ("exceeds 32 bits", "above 2^32 - 1"),
    "mean_flag_clear": ("MEAN has its required flag clear", "MEAN: required flag clear"),
}


def test_python_and_js_agree_on_the_edges_of_the_spec(node, clip, tmp_path):
    """Each variant: both decoders refuse it, or both decode it to the same frames."""
    for name, (data, valid) in _hostile_variants(clip).items():
        path = tmp_path / f"{name}.apca"
        path.write_bytes(data)
        out = path.with_suffix(".f32")
        run = subprocess.run(
            [node, str(JS / "cli.mjs"), "decode", str(path), str(out)],
            capture_output=True,
            text=True,
        )
        if not valid:
            py, js = _WHY.get(name, ("", ""))
            with pytest.raises(apca.ApcaFormatError, match=py):
                apca.decode_frames(apca.decode(data))
            assert run.returncode == 1 and js in run.stderr, (name, run.stderr)
            assert not out.exists(), name
            continue
        want = apca.decode_frames(apca.decode(data))
        assert run.returncode == 0, (name, run.stderr)
        got = np.fromfile(out, np.float32).reshape(want.shape)
        assert np.abs(got - want).max() <= 1e-6 * jaxsimp.bbox_diagonal(want), name

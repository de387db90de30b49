"""The command-line core both tools share: exit codes, --debug on either side, atomic
reports, output checks, Ctrl-C, unwrapped output off a terminal, the process set-up before
NumPy loads, and the lazy public namespaces."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import jaxsimp
from jaxsimp.internal import (
    add_command,
    build_parser,
    check_output,
    cli_main,
    console,
    write_report,
)

ROOT = pathlib.Path(__file__).parents[1]


def _tool(run):
    parser, commands = build_parser("tool", "a test tool")
    add_command(commands, "go", help="run").set_defaults(run=run)
    return parser


@pytest.mark.parametrize(
    "exc, code, text",
    [
        (ValueError("--ratio must be in (0, 1], got 2"), 2, "tool go: error: --ratio must be"),
        (jaxsimp.PointFileError("x.ply: no such file"), 1, "tool go: x.ply: no such file"),
        (OSError(30, "Read-only file system"), 1, "tool go: [Errno 30] Read-only file system"),
        (KeyboardInterrupt(), 130, "tool go: interrupted"),
    ],
)
def test_failures_map_to_exit_codes_and_one_line(exc, code, text, capsys):
    def run(args):
        raise exc

    assert cli_main(_tool(run), ["go"]) == code
    err = capsys.readouterr().err
    assert err.startswith(text) and err.count("\n") == 1


def test_debug_is_accepted_before_and_after_the_command():
    def run(args):
        raise jaxsimp.JaxsimpError("bad data")

    for argv in (["--debug", "go"], ["go", "--debug"]):
        with pytest.raises(jaxsimp.JaxsimpError, match="bad data"):
            cli_main(_tool(run), argv)
    assert cli_main(_tool(lambda args: 0), ["go"]) == 0


def test_multi_line_messages_become_one_line(capsys):
    def run(args):
        raise jaxsimp.JaxsimpError("first line\n  second line")

    assert cli_main(_tool(run), ["go"]) == 1
    assert capsys.readouterr().err == "tool go: first line second line\n"


def test_report_is_written_whole_or_not_at_all(tmp_path):
    target = tmp_path / "r.json"
    write_report(target, {"a": 1, "b": [1.5, "x"]})
    assert json.loads(target.read_text()) == {"a": 1, "b": [1.5, "x"]}
    with pytest.raises(TypeError):
        write_report(target, {"a": object()})
    assert json.loads(target.read_text()) == {"a": 1, "b": [1.5, "x"]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]
    write_report(None, {"ignored": True})


def _fresh(code: str, **env) -> str:
    full = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "codec")]), **env)
    full.pop("EAGER_IMPORT", None)
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=full
    ).stdout.strip()


HEAVY = ("jax", "numba", "pxr", "trimesh", "scipy", "numpy")


def test_import_jaxsimp_loads_no_heavy_module():
    code = f"import sys, jaxsimp; print([m for m in {HEAVY!r} if m in sys.modules])"
    assert _fresh(code) == "[]"


def test_public_names_resolve_and_steps_live_in_internal():
    code = (
        "import jaxsimp, jaxsimp.internal as i; "
        "missing = [n for n in jaxsimp.__all__ if not hasattr(jaxsimp, n)]; "
        "missing += [n for n in i.__all__ if not hasattr(i, n)]; "
        "print(missing, 'octree_simplify' in jaxsimp.__all__, jaxsimp.__version__)"
    )
    assert _fresh(code) == "[] False 0.1.0"


def test_cli_sets_threads_and_compilation_cache_before_numpy(tmp_path):
    code = (
        "import os, sys, jaxsimp._cli; "
        "print('numpy' in sys.modules, os.environ['OPENBLAS_NUM_THREADS'], "
        "os.environ['JAX_COMPILATION_CACHE_DIR'])"
    )
    out = _fresh(code, JAXSIMP_CACHE_DIR=str(tmp_path))
    assert out == f"False 1 {tmp_path / 'jax'}"


def test_second_cli_call_reads_the_compilation_cache(tmp_path):
    rng = np.random.default_rng(0)
    p = rng.normal(size=(600, 3))
    np.savez(tmp_path / "s.npz", points=(p / np.linalg.norm(p, axis=1, keepdims=True)))
    cache = tmp_path / "cache"
    env = dict(os.environ, JAXSIMP_CACHE_DIR=str(cache), PYTHONPATH=os.pathsep.join([str(ROOT)]))
    env.pop("EAGER_IMPORT", None)
    cmd = [sys.executable, "-m", "jaxsimp", "reconstruct", str(tmp_path / "s.npz")]
    cmd += ["-o", str(tmp_path / "s.ply"), "--ratio", "0.3", "--quiet"]
    subprocess.run(cmd, check=True, env=env)
    entries = sorted(p.name for p in (cache / "jax").iterdir())
    assert entries and all(name.endswith("-cache") for name in entries)
    # JAX_LOG_COMPILES raises JAX's "cache hit" log line to a warning on stderr.
    again = subprocess.run(
        cmd, check=True, env=dict(env, JAX_LOG_COMPILES="1"), capture_output=True, text=True
    )
    hits = [line for line in again.stderr.splitlines() if "compilation cache hit" in line]
    assert len(hits) == len(entries)
    assert sorted(p.name for p in (cache / "jax").iterdir()) == entries


def test_import_apca_and_a_codec_1_decode_load_no_heavy_module():
    tiny = ROOT / "spec" / "vectors" / "tiny.apca"
    code = (
        "import sys, apca; before = [m for m in HEAVY if m in sys.modules]; "
        f"record = apca.read({str(tiny)!r}); apca.info(open({str(tiny)!r}, 'rb').read()); "
        "print(before, [m for m in HEAVY if m in sys.modules and m != 'numpy'], record.n_frames)"
    )
    assert _fresh(f"HEAVY = {HEAVY!r}; {code}") == "[] [] 3"


def test_apca_info_command_loads_no_jax(tmp_path):
    tiny = ROOT / "spec" / "vectors" / "tiny.apca"
    code = (
        "import sys, apca._cli; "
        f"code = apca._cli.main(['info', {str(tiny)!r}, '--json']); "
        "print(code, [m for m in ('jax', 'numba', 'pxr', 'trimesh', 'scipy') if m in sys.modules])"
    )
    assert _fresh(code).splitlines()[-1] == "0 []"


# -- outputs, Ctrl-C, line wrapping ----------------------------------------------------------


def test_check_output_finds_the_input_under_any_name(tmp_path):
    src = tmp_path / "in.npz"
    src.write_bytes(b"data")
    os.link(src, tmp_path / "hard.npz")
    (tmp_path / "sub").mkdir()
    for alias in (src, tmp_path / "sub" / ".." / "in.npz", tmp_path / "hard.npz"):
        with pytest.raises(ValueError, match=r"hard.npz|in.npz") as info:
            check_output(alias, inputs=[src])
        assert "same file as the input" in str(info.value) and str(src) in str(info.value)
    with pytest.raises(ValueError, match="holds the input"):
        check_output(tmp_path, inputs=[src], folder=True)
    with pytest.raises(ValueError, match="same file as the output"):
        check_output(tmp_path / "r.json", outputs=[tmp_path / "r.json"], what="--report")
    assert check_output(tmp_path / "out.npz", inputs=[src], suffixes=(".npz",)) == (
        tmp_path / "out.npz"
    )
    assert check_output(None, inputs=[src]) is None


def test_check_output_refuses_folders_it_cannot_use(tmp_path):
    (tmp_path / "file").write_bytes(b"")
    (tmp_path / "dir.npz").mkdir()
    cases = [
        (tmp_path / "nope" / "x.npz", {}, FileNotFoundError, "folder .*nope does not exist"),
        (tmp_path / "file" / "x.npz", {}, NotADirectoryError, "file is not a folder"),
        (tmp_path / "dir.npz", {}, IsADirectoryError, "is a folder; give a file name"),
        (tmp_path / "file", {"folder": True}, FileExistsError, "exists and is not a folder"),
        (tmp_path / "x.stl", {"suffixes": (".npz",)}, ValueError, "'.stl'; supported: .npz"),
    ]
    for path, kwargs, error, message in cases:
        with pytest.raises(error, match=message):
            check_output(path, **kwargs)


def test_os_errors_print_their_file_not_errno_decoration(capsys):
    def run(args):
        raise PermissionError(13, "Permission denied", "/data/out.usdc")

    assert cli_main(_tool(run), ["go"]) == 1
    assert capsys.readouterr().err == "tool go: /data/out.usdc: Permission denied\n"


# Runs `apca encode` with an encoder that reports when it has started, then waits.
_INTERRUPTED = """
import sys, time
import apca, apca._cli
def encode(*args, **kwargs):
    print("started", flush=True)
    time.sleep(120)
apca.encode = encode
sys.exit(apca._cli.main(["encode", sys.argv[1], "-o", sys.argv[2], "--kg", "1"]))
"""


def test_ctrl_c_is_one_line_and_exit_code_130(tmp_path):
    import signal

    frames, faces = jaxsimp.procedural_animation(n_frames=4, rings=4, segments=4)
    np.savez(tmp_path / "in.npz", vertices=frames, faces=faces)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "codec")]))
    env.pop("EAGER_IMPORT", None)
    out = tmp_path / "out.apca"
    proc = subprocess.Popen(
        [sys.executable, "-c", _INTERRUPTED, str(tmp_path / "in.npz"), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout.readline() == "started\n"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 130 and err == "apca encode: interrupted\n", err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.npz"]


def test_consoles_do_not_wrap_off_a_terminal(capsys):
    from apca._cli import _console

    sentence = " ".join(f"word{i}" for i in range(60))  # about 400 columns
    console().print(sentence)
    _console().print(sentence)
    captured = capsys.readouterr()
    assert captured.err == sentence + "\n" and captured.out == sentence + "\n"


def test_the_clis_output_suffixes_are_the_writers():
    from jaxsimp._cli import _main, _mesh
    from jaxsimp._io._points import FORMATS

    assert _mesh.MESH_SUFFIXES == jaxsimp.internal.MESH_SUFFIXES
    assert _main.POINT_SUFFIXES == FORMATS


def test_usage_errors_are_one_line_with_exit_code_2(capsys):
    with pytest.raises(SystemExit) as usage:
        cli_main(_tool(lambda args: 0), ["go", "--no-such-option"])
    assert usage.value.code == 2
    err = capsys.readouterr().err
    assert err == "tool: error: unrecognized arguments: --no-such-option (see --help)\n"

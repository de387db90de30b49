"""Fuzzing every reader: mutated seed files either read into a valid result or raise
`JaxsimpError`, within 10 s and 1 GiB of address space over the worker's start.

The harness (seeds, mutation families, contract checks, the memory-capped worker subprocess) is
benchmarks/fuzz.py, whose long run reports executions, crashes, hangs and peak memory; here each
reader and mutation family gets a short derandomised hypothesis run in one shared worker.
Known crashes in files that other work owns are marked xfail(strict=True) for exactly that
reader and family, so that their fix turns the case into an XPASS, which fails until the mark
goes.
"""

import importlib.util
import pathlib
import re
import sys

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

ROOT = pathlib.Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("fuzz_harness", ROOT / "benchmarks" / "fuzz.py")
fuzz = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = fuzz
_spec.loader.exec_module(fuzz)

CAP_MIB = 1024
TIMEOUT_S = 10.0  # the long run uses 5 s; twice that here, where the suite shares the CPUs

# (reader, family) -> the crash it still shows, in a file that other work is fixing.
XFAIL: dict[tuple[str, str], str] = {}


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    seeds = fuzz.make_seeds(tmp_path_factory.mktemp("seeds"))
    warmup = [(t, s) for t, ss in seeds.items() for s in ss]
    crashes = tmp_path_factory.mktemp("crashes")
    with fuzz.Worker(
        warmup, cap_mib=CAP_MIB, timeout_s=TIMEOUT_S, stderr_path=crashes / "worker.err"
    ) as worker:
        yield seeds, worker, crashes


def _cases():
    for target, t in fuzz.TARGETS.items():
        for family in t.families:
            reason = XFAIL.get((target, family))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            yield pytest.param(target, family, id=f"{target}-{family}", marks=marks)


@pytest.mark.parametrize("target, family", list(_cases()))
def test_reader_contract_on_mutated_inputs(harness, target, family):
    seeds, worker, crashes = harness
    others = [s for ss in seeds.values() for s in ss]

    @settings(
        max_examples=fuzz.TARGETS[target].ci_examples,
        deadline=None,
        derandomize=True,
        database=None,
        phases=[Phase.generate],  # no shrinking: the failing input is saved instead
        suppress_health_check=list(HealthCheck),
    )
    @given(st.integers(0, 1 << 16), st.integers(0, 1 << 16), st.randoms(use_true_random=False))
    def check(pick, pick_other, rnd):
        seed = seeds[target][pick % len(seeds[target])]
        pool = seeds[target] if len(seeds[target]) > 1 and pick_other % 2 else others
        files = fuzz.mutate(target, family, rnd, seed, pool[pick_other % len(pool)])
        result = worker.run(target, files)
        if result.bad:
            folder = crashes / f"{target}-{family}"
            fuzz.save_input(folder, files, result)
        assert not result.bad, (
            f"{target} / {family}: {result.kind}: {result.signature()}\n"
            f"input saved in {folder}\n{result.detail[-3000:]}"
        )

    check()


def test_worker_reports_every_way_a_reader_can_fail(tmp_path):
    """The harness itself: a memory bomb is stopped by the cap and reported as MemoryError,
    a sleeping reader as a hang, a foreign exception as a crash, a dead worker as a crash; a
    project error is a rejection; the worker comes back after each."""
    with fuzz.Worker([], cap_mib=256, timeout_s=2.0, stderr_path=tmp_path / "err") as worker:
        bomb = worker.run("selftest-bomb", {"in.bin": b"512"})  # 512 MiB > the 256 MiB cap
        assert bomb.kind == "crash" and bomb.where.startswith("MemoryError"), bomb
        small = worker.run("selftest-bomb", {"in.bin": b"64"})  # under the cap: fine
        assert small.kind == "ok" and small.maxrss_kib > worker.start_rss_kib + 60 * 1024
        hang = worker.run("selftest-hang", {"in.bin": b""})
        assert hang.kind == "hang" and worker.restarts == 1
        crash = worker.run("selftest-crash", {"in.bin": b"12"})
        assert crash.kind == "crash" and crash.where.startswith("error at benchmarks/fuzz.py"), (
            crash
        )
        assert worker.run("selftest-reject", {"in.bin": b""}).kind == "rejected"
        died = worker.run("selftest-abort", {"in.bin": b""})
        assert died.kind == "crash" and "SIGABRT" in died.detail and worker.restarts == 2
        assert worker.run("selftest-reject", {"in.bin": b""}).kind == "rejected"


_USDA = """#usda 1.0
(
    startTimeCode = 0
    endTimeCode = 1
    timeCodesPerSecond = {fps}
)
def Mesh "M"
{{
    int[] faceVertexCounts = [3]
    int[] faceVertexIndices = [{indices}]
    point3f[] points.timeSamples = {{
        0: {s0},
        1: [(0, 0, 0), ({x}, 0, 0), (0, 1, 0)],
    }}
}}
"""


_FIRST = "[(0, 0, 0), (1, 0, 0), (0, 1, 0)]"


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"x": "nan"}, "frame 1 (0-based) has NaN/Inf at vertex 1"),
        ({"x": "1e39"}, "frame 1 (0-based) has NaN/Inf at vertex 1"),  # float32 overflow
        ({"indices": "0, -1, 2"}, "face 0 [0, -1, 2] indexes outside the 3 vertices"),
        ({"fps": "-24"}, "timeCodesPerSecond must be a positive number, got -24.0"),
        ({"s0": "None"}, "/M: no [N, 3] points at time code 0: None"),  # a blocked sample
    ],
)
def test_usd_garbage_found_by_the_fuzzer_is_an_apca_error(tmp_path, fields, message):
    """read_usd_animation returned NaN frames, negative face indices and a negative rate, and
    raised TypeError on a blocked points sample."""
    import apca

    path = tmp_path / "m.usda"
    path.write_text(
        _USDA.format(**({"fps": 24, "indices": "0, 1, 2", "x": 1, "s0": _FIRST} | fields))
    )
    with pytest.raises(apca.ApcaError, match=re.escape(message)) as info:
        apca.read_usd_animation(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)

"""Every decode path takes any bytes: mutations of valid frames in-process, and a short
coverage-guided atheris run per path from the corpus in ``tests/fuzz_corpus`` (the long
run, 10^6 inputs per path, is ``tools/fuzz.py``; see the README)."""

from __future__ import annotations

import importlib.util
import random
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("fuzz_tool", ROOT / "tools" / "fuzz.py")
assert _spec is not None and _spec.loader is not None
fuzz = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fuzz)
CORPUS = ROOT / "tests" / "fuzz_corpus"
MavCodec, Signing, AIR_LINK, wire = fuzz.MavCodec, fuzz.Signing, fuzz.AIR_LINK, fuzz.wire
FirmwareNode, FirmwareParams, Home = fuzz.FirmwareNode, fuzz.FirmwareParams, fuzz.Home


def test_the_corpus_has_seeds_for_every_path() -> None:
    seeds = fuzz.seeds()
    assert set(seeds) == set(fuzz.PATHS)
    for path, inputs in seeds.items():  # signing timestamps differ, the frames' sizes not
        assert sorted(len(p.read_bytes()) for p in (CORPUS / path).iterdir()) \
            == sorted(len(d) for d in inputs)


def _frames(path: str, data: bytes) -> int:
    """MAVLink frames in one seed of ``path``, counted without checking signatures."""
    if path == "air":
        return len(MavCodec(0, 0).parse(fuzz.unpack_air(data).payload))
    return len(MavCodec(0, 0).parse(data))


def test_the_seeds_are_accepted_as_valid_input() -> None:
    # the fuzzers start from these: were they refused, every mutation would test refusal only.
    # A fresh receiver each: the seeds repeat frames, which one receiver refuses as replays.
    def node() -> FirmwareNode:
        return FirmwareNode(3, FirmwareParams(), Home(), Signing(fuzz.KEY, AIR_LINK))

    feeds = {"air": lambda n, d: n.receive_air(d, 1, 1.0),
             "companion": lambda n, d: n.receive_companion(d, 1.0),
             "gcs": lambda n, d: n.receive_gcs(d, 1.0)}
    seeds = fuzz.seeds()
    for path, feed in feeds.items():
        for data in seeds[path]:
            n = node()
            feed(n, data)
            assert n.counters.parse.frames_ok == _frames(path, data) > 0, path
            assert n.counters.parse.bad_packets == 0 and n.counters.bad_envelopes == 0, path
    for data in seeds["leader"]:
        leader = fuzz._leader_process()
        leader.take(data)
        assert leader.codec.stats.frames_ok == _frames("leader", data) > 0
        assert leader.codec.stats.bad_packets == 0
    for data in seeds["wire"]:
        for _, packet in wire.decode(data).packets:  # raises WireError if refused
            fuzz.unpack_air(packet)


def test_the_stored_corpus_replays_through_every_path_without_an_exception() -> None:
    targets = fuzz.targets()
    for path in fuzz.PATHS:
        files = sorted((CORPUS / path).iterdir())
        assert files, path
        for f in files:  # signed long ago: refused as replays, and counted, never raised
            targets[path](f.read_bytes())


@pytest.mark.parametrize("path", fuzz.PATHS)
def test_mutated_valid_frames_never_raise(path: str) -> None:
    fuzz.run_mutations(path, 3000, seed=1)  # an exception here is the bug the fuzzer hunts
    # and the mutations are mutations: most change the frame, so the decoders meet bad input
    rng = random.Random(1)
    corpus = fuzz.seeds()[path]
    changed = sum(fuzz.mutate(d, rng) != d for d in (rng.choice(corpus) for _ in range(500)))
    assert changed >= 450


def test_a_mutated_frame_is_counted_as_bad_not_raised() -> None:
    node = FirmwareNode(3, FirmwareParams(), Home())
    rng = random.Random(2)
    frame = fuzz.seeds()["companion"][0]
    for _ in range(300):
        node.receive_companion(fuzz.mutate(frame, rng), 1.0)
    parse = node.counters.parse
    assert parse.bad_packets > 100 and parse.frames_ok > 0  # refusals counted, some intact


@pytest.mark.slow  # 5-13 s a path, mostly the instrumented start-up; the mutations above
@pytest.mark.parametrize("path", fuzz.PATHS)  # and the planted crash below stay local
def test_a_short_atheris_run_finds_nothing(path: str, tmp_path: Path) -> None:
    pytest.importorskip("atheris")
    work = tmp_path / "corpus"
    work.mkdir()
    res = subprocess.run([sys.executable, str(ROOT / "tools" / "fuzz.py"), "atheris", path,
                          "--runs", "3000", str(work), str(CORPUS / path)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Done 3000 runs" in res.stderr


PLANTED = """
import importlib.util, sys
sys.argv = ["fuzz.py", "atheris"]  # instrument the imports, as the tool's atheris mode does
spec = importlib.util.spec_from_file_location("fuzz_tool", {tool!r})
fuzz = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fuzz)
real = fuzz.wire.decode
def planted(data):
    if len(data) % 7 == 3:
        raise RuntimeError("planted decoder bug")
    return real(data)
fuzz.wire.decode = planted
fuzz.run_atheris("wire", ["-runs=3000", "-artifact_prefix={out}/", {corpus!r}])
"""
"""a decoder bug planted on the wire path (inputs of 3 bytes mod 7 raise), fuzzed as the tool
fuzzes"""


def test_an_atheris_crash_is_reported_with_a_reproducer(tmp_path: Path) -> None:
    pytest.importorskip("atheris")
    (tmp_path / "corpus").mkdir()
    code = PLANTED.format(tool=str(ROOT / "tools" / "fuzz.py"), out=tmp_path,
                          corpus=str(tmp_path / "corpus"))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    log = res.stdout + res.stderr
    assert res.returncode != 0, log[-3000:]
    assert "RuntimeError: planted decoder bug" in log and "wire_path" in log  # the traceback
    crashes = list(tmp_path.glob("crash-*"))
    assert len(crashes) == 1 and f"Test unit written to {crashes[0]}" in log
    assert len(crashes[0].read_bytes()) % 7 == 3  # the reproducer replays the crash

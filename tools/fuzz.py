"""Fuzz every decode path: coverage-guided with atheris, and by mutating valid frames.

Paths (each takes arbitrary bytes; any exception is a bug):

  air        FirmwareNode.receive_air (a follower, signed), then its update()
  companion  FirmwareNode.receive_companion (the leader's vehicle)
  gcs        FirmwareNode.receive_gcs (unsigned reads allowed)
  wire       swarm_sitl.processes.wire.decode and the radio's air-envelope read
  leader     LeaderProcess.take (the leader process's companion input)

Usage:

  python tools/fuzz.py mutate PATH --runs N      # N mutations of valid frames, in-process
  python tools/fuzz.py atheris PATH --runs N [CORPUS_DIR...] [-libfuzzer_flag=V...]
  python tools/fuzz.py corpus DIR                # write the seed corpus (valid inputs)

The long run is ``--runs 1000000`` for each path in both modes (docs/security.md, "Fuzzing").
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import random
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
PACKAGES = ("follower_firmware", "swarm_sitl", "leader_brain")



def _instrumented() -> contextlib.AbstractContextManager[object]:
    """In atheris mode, import the project's modules with coverage instrumentation."""
    if sys.argv[1:2] != ["atheris"]:
        return contextlib.nullcontext()
    import atheris

    return atheris.instrument_imports(include=list(PACKAGES))  # type: ignore[no-any-return]


with _instrumented():
    from follower_firmware.link import (
        AIR_LINK,
        COMPANION_LINK,
        GCS_LINK,
        MavCodec,
        Signing,
        mavlink,
    )
    from follower_firmware.messages import (
        LEADER_COMPID,
        AirPacket,
        pack_air,
        setpoint_message,
        state_message,
        unpack_air,
    )
    from follower_firmware.node import FirmwareNode
    from follower_firmware.params import FirmwareParams, Home
    from leader_brain.bridge import mission_from_scenario
    from leader_brain.runtime.leader_process import LeaderConfig, LeaderProcess
    from swarm_sitl.model.config import load_scenario
    from swarm_sitl.processes import wire

KEY = bytes(range(32))
STATE = np.array([200.0, -380.0, math.pi / 2, 0.1, 15.0, 0.02])
PATHS = ("air", "companion", "gcs", "wire", "leader")
Target = Callable[[bytes], None]


def seeds() -> dict[str, list[bytes]]:
    """Valid inputs per path: the frames and datagrams a real run carries."""
    p = FirmwareParams()
    leader = MavCodec(1, LEADER_COMPID, signing=Signing(KEY, COMPANION_LINK))
    follower = MavCodec(4, 1, signing=Signing(KEY, AIR_LINK))
    gcs = MavCodec(255, 190, signing=Signing(KEY, GCS_LINK))
    sp = [leader.encode(setpoint_message(t, 0.5, 0.1, 0.0, p)) for t in (1, 3, 5)]
    odo = [follower.encode(state_message(STATE, 1.0 + k, 100.0)) for k in range(3)]
    reads = [gcs.encode(mavlink.MAVLink_param_request_list_message(3, 1)),
             gcs.encode(mavlink.MAVLink_param_set_message(3, 1, b"FS_SHORT_S", 2.0, 9)),
             MavCodec(255, 190).encode(mavlink.MAVLink_command_long_message(
                 3, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))]
    marker = [leader.encode(mavlink.MAVLink_system_time_message(0, 1500))]
    return {
        "air": [pack_air(AirPacket(0, 2, 0, f)) for f in sp] + [
            pack_air(AirPacket(3, None, 2, f)) for f in odo],
        "companion": sp + [b"".join(sp)] + marker,
        "gcs": reads + [b"".join(reads)],
        "wire": [wire.round_msg(3, 1.5, True, [(0, pack_air(AirPacket(0, 2, 0, sp[0])))]),
                 wire.reply_msg(3, 2, STATE, [pack_air(AirPacket(2, 0, 1, odo[0]))]),
                 wire.counters_msg(2, {"bad_packets": 3, "mode": "OFFBOARD"}),
                 wire.air_msg(1, [pack_air(AirPacket(1, None, 1, odo[1]))]),
                 wire.step_msg(4, 2.0), wire.truth_msg(2, 1.0, STATE), wire.hello_msg(5)],
        "leader": odo + [b"".join(odo)] + marker,
    }


def targets() -> dict[str, Target]:
    """One function per path that feeds its bytes to the real decoders.

    Each firmware path feeds a signed node and an unsigned one: mutations can never forge a
    signature, so only the unsigned node takes mutated frames on to the message handlers.
    """
    def nodes(sysid: int) -> tuple[FirmwareNode, FirmwareNode]:
        return (FirmwareNode(sysid, FirmwareParams(), Home(), Signing(KEY, AIR_LINK)),
                FirmwareNode(sysid, FirmwareParams(), Home()))

    follower, root, gcs_node = nodes(3), nodes(1), nodes(3)
    leader = _leader_process()
    clock = [0.0]

    def air(data: bytes) -> None:
        clock[0] += 0.01
        for node in follower:
            node.receive_air(data, 1, clock[0])
            node.update(clock[0], STATE)

    def companion(data: bytes) -> None:
        for node in root:
            node.receive_companion(data, 0.0)
            node.flush(0.0)

    def gcs(data: bytes) -> None:
        for node in gcs_node:
            node.receive_gcs(data, 0.0)
            node.flush(0.0)

    def wire_path(data: bytes) -> None:
        try:
            msg = wire.decode(data)
        except wire.WireError:
            return
        for _, packet in msg.packets:
            try:
                unpack_air(packet)
            except ValueError:
                continue

    def leader_path(data: bytes) -> None:
        leader.take(data)
        leader.brain.decide()

    return {"air": air, "companion": companion, "gcs": gcs, "wire": wire_path,
            "leader": leader_path}


def _leader_process() -> LeaderProcess:
    """A leader process on a link that is never used (only ``take`` is fuzzed)."""

    class _NoLink:
        oversize = 0

        def close(self) -> None:
            """Nothing to close."""

    cfg = LeaderConfig(mission=json.loads(mission_from_scenario(load_scenario("keep")).to_json()),
                       target=(200.0, 400.0, 40.0), obstacle=(0.0, 0.0, 0.0),
                       ref_heading_rad=math.pi / 2, companion_url="udpout:127.0.0.1:9",
                       controller="slot")
    proc = LeaderProcess(cfg, _NoLink())  # type: ignore[arg-type]
    proc.codec = MavCodec(1, LEADER_COMPID, signing=Signing(KEY, COMPANION_LINK))
    return proc


def mutate(data: bytes, rng: random.Random) -> bytes:
    """One random mutation: flip, set, insert, delete, truncate, splice or repeat bytes."""
    buf = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(7)
        i = rng.randrange(len(buf) + 1)
        if op == 0 and buf:
            buf[i % len(buf)] ^= 1 << rng.randrange(8)
        elif op == 1 and buf:
            buf[i % len(buf)] = rng.choice((0, 0xFF, 0xFD, 0xFE, 0x7F, 0x80, rng.randrange(256)))
        elif op == 2:
            buf[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif op == 3 and buf:
            del buf[i:i + rng.randint(1, 8)]
        elif op == 4:
            del buf[i:]
        elif op == 5:
            buf += data[:rng.randrange(len(data) + 1)]
        else:
            buf = buf * rng.randint(1, 3)
    return bytes(buf)


def run_mutations(path: str, runs: int, seed: int = 0) -> float:
    """``runs`` mutated valid inputs through ``path``; returns inputs per second."""
    target, corpus, rng = targets()[path], seeds()[path], random.Random(seed)
    start = time.perf_counter()
    for _ in range(runs):
        target(mutate(rng.choice(corpus), rng))
    return runs / (time.perf_counter() - start)


def run_atheris(path: str, argv: list[str]) -> None:
    """Hand ``path``'s target to libFuzzer (never returns: libFuzzer exits the process)."""
    import atheris

    target = targets()[path]
    dirs = [Path(a) for a in argv if not a.startswith("-") and Path(a).is_dir()]
    if dirs:
        # Seeds signed now, into the corpus libFuzzer writes to (the first folder): stored
        # ones are over a minute old, so the signed nodes refuse them as replays.
        for k, data in enumerate(seeds()[path]):
            (dirs[0] / f"fresh{k}").write_bytes(data)
    atheris.Setup([sys.argv[0], *argv], target)
    atheris.Fuzz()


def write_corpus(out: Path) -> None:
    """Write the seed inputs, one file each, under ``out/PATH/``."""
    for path, inputs in seeds().items():
        (out / path).mkdir(parents=True, exist_ok=True)
        for k, data in enumerate(inputs):
            (out / path / f"seed{k}").write_bytes(data)


def main() -> int:
    """Entry point; see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("mutate", "atheris", "corpus"))
    ap.add_argument("path", help="a decode path, 'all' (mutate), or the corpus folder")
    ap.add_argument("--runs", type=int, default=100_000)
    ap.add_argument("libfuzzer_args", nargs="*", help="atheris: corpus dirs, -flags")
    # libFuzzer's own flags (-max_total_time=S, -jobs=N, ...) pass through untouched
    args, flags = ap.parse_known_intermixed_args()
    if flags and args.mode != "atheris":
        ap.error(f"unrecognized arguments: {' '.join(flags)}")
    if args.mode == "corpus":
        write_corpus(Path(args.path))
        return 0
    if args.mode == "mutate":
        for path in PATHS if args.path == "all" else (args.path,):
            rate = run_mutations(path, args.runs)
            print(f"{path:10s} {args.runs} mutated inputs, no exception ({rate:,.0f}/s)")
        return 0
    if args.path not in PATHS:
        ap.error(f"path must be one of {PATHS}")
    run_atheris(args.path, [f"-runs={args.runs}", *flags, *args.libfuzzer_args])
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The codec's own encoder and decoder: pymavlink's bytes and messages, at less cost.

``MavCodec.encode`` builds frames from each message type's precomputed layout, and
``MavCodec.parse`` decodes frames it would accept the same way; anything else still goes
through pymavlink's decode. These tests hold both to pymavlink on every message of the
dialect, signed and unsigned, and check that signatures and their refusals are unchanged.
"""

from __future__ import annotations

import random
import struct
from typing import Any

import numpy as np
import pytest

from follower_firmware.link import MavCodec, Signing, frame_length, mavlink
from follower_firmware.messages import state_message

KEY = bytes(range(32))
_INTS = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
         "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
         "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}


def _value(rng: random.Random, ftype: str) -> Any:
    if ftype in _INTS:
        lo, hi = _INTS[ftype]
        return rng.choice([0, lo, hi, rng.randint(lo, hi)])
    # zeros often: MAVLink 2 cuts a payload's trailing zero bytes
    x = rng.choice([0.0, rng.uniform(-1e4, 1e4)])
    return struct.unpack("<f", struct.pack("<f", x))[0] if ftype == "float" else x


def random_message(rng: random.Random, cls: type[mavlink.MAVLink_message]
                   ) -> mavlink.MAVLink_message:
    """An instance of ``cls`` with random field values (short strings, zero-heavy)."""
    length = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args: list[Any] = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = length[name]
        if ftype == "char":
            k = rng.randint(0, n) if n else 1
            args.append(bytes(rng.choice(b"azAZ09_") for _ in range(k)))
        elif n:
            args.append([_value(rng, ftype) for _ in range(n)])
        else:
            args.append(_value(rng, ftype))
    return cls(*args)


def _stock(sysid: int, compid: int, key: bytes | None, link_id: int = 0,
           timestamp: int = 0) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = timestamp
    return mav


def _same_message(a: mavlink.MAVLink_message, b: mavlink.MAVLink_message) -> None:
    """Same type, header and every attribute (fields, raw strings, frame, payload, CRC,
    signed flag and link id); repr so that NaN equals NaN."""
    assert type(a) is type(b)
    assert vars(a.get_header()) == vars(b.get_header())
    assert ({k: repr(v) for k, v in vars(a).items() if k != "_header"}
            == {k: repr(v) for k, v in vars(b).items() if k != "_header"})


@pytest.mark.parametrize("signed", [False, True])
def test_every_message_encodes_to_pymavlinks_bytes(signed: bool) -> None:
    rng = random.Random(13)
    for cls in mavlink.mavlink_map.values():
        for seq in (0, 255):
            ours = MavCodec(7, 191, seq, signing=Signing(KEY, 2) if signed else None)
            stamp = ours.replay_state()[0]
            stock = _stock(7, 191, KEY if signed else None, 2, stamp)
            stock.seq = seq
            msg = random_message(rng, cls)
            frame = ours.encode(msg)
            assert frame == bytes(msg.pack(stock)), cls.msgname
            assert ours.replay_state()[0] == stock.signing.timestamp
            assert frame_length(frame) == len(frame)  # what streams and logs split frames by


@pytest.mark.parametrize("signed", [False, True])
def test_every_message_decodes_as_pymavlink_does_without_pymavlinks_decode(
        signed: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = random.Random(14)
    for cls in mavlink.mavlink_map.values():
        ours = MavCodec(0, 0, signing=Signing(KEY, 1) if signed else None)
        now = ours.replay_state()[0]
        stock = _stock(0, 0, KEY if signed else None, 1, now)
        frame = bytes(random_message(rng, cls).pack(_stock(4, 1, KEY if signed else None, 0,
                                                           now + 1000)))
        expected = stock.decode(bytearray(frame))
        with monkeypatch.context() as m:
            m.setattr(ours._mav, "decode", _no_fallback)  # the fast path decides alone
            got = ours.parse(frame)
        assert len(got) == 1, (cls.msgname, ours.stats)
        _same_message(got[0], expected)
        assert ours.replay_state() == (stock.signing.timestamp, stock.signing.stream_timestamps)


def _no_fallback(frame: bytearray) -> mavlink.MAVLink_message:
    raise AssertionError("pymavlink's decode was asked for a frame the codec should decode")


def test_our_signatures_pass_pymavlinks_check_and_pymavlinks_pass_ours() -> None:
    rng = random.Random(15)
    ours_tx = MavCodec(1, 191, signing=Signing(KEY, 1))
    ours_rx = MavCodec(0, 0, signing=Signing(KEY, 3))
    stock_rx = _stock(0, 0, KEY, 3, 0)
    stock_tx = _stock(2, 1, KEY, 0, ours_rx.replay_state()[0])
    for cls in rng.sample(sorted(mavlink.mavlink_map.values(), key=lambda c: c.id), 40):
        frame = ours_tx.encode(random_message(rng, cls))
        assert stock_rx.decode(bytearray(frame)).get_signed()
        frame = bytes(random_message(rng, cls).pack(stock_tx))
        (msg,) = ours_rx.parse(frame)
        assert msg.get_signed() and msg.get_link_id() == 0
    assert ours_rx.stats.bad_packets == 0


def test_refused_signatures_are_refused_and_counted_as_before() -> None:
    """Wrong key, a tampered byte, a replay and a stale new stream: each refused, counted
    by kind, the stream's timestamp untouched, as pymavlink's own check decides."""
    msg = state_message(np.array([10.0, -20.0, 0.5, 0.1, 15.0, 0.02]), 3.0, 100.0)
    good = MavCodec(2, 1, signing=Signing(KEY, 0))
    other = MavCodec(2, 1, signing=Signing(bytes(32), 0))
    rx = MavCodec(0, 0, signing=Signing(KEY, 1))
    first = good.encode(msg)
    assert len(rx.parse(first)) == 1
    streams = rx.replay_state()[1]
    tampered = bytearray(good.encode(msg))
    tampered[20] ^= 0x01
    crc = mavlink.x25crc(tampered[1:-15] + bytes((msg.crc_extra,))).crc
    tampered[-15:-13] = struct.pack("<H", crc)  # a valid CRC: only the signature is wrong
    # a new stream (link 5) starting 100 s behind the receiver's clock: over pymavlink's minute
    stale = bytes(msg.pack(_stock(2, 1, KEY, 5, rx.replay_state()[0] - 10**7)))
    for frame in (other.encode(msg), bytes(tampered), first, stale):
        stock = _stock(0, 0, KEY, 1, rx.replay_state()[0])
        stock.signing.stream_timestamps = dict(rx.replay_state()[1])
        with pytest.raises(mavlink.MAVError):
            stock.decode(bytearray(frame))
        assert rx.parse(frame) == []
    assert (rx.stats.bad_signature, rx.stats.replayed, rx.stats.frames_ok) == (2, 2, 1)
    assert rx.replay_state()[1] == streams

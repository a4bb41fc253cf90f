"""MAVLink FTP, read-only, serving one file: the parameter list ``@PARAM/param.pck``.

ArduPilot serves its parameters as this virtual file (``libraries/AP_Filesystem/
AP_Filesystem_Param.cpp``; the session handling follows ``libraries/GCS_MAVLink/GCS_FTP.cpp``),
and MAVProxy fetches it before the PARAM protocol: it asks for the file first and falls back
to ``PARAM_REQUEST_LIST`` only on its next parameter check a second later, so serving the file
is what makes the list arrive in one round trip.

The file (the layout MAVProxy's ``modules/lib/param_ftp.py`` decodes; a test holds it to that
decoder): a header of three little-endian u16, magic ``0x671b``, the number of parameters in
the file and the total; then per parameter one type byte (4: float), one byte holding the
length of the name's new part less one (high nibble) and the length of the part shared with
the previous name (low nibble), the new part, and the value. A query after the path (MAVProxy
asks ``?withdefaults=1``) is answered with the plain file, which both read.

Operations (the MAVLink FTP payload: seq u16, session, opcode, size, req_opcode,
burst_complete, padding, offset u32, data; every reply carries the request's session and its
seq plus one): ``OpenFileRO`` of the file opens the one session, with the id the station chose
(a new open replaces it: a station that went away without closing cannot lock the next one
out) and answers its size; ``ReadFile`` and ``BurstReadFile`` of that session answer with
the bytes at the offset, a burst in packets of up to 239 bytes, the last one marked complete;
past the end, ``EndOfFile``. ``TerminateSession`` and ``ResetSessions`` close it. Anything
else is refused at once with :func:`follower_firmware.telemetry.ftp_nak` (there is nothing
else to read, and nothing may be written).
"""

from __future__ import annotations

import struct

from follower_firmware.link import mavlink
from follower_firmware.params import PARAM_ORDER, FirmwareParams
from follower_firmware.telemetry import ftp_nak

PARAM_FILE = "@PARAM/param.pck"
MAGIC = 0x671B
_TYPE_FLOAT = 4
MAX_DATA = 239
"""the data bytes one FTP packet carries"""
_HEADER = struct.Struct("<HBBBBBBI")
_TERMINATE, _RESET, _OPEN_RO, _READ, _BURST = 1, 2, 4, 5, 15
_ACK, _NAK = 128, 129
_ERR_FAIL, _ERR_INVALID_SESSION, _ERR_EOF = 1, 4, 6
BURST_PACKETS_MAX = 16
"""packets one burst may answer with at most (the file is far shorter)"""


def param_file(params: FirmwareParams) -> bytes:
    """The parameter list as ArduPilot's ``@PARAM/param.pck``."""
    out = bytearray(struct.pack("<HHH", MAGIC, len(PARAM_ORDER), len(PARAM_ORDER)))
    last = b""
    for pid in PARAM_ORDER:
        name = pid.encode("ascii")
        common = 0
        while common < min(len(name) - 1, len(last), 15) and name[common] == last[common]:
            common += 1
        rest = name[common:]
        out += bytes([_TYPE_FLOAT, (len(rest) - 1) << 4 | common]) + rest
        out += struct.pack("<f", params.value_of(pid))
        last = name
    return bytes(out)


class ParamFtp:
    """One vehicle's FTP server of :data:`PARAM_FILE`."""

    def __init__(self) -> None:
        self._file: bytes | None = None
        """the open session's snapshot of the file (None: no session)"""
        self._session = -1
        """the open session's id, the client's choice (ArduPilot's GCS_FTP echoes it)"""

    def answer(self, request: mavlink.MAVLink_message, src: tuple[int, int],
               params: FirmwareParams) -> list[mavlink.MAVLink_message]:
        """The FILE_TRANSFER_PROTOCOL replies to one request from ``src``."""
        data = bytes(request.payload)
        seq, session, opcode, size, _, _, _, offset = _HEADER.unpack_from(data.ljust(12, b"\0"))
        if opcode == _OPEN_RO:
            path = data[12:12 + size].split(b"\0")[0].decode("ascii", "replace")
            if path.split("?")[0] != PARAM_FILE:
                return [ftp_nak(request, src)]
            self._file, self._session = param_file(params), session
            return [_reply(src, seq, session, opcode, struct.pack("<I", len(self._file)), 0)]
        if opcode in (_TERMINATE, _RESET):
            self._file = None
            return [_reply(src, seq, session, opcode, b"", 0)]
        if opcode not in (_READ, _BURST):
            return [ftp_nak(request, src)]
        if self._file is None or session != self._session:
            return [_nak(src, seq, session, opcode, _ERR_INVALID_SESSION)]
        if offset >= len(self._file):
            return [_nak(src, seq, session, opcode, _ERR_EOF)]
        step = min(max(size, 1), MAX_DATA)
        if opcode == _READ:
            return [_reply(src, seq, session, opcode, self._file[offset:offset + step], offset)]
        out = []
        for k, at in enumerate(range(offset, len(self._file), step)):
            chunk = self._file[at:at + step]
            last = at + step >= len(self._file) or k + 1 == BURST_PACKETS_MAX
            out.append(_reply(src, seq + k, session, opcode, chunk, at, complete=last))
            if last:
                break
        return out


def _reply(src: tuple[int, int], seq: int, session: int, req_opcode: int, data: bytes,
           offset: int, complete: bool = False) -> mavlink.MAVLink_message:
    """An ACK answering request ``seq`` (its seq is the request's plus one)."""
    head = _HEADER.pack((seq + 1) & 0xFFFF, session, _ACK, len(data), req_opcode,
                        int(complete), 0, offset)
    return _message(src, head + data)


def _nak(src: tuple[int, int], seq: int, session: int, req_opcode: int, err: int
         ) -> mavlink.MAVLink_message:
    head = _HEADER.pack((seq + 1) & 0xFFFF, session, _NAK, 1, req_opcode, 0, 0, 0)
    return _message(src, head + bytes([err]))


def _message(src: tuple[int, int], payload: bytes) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_file_transfer_protocol_message(
        target_network=0, target_system=src[0], target_component=src[1],
        payload=list(payload.ljust(251, b"\0")))

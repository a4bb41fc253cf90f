"""The swarm's MAVLink 2 signing key on disk, and the replay state that outlives a process.

One 32-byte key per swarm. Its file (mode 0600, never inside the repository) holds a random
passphrase of 256 bits (43 base64url characters), and the key is the SHA-256 of that
passphrase: MAVProxy's ``signing key PASSPHRASE`` derives its key the same way, so a ground
station can be given the very same key. The file is looked for at

* ``--key-file PATH`` where a command offers it, else
* ``$SWARM_KEY_FILE``, else
* ``$XDG_CONFIG_HOME/swarm-sitl/swarm.key``, else ``~/.config/swarm-sitl/swarm.key``.

:func:`load_or_create_key` makes the key on first use. The key's bytes are never printed or
logged; :func:`key_id` is a non-secret fingerprint (a SHA-256 of a fixed label and the key:
it identifies the key without helping to guess it) so two machines can check they hold the
same key.

Replay state (``<key file>.replay/<role>.json``): the last signing timestamp each process
accepted per (link id, system id, component id) stream and the last one it sent, so a restart
neither accepts frames recorded before it nor reuses its own timestamps. The values are
pymavlink's :class:`MAVLinkSigning` fields; this module only stores them.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
from pathlib import Path

from follower_firmware.link import Signing

KEY_BYTES = 32
PASSPHRASE_CHARS = 43
KEY_ENV = "SWARM_KEY_FILE"
_ID_LABEL = b"swarm-sitl key id v1"

StreamStamps = dict[tuple[int, int, int], int]
"""(link id, sysid, compid) -> last accepted signing timestamp (10 us units since 2015)"""


class KeyFileError(OSError):
    """The key file is missing, unreadable, of the wrong size or too widely readable."""


def default_key_path() -> Path:
    """Where the swarm's key lives unless a flag says otherwise (see the module doc)."""
    env = os.environ.get(KEY_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "swarm-sitl" / "swarm.key"


def write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically; the file is 0600 from its first byte."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def _key_of(passphrase: bytes) -> bytes:
    return hashlib.sha256(passphrase).digest()


def _read_passphrase(path: Path) -> bytes:
    try:
        mode = path.stat().st_mode
        data = path.read_bytes().strip()
    except OSError as exc:
        raise KeyFileError(f"cannot read the swarm key {path}: {exc.strerror}") from exc
    if mode & 0o077:
        raise KeyFileError(f"the swarm key {path} is readable by others "
                           f"(mode {mode & 0o777:o}); chmod 600 {path}")
    if len(data) < PASSPHRASE_CHARS or not data.isascii():
        raise KeyFileError(f"the swarm key {path} is not a key file "
                           f"(expected {PASSPHRASE_CHARS} ASCII characters or more)")
    return data


def read_key(path: Path) -> bytes:
    """The 32-byte key of ``path``; KeyFileError if absent, malformed or readable by others."""
    return _key_of(_read_passphrase(path))


def new_key(path: Path) -> bytes:
    """Write a fresh random key file to ``path`` (replacing any) and return the key."""
    passphrase = secrets.token_urlsafe(KEY_BYTES).encode()
    write_private(path, passphrase + b"\n")
    return _key_of(passphrase)


def load_or_create_key(path: Path) -> bytes:
    """The key in ``path``, created on first use."""
    if not path.exists():
        return new_key(path)
    return read_key(path)


def rotate_key(path: Path) -> tuple[str, str]:
    """Replace the key by a fresh one, keeping the old as ``<path>.prev``; (old id, new id)."""
    old = _read_passphrase(path)
    write_private(path.with_name(path.name + ".prev"), old + b"\n")
    return key_id(_key_of(old)), key_id(new_key(path))


def key_id(key: bytes) -> str:
    """A short non-secret fingerprint of ``key`` (16 hex digits)."""
    return hashlib.sha256(_ID_LABEL + key).hexdigest()[:16]


def replay_path(key_path: Path, role: str) -> Path:
    """The replay-state file of process ``role`` (e.g. ``vehicle3``, ``leader``)."""
    return key_path.with_name(key_path.name + ".replay") / f"{role}.json"


def load_replay(path: Path) -> tuple[int, StreamStamps]:
    """(last sent timestamp, accepted stream timestamps); zeros when there is no state yet.

    A corrupt file is an error, not a fresh start: a fresh start would reopen every replay.
    """
    if not path.exists():
        return 0, {}
    try:
        data = json.loads(path.read_text())
        streams = {(int(k[0]), int(k[1]), int(k[2])): int(v) for k, v in data["streams"]}
        return int(data["sent"]), streams
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise KeyFileError(f"corrupt replay state {path} ({exc}); delete it only if no "
                        "recorded traffic can reach this process") from exc


def save_replay(path: Path, sent: int, streams: StreamStamps) -> None:
    """Store the replay state (0600, atomic)."""
    body = {"sent": sent, "streams": [[list(k), v] for k, v in sorted(streams.items())]}
    write_private(path, json.dumps(body).encode())


def signing_for(key_path: Path, role: str, link_id: int) -> Signing:
    """Signing for process ``role`` with the key of ``key_path`` and its saved replay state."""
    sent, streams = load_replay(replay_path(key_path, role))
    return Signing(read_key(key_path), link_id, sent, streams)


def persist_replay(key_path: Path, role: str, state: tuple[int, StreamStamps]) -> None:
    """Save a codec's ``replay_state()`` for the next start of ``role``."""
    save_replay(replay_path(key_path, role), *state)

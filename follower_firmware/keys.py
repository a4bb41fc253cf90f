"""The swarm's MAVLink 2 signing keys on disk, and the replay state that outlives a process.

A key file (mode 0600, never inside the repository) holds a random passphrase of 256 bits
(43 base64url characters), and the key is the SHA-256 of that passphrase: MAVProxy's
``signing key PASSPHRASE`` derives its key the same way. A key set is the ground key's file
and, in ``<file>.links/``, one link key per UAV (``uav1.key`` .. ``uav6.key``), which that UAV
shares with the leader alone (:func:`signing_for` says who holds what); a ground key without
a ``.links`` folder is the older one-key set-up. The ground key's file is looked for at

* ``--key-file PATH`` where a command offers it, else
* ``$SWARM_KEY_FILE``, else
* ``$XDG_CONFIG_HOME/swarm-sitl/swarm.key``, else ``~/.config/swarm-sitl/swarm.key``.

:func:`load_or_create_set` makes the set on first use. Only a private regular file of
bounded size is ever read (:func:`read_private`); every write is a unique temporary file
opened ``O_EXCL | O_NOFOLLOW``, flushed and renamed (:func:`write_private`). The keys' bytes
are never printed or logged; :func:`key_id` is a non-secret fingerprint (a SHA-256 of a
fixed label and the key: it identifies the key without helping to guess it) so two machines
can check they hold the same key.

Replay state (``<key file>.replay/<role>.json``): the signing timestamp each process may have
accepted up to per (link id, system id, component id) stream, and the last one it sent.
:class:`ReplayStore` rewrites it before a codec accepts a timestamp beyond it, so the state
holds however the process ended. The MAVLink signing guide (mavlink.io, "Message Signing",
timestamp handling) asks for the timestamp to be stored at least once a minute; this stores
it ahead of what is accepted, since a minute of traffic stored late is a minute of replays.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import secrets
import stat
import sys
from collections.abc import Mapping
from pathlib import Path

from follower_firmware.link import Signing
from follower_firmware.messages import LEADER_COMPID, VEHICLE_COMPID
from follower_firmware.swarm import NUM_UAVS

KEY_BYTES = 32
PASSPHRASE_CHARS = 43
KEY_ENV = "SWARM_KEY_FILE"
KEY_FILE_MAX_BYTES = 4096
"""a key file is one line: anything longer is not one (and is never read whole)"""
REPLAY_FILE_MAX_BYTES = 1 << 20
RESERVE_S = 1.0
"""how far ahead of an accepted timestamp the replay state on disk reaches (one write per
this much signing time, per process)"""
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
    """Write ``data`` to ``path`` atomically and durably; the file is 0600 from its first byte.

    The temporary file has a unique random name and is opened ``O_EXCL | O_NOFOLLOW``, so two
    processes writing one path at once (or a planted symlink) never share or redirect it; the
    last rename wins whole. KeyFileError (one line) when the folder cannot be written.
    """
    _publish(Path(path), data, replace=True)


def _publish(path: Path, data: bytes, replace: bool) -> bool:
    """Write a private temporary file next to ``path`` and move it there: over what is there
    (``replace``), or only if nothing is (a hard link fails on an existing name: no
    check-then-write); whether it was written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    except OSError as exc:
        raise KeyFileError(f"cannot write {path}: {exc.strerror} (in {path.parent})") from exc
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        if replace:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                return False
        _sync_dir(path.parent)
        return True
    except OSError as exc:
        raise KeyFileError(f"cannot write {path}: {exc.strerror}") from exc
    finally:
        tmp.unlink(missing_ok=True)  # gone after a rename; left after a link or a failure


def _sync_dir(folder: Path) -> None:
    """fsync a folder, so a rename in it survives a power cut."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _key_of(passphrase: bytes) -> bytes:
    return hashlib.sha256(passphrase).digest()


def read_private(path: Path, what: str, limit: int) -> bytes:
    """The bytes of ``path``, refused (KeyFileError, one line) unless it is a regular file of
    at most ``limit`` bytes readable by its owner only: judged on the opened descriptor before
    reading, so a FIFO, a device such as /dev/zero, a dangling or looping symlink or a swap
    between check and read cannot hang, flood or fool the reader."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError as exc:
        why = exc.strerror
        if os.path.islink(path):
            why = ("a symlink that loops (too many levels of symbolic links)"
                   if exc.errno == errno.ELOOP else "a symlink that points nowhere")
        raise KeyFileError(f"cannot read {what} {path}: {why}") from exc
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"{what} {path} is not a regular file "
                               f"({_kind(st.st_mode)}); refusing to read it")
        if st.st_mode & 0o077:
            raise KeyFileError(f"{what} {path} is readable by others "
                               f"(mode {st.st_mode & 0o777:o}); chmod 600 {path}")
        if st.st_size > limit:
            raise KeyFileError(f"{what} {path} is {st.st_size} bytes, more than {limit}: "
                               "not one")
        data = os.read(fd, limit + 1)
    except KeyFileError:
        raise
    except OSError as exc:
        raise KeyFileError(f"cannot read {what} {path}: {exc.strerror}") from exc
    finally:
        os.close(fd)
    if len(data) > limit:  # it grew since fstat
        raise KeyFileError(f"{what} {path} is more than {limit} bytes: not one")
    return data


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a file"


def _read_passphrase(path: Path) -> bytes:
    data = read_private(path, "the swarm key", KEY_FILE_MAX_BYTES).strip()
    if len(data) < PASSPHRASE_CHARS or not data.isascii():
        raise KeyFileError(f"the swarm key {path} is not a key file "
                           f"(expected {PASSPHRASE_CHARS} ASCII characters or more)")
    return data


def read_key(path: Path) -> bytes:
    """The 32-byte key of ``path``; KeyFileError if absent, malformed or readable by others."""
    return _key_of(_read_passphrase(path))


def new_key(path: Path, replace: bool = True) -> bytes:
    """Write a fresh random key file to ``path`` and return the key; with ``replace=False``
    KeyFileError if anything is at ``path`` already (decided by the filesystem, atomically)."""
    passphrase = secrets.token_urlsafe(KEY_BYTES).encode()
    if not _publish(Path(path), passphrase + b"\n", replace):
        raise KeyFileError(f"{path} exists; use 'swarm key rotate' to replace it")
    return _key_of(passphrase)


def load_or_create_key(path: Path) -> bytes:
    """The key in ``path``, created on first use. Only a name that holds nothing at all is
    created (a dangling symlink is refused, not replaced); of several processes creating it
    at once one wins, and the others read its key."""
    path = Path(path)
    if not os.path.lexists(path):
        passphrase = secrets.token_urlsafe(KEY_BYTES).encode()
        if _publish(path, passphrase + b"\n", replace=False):
            return _key_of(passphrase)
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
    if not os.path.lexists(path):
        return 0, {}
    raw = read_private(path, "the replay state", REPLAY_FILE_MAX_BYTES)
    try:
        data = json.loads(raw)
        streams = {(int(k[0]), int(k[1]), int(k[2])): int(v) for k, v in data["streams"]}
        return int(data["sent"]), streams
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise KeyFileError(f"corrupt replay state {path} ({exc}); delete it only if no "
                        "recorded traffic can reach this process") from exc


def save_replay(path: Path, sent: int, streams: StreamStamps) -> None:
    """Store the replay state (0600, atomic)."""
    body = {"sent": sent, "streams": [[list(k), v] for k, v in sorted(streams.items())]}
    write_private(path, json.dumps(body).encode())


def claim_replay(path: Path) -> int:
    """Hold ``path``'s lock (``<role>.lock`` beside it) for as long as this process runs; the
    lock's file descriptor.

    Two live processes with one role on one key set (two ``swarm sitl`` runs on the default
    key set, say) would each refuse the other's frames as replays and overwrite the other's
    state. The second is refused here, in one line. The lock is a POSIX record lock: the
    kernel drops it when the process ends however it ends, and a process may claim its own
    role again (a restart in one process)."""
    lock_path = path.with_suffix(".lock")
    try:
        lock_path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    except OSError as exc:
        raise KeyFileError(f"cannot open the replay lock {lock_path}: {exc.strerror}") from exc
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno not in (errno.EACCES, errno.EAGAIN):
            raise KeyFileError(f"cannot lock {lock_path}: {exc.strerror}") from exc
        raise KeyFileError(
            f"the replay state {path} is in use by another running process: two runs on one "
            "key set refuse each other's frames as replays; give this run its own key set "
            "(--key-file or $SWARM_KEY_FILE)") from exc
    return fd


class ReplayStore:
    """A process's replay state on disk while it runs (``Signing.store``): before a codec
    accepts a timestamp beyond what the file holds, the file is rewritten, durably, with
    every stream reserved RESERVE_S ahead. However the process ends (``kill -9`` too), the
    next start refuses every frame it accepted. A write that fails is said once on stderr
    and counted (``failures``); the flight goes on, and the start floor of
    ``follower_firmware.link`` still refuses anything older than START_SLACK_S."""

    reserve_s = RESERVE_S

    def __init__(self, path: Path, sent: int, lock_fd: int | None = None) -> None:
        self.path = path
        self.sent = sent
        self.lock_fd = lock_fd
        """the :func:`claim_replay` lock this store's process holds, if any"""
        self.failures = 0
        self.writes = 0

    def release(self) -> None:
        """Give up the role's lock before this process ends (a run that ended in-process)."""
        if self.lock_fd is not None:
            os.close(self.lock_fd)
            self.lock_fd = None

    def reserve(self, streams: Mapping[tuple[int, int, int], int]) -> None:
        """Write ``streams`` as the accepted timestamps (see the class doc)."""
        try:
            save_replay(self.path, self.sent, dict(streams))
            self.writes += 1
        except KeyFileError as exc:
            self.failures += 1
            if self.failures == 1:
                print(f"{exc}; flying on without durable replay state", file=sys.stderr,
                      flush=True)


def links_dir(key_path: Path) -> Path:
    """The folder of the link keys that go with the ground key ``key_path``."""
    return key_path.with_name(key_path.name + ".links")


def link_key_path(key_path: Path, sysid: int) -> Path:
    """The file of the key UAV ``sysid`` shares with the leader alone."""
    if not 1 <= sysid <= NUM_UAVS:
        raise ValueError(f"sysid must be 1..{NUM_UAVS}, got {sysid}")
    return links_dir(key_path) / f"uav{sysid}.key"


def has_link_keys(key_path: Path) -> bool:
    """Whether ``key_path`` is a key set (keys per link) rather than one swarm key."""
    return os.path.lexists(links_dir(key_path))


def load_or_create_set(key_path: Path) -> bytes:
    """The ground key of the set at ``key_path``, the set (ground key and one link key per
    UAV) created on first use; each file is created race-free (see load_or_create_key)."""
    ground = load_or_create_key(key_path)
    for sysid in range(1, NUM_UAVS + 1):
        load_or_create_key(link_key_path(key_path, sysid))
    return ground


def set_names(key_path: Path) -> dict[str, Path]:
    """Every key file of the set at ``key_path`` by name: ``ground``, ``uav1`` .. ``uav6``."""
    return {"ground": key_path,
            **{f"uav{n}": link_key_path(key_path, n) for n in range(1, NUM_UAVS + 1)}}


def vehicle_key(key_path: Path, sysid: int) -> bytes:
    """The key UAV ``sysid`` signs with: its link key, or the one swarm key."""
    return read_key(link_key_path(key_path, sysid) if has_link_keys(key_path) else key_path)


def _holder(role: str) -> int | None:
    """The sysid whose keys process ``role`` holds (``vehicle3``, ``vehicle3-host``), None
    for the leader (every link key)."""
    if role == "leader":
        return None
    digits = role.removeprefix("vehicle").split("-")[0]
    if not role.startswith("vehicle") or not digits.isdigit():
        raise ValueError(f"unknown signing role {role!r}: expected leader or vehicleN")
    return int(digits)


def signing_for(key_path: Path, role: str, link_id: int) -> Signing:
    """Signing for process ``role`` with the keys it may hold, its saved replay state, and
    a :class:`ReplayStore` that keeps that state on disk while it runs. Another live process
    holding ``role`` on this key set is refused (:func:`claim_replay`).

    One swarm key (no ``.links`` folder): that key for everything. A key set: the leader
    holds every link key, signs what it sends to UAV n with n's and checks frames from n
    with n's; UAV n holds its own link key (its frames and the leader's to it) and the
    ground key (a ground station's writes, and its telemetry), and relays the rest
    unchecked.
    """
    path = replay_path(key_path, role)
    lock_fd = claim_replay(path)
    sent, streams = load_replay(path)
    store = ReplayStore(path, sent, lock_fd)
    if not has_link_keys(key_path):
        return Signing(read_key(key_path), link_id, sent, streams, store=store)
    holder = _holder(role)
    if holder is None:
        keys = {n: read_key(link_key_path(key_path, n)) for n in range(1, NUM_UAVS + 1)}
        return Signing(keys[1], link_id, sent, streams, store=store,
                       peers={(n, VEHICLE_COMPID): k for n, k in keys.items()},
                       outgoing=keys)
    own = read_key(link_key_path(key_path, holder))
    return Signing(own, link_id, sent, streams, store=store,
                   peers={(1, LEADER_COMPID): own}, ground=read_key(key_path))


def persist_replay(key_path: Path, role: str, state: tuple[int, StreamStamps]) -> bool:
    """Save a codec's ``replay_state()`` for the next start of ``role``; whether it was
    saved. A folder that cannot be written is one line on stderr at a process's exit, not a
    traceback: the state written while it ran (:class:`ReplayStore`) is what protects."""
    try:
        save_replay(replay_path(key_path, role), *state)
    except KeyFileError as exc:
        print(f"{role}: {exc}: the replay state is the one last written", file=sys.stderr,
              flush=True)
        return False
    return True

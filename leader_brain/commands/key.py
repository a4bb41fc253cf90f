"""``swarm key new|show-id|rotate``: the swarm's MAVLink 2 signing key file.

The key itself is never printed; ``show-id`` prints a fingerprint that identifies it (see
``follower_firmware.keys``). docs/security.md describes the rotation procedure.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from follower_firmware.keys import (
    KeyFileError,
    default_key_path,
    key_id,
    new_key,
    read_key,
    rotate_key,
)
from leader_brain.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``key`` subcommand."""
    p = sub.add_parser("key", help="the swarm's signing key: new, show-id, rotate",
                       description=__doc__)
    p.add_argument("action", choices=("new", "show-id", "rotate"),
                   help="new: create the key file (refuses to overwrite one); show-id: print "
                   "the key's fingerprint; rotate: replace the key, keeping the old one as "
                   "FILE.prev")
    p.add_argument("--key-file", type=Path, default=None, metavar="FILE",
                   help="key file (default: $SWARM_KEY_FILE, else "
                   "$XDG_CONFIG_HOME/swarm-sitl/swarm.key or ~/.config/swarm-sitl/swarm.key)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Do the action; print the key file's path and fingerprint(s), never the key."""
    path = args.key_file if args.key_file is not None else default_key_path()
    try:
        if args.action == "new":
            print(f"new key {key_id(new_key(path, replace=False))} in {path}")
        elif args.action == "show-id":
            print(f"{key_id(read_key(path))} {path}")
        else:
            old, new = rotate_key(path)
            print(f"rotated {path}: {old} -> {new} (previous key kept in {path}.prev)")
    except KeyFileError as exc:
        raise UserError(str(exc)) from exc
    return 0

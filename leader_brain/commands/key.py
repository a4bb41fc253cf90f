"""``swarm key new|show-id|rotate``: the swarm's MAVLink 2 signing keys.

A key set is FILE (the ground-station key: MAVProxy's ``signing key`` takes its passphrase)
and FILE.links/uav1.key .. uav6.key, the key each UAV shares with the leader alone. The
leader's companion gets every link key; UAV n's companion gets uav{n}.key and FILE; a
ground station FILE only. The keys themselves are never printed; ``show-id`` prints a
fingerprint of each (see ``follower_firmware.keys``). docs/security.md describes the rotation
procedure.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from follower_firmware.keys import (
    KeyFileError,
    default_key_path,
    key_id,
    new_key,
    read_key,
    rotate_key,
    set_names,
)
from leader_brain.errors import UserError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``key`` subcommand."""
    p = sub.add_parser("key", help="the swarm's signing keys: new, show-id, rotate",
                       description=__doc__)
    p.add_argument("action", choices=("new", "show-id", "rotate"),
                   help="new: issue the key set (refuses to overwrite a key); show-id: print "
                   "each key's fingerprint; rotate: replace keys, keeping each old one as "
                   "NAME.prev")
    p.add_argument("--key-file", type=Path, default=None, metavar="FILE",
                   help="the ground key; the link keys are in FILE.links/ (default: "
                   "$SWARM_KEY_FILE, else $XDG_CONFIG_HOME/swarm-sitl/swarm.key or "
                   "~/.config/swarm-sitl/swarm.key)")
    p.add_argument("--only", default=None, metavar="NAME",
                   help="rotate: only this key (ground, uav1 .. uav6), e.g. the link key of "
                   "a UAV that was lost or captured")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Do the action; print the key files' paths and fingerprints, never a key."""
    path = args.key_file if args.key_file is not None else default_key_path()
    names = set_names(path)
    if args.only is not None and (args.action != "rotate" or args.only not in names):
        raise UserError(f"--only {args.only}: use it with rotate, naming one of "
                        f"{', '.join(names)}")
    try:
        if args.action == "new":
            for name, file in names.items():
                print(f"new key {key_id(new_key(file, replace=False))} {name} in {file}")
        elif args.action == "show-id":
            for name, file in names.items():
                if name == "ground" or os.path.lexists(file):
                    print(f"{key_id(read_key(file))} {name} {file}")
        else:
            for name, file in names.items():
                if args.only in (None, name) and (name == "ground" or os.path.lexists(file)):
                    old, new = rotate_key(file)
                    print(f"rotated {name} {file}: {old} -> {new} (previous key kept in "
                          f"{file}.prev)")
    except KeyFileError as exc:
        raise UserError(str(exc)) from exc
    return 0

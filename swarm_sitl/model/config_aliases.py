"""The old names a scenario may still use, and their new ones.

The air's section was ``[noise]`` when it was a random displacement per decision step; it is
``[disturbance]`` now that it is a steady wind plus Dryden turbulence in physical units, and
its intensity is ``sigma_uv_mps`` (MIL-F-8785C's sigma_u = sigma_v in m/s). The old names are
read as the new ones, one for one (``sigma_xy_mps`` has meant that intensity, in m/s, since
both backends fly the same air, so a value carries over unchanged), and a user who writes
them is told once. Errors name the field as the user wrote it.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping
from typing import Any

from swarm_sitl.model.config_domains import ConfigError

SECTION_ALIASES: dict[str, str] = {"noise": "disturbance"}
"""old section name -> its name now"""
FIELD_ALIASES: dict[str, dict[str, str]] = {"disturbance": {"sigma_xy_mps": "sigma_uv_mps"}}
"""section (its name now) -> old field name -> its name now"""
_told: set[str] = set()
"""the old names this process has warned about (each once)"""


def canonical_path(path: Iterable[str]) -> tuple[str, ...]:
    """A dotted key path with every old name replaced by its new one."""
    parts = list(path)
    if parts:
        parts[0] = SECTION_ALIASES.get(parts[0], parts[0])
    if len(parts) == 2:
        parts[1] = FIELD_ALIASES.get(parts[0], {}).get(parts[1], parts[1])
    return tuple(parts)


def canonical(data: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, str]]:
    """A raw scenario mapping under the new names, and the names as written of the entries
    that used an old one (new dotted name -> written). Two spellings of one field is an error."""
    out: dict[str, Any] = {}
    shown: dict[str, str] = {}
    for key, value in data.items():
        section = SECTION_ALIASES.get(key, key)
        if section != key:
            shown.setdefault(section, key)
        if not isinstance(value, Mapping):
            if section in out:
                raise ConfigError(f"{key} and {shown.get(section, section)} name the same "
                                  "section; give one")
            out[section] = value
            continue
        table = out.setdefault(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"{key}: must be a table of fields")
        for field, v in value.items():
            name = FIELD_ALIASES.get(section, {}).get(field, field)
            new = f"{section}.{name}"
            written = f"{key}.{field}"
            if name in table:
                raise ConfigError(f"{written} and {shown.get(new, new)} name the same field; "
                                  "give one")
            table[name] = v
            if written != new:
                shown[new] = written
    return out, shown


def drop_spellings(data: dict[str, Any], path: Iterable[str]) -> None:
    """Remove from ``data`` every spelling of the field ``path`` names, so an override written
    under one name replaces a value the file gave under another."""
    target = canonical_path(path)
    if len(target) != 2:
        return
    for key, table in data.items():
        if SECTION_ALIASES.get(key, key) == target[0] and isinstance(table, dict):
            for field in [f for f in table if canonical_path((key, f)) == target]:
                del table[field]


def old_names(data: Mapping[str, Any]) -> list[str]:
    """The old names a raw mapping uses, as ``old -> new`` phrases."""
    used = []
    for key, value in data.items():
        section = SECTION_ALIASES.get(key, key)
        if section != key:
            used.append(f"[{key}] -> [{section}]")
        if isinstance(value, Mapping):
            used += [f"{section}.{f} -> {section}.{FIELD_ALIASES[section][f]}"
                     for f in value if f in FIELD_ALIASES.get(section, {})]
    return used


def warn_old_names(data: Mapping[str, Any], source: str) -> None:
    """Say once per process, in one line on stderr, that ``source`` uses old names."""
    new = [u for u in old_names(data) if u not in _told]
    if new:
        _told.update(new)
        print(f"warning: {source} uses old names, read as the new ones: {', '.join(new)} "
              "(docs/design.md, \"The air\")", file=sys.stderr)

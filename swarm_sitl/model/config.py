"""Frozen scenario configuration loaded from ``configs/scenarios/*.toml``.

Every field can be overridden with ``section.field=value`` strings (the CLI's ``--set``).
Values are parsed as TOML literals, never evaluated as code. The sections and their
constraints are :mod:`swarm_sitl.model.config_sections` (re-exported here); this module
loads, overrides and writes them.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from swarm_sitl.model import config_aliases as aliases
from swarm_sitl.model.config_domains import ConfigError, domain_error, show
from swarm_sitl.model.config_sections import (
    COMM_VARIANTS,
    DTYPES,
    REWARD_MODES,
    SLOT_FRAMES,
    TASKS,
    CommConfig,
    DisturbanceConfig,
    FormationConfig,
    ModelConfig,
    ObstacleConfig,
    RandomizationConfig,
    RewardConfig,
    Scenario,
    TargetConfig,
)
from swarm_sitl.model.sensor import SensorConfig

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = [
    "COMM_VARIANTS", "CONFIG_DIR", "DTYPES", "REWARD_MODES", "SLOT_FRAMES", "TASKS",
    "CommConfig", "ConfigError", "DisturbanceConfig", "FormationConfig", "ModelConfig",
    "ObstacleConfig", "RandomizationConfig", "RewardConfig", "Scenario", "SensorConfig",
    "TargetConfig",
    "apply_overrides", "load_scenario", "parse_override", "scenario_from_dict",
    "scenario_path", "scenario_to_dict", "scenario_to_toml", "toml_value",
]

_D = TypeVar("_D", bound="DataclassInstance")


def _config_dir() -> Path:
    """``configs/`` of the source tree (checkouts, editable installs), else the copy a
    regular install puts under ``<prefix>/share/swarm-sitl/configs`` (pyproject data-files)."""
    source = Path(__file__).resolve().parents[2] / "configs"
    if source.is_dir():
        return source
    return Path(sys.prefix) / "share" / "swarm-sitl" / "configs"


CONFIG_DIR = _config_dir()


def _build(cls: type[_D], data: Mapping[str, Any], prefix: str,
           shown: Mapping[str, str]) -> _D:
    """Build a (nested) frozen dataclass from a mapping, rejecting unknown keys; errors name
    a field as ``shown`` says it was written (an old name, ``config_aliases``)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        label = shown.get(name, name)
        if key not in fields:
            raise ConfigError(f"{show(label)}: unknown key; allowed: "
                              f"{', '.join(sorted(fields))}")
        sub = _dataclass_type(fields[key])
        if sub is not None:
            if not isinstance(value, Mapping):
                raise ConfigError(f"{label}: must be a table of fields")
            kwargs[key] = _build(sub, value, f"{name}.", shown)
        else:
            kwargs[key] = _coerce(value, fields[key], name, label)
    return cls(**kwargs)


def _dataclass_type(f: dataclasses.Field[Any]) -> type[DataclassInstance] | None:
    default = f.default_factory() if f.default_factory is not dataclasses.MISSING else None
    # A section's default is a dataclass instance; is_dataclass is also true of the class.
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return type(default)
    return None


def _coerce(value: object, f: dataclasses.Field[Any], key: str,
            name: str) -> bool | int | float | str | tuple[float, ...]:
    """``value`` as field ``key``'s type, within its domain; errors say ``name``."""
    default = f.default
    shown = show(value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: must be true or false, got {shown}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: must be an integer, got {shown}")
        _in_domain(key, name, value)
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{name}: must be a number, got {shown}")
        if not math.isfinite(value):
            raise ConfigError(f"{name}: must be finite, got {shown}")
        _in_domain(key, name, value)
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{name}: must be a string, got {shown}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list | tuple) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise ConfigError(f"{name}: must be a list of numbers, got {shown}")
        if not all(math.isfinite(v) for v in value):
            raise ConfigError(f"{name}: every value must be finite, got {shown}")
        for v in value:
            _in_domain(key, name, v)
        return tuple(float(v) for v in value)
    raise ConfigError(f"{name}: unsupported field type")


def _in_domain(key: str, name: str, value: float) -> None:
    why = domain_error(key, value)
    if why is not None:
        raise ConfigError(name + why[len(key):])


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``a.b=value`` into its key path and a TOML-parsed value (bare words are strings)."""
    if "=" not in text:
        raise ConfigError(f"--set {show(text)}: expected section.field=value")
    key, raw = text.split("=", 1)
    path = [p.strip() for p in key.strip().split(".")]
    if not all(path):
        raise ConfigError(f"--set {show(text)}: empty key")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_overrides(data: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Return a copy of a raw config mapping with ``--set`` overrides applied."""
    out = _deep_copy(data)
    for text in overrides:
        path, value = parse_override(text)
        aliases.drop_spellings(out, path)
        node = out
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {show(text)}: {show(part)} is not a section")
            node = child
        node[path[-1]] = value
    return out


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def scenario_path(task: str) -> Path:
    """Path of the shipped scenario file of a task."""
    if task not in TASKS:
        raise ConfigError(f"task: must be one of {TASKS}, got {task!r}")
    return CONFIG_DIR / "scenarios" / f"{task}.toml"


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Build and validate a Scenario from a raw mapping (old names read as the new ones)."""
    canon, shown = aliases.canonical(data)
    try:
        return _build(Scenario, canon, "", shown)
    except ConfigError as exc:
        # A section's own checks name its fields by their new names: say the one written.
        field, sep, rest = str(exc).partition(": ")
        if sep and field in shown:
            raise ConfigError(f"{shown[field]}: {rest}") from exc
        raise


def load_scenario(
    task: str = "keep", overrides: Sequence[str] = (), path: Path | None = None
) -> Scenario:
    """Load ``configs/scenarios/<task>.toml`` (or ``path``) and apply ``--set`` overrides."""
    src = path if path is not None else scenario_path(task)
    try:
        with open(src, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(f"scenario file not found: {src}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{src}: not valid TOML ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{src}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at "
                          f"offset {exc.start})") from exc
    if path is None and data.get("task", task) != task:
        # the shipped file of one task must not fly another in its place
        raise ConfigError(f"{src}: says task = {show(data['task'])}, but task {task!r} was "
                          "asked for")
    data.setdefault("task", task)
    scenario = scenario_from_dict(apply_overrides(data, overrides))
    # after the build: a scenario that is refused gets its one-line error alone
    aliases.warn_old_names(data, str(src))
    aliases.warn_old_names(apply_overrides({}, overrides), "the overrides (--set)")
    return scenario


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """A plain mapping of a Scenario (tuples as lists), suitable for TOML or JSON."""

    def conv(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, tuple):
            return list(v)
        return v

    plain: dict[str, Any] = conv(dataclasses.asdict(scenario))
    return plain


def scenario_to_toml(scenario: Scenario) -> str:
    """Serialize a Scenario as TOML (top-level scalars first, then one table per section)."""
    data = scenario_to_dict(scenario)
    lines = [f"{k} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for section, body in data.items():
        if isinstance(body, dict):
            lines.append(f"\n[{section}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in body.items()]
    return "\n".join(lines) + "\n"


def toml_value(v: object) -> str:
    """A TOML literal of a bool, string, number, or a list or tuple of them."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)

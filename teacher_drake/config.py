"""Strict loading of frozen config dataclasses from YAML files or dicts.

Configs are frozen dataclasses; a mistyped key is an error, never silently
ignored (dacite with ``strict=True``). Lists in YAML become tuples.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import dacite
import yaml

C = TypeVar("C")


class ConfigError(ValueError):
    """A config file or dict does not match its dataclass."""


def from_dict(cls: type[C], data: Mapping[str, Any], *, source: str = "config") -> C:
    """Build ``cls`` from ``data``; unknown keys and wrong types raise ConfigError."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a mapping for {cls.__name__}, got {type(data).__name__}")
    try:
        return dacite.from_dict(cls, dict(data), config=dacite.Config(strict=True, cast=[tuple, Path]))
    except dacite.UnexpectedDataError as err:
        valid = ", ".join(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]
        raise ConfigError(f"{source}: unknown key(s) {sorted(err.keys)} for {cls.__name__} (valid: {valid})") from None
    except dacite.DaciteError as err:
        raise ConfigError(f"{source}: {err}") from None


def load_yaml(cls: type[C], path: str | Path) -> C:
    """Load ``cls`` from the YAML file at ``path``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None
    return from_dict(cls, data, source=str(path))


def to_dict(config: Any) -> dict[str, Any]:
    """Plain-Python dict of a config dataclass (tuples become lists), ready for YAML/JSON."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (tuple, list)):
            return [plain(v) for v in value]
        if isinstance(value, Path):
            return str(value)
        return value

    return plain(config)


def save_yaml(config: Any, path: str | Path) -> Path:
    """Write a config dataclass to ``path`` as YAML; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(to_dict(config), sort_keys=False))
    return path

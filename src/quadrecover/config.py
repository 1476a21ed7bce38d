"""Loading typed parameter dataclasses from YAML with errors that name the field.

Every parameter set in quadrecover is a frozen dataclass whose ``__post_init__`` checks
ranges. ``from_mapping`` builds one from a dict (e.g. a YAML section): an unknown or
missing key, or a value of the wrong kind, raises ``ConfigError`` naming ``section.key``.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar, get_type_hints

import numpy as np
import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, unknown, malformed or out of range."""


def check_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")


def check_positive(name: str, value: float) -> None:
    check_finite(name, value)
    if value <= 0.0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")


def check_nonnegative(name: str, value: float) -> None:
    check_finite(name, value)
    if value < 0.0:
        raise ConfigError(f"{name} must be >= 0, got {value!r}")


def check_range(name: str, value: float, lo: float, hi: float) -> None:
    check_finite(name, value)
    if not lo <= value <= hi:
        raise ConfigError(f"{name} must be in [{lo}, {hi}], got {value!r}")


BINNINGS = (1, 2, 4)  # on-sensor binning factors a camera may be configured with


def check_binning(name: str, b: Any, width: int = 0, height: int = 0) -> None:
    """``name`` is a supported binning factor that divides the sensor size (if given), else a ConfigError."""
    if isinstance(b, bool) or b not in BINNINGS:
        raise ConfigError(f"{name} must be one of {', '.join(map(str, BINNINGS))}, got {b!r}")
    if width % b or height % b:
        raise ConfigError(f"{name} {b} must divide the sensor size {width}x{height}")


def _convert(section: str, key: str, hint: Any, value: Any) -> Any:
    where = f"{section}.{key}" if section else key
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where} must be a mapping, got {type(value).__name__}")
        return from_mapping(hint, value, where)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    if hint is tuple or getattr(hint, "__origin__", None) is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        try:
            return tuple(float(v) for v in value)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where} must be a list of numbers, got {value!r}") from exc
    return value


@functools.cache
def _fields_of(cls: type) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The type hints and init fields of a dataclass (resolving the hints compiles their
    strings: a run builds the same classes many times)."""
    return get_type_hints(cls), tuple(f.name for f in dataclasses.fields(cls) if f.init)


def from_mapping(cls: type[T], data: Mapping[str, Any], section: str = "") -> T:
    """Build the dataclass ``cls`` from ``data``; every field must be given, none extra."""
    hints, fields = _fields_of(cls)
    unknown = set(data).difference(fields)
    if unknown:
        where = f" in {section}" if section else ""
        raise ConfigError(f"unknown key(s){where}: {', '.join(sorted(unknown))}")
    kwargs = {}
    for name in fields:
        if name not in data:
            where = f"{section}.{name}" if section else name
            raise ConfigError(f"missing key {where}")
        kwargs[name] = _convert(section, name, hints[name], data[name])
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{section}: {exc}" if section else str(exc)) from None


def to_mapping(obj: Any) -> dict[str, Any]:
    """Inverse of ``from_mapping``: plain dict of lists/floats, YAML- and JSON-safe."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            v = to_mapping(v)
        elif isinstance(v, (tuple, np.ndarray)):
            v = [float(x) for x in v]
        out[f.name] = v
    return out


def merge_overrides(base: dict, overrides: Mapping[str, Any], where: str = "") -> dict:
    """Deep-merge ``overrides`` into a copy of ``base``; keys may be dotted ("a.b.c")."""
    out = copy.deepcopy(base)
    for key, value in overrides.items():
        parts = str(key).split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"override {where}{'.'.join(parts[: i + 1])}: not a section")
            node = node[part]
        last = parts[-1]
        if isinstance(value, Mapping) and isinstance(node.get(last), dict):
            node[last] = merge_overrides(node[last], value, f"{where}{key}.")
        else:
            if last not in node:
                raise ConfigError(f"override {where}{key}: unknown key")
            if isinstance(node[last], dict):
                raise ConfigError(f"override {where}{key}: a section, not a value (name one of its keys)")
            node[last] = value
    return out


def load_yaml(path: str | Path) -> dict[str, Any]:
    """The mapping in a YAML file (a fresh copy: callers may change it). A text is parsed once
    per process (a campaign flies thousands of throws on the same 8 files)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    text = path.read_text()
    data = _PARSED.get(text)
    if data is None:
        try:
            data = yaml.load(text, Loader=_Loader)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: top level must be a mapping")
        if len(_PARSED) < 256:
            _PARSED[text] = data
    return copy.deepcopy(data)


_PARSED: dict[str, dict[str, Any]] = {}  # load_yaml's parsed texts

PARAMS_DIR = Path(__file__).with_name("params")


# libyaml's parser when PyYAML has it (the same documents, ~10x faster: a throw loads 8 files)
class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """Safe loading, and a key given twice in one mapping is an error (YAML would let the
    last one win silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep)

"""Strict conversion between plain mappings (YAML) and config dataclasses."""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any, TypeVar

import yaml

from doorpass.errors import ConfigError

T = TypeVar("T")

_BASE_KEY = "base"


def config_from_mapping(cls: type[T], data: Mapping[str, Any], where: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and wrong types raise :class:`ConfigError`.

    Keys missing from ``data`` take the dataclass default. ``where`` prefixes key names in errors.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where or 'config'}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        name = _join(where, unknown[0])
        raise ConfigError(f"unknown config key '{name}' (known: {', '.join(sorted(fields))})")
    values = {key: _convert(hints[key], value, _join(where, key)) for key, value in data.items()}
    return cls(**values)


def config_to_dict(config: Any) -> dict[str, Any]:
    """The plain (YAML- and JSON-ready) form of a config dataclass; tuples become lists."""
    return _plain(dataclasses.asdict(config))


def parse_overrides(overrides: Sequence[str]) -> dict[str, Any]:
    """Turn ``["a.b=3", "c=[1, 2]"]`` into a nested mapping; values are parsed as YAML."""
    tree: dict[str, Any] = {}
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"override '{item}' is not of the form key.sub=value")
        node = tree
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override '{item}' sets inside '{part}', which is a value")
        try:
            node[parts[-1]] = yaml.safe_load(raw)
        except yaml.YAMLError as error:
            raise ConfigError(f"override '{item}': value is not valid YAML ({error})") from None
    return tree


def available_presets(family: str) -> list[str]:
    """Names of the presets of ``family`` (``sim``, ``train``, ...)."""
    folder = resources.files("doorpass.configs") / family
    if not folder.is_dir():
        return []
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_preset(cls: type[T], family: str, name: str, overrides: Sequence[str] = ()) -> T:
    """Load preset ``name`` of ``family`` into ``cls``, following ``base:`` and then ``overrides``."""
    merged = _merge(_preset_mapping(family, name, seen=()), parse_overrides(overrides))
    return config_from_mapping(cls, merged)


def _preset_mapping(family: str, name: str, seen: tuple[str, ...]) -> dict[str, Any]:
    if name in seen:
        raise ConfigError(f"preset '{family}/{name}' is its own base ({' -> '.join(seen + (name,))})")
    path = resources.files("doorpass.configs") / family / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(available_presets(family)) or "none"
        raise ConfigError(f"unknown {family} preset '{name}' (known: {known})")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise ConfigError(f"preset '{family}/{name}' is not valid YAML: {error}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"preset '{family}/{name}' must be a mapping")
    base = data.pop(_BASE_KEY, None)
    if base is None:
        return data
    return _merge(_preset_mapping(family, str(base), seen + (name,)), data)


def _merge(base: dict[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(dict(out[key]), value)
        else:
            out[key] = value
    return out


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _float_literal(text: str, where: str) -> float:
    """YAML 1.1 reads ``3e-4`` (no dot) as a string; accept such plain number literals for floats."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ConfigError(f"config key '{where}': expected a finite number, got {text!r}")
    return value


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return config_from_mapping(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for option in (a for a in args if a is not type(None)):
            try:
                return _convert(option, value, where)
            except ConfigError:
                continue
        raise ConfigError(f"config key '{where}': {value!r} fits none of {_type_name(tp)}")
    if origin is typing.Literal:
        if value not in args:
            choices = ", ".join(repr(a) for a in args)
            raise ConfigError(f"config key '{where}': {value!r} is not one of {choices}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config key '{where}': expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"config key '{where}': expected {len(args)} items, got {len(value)}")
            items = [_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item_type = args[0] if args else Any
            items = [_convert(item_type, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"config key '{where}': expected a mapping, got {value!r}")
        key_type, value_type = args or (Any, Any)
        return {
            _convert(key_type, k, where): _convert(value_type, v, f"{where}.{k}") for k, v in value.items()
        }
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{where}': expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key '{where}': expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str):
            value = _float_literal(value, where)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key '{where}': expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{where}': expected a string, got {value!r}")
        return value
    raise ConfigError(f"config key '{where}': unsupported type {_type_name(tp)}")

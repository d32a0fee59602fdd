"""The plumbing under the typed configs: dataclass trees to and from plain dicts with a clear
error naming the file and the dotted key, dotted overrides, YAML reading with line and column,
and the stable hash that keys every cache. mtbrl.config re-exports what others use."""

from __future__ import annotations

import hashlib
import json
import re
import types
import typing
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import yaml

from mtbrl.errors import ConfigError


def stable_hash(payload: Any) -> str:
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def to_dict(obj: Any) -> Any:
    """A dataclass tree as plain YAML/JSON-ready values (tuples become lists)."""
    if is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    return obj


# A field's metadata marking a setting added after artifacts and trials were keyed: `key_dict`
# leaves it out while it holds its default, so what was made before it still matches.
LATER = {"later": True}
# A field's metadata marking a setting that says how often the work saves itself, never what it
# makes: `key_dict` always leaves it out, whatever its value.
NOT_KEY = {"not_key": True}


def key_dict(obj: Any) -> Any:
    """`to_dict` for cache keys and trial hashes: a LATER field at its default and every NOT_KEY
    field are left out."""
    if is_dataclass(obj):
        return {f.name: key_dict(getattr(obj, f.name)) for f in fields(obj)
                if not (f.metadata.get("not_key")
                        or (f.metadata.get("later") and getattr(obj, f.name) == f.default))}
    if isinstance(obj, (tuple, list)):
        return [key_dict(v) for v in obj]
    return obj


def from_dict(cls: type, data: Any, where: str, path: str = "") -> Any:
    """Build dataclass `cls` from a mapping, naming `where` and the dotted key on any mismatch."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {path or 'the top level'} must be a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    for key in data:
        if key not in known:
            dotted = f"{path}.{key}" if path else str(key)
            raise ConfigError(f"{where}: unknown key '{dotted}'; expected one of: "
                              f"{', '.join(sorted(known))}")
    kwargs = {}
    for f in fields(cls):
        if f.name in data:
            dotted = f"{path}.{f.name}" if path else f.name
            kwargs[f.name] = _coerce(hints[f.name], data[f.name], where, dotted)
    return cls(**kwargs)


_EXPONENT_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _coerce(tp: Any, value: Any, where: str, path: str) -> Any:
    origin, args = get_origin(tp), get_args(tp)
    if is_dataclass(tp):
        return from_dict(tp, value, where, path)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(inner[0], value, where, path)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{where}: {path} must be one of {list(args)}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: {path} must be a list, got {value!r}")
        return tuple(_coerce(args[0], v, where, f"{path}[{i}]") for i, v in enumerate(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {path} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{where}: {path} must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str) and _EXPONENT_NUMBER.fullmatch(value.strip()):
            return float(value)  # PyYAML (YAML 1.1) reads 3e-4, without a dot, as a string
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: {path} must be a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {path} must be a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: {path} has unsupported type {tp}")  # pragma: no cover


def _set_dotted(data: dict, key: str, value: Any, where: str) -> None:
    node = data
    parts = key.split(".")
    for i, part in enumerate(parts[:-1]):
        if part in node and not isinstance(node[part], dict):
            raise ConfigError(f"{where}: unknown key '{key}': '{'.'.join(parts[:i + 1])}' is a "
                              "setting, not a section")
        if part not in node:
            _unknown(node, parts[:i + 1], where)
        node = node[part]
    if parts[-1] not in node:
        _unknown(node, parts, where)
    node[parts[-1]] = value


def _unknown(node: dict, parts: list[str], where: str) -> None:
    valid = ", ".join(sorted(f"{k}.*" if isinstance(v, dict) else k for k, v in node.items()))
    section = ".".join(parts[:-1])
    raise ConfigError(f"{where}: unknown key '{'.'.join(parts)}'; "
                      f"{f'{section} has' if section else 'expected one of'}: {valid}")


def yaml_error(where: str | Path, exc: yaml.YAMLError) -> ConfigError:
    """A YAML syntax error as one line: the file, the line and column, what the parser saw."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    problem = getattr(exc, "problem", None) or exc.__class__.__name__
    return ConfigError(f"{where}: not valid YAML{at}: {problem}")


def read_yaml(path: str | Path, what: str = "config") -> Any:
    """The parsed content of a YAML file; a missing file or a syntax error is one ConfigError."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} file does not exist") from None
    except (IsADirectoryError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not a readable {what} file ({exc.__class__.__name__})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise yaml_error(path, exc) from None

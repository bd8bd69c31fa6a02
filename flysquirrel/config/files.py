"""Configs from files: `--config FILE` (YAML or JSON) holding any subset of a config's fields.

    {"sim": {"integrator": "rk4", "substeps": 16}, "vehicle": {"mass_kg": 0.7}}

The file may also be a run folder's config.json (`flysquirrel reproduce` / `train` write one): its
"flight" section is used. Missing fields keep their defaults; an unknown key, a wrong type or an
out-of-range value is a ConfigError naming the key and the fix (the CLI prints it as one line, exit 2).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import types
import typing
from pathlib import Path

import yaml

from flysquirrel.config.flight import FlightConfig
from flysquirrel.config.ranges import short
from flysquirrel.errors import ConfigError

MAX_BYTES = 1 << 20
"""A config file is a few kB; larger is refused before parsing (1 MiB)."""
MAX_DEPTH = 16
"""Nesting of mappings and lists a config file may have (FlightConfig needs 3)."""


class _NoAliasLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses aliases (*name): a 400-byte 'billion laughs' file expands to 10^9 values."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.events.AliasEvent):
            mark = self.peek_event().start_mark
            raise ConfigError(f"{self.name}: YAML alias at line {mark.line + 1}; aliases (*name) are not allowed in "
                              "config files, write the values out")
        return super().compose_node(parent, index)


def read_config_file(path: Path) -> dict:
    """The mapping in a .yaml/.yml/.json file; ConfigError when it is missing, not UTF-8, larger than
    MAX_BYTES, nested deeper than MAX_DEPTH, uses YAML aliases or is not a mapping."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--config {path}: no such file; pass a YAML or JSON file")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise ConfigError(f"--config {path}: {size} bytes, more than a config file's {MAX_BYTES}; pass the file of "
                          "config fields")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"--config {path}: not UTF-8 text (byte {err.start}); save it as UTF-8") from None
    kind = "JSON" if path.suffix == ".json" else "YAML"
    try:
        if kind == "JSON":
            data = json.loads(text)
        else:
            loader = _NoAliasLoader(text)
            loader.name = f"--config {path}"
            try:
                data = loader.get_single_data()
            finally:
                loader.dispose()
    except (ValueError, yaml.YAMLError) as err:  # JSONDecodeError, an integer of more than 4300 digits
        line = getattr(err, "lineno", None) or getattr(getattr(err, "problem_mark", None), "line", -1) + 1
        raise ConfigError(f"--config {path}: not valid {kind} (line {line}); fix the syntax") from None
    except RecursionError:
        data = None
        _too_deep(path)
    _check_depth(data, path)
    if not isinstance(data, dict):
        raise ConfigError(f"--config {path}: the file holds a {type(data).__name__}, not a mapping of fields")
    return data


def _too_deep(path: Path) -> None:
    raise ConfigError(f"--config {path}: nested deeper than {MAX_DEPTH} levels; a config file is a mapping of "
                      "sections of fields")


def _check_depth(data: object, path: Path) -> None:
    stack = [(data, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            _too_deep(path)
        children = node.values() if isinstance(node, dict) else node if isinstance(node, list) else ()
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list))


def flight_config_from_file(path: Path, base: FlightConfig = FlightConfig()) -> FlightConfig:
    """`base` with the fields of the file replaced (a run folder's config.json: its "flight" section)."""
    data = read_config_file(path)
    names = {f.name for f in dataclasses.fields(FlightConfig)}
    if "flight" in data and isinstance(data["flight"], dict) and not set(data) <= names:
        data = data["flight"]
    return replace_from_dict(base, data, where=str(path))


def replace_from_dict(base, data: dict, *, where: str, prefix: str = ""):
    """A copy of the dataclass `base` with `data`'s fields (nested dicts for nested dataclasses) replaced;
    validation is the dataclasses' own (__post_init__)."""
    fields = {f.name: f for f in dataclasses.fields(base)}
    hints = typing.get_type_hints(type(base))
    changes = {}
    for key, value in data.items():
        name = prefix + (short(key, 60) if not isinstance(key, str) else key if len(key) <= 60 else key[:57] + "...")
        if key not in fields:
            close = difflib.get_close_matches(str(key)[:100], list(fields), n=1)
            known = ", ".join(fields)
            if len(known) > 300:  # a long config: the first fields and the count, so the line stays readable
                known = known[:300].rsplit(", ", 1)[0] + f", ... ({len(fields)} fields: see --help)"
            hint = f" (did you mean {prefix}{close[0]}?)" if close else f"; known: {known}"
            raise ConfigError(f"{where}: unknown config key {name}{hint}")
        current = getattr(base, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: {name} must be a mapping of its fields, got {short(value)}")
            changes[key] = replace_from_dict(current, value, where=where, prefix=f"{name}.")
        else:
            changes[key] = _coerce(value, hints[key], name, where)
    return dataclasses.replace(base, **changes)


def _coerce(value, hint, name: str, where: str):
    """JSON/YAML value -> the field's type (lists -> tuples, ints -> floats); ConfigError otherwise."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for arg in (a for a in args if a is not type(None)):
            try:
                return _coerce(value, arg, name, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: {name} = {short(value)} has the wrong type; expected {hint}")
    if origin is typing.Literal:
        if value in args:
            return value
        raise ConfigError(f"{where}: {name} = {short(value)}; use one of {', '.join(map(repr, args))}")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: {name} must be a list, got {short(value)}")
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(items) != len(value):
            raise ConfigError(f"{where}: {name} needs {len(items)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{name}[{i}]", where) for i, (v, a) in enumerate(zip(value, items, strict=True)))
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if hint in (int, str, bool) and type(value) is hint:
        return value
    expected = getattr(hint, '__name__', hint)
    raise ConfigError(f"{where}: {name} = {short(value)} has the wrong type; expected {expected}")

"""Typed configs: dataclasses read from and written to YAML with Drake's typed YAML.

Every config in sdn-drake (law families, encoders, training settings, pipeline settings) is a
plain (mutable) dataclass with ``list`` rather than ``tuple`` fields, so that
``pydrake.common.yaml.yaml_load_typed`` / ``yaml_dump_typed`` read and write it field by field,
rejecting unknown fields and values of the wrong type. A config class derives from
:class:`~sdn_drake.checks.Checked`; its checks run (on every nested config too) after every
load, so a loaded config is checked exactly as a constructed one.
Checkpoints store the same configs as JSON (``dataclasses.asdict``), read back with
:func:`config_from_dict`.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from pathlib import Path
from typing import TypeVar

import yaml
from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load, yaml_load_typed

T = TypeVar("T")


class ConfigError(ValueError):
    """A config value or file that cannot be used; the message names the source and field."""


def _checked(config, source: str):
    """Checks every nested config, innermost first (its field types and ``validate()``, see
    :class:`~sdn_drake.checks.Checked`)."""
    for item in dataclasses.fields(config):
        value = getattr(config, item.name)
        if dataclasses.is_dataclass(value):
            _checked(value, f"{source}: {item.name}")
    check = getattr(config, "check", None) or getattr(config, "validate", None)
    if check is not None:
        try:
            check()
        except ValueError as err:
            raise ConfigError(f"{source}: {err}") from err
    return config


def config_from_dict(schema: type[T], data, source: str) -> T:
    """``schema`` filled from a dict (missing fields keep their defaults), then validated."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of {schema.__name__} fields, got "
                          f"{type(data).__name__}")
    return config_from_yaml(schema, json.dumps(data), source)


# What Drake's typed YAML raises for a value of the wrong shape: it asserts that a nested
# config is given as a mapping (``sdn: 3``), hence AssertionError.
_LOAD_ERRORS = (RuntimeError, ValueError, TypeError, KeyError, AttributeError, AssertionError)


def _scalar_for_list(schema, data, prefix: str = "") -> str | None:
    """The dotted name of a ``list`` field of ``schema`` (or a list entry of a ``dict`` field)
    that ``data`` gives as one string (``learned: kp``, ``fixed: {kp: abc}``), which Drake's
    typed YAML would read as a list of its characters."""
    if not isinstance(data, dict):
        return None
    hints = typing.get_type_hints(schema)
    for name, value in data.items():
        hint = hints.get(name)
        if typing.get_origin(hint) is list and isinstance(value, str):
            return prefix + name
        if typing.get_origin(hint) is dict and isinstance(value, dict) \
                and typing.get_origin(typing.get_args(hint)[1]) is list:
            for key, entry in value.items():
                if isinstance(entry, str):
                    return f"{prefix}{name}.{key}"
        if dataclasses.is_dataclass(hint):
            inner = _scalar_for_list(hint, value, f"{prefix}{name}.")
            if inner:
                return inner
    return None


def _in_mapping_field(schema, dotted: str) -> bool:
    """Whether ``dotted`` names an entry of a ``dict`` field (``fixed.kp``), not a field."""
    names = dotted.split(".")
    for name in names[:-1]:
        hint = typing.get_type_hints(schema).get(name)
        if typing.get_origin(hint) is dict:
            return True
        schema = hint
    return False


def _failing_field(schema, data, prefix: str = "") -> str | None:
    """The dotted name of the (innermost) field of ``data`` that ``schema`` refuses."""
    if not isinstance(data, dict):
        return None
    types = {f.name: f.type for f in dataclasses.fields(schema)}
    for name, value in data.items():
        try:
            yaml_load_typed(schema=schema, data=yaml_dump({name: value}))
        except _LOAD_ERRORS:
            inner = (_failing_field(types[name], value, f"{prefix}{name}.")
                     if dataclasses.is_dataclass(types.get(name)) else None)
            return inner or prefix + name
    return None


class _UniqueKeyLoader(yaml.SafeLoader):
    """A YAML loader that refuses a key given twice in one mapping (YAML's rule; PyYAML and
    Drake would keep the last one silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"the key {key!r} is given twice", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def _check_unique_keys(text: str):
    """yaml.YAMLError (with the line) where a mapping in ``text`` gives a key twice."""
    yaml.load(text, Loader=_UniqueKeyLoader)


def config_from_yaml(schema: type[T], text: str, source: str) -> T:
    """``schema`` filled from YAML text, then validated; ConfigError naming ``source`` and the
    field."""
    if not text.strip():
        raise ConfigError(f"{source}: the config file is empty (give name: value lines, as "
                          f"--print-config writes, or leave the option out for the defaults)")
    try:
        _check_unique_keys(text)
        data = yaml_load(data=text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err)
        raise ConfigError(f"{source}: not valid YAML{where}: {problem}") from err
    if not isinstance(data, dict):
        found = "nothing (an empty file)" if data is None else f"a {type(data).__name__}"
        raise ConfigError(f"{source}: expected a mapping of {schema.__name__} fields "
                          f"(name: value lines, as --print-config writes), got {found}")
    scalar = _scalar_for_list(schema, data)
    if scalar:
        text = _data_at(data, scalar)
        example = "" if _in_mapping_field(schema, scalar) else f" (for example [{text}])"
        raise ConfigError(f"{source}: field {scalar!r} must be a list{example}, got the string "
                          f"{text!r}")
    try:
        config = yaml_load_typed(schema=schema, data=text)
    except _LOAD_ERRORS as err:
        try:
            field = _failing_field(schema, data)
        except _LOAD_ERRORS:
            field = None
        where = f" field {field!r}" if field else ""
        detail = ("a group of settings must be given as a mapping of its fields"
                  if isinstance(err, AssertionError) else err)
        raise ConfigError(f"{source}: not a valid {schema.__name__}{where} ({detail})") from err
    return _checked(config, source)


def _data_at(data: dict, dotted: str):
    """The value at a dotted field name in nested YAML data."""
    for name in dotted.split("."):
        data = data[name]
    return data


def read_config_text(path, what: str = "config") -> str:
    """The text of a YAML file; ConfigError naming the file when it cannot be read or is not
    text."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the {what} file ({err.strerror})") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not a text (YAML) file: byte {err.start} is not UTF-8 "
                          f"(is it a checkpoint or data file?)") from err


def load_config(schema: type[T], path) -> T:
    """Reads a YAML config file (as printed by :func:`dump_config`)."""
    return config_from_yaml(schema, read_config_text(path), str(path))


def dump_config(config) -> str:
    """YAML text of a config dataclass; :func:`load_config` reads it back to an equal config."""
    return yaml_dump_typed(config)


def config_to_dict(config) -> dict:
    """A JSON-ready dict of a config dataclass (for metrics and checkpoints)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def overlay_changes(config, base, changed):
    """Sets on ``config`` every field (nested configs field by field) in which ``changed``
    differs from ``base``: a preset such as ``quick()`` applied on top of a loaded config."""
    for item in dataclasses.fields(config):
        old, new = getattr(base, item.name), getattr(changed, item.name)
        if dataclasses.is_dataclass(new) and dataclasses.is_dataclass(getattr(config,
                                                                              item.name)):
            overlay_changes(getattr(config, item.name), old, new)
        elif old != new:
            setattr(config, item.name, new)
    return config


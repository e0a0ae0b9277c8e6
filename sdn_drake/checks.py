"""The checks every config dataclass runs when it is made: each error names the class, the
field, what was expected and the value given.

A config (law family, encoder, training, selection or pipeline settings) derives from
:class:`Checked`. Constructing one, from Python or from a YAML file (:mod:`sdn_drake.config`),
checks every field against its annotation (a whole number, a number, true or false, text, a
list of them, a nested config, or None where the annotation allows it; a field's
``metadata["expected"]`` words what it takes where the annotation does not), then runs the class's
``validate()``, which checks ranges with :func:`at_least`, :func:`positive`,
:func:`non_negative`, :func:`one_of`, :func:`check_seed` and :func:`require`. No Drake and no
torch here: every layer uses it.
:class:`TrainingDiverged` is the error of a training run whose loss stopped being finite.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import types
import typing
from collections.abc import Mapping


class TrainingDiverged(ValueError):
    """A training loss became NaN or infinite (raised by the training engine): the learning
    rate is too large for the data, or the data's scale is too large (states or actions of
    1e100, say).
    Here rather than beside the engine so that the command line can catch it without torch."""


class Checked:
    """Base of the config dataclasses: field types checked on construction, then
    :meth:`validate`."""

    def __post_init__(self):
        self.check()

    def check(self):
        """Checks every field against its annotation (a tuple given for a list field becomes a
        list), then :meth:`validate`; ValueError naming the first field that is wrong."""
        hints = _field_types(type(self))
        for item in dataclasses.fields(self):
            value, hint = getattr(self, item.name), hints[item.name]
            if not _matches(value, hint):
                expected = item.metadata.get("expected") or _describe(hint)
                raise ValueError(f"{type(self).__name__}.{item.name} must be {expected}, got "
                                 f"{value!r}")
            if typing.get_origin(hint) is list and isinstance(value, tuple):
                object.__setattr__(self, item.name, list(value))
        self.validate()

    def validate(self):
        """Range checks beyond the field types (the subclasses' own); ValueError naming the
        field."""


def require(config, condition: bool, name: str, expected: str):
    """ValueError ``"<Class>.<name> must be <expected>, got <value>"`` unless ``condition``."""
    if not condition:
        raise ValueError(f"{type(config).__name__}.{name} must be {expected}, got "
                         f"{getattr(config, name)!r}")


SEED_LIMIT = 2 ** 31
"""Seeds are whole numbers in [0, 2^31): what the command line's --seed takes, with room for
the offsets the pipelines add for their own draws."""


def check_seed(config, name: str = "seed"):
    """The named field is a seed in [0, :data:`SEED_LIMIT`)."""
    require(config, 0 <= getattr(config, name) < SEED_LIMIT, name, "in [0, 2^31)")


def at_least(config, minimum, *names: str):
    """Every named field >= ``minimum``."""
    for name in names:
        require(config, getattr(config, name) >= minimum, name, f">= {minimum}")


def positive(config, *names: str, unit: str = ""):
    """Every named field finite and > 0 (``unit`` is said in the message)."""
    for name in names:
        value = getattr(config, name)
        require(config, math.isfinite(value) and value > 0, name,
                f"> 0{' ' + unit if unit else ''}")


def non_negative(config, *names: str, unit: str = ""):
    """Every named field finite and >= 0."""
    for name in names:
        value = getattr(config, name)
        require(config, math.isfinite(value) and value >= 0, name,
                f">= 0{' ' + unit if unit else ''}")


def one_of(config, name: str, choices):
    """The named field is one of ``choices``."""
    require(config, getattr(config, name) in choices, name, f"one of {list(choices)}")


@functools.cache
def _field_types(cls) -> dict:
    return typing.get_type_hints(cls)


def _matches(value, hint) -> bool:
    """Whether ``value`` is of the annotated type ``hint`` (ints count as numbers, never bools)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, h) for h in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, numbers.Real) and not isinstance(value, bool)
    if origin is list:
        return isinstance(value, (list, tuple)) and all(_matches(v, args[0]) for v in value)
    if origin is tuple:
        return (isinstance(value, (list, tuple)) and len(value) == len(args)
                and all(_matches(v, h) for v, h in zip(value, args)))
    if origin is dict:
        return isinstance(value, Mapping)
    return isinstance(value, hint) if isinstance(hint, type) else True


def _describe(hint) -> str:
    """What ``hint`` asks for, in words."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(h) for h in args)
    if origin is list:
        return f"a list ({_describe(args[0])} each)"
    if origin is tuple:
        return f"{len(args)} numbers"
    words = {type(None): "None", bool: "true or false", int: "a whole number",
             float: "a number", str: "text", dict: "a mapping"}
    if (origin or hint) in words:
        return words[origin or hint]
    name = getattr(hint, "__name__", str(hint))
    return f"{'an' if name[:1] in 'AEIOU' else 'a'} {name}"

"""How a config field is declared once and checked (standard library only, so every layer may use it, the hardware
one included): `param` puts a field's default, docstring and allowed range or choices into the dataclass field's
metadata, and `check_fields` (a config's `__post_init__`) refuses any value outside them with one message style,
`OWNER: field 'NAME' = VALUE is outside the allowed range [LOW, HIGH]`."""

from __future__ import annotations

import math
import numbers
import re
import typing
from dataclasses import MISSING, field, fields


def check_range(owner: str, name: str, value: float, low: float, high: float,
                error: type[ValueError] = ValueError) -> None:
    """Raise `error` naming `owner.name` and the allowed range unless value is a finite number in [low, high]."""
    if not isinstance(value, (int, float)) or not math.isfinite(value) or not low <= value <= high:
        raise error(f"{owner}: field '{name}' = {value!r} is outside the allowed range [{low}, {high}]")


def param(default=MISSING, doc: str = "", *, low: float | None = None, high: float | None = None,
          choices: tuple | None = None, factory=None):
    """A config field declared once: its default (none: a required field; or `factory` for a nested config), its
    docstring, and its allowed closed range [low, high] or its allowed `choices`."""
    meta = {"doc": doc, "low": low, "high": high, "choices": None if choices is None else tuple(choices)}
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


def owner_name(cls) -> str:
    """How messages name a config class: 'SimConfig' -> 'sim config', 'WarmStartConfig' -> 'warm start config'."""
    return re.sub(r"(?<!^)(?=[A-Z])", " ", cls.__name__).lower()


def field_choices(cls, name: str) -> tuple:
    """The allowed values declared for field `name` of config class `cls` (empty: not a choice)."""
    return next(f for f in fields(cls) if f.name == name).metadata.get("choices") or ()


def check_fields(cfg) -> None:
    """Raise ValueError naming the config, the field and its allowed range or choices for any value outside its
    declaration (`param`); a whole-number field must hold a whole number."""
    owner = owner_name(type(cfg))
    hints = typing.get_type_hints(type(cfg))
    for f in fields(cfg):
        value, meta = getattr(cfg, f.name), f.metadata
        choices = meta.get("choices")
        if choices is not None and value not in choices:
            raise ValueError(f"{owner}: field '{f.name}' is {value!r}; allowed: {', '.join(map(str, choices))}")
        if meta.get("low") is not None or meta.get("high") is not None:
            low = -math.inf if meta.get("low") is None else meta["low"]
            high = math.inf if meta.get("high") is None else meta["high"]
            check_range(owner, f.name, value, low, high, error=ValueError)
        if hints.get(f.name) is int and (isinstance(value, bool) or not isinstance(value, numbers.Integral)):
            if not (isinstance(value, float) and value.is_integer()):
                raise ValueError(f"{owner}: field '{f.name}' = {value!r} must be a whole number")

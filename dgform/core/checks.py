"""Checks shared by the typed configs: a hand-written JSON config is refused where it is read, with the
field named, not where a value is first used."""

from __future__ import annotations

import dataclasses
import math
import numbers
import typing
from typing import Any

import tyro

from dgform.core.errors import require

FLAT = tyro.conf.arg(name="")
"""Nested settings as options of their own (``--alpha-lr``): also lets a bad value's InputError reach
the CLI, which prints it as one line (tyro boxes errors of prefixed nested configs)."""


def check_types(config: Any) -> None:
    """Each int, float, bool or str field of a config dataclass holds that type (a float a finite
    number): a hand-written JSON config is refused here, not where the value is first used."""
    hints = typing.get_type_hints(type(config))
    owner = type(config).__name__
    for f in dataclasses.fields(config):
        kind, v = hints.get(f.name), getattr(config, f.name)
        if kind is float:
            ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
            require(ok, owner, f.name, f"must be a finite number, got {str(v)[:40]!r}")
        elif kind is int:
            ok = isinstance(v, numbers.Integral) and not isinstance(v, bool)
            require(ok, owner, f.name, f"must be a whole number, got {str(v)[:40]!r}")
        elif kind in (bool, str):
            require(isinstance(v, kind), owner, f.name, f"must be {kind.__name__}, got {str(v)[:40]!r}")


def tuples(d: dict) -> dict:
    """JSON turns tuples into lists; frozen configs (hashable, compared by value) want them back."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}

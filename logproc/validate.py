"""Range checks for the stages' config dataclasses (a recipe's tables): every number finite,
counts and thresholds in their range. A failed check is a :class:`RecipeError`; the recipe
loader adds the file and the table to it."""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Iterable
from typing import Any

from logproc.errors import RecipeError


def check_ranges(
    config: Any,
    *,
    positive: Iterable[str] = (),
    non_negative: Iterable[str] = (),
    fraction: Iterable[str] = (),
) -> None:
    """Raise :class:`RecipeError` when a numeric field of the dataclass ``config`` is NaN or
    infinite, a ``positive`` one is not > 0, a ``non_negative`` one is < 0, or a ``fraction``
    one is outside [0, 1]. ``None`` values (optional fields left unset) pass."""
    values = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    for name, value in values.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise RecipeError(f"{name} must be a finite number, got {value!r}")
    for name in positive:
        if values[name] is not None and not values[name] > 0:
            raise RecipeError(f"{name} must be > 0, got {values[name]!r}")
    for name in non_negative:
        if values[name] is not None and not values[name] >= 0:
            raise RecipeError(f"{name} must be >= 0, got {values[name]!r}")
    for name in fraction:
        if values[name] is not None and not 0 <= values[name] <= 1:
            raise RecipeError(f"{name} must be between 0 and 1, got {values[name]!r}")


def check_choices(config: Any) -> None:
    """Raise :class:`RecipeError` when a ``Literal``-typed field of ``config`` holds a value
    outside its choices (dataclasses do not check types at run time)."""
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        hint = hints[f.name]
        if typing.get_origin(hint) is typing.Literal:
            value = getattr(config, f.name)
            allowed = typing.get_args(hint)
            if value not in allowed:
                raise RecipeError(
                    f"unknown {f.name} {value!r}", hint=f"use one of {', '.join(map(str, allowed))}"
                )

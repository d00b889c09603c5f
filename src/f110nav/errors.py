"""Errors that name the offending field and the range it must lie in.

Every edge (CLI, ROS parameter callback, TOML loader) turns these into one line for a person,
so the message must be complete on its own.
"""

from __future__ import annotations

import math


class ConfigError(ValueError):
    """A value outside its allowed range; `field` and `allowed` say which and where."""

    def __init__(self, field: str, allowed: str, value: object) -> None:
        self.field = field
        self.allowed = allowed
        self.value = value
        super().__init__(f"{field} must be {allowed}, got {value!r}")

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, str, object]]:
        """Pickled with its three fields (a process pool or Dask sends it back whole)."""
        return type(self), (self.field, self.allowed, self.value)


def require_number(field: str, value: object, *, unit: str = "") -> float:
    """Return `value` as a finite float or raise ConfigError."""
    return require_range(field, value, low=-math.inf, unit=unit)


def require_range(
    field: str,
    value: object,
    *,
    low: float,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
) -> float:
    """Return `value` as a float inside [low, high] (ends open as asked) or raise ConfigError."""
    left = "(" if low_open or math.isinf(low) else "["
    right = ")" if high_open or math.isinf(high) else "]"
    allowed = f"a finite number in {left}{low:g}, {high:g}{right}{_unit(unit)}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field, allowed, value)
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(field, allowed, value)
    too_low = number <= low if low_open else number < low
    too_high = number >= high if high_open else number > high
    if too_low or too_high:
        raise ConfigError(field, allowed, value)
    return number


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def validate_fields(obj: object, prefix: str, ranges: dict[str, tuple[float, float, str]]) -> None:
    """Check and normalise fields of a frozen dataclass: {name: (low, high, unit)}, closed ranges.

    Errors name the field as `prefix.name`, as a profile file spells it.
    """
    for name, (low, high, unit) in ranges.items():
        value = require_range(f"{prefix}.{name}", getattr(obj, name), low=low, high=high, unit=unit)
        object.__setattr__(obj, name, value)

"""Value checks for every setting, from ``gymnasium.make`` down to the kernels.

Each parameter has one name and one range, checked by one of these functions where
the parameter is owned (the mesh, a settings object, the world, a scene); the error
is a :class:`ParameterError` (a ``ValueError``) whose message names the parameter
and what is allowed: ``damping must be a finite number >= 0, got -1.0``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "ParameterError",
    "positive",
    "non_negative",
    "finite",
    "in_range",
    "integer",
    "boolean",
    "vector",
    "one_of",
]


class ParameterError(ValueError):
    """A setting outside what is allowed: ``name`` must be ``allowed``, got ``value``."""

    def __init__(self, name: str, allowed: str, value):
        super().__init__(f"{name} must be {allowed}, got {value!r}")
        self.name = name
        self.allowed = allowed
        self.value = value

    def renamed(self, name: str) -> ParameterError:
        """The same error for a parameter the caller knows under ``name``."""
        return ParameterError(name, self.allowed, self.value)


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def positive(name: str, value) -> float:
    """A finite number > 0."""
    if not _is_number(value) or not math.isfinite(value) or value <= 0:
        raise ParameterError(name, "a positive finite number", value)
    return float(value)


def non_negative(name: str, value) -> float:
    """A finite number >= 0."""
    if not _is_number(value) or not math.isfinite(value) or value < 0:
        raise ParameterError(name, "a finite number >= 0", value)
    return float(value)


def finite(name: str, value) -> float:
    if not _is_number(value) or not math.isfinite(value):
        raise ParameterError(name, "a finite number", value)
    return float(value)


def in_range(name: str, value, low: float, high: float, *, low_open: bool = False,
             high_open: bool = False) -> float:
    """A number in ``[low, high]``, ``(low, ...`` with ``low_open``, ``..., high)`` with
    ``high_open``."""
    ok = _is_number(value) and math.isfinite(value)
    if ok:
        ok = (value > low if low_open else value >= low) and (value < high if high_open else value <= high)
    if not ok:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ParameterError(name, f"a number in {interval}", value)
    return float(value)


def integer(name: str, value, minimum: int, allow_none: bool = False, none: str = "None"):
    """An integer >= ``minimum`` (or ``None`` with ``allow_none``; ``none`` is how the
    caller spells it, e.g. ``null`` in YAML)."""
    if allow_none and value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        extra = f" or {none}" if allow_none else ""
        raise ParameterError(name, f"an integer >= {minimum}{extra}", value)
    return int(value)


def boolean(name: str, value, allow_none: bool = False):
    if allow_none and value is None:
        return None
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterError(name, "True, False or None" if allow_none else "True or False", value)
    return bool(value)


def vector(name: str, value, dim: int) -> np.ndarray:
    """A finite vector of length ``dim`` (a new float64 array)."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (dim,) or not np.all(np.isfinite(arr)):
        raise ParameterError(name, f"a finite vector of length {dim}", value)
    return arr


def one_of(name: str, value, allowed) -> str:
    if value not in allowed:
        raise ParameterError(name, f"one of {', '.join(map(str, allowed))}", value)
    return value

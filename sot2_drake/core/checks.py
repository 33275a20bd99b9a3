"""Input checks shared by every system: one-line errors that name the offending field."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Literal

import numpy as np


class ScenarioError(ValueError):
    """A scenario that cannot be loaded or built; the message names the file and the field."""


class ReportError(RuntimeError):
    """A table that could not be formatted from runs already saved (``results.json``); the
    message names the table and where the runs are."""


Bound = Literal["any", "positive", "nonnegative"]


def per_joint(
    name: str, values: Sequence[float] | float, n: int, *, bound: Bound = "any"
) -> np.ndarray:
    """``values`` as a length-``n`` vector (one value broadcasts to every joint).

    Raises ``ValueError`` naming ``name`` when the length is neither 1 nor ``n``, a value is not
    finite, or a value breaks ``bound``.
    """
    array = np.atleast_1d(np.asarray(values, dtype=float)).ravel()
    if array.size == 1:
        array = np.full(n, array[0])
    if array.size != n:
        raise ValueError(f"{name} has {array.size} entries; expected 1 or {n} (one per joint)")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    if bound == "positive" and np.any(array <= 0.0):
        raise ValueError(f"{name} must be > 0, got {array.tolist()}")
    if bound == "nonnegative" and np.any(array < 0.0):
        raise ValueError(f"{name} must be >= 0, got {array.tolist()}")
    return array


def positive_scalar(name: str, value: float) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` unless finite and > 0."""
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


def nonnegative_scalar(name: str, value: float) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` unless finite and >= 0."""
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {value}")
    return value


def integer_at_least(name: str, value: object, minimum: int) -> int:
    """``value`` as an int, or ``ValueError`` naming ``name`` unless an integer >= ``minimum``.

    Integral floats (``3.0``) are accepted; ``1.5``, ``nan`` and booleans are not.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if not isinstance(value, numbers.Integral) and not (
        math.isfinite(float(value)) and float(value).is_integer()
    ):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    count = int(value)
    if count < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return count

"""Checks for the settings dataclasses of every part.

Each part owns its settings as frozen dataclasses and checks them once, in
``__post_init__``, with these helpers. A failed check raises :class:`ValueError` whose
message starts with the field's name, e.g. ``horizon: expected an integer >= 2, got 1``,
so the same message reads well from plain Python and, located at the dataclass, from
the launch-config loader (``bluerov2.yaml: mpc: horizon: expected ...``).

Every number of a settings object must be finite: :func:`finite` walks all fields
(tuples included) and rejects NaN and infinity, so a check such as ``> 0`` never has to
think about them. Fields that may be unbounded say so with ``None``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any

Number = int | float


def _numbers(value: Any) -> Iterable[float]:
    if isinstance(value, bool):
        return
    if isinstance(value, (int, float)):
        yield float(value)
    elif isinstance(value, (tuple, list)):
        for item in value:
            yield from _numbers(item)


def finite(settings: Any) -> None:
    """Reject NaN or infinity in any number (or tuple of numbers) field of a dataclass.

    Raises:
        ValueError: naming the first non-finite field.
    """
    for item in dataclasses.fields(settings):
        value = getattr(settings, item.name)
        if any(not math.isfinite(x) for x in _numbers(value)):
            raise ValueError(f"{item.name}: expected finite numbers, got {_show(value)}")


def _show(value: Any) -> str:
    return repr(list(value)) if isinstance(value, tuple) else repr(value)


def _values(settings: Any, name: str) -> list[float]:
    value = getattr(settings, name)
    if value is None:
        return []
    return list(_numbers(value))


def positive(settings: Any, *names: str) -> None:
    """Every number in each named field is > 0 (None passes: it means 'not set')."""
    for name in names:
        if any(not x > 0 for x in _values(settings, name)):
            raise ValueError(f"{name}: expected numbers > 0, got {_show(getattr(settings, name))}")


def non_negative(settings: Any, *names: str) -> None:
    """Every number in each named field is >= 0 (None passes)."""
    for name in names:
        if any(not x >= 0 for x in _values(settings, name)):
            raise ValueError(f"{name}: expected numbers >= 0, got {_show(getattr(settings, name))}")


def in_range(
    settings: Any,
    name: str,
    low: Number | None = None,
    high: Number | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """Every number in the field lies in the interval; open ends exclude the bound."""
    for x in _values(settings, name):
        bad = (low is not None and (x <= low if low_open else x < low)) or (
            high is not None and (x >= high if high_open else x > high)
        )
        if bad:
            left = "(" if low_open else "["
            right = ")" if high_open else "]"
            interval = f"{left}{'-inf' if low is None else low}, {'inf' if high is None else high}{right}"
            raise ValueError(f"{name}: expected numbers in {interval}, got {_show(getattr(settings, name))}")


def length(settings: Any, name: str, *sizes: int) -> None:
    """The sequence field has one of the given lengths (None passes)."""
    value = getattr(settings, name)
    if value is not None and len(value) not in sizes:
        expected = " or ".join(str(s) for s in sizes)
        raise ValueError(f"{name}: expected {expected} values, got {len(value)}")


def one_of(settings: Any, name: str, choices: Sequence[Any]) -> None:
    """The field is one of the choices (a run-time guard for Literal fields)."""
    value = getattr(settings, name)
    if value not in choices:
        raise ValueError(f"{name}: expected one of {list(choices)}, got {value!r}")


def require(condition: bool, name: str, message: str) -> None:
    """Raise ``ValueError('name: message')`` unless ``condition`` holds (cross-field checks)."""
    if not condition:
        raise ValueError(f"{name}: {message}")

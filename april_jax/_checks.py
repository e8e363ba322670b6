"""Small argument checks shared by the algorithm's modules (Python level, before compiling)."""

from __future__ import annotations

import numbers
from typing import Any


def check_positive_int(name: str, value: Any, where: str) -> None:
    """Raise ``ValueError`` unless ``value`` is a Python int >= 1."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{where}: {name} must be an integer >= 1, got {value!r}")

"""Argument types of the ``april`` console script, shared by its commands.

Each is an ``argparse`` ``type=``: it parses the text and raises
``argparse.ArgumentTypeError`` naming the option and what is allowed, so a
bad value ends the command before any env is built or anything compiles.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

__all__ = ["env_name", "expert_spec", "int_at_least", "nonneg_float", "port", "positive_int"]


def int_at_least(name: str, minimum: int) -> Callable[[str], int]:
    """The type of an integer option ``name`` that must be ``>= minimum``."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= {minimum}, "
                                             f"got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= {minimum}, "
                                             f"got {value}")
        return value
    return parse


def positive_int(name: str) -> Callable[[str], int]:
    """The type of an integer option ``name`` that must be ``>= 1``."""
    return int_at_least(name, 1)


def nonneg_float(name: str) -> Callable[[str], float]:
    """The type of a finite real option ``name`` that must be ``>= 0``."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number >= 0, got {text!r}") from None
        if not value >= 0 or value == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number >= 0, got {text}")
        return value
    return parse


def env_name(text: str) -> str:
    """An ``envs.make`` name: one of the project's envs, ``gymnax:NAME`` or ``brax:NAME``."""
    import envs

    try:
        envs.check_name(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err).replace("envs.make: ", "")) from None
    return text


def port(text: str) -> int:
    """A TCP port, 0-65535 (0: a free one)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"--port must be an integer in [0, 65535] (0: a free "
                                         f"port), got {text!r}")
    return value


def expert_spec(text: str) -> str:
    """``person`` or a teacher (:func:`april_jax.methods.experts.parse`): ``emulated``, or
    ``KEY=VALUE[,KEY=VALUE...]`` with KEY among eps/flip, beta/boltzmann, equal,
    skip, gamma; the syntax and ranges are checked here, before any env or compile."""
    from april_jax.methods import experts as teachers

    text = text.strip()
    if text == "person":
        return text
    try:
        teachers.parse_fields(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{err} (or person)") from None
    return text

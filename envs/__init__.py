"""Environments for april-jax: pure JAX step functions behind one contract.

>>> import envs
>>> env, params = envs.make("mountain_car")

See ``envs.base`` for the contract a user's own environment must follow.
"""

from __future__ import annotations

from envs.base import Environment, StepResult, pytree_dataclass, static_field
from envs.cancer import Cancer, CancerOutcome, CancerParams, CancerState
from envs.mountain_car import (
    MountainCar,
    MountainCarOutcome,
    MountainCarParams,
    MountainCarState,
)

_REGISTRY = {
    "mountain_car": MountainCar,
    "cancer": Cancer,
}


def registered() -> tuple[str, ...]:
    """The names ``make`` accepts."""
    return tuple(sorted(_REGISTRY))


def make(name: str) -> tuple[Environment, object]:
    """Return ``(env, default_params)`` for a registered environment name.

    Raises:
      ValueError: if ``name`` is not registered; the message lists valid names.
    """
    if name not in _REGISTRY:
        raise ValueError(
            f"envs.make: unknown environment {name!r}; valid names are "
            + ", ".join(repr(n) for n in registered())
        )
    env = _REGISTRY[name]()
    return env, env.default_params()


__all__ = [
    "Cancer",
    "CancerOutcome",
    "CancerParams",
    "CancerState",
    "Environment",
    "MountainCar",
    "MountainCarOutcome",
    "MountainCarParams",
    "MountainCarState",
    "StepResult",
    "make",
    "pytree_dataclass",
    "registered",
    "static_field",
]

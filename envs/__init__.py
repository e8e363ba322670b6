"""Environments for april-jax: pure JAX step functions behind one contract.

>>> import envs
>>> env, params = envs.make("mountain_car")
>>> env, params = envs.make("swarm", num_robots=8, target="dispersion")

See ``envs.base`` for the contract a user's own environment must follow.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from envs.base import Environment, StepResult, pytree_dataclass, static_field
from envs.cancer import PREFERENCES as CANCER_PREFERENCES
from envs.cancer import Cancer, CancerOutcome, CancerParams, CancerState
from envs.swarm import TARGETS as SWARM_TARGETS
from envs.swarm import Swarm, SwarmOutcome, SwarmParams, SwarmState
from envs.mountain_car import (
    MountainCar,
    MountainCarOutcome,
    MountainCarParams,
    MountainCarState,
)

_REGISTRY = {
    "mountain_car": MountainCar,
    "cancer": Cancer,
    "swarm": Swarm,
}


def registered() -> tuple[str, ...]:
    """The names ``make`` accepts."""
    return tuple(sorted(_REGISTRY))


def make(name: str, **options) -> tuple[Environment, object]:
    """Return ``(env, default_params)`` for a registered environment name.

    ``options`` are the environment's own settings (its dataclass fields),
    e.g. ``envs.make("swarm", num_robots=12, target="dispersion")``.

    Raises:
      ValueError: if ``name`` is not registered (the message lists valid
        names), or an option is not one of the env's settings or out of range.
    """
    if name not in _REGISTRY:
        raise ValueError(
            f"envs.make: unknown environment {name!r}; valid names are "
            + ", ".join(repr(n) for n in registered())
        )
    cls = _REGISTRY[name]
    settable = [f.name for f in dataclasses.fields(cls) if f.name not in _DESCRIPTION]
    unknown = sorted(set(options) - set(settable))
    if unknown:
        raise ValueError(
            f"envs.make({name!r}): unknown option(s) {', '.join(unknown)}; "
            + (f"valid options are {', '.join(settable)}" if settable else "it takes none"))
    env = cls(**options)
    return env, env.default_params()


# Fields that describe an env's interface rather than configure it.
_DESCRIPTION = ("name", "obs_dim", "sensorimotor_dim", "action_dim", "default_hidden",
                "stochastic")


def options(env: Environment, changed_only: bool = False) -> dict:
    """The ``make`` options of ``env`` (its own settings, e.g. the swarm's
    ``target``), floats as float32 values; only those that differ from the
    class defaults with ``changed_only``. ``{}`` for the paper tasks."""
    if not dataclasses.is_dataclass(env):
        return {}
    out = {}
    for field in dataclasses.fields(env):
        if field.name in _DESCRIPTION:
            continue
        value = getattr(env, field.name)
        if changed_only and value == field.default:
            continue
        out[field.name] = float(np.float32(value)) if isinstance(value, float) else value
    return out


__all__ = [
    "CANCER_PREFERENCES",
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
    "SWARM_TARGETS",
    "Swarm",
    "SwarmOutcome",
    "SwarmParams",
    "SwarmState",
    "make",
    "options",
    "pytree_dataclass",
    "registered",
    "static_field",
]

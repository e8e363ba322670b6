"""Environments for april-jax: pure JAX step functions behind one contract.

>>> import envs
>>> env, params = envs.make("mountain_car")
>>> env, params = envs.make("swarm", num_robots=8, target="dispersion")
>>> env, params = envs.make("gymnax:CartPole-v1")      # = envs.from_gymnax("CartPole-v1")
>>> env, params = envs.make("brax:inverted_pendulum")  # = envs.from_brax("inverted_pendulum")

See ``envs.base`` for the contract a user's own environment must follow, and
``docs/environments.md`` for its optional methods (what the library asks an env).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from envs.base import (
    OPTIONAL,
    Environment,
    PhysicalView,
    Series,
    StepResult,
    offers,
    pytree_dataclass,
    static_field,
)
from envs.cancer import PREFERENCES as CANCER_PREFERENCES
from envs.cancer import Cancer, CancerOutcome, CancerParams, CancerState
from envs.gymnax_adapter import GymnaxEnv, GymnaxOutcome, GymnaxState, from_gymnax
from envs.mountain_car import (
    MountainCar,
    MountainCarOutcome,
    MountainCarParams,
    MountainCarState,
)
from envs.myopic import Discounted, DiscountedOutcome, has_step_score
from envs.swarm import TARGETS as SWARM_TARGETS
from envs.swarm import Swarm, SwarmOutcome, SwarmParams, SwarmState

_REGISTRY = {
    "mountain_car": MountainCar,
    "cancer": Cancer,
    "swarm": Swarm,
}


PREFIXES = ("gymnax:", "brax:")
"""Prefixes ``make`` routes to the adapters: ``gymnax:NAME`` → :func:`from_gymnax`,
``brax:NAME`` → :func:`from_brax`."""


def registered() -> tuple[str, ...]:
    """The names of the project's own envs ``make`` accepts (besides ``gymnax:NAME``
    and ``brax:NAME``)."""
    return tuple(sorted(_REGISTRY))


def _adapter(name: str):
    """``(function, NAME)`` for an adapter name, else ``None``."""
    if name.startswith("gymnax:"):
        return from_gymnax, name[len("gymnax:"):]
    if name.startswith("brax:"):
        from envs.brax_adapter import from_brax
        return from_brax, name[len("brax:"):]
    return None


def check_name(name: str) -> None:
    """Raise ``ValueError`` unless ``make`` accepts ``name`` (the message lists the
    valid names); builds nothing for the project's own envs and nothing heavy
    for the adapters (their names are checked against gymnax's / brax's registry)."""
    if not isinstance(name, str):
        raise ValueError(f"envs.make: name must be a string, got {name!r}")
    adapter = _adapter(name)
    if adapter is None:
        if name not in _REGISTRY:
            raise ValueError(
                f"envs.make: unknown environment {name!r}; valid names are "
                + ", ".join(repr(n) for n in registered())
                + ", 'gymnax:NAME' (envs.gymnax_names()) and 'brax:NAME' (envs.brax_names())")
        return
    if name.startswith("gymnax:"):
        valid = gymnax_names()
    else:
        from envs.brax_adapter import brax_names
        valid = brax_names()
    inner = adapter[1]
    if inner not in valid:
        kind = name.split(":")[0]
        raise ValueError(f"envs.make: unknown {kind} environment {inner!r} in {name!r}; "
                         f"valid names are " + ", ".join(f"'{kind}:{n}'" for n in valid))


def gymnax_names() -> tuple[str, ...]:
    """The ``NAME`` of ``gymnax:NAME`` (gymnax's registered ids)."""
    from envs.gymnax_adapter import gymnax_names as names
    return names()


def brax_names() -> tuple[str, ...]:
    """The ``NAME`` of ``brax:NAME`` (brax's registered envs)."""
    from envs.brax_adapter import brax_names as names
    return names()


def make(name: str, **options) -> tuple[Environment, object]:
    """Return ``(env, default_params)`` for a registered environment name.

    ``options`` are the environment's own settings (its dataclass fields),
    e.g. ``envs.make("swarm", num_robots=12, target="dispersion")``;
    ``gymnax:NAME`` and ``brax:NAME`` pass them to :func:`from_gymnax` /
    :func:`from_brax`.

    Raises:
      ValueError: if ``name`` is not registered (the message lists valid
        names), or an option is not one of the env's settings or out of range.
    """
    check_name(name)
    adapter = _adapter(name)
    if adapter is not None:
        fn, inner = adapter
        return fn(inner, **options)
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
    if hasattr(env, "make_options"):  # the adapters
        return env.make_options(changed_only)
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
    "Discounted",
    "DiscountedOutcome",
    "Environment",
    "GymnaxEnv",
    "GymnaxOutcome",
    "GymnaxState",
    "PREFIXES",
    "brax_names",
    "check_name",
    "has_step_score",
    "from_brax",
    "from_gymnax",
    "gymnax_names",
    "MountainCar",
    "MountainCarOutcome",
    "MountainCarParams",
    "MountainCarState",
    "OPTIONAL",
    "PhysicalView",
    "Series",
    "StepResult",
    "SWARM_TARGETS",
    "Swarm",
    "SwarmOutcome",
    "SwarmParams",
    "SwarmState",
    "make",
    "offers",
    "options",
    "pytree_dataclass",
    "registered",
    "static_field",
]


def from_brax(name: str, **options):
    """See :func:`envs.brax_adapter.from_brax` (imported on first use: brax is heavy)."""
    from envs.brax_adapter import from_brax as build
    return build(name, **options)

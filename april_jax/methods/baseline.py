"""What the baselines share: the episode interface and the pieces behind it.

The baselines (:mod:`april_jax.methods.cmaes`, :mod:`april_jax.methods.onebit`)
follow the uniform episode interface the CLI drives and checkpoints:
``init(key, params, runs) -> state`` (every leaf has a leading run axis R; every
key lives inside it) and ``step(state, params) -> (state, Performance)``
(jittable; Performance fields of shape (R, points_per_step)). Run r's key is
``fold_in(key, r)`` (with JAX's default partitionable threefry that is
``split(key, R)[r]``), so a run's results do not depend on how many runs share
the batch.

:func:`run_episodes` drives one for a number of x-axis points.

References:
  ``docs/design.md`` §6.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp

from april_jax._checks import check_positive_int, check_real
from april_jax.core.evaluate import Performance, evaluate
from april_jax.core.policy import MLPPolicy

__all__ = [
    "check_baseline",
    "check_init",
    "outcome_zeros",
    "perf_zeros",
    "run_episodes",
    "run_keys",
    "step_jit",
    "tree_take",
    "tree_where",
]


def check_baseline(where: str, env: Any, policy: Any, sigma0: Any, eval_rollouts: Any) -> None:
    """Check a baseline's description: a policy that fits ``env``, ``sigma0`` and ``eval_rollouts``.

    Raises:
      TypeError: ``policy`` is not an :class:`MLPPolicy` (or ``sigma0`` not a real number).
      ValueError: the policy's sizes do not match the env, ``sigma0`` is not a
        finite number > 0, or ``eval_rollouts`` not an integer >= 1.
    """
    if not isinstance(policy, MLPPolicy):
        raise TypeError(f"{where}: policy must be an MLPPolicy, got {type(policy).__name__}")
    if policy.num_inputs != env.obs_dim or policy.num_outputs != env.action_dim:
        raise ValueError(
            f"{where}: policy has {policy.num_inputs} inputs and {policy.num_outputs} outputs; "
            f"env {getattr(env, 'name', type(env).__name__)!r} needs {env.obs_dim} and "
            f"{env.action_dim}")
    check_real("sigma0", sigma0, where, low=0.0, low_open=True, high=math.inf, high_open=True)
    check_positive_int("eval_rollouts", eval_rollouts, where)


def check_init(where: str, method: Any, key: Any, params: Any, runs: Any) -> None:
    """Check the arguments of a baseline's ``init(key, params, runs)``.

    Raises:
      ValueError: ``runs`` is not an integer >= 1, ``key`` is not one typed
        PRNG key, or ``params`` do not fit ``method.env``.
    """
    check_positive_int("runs", runs, where)
    if not (isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
            and key.shape == ()):
        raise ValueError(f"{where}: key must be a single typed PRNG key from "
                         f"jax.random.key(seed), got {getattr(key, 'dtype', type(key))} "
                         f"with shape {jnp.shape(key)}")
    method.env.check_params(params)


def outcome_zeros(env: Any, params: Any, runs: int) -> Any:
    """An all-zero outcome pytree with leaves of shape (runs,): a placeholder."""
    def one(k):
        return env.outcome(env.reset(k, params).state, params)
    shapes = jax.eval_shape(one, jax.random.key(0))
    return jax.tree.map(lambda s: jnp.zeros((runs, *s.shape), s.dtype), shapes)


def perf_zeros(env: Any, params: Any, policy: MLPPolicy, runs: int) -> Performance:
    """An all-zero Performance with fields of shape (runs,): a placeholder."""
    shapes = jax.eval_shape(
        lambda t, k: evaluate(env, policy, t, k, params, 1),
        jax.ShapeDtypeStruct((1, policy.num_params), jnp.float32), jax.random.key(0))
    return jax.tree.map(lambda s: jnp.zeros((runs, *s.shape[1:]), s.dtype), shapes)


def run_keys(key: jax.Array, runs: int) -> jax.Array:
    """(runs,) run keys; run r's is ``fold_in(key, r)``, whatever ``runs`` is."""
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, jnp.arange(runs, dtype=jnp.uint32))


def tree_take(tree: Any, i: jax.Array) -> Any:
    """Every leaf indexed at ``i`` along its first axis."""
    return jax.tree.map(lambda x: x[i], tree)


def tree_where(cond: jax.Array, a: Any, b: Any) -> Any:
    """``jnp.where(cond, a, b)`` leaf by leaf over two pytrees of one structure."""
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


@functools.partial(jax.jit, static_argnums=0)
def step_jit(method: Any, state: Any, params: Any) -> tuple[Any, Performance]:
    """``method.step(state, params)``, jitted once per method (``method`` static)."""
    return method.step(state, params)


def run_episodes(method: Any, params: Any, key: jax.Array, runs: int, trajectories: int) -> Performance:
    """Drive ``method`` for ``trajectories`` x-axis points.

    Args:
      method: a baseline (:class:`~april_jax.methods.cmaes.CMAESMethod`,
        :class:`~april_jax.methods.onebit.OneBitMethod`), validated.
      params: the env's params.
      key: master PRNG key (run r's key is ``fold_in(key, r)``).
      runs: R, validated.
      trajectories: the x-axis length, validated.

    Returns:
      :class:`Performance` with fields of shape (R, trajectories).
    """
    state = method.init(key, params, runs)
    steps = -(-trajectories // method.points_per_step)
    curves = []
    for _ in range(steps):
        state, perf = step_jit(method, state, params)
        curves.append(perf)
    return jax.tree.map(lambda *c: jnp.concatenate(c, axis=1)[:, :trajectories], *curves)

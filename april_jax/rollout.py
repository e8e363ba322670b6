"""Batched rollouts: ``lax.scan`` over time, batched over K trajectories of P policies.

Axis order of every array in a :class:`Trajectory`: ``(P, K, T, ...)`` —
policy, trajectory of that policy, time step. Per-trajectory summaries
(``outcome``, ``length``) are ``(P, K)``.

Random numbers: trajectory ``k`` of policy ``p`` gets its own key, and step
``t`` of it the key ``fold_in(key_pk, t)``. With ``common_random_numbers=True``
trajectory ``k`` uses the same key for every policy, so candidates are compared
under identical noise (lower-variance comparisons, SPEC/STYLE "Rollouts").

Step ``t`` is *valid* when the trajectory had not ended before it: its
sensorimotor vector then counts in the behaviour vector; the rest are masked.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from april_jax.policy import MLPPolicy
from envs.base import Environment, check_positive_int


class Trajectory(NamedTuple):
    """A batch of trajectories, axes ``(P, K, T, ...)``.

    Attributes:
      sensorimotor: (P, K, T, S) float32, each coordinate in [-1, 1]; the
        vector of step t is (scaled policy inputs before the step, action).
      valid: (P, K, T) bool, step t was taken before the trajectory ended.
      length: (P, K) int32, number of valid steps.
      outcome: the env's named outcome, leaves of shape (P, K).
      final_state: the env's state after the last step, leaves (P, K).
    """

    sensorimotor: jax.Array
    valid: jax.Array
    length: jax.Array
    outcome: Any
    final_state: Any


def _check(env, policy, thetas, key, params, num_trajectories):
    if not isinstance(env, Environment):
        raise TypeError(f"rollout: env must be an envs.Environment, got {type(env).__name__}")
    if not isinstance(policy, MLPPolicy):
        raise TypeError(f"rollout: policy must be an MLPPolicy, got {type(policy).__name__}")
    if policy.num_inputs != env.obs_dim or policy.num_outputs != env.action_dim:
        raise ValueError(
            f"rollout: policy has {policy.num_inputs} inputs and {policy.num_outputs} "
            f"outputs; env {env.name!r} needs {env.obs_dim} and {env.action_dim}"
        )
    shape = jnp.shape(thetas)
    if len(shape) != 2 or shape[-1] != policy.num_params:
        raise ValueError(
            f"rollout: thetas must have shape (P, {policy.num_params}) for this "
            f"policy, got {shape}"
        )
    if shape[0] < 1:
        raise ValueError("rollout: thetas must hold at least one policy (P >= 1)")
    check_positive_int("num_trajectories", num_trajectories, "rollout")
    if not (isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
            and key.shape == ()):
        raise ValueError(
            "rollout: key must be a single typed PRNG key from jax.random.key(seed), "
            f"got {getattr(key, 'dtype', type(key))} with shape {jnp.shape(key)}"
        )
    env.check_params(params)


def rollout(
    env: Environment,
    policy: MLPPolicy,
    thetas: jax.Array,
    key: jax.Array,
    params: Any,
    num_trajectories: int = 1,
    common_random_numbers: bool = False,
) -> Trajectory:
    """Roll out P policies for K trajectories each, over the env's horizon.

    Args:
      env: an environment following the ``envs`` contract (static).
      policy: the network description (static).
      thetas: (P, n) flat policy parameters.
      key: a typed PRNG key.
      params: the env's params (its horizon fixes T).
      num_trajectories: K (static).
      common_random_numbers: share trajectory keys across policies (static).

    Returns:
      A :class:`Trajectory` with axes (P, K, T, ...).

    Inputs are validated here, before compiling; the work itself is
    :func:`rollout_jit`, jitted once per (env, policy, K, CRN, horizon).
    """
    _check(env, policy, thetas, key, params, num_trajectories)
    return rollout_jit(env, policy, thetas, key, params, num_trajectories,
                       common_random_numbers)


@functools.partial(jax.jit, static_argnums=(0, 1, 5, 6))
def rollout_jit(env, policy, thetas, key, params, num_trajectories=1,
                common_random_numbers=False) -> Trajectory:
    """:func:`rollout` without input validation (for use inside jitted code)."""
    num_policies = thetas.shape[0]
    k = num_trajectories
    batch = num_policies * k
    horizon = env.horizon(params)
    if common_random_numbers:
        keys = jnp.tile(jax.random.split(key, k), num_policies)
    else:
        keys = jax.random.split(key, batch)
    # Internally one flat batch B = P*K (policy-major): on a CPU a flat batch
    # vectorises several times better than (P, K, ...) broadcasting.
    weights = policy.batch_major(jnp.repeat(thetas, k, axis=0))

    reset = jax.vmap(lambda kk: env.reset(kk, params))
    step = jax.vmap(lambda kk, s, a: env.step(kk, s, a, params))
    # The policy's inputs as separate (B,) arrays: no (B, I) stack to slice.
    policy_input = jax.vmap(
        lambda o: tuple(env.policy_input(o, params)[i] for i in range(env.obs_dim)))
    sensorimotor = jax.vmap(lambda o, a: env.sensorimotor(o, a, params))
    fold_in = jax.vmap(jax.random.fold_in, in_axes=(0, None))

    observation = jax.vmap(lambda s: env.observation(s, params))
    is_done = jax.vmap(lambda s: env.is_done(s, params))

    def body(state, t):
        # Only the state is carried; obs and done are derived from it, which
        # keeps the loop body to a few fused kernels.
        obs = observation(state)
        action = env.action_from_output(policy.apply_batch(weights, policy_input(obs)))
        sm = sensorimotor(obs, action)
        nxt = step(fold_in(keys, t), state, action)
        return nxt.state, (sm, ~is_done(state))

    final, (sm, valid) = jax.lax.scan(
        body, reset(keys).state, jnp.arange(horizon, dtype=jnp.int32)
    )
    outcome = jax.vmap(lambda f: env.outcome(f, params))(final)

    def unflat(x, time_major=False):
        # (T, B, ...) -> (P, K, T, ...) or (B, ...) -> (P, K, ...)
        if time_major:
            x = jnp.moveaxis(x, 0, 1)
        return x.reshape(num_policies, k, *x.shape[1:])

    valid = unflat(valid, True)
    return Trajectory(
        sensorimotor=unflat(sm, True).astype(jnp.float32),
        valid=valid,
        length=jnp.sum(valid, axis=-1, dtype=jnp.int32),
        outcome=jax.tree.map(unflat, outcome),
        final_state=jax.tree.map(unflat, final),
    )

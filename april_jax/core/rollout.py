"""Batched rollouts: ``lax.scan`` over time, batched over K trajectories of P policies.

Axis order of every array in a :class:`Trajectory`: ``(P, K, T, ...)`` —
policy, trajectory of that policy, time step. Per-trajectory summaries
(``outcome``, ``length``) are ``(P, K)``.

Random numbers: trajectory ``k`` of policy ``p`` gets its own key, and step
``t`` of it the key ``fold_in(key_pk, t)``. With ``common_random_numbers=True``
trajectory ``k`` uses the same key for every policy, so candidates are compared
under identical noise (lower-variance comparisons).

Step ``t`` is *valid* when the trajectory had not ended before it: its
sensorimotor vector then counts in the behaviour vector; the rest are masked.

Multi-agent environments (``env.num_agents = N > 1``, e.g. the swarm) run the
*same* policy on every agent: the observation of a step is (N, obs_dim), the
action (N, action_dim), the sensorimotor vector (N, S). The trajectory then
pools the agents: its time axis holds the T x N agent-steps, time-major
(step t of agent a at index t * N + a), so the behaviour representation
(docs/design.md §2) counts every agent's vectors; ``length`` stays in steps.

With ``record_states=True`` the trajectory also keeps the env's state before
every step and the step's physical action (``states``, ``actions``): what the
web page draws (:mod:`april_jax.person.views`) is then the demonstrated
trajectory itself, never a re-implementation of this loop.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from april_jax._checks import check_bool, check_int, check_positive_int
from april_jax.core.policy import MLPPolicy


class Trajectory(NamedTuple):
    """A batch of trajectories, axes ``(P, K, T, ...)``.

    Attributes:
      sensorimotor: (P, K, T, S) float32, each coordinate in [-1, 1]; the
        vector of step t is (scaled policy inputs before the step, action),
        and exactly 0 at invalid steps (T x N agent-steps for N agents).
      valid: (P, K, T) bool, step t was taken before the trajectory ended.
      length: (P, K) int32, number of valid steps.
      outcome: the env's named outcome, leaves of shape (P, K).
      final_state: the env's state after the last step, leaves (P, K).
      states: with ``record_states``, the env's state before step t, leaves
        (P, K, T, ...) (the state after the last valid step is ``states`` at
        index ``length``, or ``final_state`` when ``length`` = T); otherwise None.
      actions: with ``record_states``, the physical action of step t, (P, K,
        T, action_dim) or (P, K, T, N, action_dim) for N agents; otherwise None.
    """

    sensorimotor: jax.Array
    valid: jax.Array
    length: jax.Array
    outcome: Any
    final_state: Any
    states: Any = None
    actions: Any = None


_CONTRACT = ("reset", "step", "horizon", "observation", "is_done", "policy_input",
             "action_from_output", "sensorimotor", "outcome", "check_params")


def check_env(env: Any, where: str) -> None:
    """Raise ``TypeError`` unless ``env`` follows the environment contract.

    The algorithm meets environments through the contract of ``envs/base.py``,
    duck-typed: a user's own environment need not subclass anything, but it
    needs the contract's methods.

    Args:
      env: what the user gave as the env.
      where: the function or class the message names, e.g. ``"run"``.

    Raises:
      TypeError: ``env`` is a name (a string: ``envs.make(name)`` builds the
        env) or lacks a method of the contract.
    """
    if isinstance(env, str):
        raise TypeError(f"{where}: env must be an environment, got the string {env!r}; build "
                        f"one with env, params = envs.make({env!r})")
    missing = [m for m in _CONTRACT if not callable(getattr(env, m, None))]
    if missing:
        raise TypeError(
            f"{where}: env must be an environment following the contract of envs/base.py "
            f"(envs.make(name) builds one); {type(env).__name__} is missing: {', '.join(missing)}")


def _check(env, policy, thetas, key, params, num_trajectories):
    check_env(env, "rollout")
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
    env: Any,
    policy: MLPPolicy,
    thetas: jax.Array,
    key: jax.Array,
    params: Any,
    num_trajectories: int = 1,
    common_random_numbers: bool = False,
    early_exit_chunk: int | None = None,
    record_states: bool = False,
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
      early_exit_chunk: check every this many steps whether every trajectory
        has ended and stop then (static). ``None``: 50 for horizons above 100,
        else no check; ``0``: never stop early (one plain scan). The result is
        the same either way; only the time differs.
      record_states: also return every step's state and action
        (``Trajectory.states``, ``.actions``; static). The trajectory is the
        same; the loop is then one plain scan over the horizon.

    Returns:
      A :class:`Trajectory` with axes (P, K, T, ...).

    Inputs are validated here, before compiling; the work itself is
    :func:`rollout_jit`, jitted once per (env, policy, K, CRN, horizon).
    """
    _check(env, policy, thetas, key, params, num_trajectories)
    check_int("early_exit_chunk", early_exit_chunk, 0, "rollout", allow_none=True)
    check_bool("record_states", record_states, "rollout")
    return rollout_jit(env, policy, thetas, key, params, num_trajectories,
                       common_random_numbers, early_exit_chunk, record_states)


def num_agents(env: Any) -> int:
    """Agents sharing the policy in ``env`` (``env.num_agents``; 1 if absent)."""
    return int(getattr(env, "num_agents", 1))


def _chunk_length(horizon: int, early_exit_chunk: int | None) -> int:
    """Steps per chunk of the early-exit loop (>= horizon: one plain scan)."""
    if early_exit_chunk is None:  # auto: long horizons check every 50 steps
        return 50 if horizon > 100 else horizon
    return horizon if early_exit_chunk <= 0 else early_exit_chunk


def _chunked_scan(body, carry, is_done, horizon, chunk, batch, sm_dim):
    """``scan(body)`` over the horizon in chunks, stopping once all are done.

    Equal to the plain scan: a step taken after its trajectory ended changes
    nothing (absorbing states) and its outputs are masked as invalid, so
    skipping the chunks after every trajectory has ended skips nothing real.
    Padding steps past the horizon never run into a live trajectory: the
    horizon ends every trajectory.
    """
    n_chunks = -(-horizon // chunk)
    sm0 = tuple(jnp.zeros((n_chunks * chunk, batch), jnp.float32) for _ in range(sm_dim))

    def cond(loop):
        c, (state, _), _ = loop
        return (c < n_chunks) & ~jnp.all(is_done(state))

    def run_chunk(loop):
        c, carry, sm = loop
        ts = c * chunk + jnp.arange(chunk, dtype=jnp.int32)
        carry, sm_c = jax.lax.scan(body, carry, ts)
        sm = tuple(jax.lax.dynamic_update_slice(a, b.astype(jnp.float32), (c * chunk, 0))
                   for a, b in zip(sm, sm_c))
        return c + 1, carry, sm

    _, carry, sm = jax.lax.while_loop(cond, run_chunk, (jnp.int32(0), carry, sm0))
    return carry, tuple(a[:horizon] for a in sm)


@functools.partial(jax.jit, static_argnums=(0, 1, 5, 6, 7, 8))
def rollout_jit(env, policy, thetas, key, params, num_trajectories=1,
                common_random_numbers=False, early_exit_chunk=None,
                record_states=False) -> Trajectory:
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
    # Every agent of a multi-agent env runs its trajectory's policy: the
    # policy batch is B * N (agent-minor).
    agents = num_agents(env)
    weights = policy.batch_major(jnp.repeat(thetas, k * agents, axis=0))

    reset = jax.vmap(lambda kk: env.reset(kk, params))
    step = jax.vmap(lambda kk, s, a: env.step(kk, s, a, params))
    # The policy's inputs as separate (B * N,) arrays: no (B, I) stack to slice.
    policy_input = jax.vmap(
        lambda o: tuple(env.policy_input(o, params)[..., i] for i in range(env.obs_dim)))
    sensorimotor = jax.vmap(lambda o, a: env.sensorimotor(o, a, params))
    fold_in = jax.vmap(jax.random.fold_in, in_axes=(0, None))

    observation = jax.vmap(lambda s: env.observation(s, params))
    is_done = jax.vmap(lambda s: env.is_done(s, params))

    sm_dim = env.sensorimotor_dim

    def body(carry, t):
        # Only the state and the live-step count are carried; obs and done are
        # derived from the state, and each sensorimotor coordinate is its own
        # (B,) output: that keeps the loop body to a few fused kernels.
        state, length = carry
        obs = observation(state)
        inputs = tuple(x.reshape(-1) for x in policy_input(obs))
        action = env.action_from_output(policy.apply_batch(weights, inputs))
        if agents > 1:
            action = action.reshape(batch, agents, -1)
        sm = sensorimotor(obs, action)
        live = ~is_done(state)
        nxt = step(fold_in(keys, t), state, action)
        sm = tuple(sm[..., j].reshape(-1) for j in range(sm_dim))
        if record_states:
            return (nxt.state, length + live), (sm, state, action)
        return (nxt.state, length + live), sm

    carry = (reset(keys).state, jnp.zeros(batch, jnp.int32))
    chunk = _chunk_length(horizon, early_exit_chunk)
    states = actions = None
    if record_states:  # every step's state: the plain scan
        (final, length), (sm, states, actions) = jax.lax.scan(
            body, carry, jnp.arange(horizon, dtype=jnp.int32))
    elif chunk >= horizon:
        (final, length), sm = jax.lax.scan(
            body, carry, jnp.arange(horizon, dtype=jnp.int32))
    else:
        (final, length), sm = _chunked_scan(body, carry, is_done, horizon, chunk,
                                            batch * agents, sm_dim)
    # Done is absorbing, so the valid steps are a prefix of each trajectory.
    valid = jnp.arange(horizon)[:, None] < length[None, :]  # (T, B)
    sm = jnp.stack(sm, axis=-1)  # (T, B * N, S)
    if agents > 1:
        # (T, B * N, S) -> (T * N, B, S): agent-steps, time-major.
        sm = jnp.moveaxis(sm.reshape(horizon, batch, agents, sm_dim), 2, 1)
        sm = sm.reshape(horizon * agents, batch, sm_dim)
        valid = jnp.repeat(valid, agents, axis=0)
    sm = jnp.where(valid[..., None], sm, 0.0)
    outcome = jax.vmap(lambda f: env.outcome(f, params))(final)

    def unflat(x, time_major=False):
        # (T, B, ...) -> (P, K, T, ...) or (B, ...) -> (P, K, ...)
        if time_major:
            x = jnp.moveaxis(x, 0, 1)
        return x.reshape(num_policies, k, *x.shape[1:])

    return Trajectory(
        sensorimotor=unflat(sm, True).astype(jnp.float32),
        valid=unflat(valid, True),
        length=unflat(length),
        outcome=jax.tree.map(unflat, outcome),
        final_state=jax.tree.map(unflat, final),
        states=None if states is None else jax.tree.map(lambda x: unflat(x, True), states),
        actions=None if actions is None else unflat(actions, True),
    )

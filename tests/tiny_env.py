"""A tiny deterministic env for fast loop tests: steer a point to a target.

It follows the ``envs`` contract without being registered (a user's own env):
x0 = 0, x' = clip(x + 0.25 a, −1, 1) with a = tanh(output), 8 steps; the
expert prefers the trajectory that ends nearer to the target 0.75.
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from envs.base import Environment, pytree_dataclass, static_field


@pytree_dataclass
class ReachParams:
    target: float = 0.75
    gain: float = 0.25
    horizon: int = static_field(default=8)


@pytree_dataclass
class ReachState:
    x: jax.Array
    t: jax.Array


class ReachOutcome(NamedTuple):
    distance: jax.Array


@dataclasses.dataclass(frozen=True)
class Reach(Environment):
    name: str = "reach"
    obs_dim: int = 2
    sensorimotor_dim: int = 2
    action_dim: int = 1
    default_hidden: int = 4
    stochastic: bool = False

    def default_params(self):
        return ReachParams()

    def horizon(self, params):
        return params.horizon

    def observation(self, state, params):
        return jnp.stack([state.x, state.t / params.horizon])

    def is_done(self, state, params):
        return state.t >= params.horizon

    def reset(self, key, params):
        del key
        return self._result(ReachState(x=jnp.float32(0.0), t=jnp.int32(0)), params)

    def step(self, key, state, action, params):
        del key
        a = jnp.reshape(action, ())
        live = state.t < params.horizon
        x = jnp.where(live, jnp.clip(state.x + params.gain * a, -1.0, 1.0), state.x)
        return self._result(ReachState(x=x, t=state.t + live.astype(jnp.int32)), params)

    def policy_input(self, obs, params):
        return jnp.stack([obs[..., 0], 2.0 * obs[..., 1] - 1.0], axis=-1)

    def action_from_output(self, output):
        return jnp.tanh(output)

    def sensorimotor(self, obs, action, params):
        return jnp.concatenate([obs[..., :1], action], axis=-1)

    def outcome(self, final, params):
        return ReachOutcome(distance=jnp.abs(final.x - params.target))

    def prefers(self, a, b):
        return a.distance < b.distance

    def metric(self, outcome):
        return outcome.distance

    def success(self, outcome):
        return outcome.distance < 0.1


@dataclasses.dataclass(frozen=True)
class ScoredReach(Reach):
    """Reach with a trajectory score (the env contract's optional ``score``): minus the
    distance to the target."""

    def score(self, outcome, params):
        return -outcome.distance


@dataclasses.dataclass(frozen=True)
class NoisyReach(Reach):
    """Reach with a noisy actuator: every trajectory depends on its rollout key."""

    name: str = "noisy_reach"
    stochastic: bool = True

    def step(self, key, state, action, params):
        noisy = jnp.reshape(action, ()) + 0.5 * jax.random.normal(key)
        return super().step(key, state, noisy, params)

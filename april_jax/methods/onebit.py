"""The one-bit (1+1)-ES ablation (``docs/design.md`` §6).

:class:`OneBitMethod` is a (1+1)-ES whose every step
rolls out one offspring once and asks the expert exactly one question, "is the
child better than its parent?" (``env.prefers(child, parent)``). A winning child
replaces the parent (and so is the best so far). Step size: the generalised
one-fifth success rule (Auger & Hansen 2013), ``σ ← σ exp(0.8/d)`` on a success,
``σ ← σ exp(−0.2/d)`` otherwise (stationary at a 1/5 success rate),
``d = √(n + 1)``. Its first step rolls out x0 itself, which becomes the parent
without a question, so the x-axis counts trajectories exactly as for CMA-ES
and ``t`` trajectories cost ``t − 1`` bits.

It follows the episode interface of :mod:`april_jax.methods.baseline`.

References:
  Auger & Hansen (2013), the generalised one-fifth success rule;
  ``docs/design.md`` §6.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from april_jax._checks import check_positive_int, check_real
from april_jax.core.evaluate import Performance, default_eval_rollouts, evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout_jit
from april_jax.methods.baseline import (
    check_baseline,
    check_init,
    outcome_zeros,
    perf_zeros,
    run_episodes,
    run_keys,
    tree_where,
)

__all__ = ["OneBitMethod", "OneBitRunState", "run_one_bit"]


class OneBitRunState(NamedTuple):
    """The state of :class:`OneBitMethod` (every leaf has a leading run axis R).

    Attributes:
      theta: (R, n) the parent (= the best so far, once a trajectory exists;
        before the first step, x0).
      sigma: (R,) the step size.
      outcome: the parent trajectory's outcome, leaves (R,).
      perf: the parent's true performance, fields (R,).
      key: (R,) PRNG keys, split at every step.
      eval_key: (R,) the fixed evaluation key of each run.
      trajectories: (R,) int32, trajectories demonstrated so far.
      successes: (R,) int32, questions the child won.
    """

    theta: jax.Array
    sigma: jax.Array
    outcome: Any
    perf: Performance
    key: jax.Array
    eval_key: jax.Array
    trajectories: jax.Array
    successes: jax.Array


@dataclasses.dataclass(frozen=True)
class OneBitMethod:
    """The one-bit (1+1)-ES ablation as an episode-by-episode method (``docs/design.md`` §6).

    Attributes:
      env: the environment (static).
      policy: the policy network.
      sigma0: initial step size (> 0; 1 in ``docs/design.md`` §6).
      eval_rollouts: evaluation rollouts of the parent's true performance.
      damping: d of the one-fifth rule (> 0); ``None``: √(n + 1).
    """

    env: Any
    policy: MLPPolicy
    sigma0: float = 1.0
    eval_rollouts: int = 1
    damping: float | None = None

    def __post_init__(self):
        check_baseline("OneBitMethod", self.env, self.policy, self.sigma0, self.eval_rollouts)
        if self.damping is not None:
            check_real("damping", self.damping, "OneBitMethod", low=0.0, low_open=True,
                       high=math.inf, high_open=True)

    @classmethod
    def for_env(cls, env: Any, policy: MLPPolicy | None = None, *, sigma0: float = 1.0,
                eval_rollouts: int | None = None, damping: float | None = None) -> OneBitMethod:
        """The ablation of ``docs/design.md`` §6 for ``env``: the paper's network, σ0 = 1."""
        policy = MLPPolicy.for_env(env) if policy is None else policy
        if not isinstance(policy, MLPPolicy):
            raise TypeError(f"OneBitMethod: policy must be an MLPPolicy, got {type(policy).__name__}")
        eval_rollouts = default_eval_rollouts(env) if eval_rollouts is None else eval_rollouts
        return cls(env, policy, sigma0, eval_rollouts, damping)

    @property
    def points_per_step(self) -> int:
        """One trajectory (and one expert bit, after the first) per step."""
        return 1

    @property
    def d(self) -> float:
        """d of the one-fifth rule: ``damping``, or √(n + 1) with n the policy's parameters."""
        return math.sqrt(self.policy.num_params + 1) if self.damping is None else self.damping

    def init(self, key: jax.Array, params: Any, runs: int) -> OneBitRunState:
        """R independent runs; run r uses only ``fold_in(key, r)`` (x0 ~ N(0, I))."""
        check_init("OneBitMethod.init", self, key, params, runs)
        keys = run_keys(key, runs)

        def one(k):
            k_theta, k_eval, k_step = jax.random.split(k, 3)
            return self.policy.init(k_theta), k_eval, k_step

        theta, eval_key, step_key = jax.vmap(one)(keys)
        zeros = jnp.zeros((runs,), jnp.int32)
        return OneBitRunState(
            theta=theta, sigma=jnp.full((runs,), self.sigma0, jnp.float32),
            outcome=outcome_zeros(self.env, params, runs),
            perf=perf_zeros(self.env, params, self.policy, runs),
            key=step_key, eval_key=eval_key, trajectories=zeros, successes=zeros)

    def step(self, state: OneBitRunState, params: Any) -> tuple[OneBitRunState, Performance]:
        """One trajectory of every run; Performance fields of shape (R, 1).

        The first step rolls out x0, which becomes the parent unasked; every
        later step rolls out a child ``θ + σ z`` and asks one bit.
        """
        return jax.vmap(self._step_one, in_axes=(0, None))(state, params)

    def _step_one(self, s: OneBitRunState, params: Any) -> tuple[OneBitRunState, Performance]:
        env = self.env
        key, k_z, k_roll = jax.random.split(s.key, 3)
        first = s.trajectories == 0
        z = jax.random.normal(k_z, s.theta.shape, jnp.float32)
        child = jnp.where(first, s.theta, s.theta + s.sigma * z)
        traj = rollout_jit(env, self.policy, child[None], k_roll, params, 1, False, None)
        out = jax.tree.map(lambda x: x[0, 0], traj.outcome)
        win = env.prefers(out, s.outcome)  # the one expert bit
        take = first | win
        perf = jax.tree.map(lambda x: x[0],
                            evaluate(env, self.policy, child[None], s.eval_key, params,
                                     self.eval_rollouts))
        factor = jnp.where(win, 0.8 / self.d, -0.2 / self.d)
        sigma = jnp.where(first, s.sigma, s.sigma * jnp.exp(factor))
        new_perf = tree_where(take, perf, s.perf)
        state = OneBitRunState(
            theta=jnp.where(take, child, s.theta), sigma=sigma,
            outcome=tree_where(take, out, s.outcome), perf=new_perf, key=key,
            eval_key=s.eval_key, trajectories=s.trajectories + 1,
            successes=s.successes + (win & ~first).astype(jnp.int32))
        return state, jax.tree.map(lambda x: x[None], new_perf)


def run_one_bit(env: Any, params: Any, key: jax.Array, runs: int, trajectories: int, *,
                policy: MLPPolicy | None = None, sigma0: float = 1.0,
                eval_rollouts: int | None = None, damping: float | None = None) -> Performance:
    """The one-bit (1+1)-ES's curves: the parent's performance after each trajectory.

    Arguments as :func:`~april_jax.methods.cmaes.run_cmaes`, and ``damping`` as
    :class:`OneBitMethod`; ``trajectories − 1`` expert bits are spent.

    Returns:
      :class:`Performance` with fields of shape (R, trajectories).

    Raises:
      TypeError, ValueError: on bad input, before anything compiles.
    """
    check_positive_int("runs", runs, "run_one_bit")
    check_positive_int("trajectories", trajectories, "run_one_bit")
    method = OneBitMethod.for_env(env, policy, sigma0=sigma0, eval_rollouts=eval_rollouts,
                                  damping=damping)
    return run_episodes(method, params, key, runs, trajectories)

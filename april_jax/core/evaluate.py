"""The reported performance of a policy: the curve every study plots (docs/design.md §5).

The learners never see this: it is the env's true metric, read by the
experimenter. For a deterministic env one rollout gives it exactly; for a
stochastic one it is the mean over ``num_rollouts`` evaluation rollouts (100 by
default, docs/design.md §5), with the success rate and the env's ``report`` quantities
(cancer: the survival rate) beside it.

Evaluation rollouts use common random numbers: every policy evaluated with
the same key meets the same noise and the same deaths, so two policies'
numbers differ only because the policies do, and a run's curve moves only
when its best policy changes (the studies pass one evaluation key per run).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout_jit

__all__ = ["Performance", "default_eval_rollouts", "evaluate"]


class Performance(NamedTuple):
    """Per-policy performance (leading axes: the policies').

    Attributes:
      value: mean ``env.metric`` over the evaluation rollouts (lower is better
        for both paper tasks).
      success: fraction of the rollouts with ``env.success``.
      extras: ``name -> mean`` of each of ``env.report``'s quantities.
    """

    value: jax.Array
    success: jax.Array
    extras: dict[str, jax.Array]


def default_eval_rollouts(env: Any) -> int:
    """100 for a stochastic env, 1 for a deterministic one (docs/design.md §5)."""
    return 100 if env.stochastic else 1


def evaluate(env: Any, policy: MLPPolicy, thetas: jax.Array, key: jax.Array,
             params: Any, num_rollouts: int) -> Performance:
    """True performance of P policies, (P, n) → fields of shape (P,).

    Jittable (``env``, ``policy`` and ``num_rollouts`` are static); inputs
    are the caller's to validate.
    """
    traj = rollout_jit(env, policy, thetas, key, params, num_rollouts, True, None)
    out = traj.outcome
    report = env.report(out) if hasattr(env, "report") else {}
    return Performance(
        value=jnp.mean(jnp.asarray(env.metric(out), jnp.float32), axis=-1),
        success=jnp.mean(jnp.asarray(env.success(out), jnp.float32), axis=-1),
        extras={k: jnp.mean(jnp.asarray(v, jnp.float32), axis=-1) for k, v in report.items()},
    )

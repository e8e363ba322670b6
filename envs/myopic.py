"""A per-step score, discounted towards the end: what B-Pref's myopic teacher reads.

B-Pref's myopic teacher (Lee et al., 2021) weighs step t of a trajectory of n
steps by ``γ^(n−1−t)``: later steps weigh more. The outcomes of april-jax
summarise a trajectory by its final state, so that sum must be kept while the
trajectory runs. :class:`Discounted` wraps an env that has the contract's
optional per-step score, ``step_score(state, next_state, params)`` (a scalar,
larger is better, whose sum over a trajectory ranks trajectories as the env's
``score`` does, up to a constant), and carries

    S ← γ·S + step_score(state, next_state, params)      (each valid step)

in its state, so its outcome holds ``discounted = Σ_t γ^(n−1−t) r_t`` beside
the wrapped env's own outcome. Everything else (the dynamics, the policy's
inputs, the sensorimotor vectors, the expert, the metric, and the optional
methods of the contract: score, success threshold, labels, physical view) is
the wrapped env's, so APRIL's results on ``Discounted(env, γ)`` with the
emulated expert are those on ``env``. :func:`april_jax.methods.experts.Myopic` reads ``discounted``.

Per-step scores here: cancer, ``(M + W)_t − (M + W)_{t+1}`` (they sum to
``(M + W)_0 − (M + W)_T``, the score −(M + W)_T up to the constant start;
``preference="final_sum"`` only); mountain car, −1 per step before the top
(they sum to −steps, the score of a trajectory that reaches the top; the
trajectories that never do all sum to −horizon).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from envs.base import StepResult, check_real, offers


class DiscountedOutcome(NamedTuple):
    """The wrapped env's outcome and the discounted per-step score."""

    inner: Any
    discounted: jax.Array


def has_step_score(env: Any) -> bool:
    """Whether ``env`` has the contract's optional per-step score."""
    return offers(env, "step_score")


@dataclasses.dataclass(frozen=True)
class Discounted:
    """``env`` with ``Σ_t γ^(n−1−t) step_score_t`` in its outcome (``discounted``).

    Attributes:
      env: an env with ``step_score(state, next_state, params)``.
      gamma: the discount in (0, 1].
    """

    env: Any
    gamma: float = 0.9

    def __post_init__(self):
        g = self.gamma
        check_real("gamma", g, "Discounted", low=0.0, high=1.0, low_open=True)
        if not has_step_score(self.env):
            raise ValueError(
                f"Discounted: env {getattr(self.env, 'name', self.env)!r} has no per-step score "
                f"(step_score(state, next_state, params)); cancer and mountain_car have one")
        if getattr(self.env, "preference", "final_sum") != "final_sum":
            raise ValueError("Discounted: cancer's per-step score follows preference='final_sum' "
                             f"only, got preference={self.env.preference!r}")

    # ----- what the rest of april-jax reads off an env

    @property
    def name(self) -> str:
        return f"{self.env.name}+discounted"

    def __getattr__(self, attr):
        # obs_dim, sensorimotor_dim, action_dim, default_hidden, stochastic,
        # num_agents, preference ... are the wrapped env's.
        if attr.startswith("__") or attr in ("env", "gamma"):
            raise AttributeError(attr)
        return getattr(self.env, attr)

    def default_params(self):
        return self.env.default_params()

    def horizon(self, params) -> int:
        return self.env.horizon(params)

    def check_params(self, params) -> None:
        self.env.check_params(params)

    def check_action(self, action) -> None:
        self.env.check_action(action)

    # ----- dynamics: the wrapped env's, plus the running sum

    def _result(self, state, params) -> StepResult:
        return StepResult(self.observation(state, params), state, self.is_done(state, params))

    def reset(self, key, params) -> StepResult:
        inner = self.env.reset(key, params)
        return self._result((inner.state, jnp.float32(0.0)), params)

    def step(self, key, state, action, params) -> StepResult:
        inner_state, acc = state
        nxt = self.env.step(key, inner_state, action, params)
        r = jnp.asarray(self.env.step_score(inner_state, nxt.state, params), jnp.float32)
        done = self.env.is_done(inner_state, params)
        acc = jnp.where(done, acc, jnp.float32(self.gamma) * acc + r)
        return self._result((nxt.state, acc), params)

    def observation(self, state, params):
        return self.env.observation(state[0], params)

    def is_done(self, state, params):
        return self.env.is_done(state[0], params)

    def policy_input(self, obs, params):
        return self.env.policy_input(obs, params)

    def action_from_output(self, output):
        return self.env.action_from_output(output)

    def sensorimotor(self, obs, action, params):
        return self.env.sensorimotor(obs, action, params)

    # ----- outcome, expert and metrics: the wrapped env's

    def outcome(self, final, params) -> DiscountedOutcome:
        return DiscountedOutcome(self.env.outcome(final[0], params), final[1])

    def prefers(self, a: DiscountedOutcome, b: DiscountedOutcome):
        return self.env.prefers(a.inner, b.inner)

    def metric(self, outcome: DiscountedOutcome):
        return self.env.metric(outcome.inner)

    def success(self, outcome: DiscountedOutcome):
        return self.env.success(outcome.inner)

    def report(self, outcome: DiscountedOutcome):
        return self.env.report(outcome.inner)

    # ----- the optional methods that read an outcome or a state: the wrapped
    # env's, on its part (None where the wrapped env has none: envs.base.offers)

    @property
    def score(self):
        """The wrapped env's ``score`` of ``outcome.inner``."""
        if not offers(self.env, "score"):
            return None
        return lambda outcome, params: self.env.score(outcome.inner, params)

    @property
    def physical_view(self):
        """The wrapped env's ``physical_view`` of the wrapped env's states."""
        if not offers(self.env, "physical_view"):
            return None
        return lambda states, actions, params: self.env.physical_view(states[0], actions, params)


__all__ = ["Discounted", "DiscountedOutcome", "has_step_score"]

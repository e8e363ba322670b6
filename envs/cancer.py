"""Cancer treatment (Zhao et al. 2009, via Fürnkranz et al. 2012), as docs/design.md §5 fixes it.

Tumour size M, toxicity W, dose D in [0, 1], monthly steps, ``horizon`` months,
start M = 1.3, W = 0:

    M' = max(0, M + [0.15 max(W, W0) - 1.2 (D - 0.5) + eps_M] * 1(M > 0))
    W' = max(0, W + 0.1 max(M, M0) + 1.2 (D - 0.5) + eps_W)
    eps ~ N(0, noise_std^2), independent per equation and month.

The indicator multiplies the whole tumour increment: a cured patient does not
relapse. Death: hazard lambda = exp(-4 + M + W); the probability of dying in a
month is 1 - exp(-(lambda_t + lambda_{t+1}) / 2) (trapezoid rule).

Death ends the patient, not the arithmetic (docs/design.md §5): ``alive`` and
``months_lived`` are frozen at death, but tumour and toxicity keep following
the dynamics (under the policy's doses) until the horizon, so the metric's
month-``horizon`` M + W is defined for every trajectory. With
``trajectory="treatment"`` (default, docs/design.md §5) the trajectory the
learner sees covers the whole treatment too: ``done`` is the horizon only, so
the sensorimotor vectors of the months after a death enter the behaviour
vector. ``trajectory="until_death"`` (the first edition's reading) ends the
trajectory at death (``done`` once dead) and the rollout masks the later
steps out. At the horizon the state is frozen.

Expert (``preference``):

* ``"final_sum"`` (default; the paper's words, "favoring the trajectory with
  minimal sum of the tumor size and toxicity level at the end of the
  12-months treatment"): the smaller final M + W wins; death does not enter.
* ``"survival"`` (the design's first edition, an ablation): a survivor
  beats a dead patient; two survivors compare by final M + W (smaller wins);
  two dead patients compare by month of death (later wins).

Metric: final M + W (lower is better), with the survival rate beside it;
success: M + W < 0.1.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.base import (
    Environment,
    PhysicalView,
    Series,
    StepResult,
    check_concrete,
    check_positive_int,
    pytree_dataclass,
    static_field,
)


@pytree_dataclass
class CancerParams:
    """Model constants and noise (leaves), horizon in months (static)."""

    noise_std: float = 0.0
    tumor0: float = 1.3
    toxicity0: float = 0.0
    tumor_growth: float = 0.15
    toxicity_growth: float = 0.1
    dose_effect: float = 1.2
    hazard_intercept: float = -4.0
    state_bound: float = 5.0  # scaling bound of M and W for the policy and behaviour
    horizon: int = static_field(default=12)

    def __post_init__(self):
        check_positive_int("horizon", self.horizon, "CancerParams")
        check_concrete("noise_std", self.noise_std, minimum=0.0, strict=False,
                       where="CancerParams")
        check_concrete("state_bound", self.state_bound, minimum=0.0, strict=True,
                       where="CancerParams")
        for name in ("tumor0", "toxicity0"):
            check_concrete(name, getattr(self, name), minimum=0.0, strict=False,
                           where="CancerParams")


@pytree_dataclass
class CancerState:
    tumor: jax.Array  # M >= 0
    toxicity: jax.Array  # W >= 0
    alive: jax.Array  # bool
    month: jax.Array  # int32, months elapsed
    months_lived: jax.Array  # int32, months survived (frozen at death)
    # done (dead or horizon reached) is derived: ``env.is_done``.


class CancerOutcome(NamedTuple):
    """Summary of one trajectory for the expert and the metric."""

    alive: jax.Array  # bool, survived the horizon
    months_lived: jax.Array  # int32
    final_sum: jax.Array  # float, M + W at the horizon (dynamics run past death)


def death_probability(tumor_before, toxicity_before, tumor_after, toxicity_after,
                      hazard_intercept=-4.0):
    """1 - exp(-(lambda_t + lambda_{t+1}) / 2), lambda = exp(c + M + W)."""
    lam0 = jnp.exp(hazard_intercept + tumor_before + toxicity_before)
    lam1 = jnp.exp(hazard_intercept + tumor_after + toxicity_after)
    return 1.0 - jnp.exp(-0.5 * (lam0 + lam1))


PREFERENCES = ("final_sum", "survival")
"""The experts of ``envs.make("cancer", preference=...)`` (module docstring)."""

TRAJECTORIES = ("treatment", "until_death")
"""What the learner's trajectory covers: the whole treatment, or until death."""

DEATH_PENALTY: float = 100.0
"""``preference="survival"``: what a death costs in :meth:`Cancer.score`, more
than any survivor's final M + W."""


@dataclasses.dataclass(frozen=True)
class Cancer(Environment[CancerState, CancerParams, CancerOutcome]):
    """The cancer treatment task. Stateless, hashable: a valid static jit argument.

    Options (``envs.make("cancer", preference=..., trajectory=...)``):
      preference: the emulated expert, ``"final_sum"`` (default, the paper) or
        ``"survival"`` (survivor first; ablation).
      trajectory: ``"treatment"`` (default: the learner's trajectory covers all
        ``horizon`` months, death recorded but not cutting it) or
        ``"until_death"`` (ablation: the trajectory ends at death).
    """

    preference: str = "final_sum"
    trajectory: str = "treatment"
    name: str = "cancer"
    obs_dim: int = 2
    sensorimotor_dim: int = 3
    action_dim: int = 1
    default_hidden: int = 99
    stochastic: bool = True
    params_type = CancerParams

    def __post_init__(self):
        where = "envs.make('cancer')"
        if self.preference not in PREFERENCES:
            raise ValueError(f"{where}: preference must be one of {PREFERENCES}, "
                             f"got {self.preference!r}")
        if self.trajectory not in TRAJECTORIES:
            raise ValueError(f"{where}: trajectory must be one of {TRAJECTORIES}, "
                             f"got {self.trajectory!r}")

    def observation(self, state: CancerState, params: CancerParams) -> jax.Array:
        return jnp.stack([state.tumor, state.toxicity], axis=-1)

    def is_done(self, state: CancerState, params: CancerParams) -> jax.Array:
        ended = state.month >= params.horizon
        return ended if self.trajectory == "treatment" else ended | ~state.alive

    def reset(self, key: jax.Array, params: CancerParams) -> StepResult:
        del key  # deterministic start
        state = CancerState(
            tumor=jnp.asarray(params.tumor0, jnp.float32),
            toxicity=jnp.asarray(params.toxicity0, jnp.float32),
            alive=jnp.ones((), bool),
            month=jnp.zeros((), jnp.int32),
            months_lived=jnp.zeros((), jnp.int32),
        )
        return self._result(state, params)

    def step(self, key: jax.Array, state: CancerState, action: jax.Array,
             params: CancerParams) -> StepResult:
        self.check_action(action)
        k_m, k_w, k_death = jax.random.split(key, 3)
        dose = jnp.clip(jnp.reshape(action, ()).astype(jnp.float32), 0.0, 1.0)
        m, w = state.tumor, state.toxicity
        eps_m = params.noise_std * jax.random.normal(k_m, (), jnp.float32)
        eps_w = params.noise_std * jax.random.normal(k_w, (), jnp.float32)
        dm = (params.tumor_growth * jnp.maximum(w, params.toxicity0)
              - params.dose_effect * (dose - 0.5) + eps_m)
        m_new = jnp.maximum(0.0, m + jnp.where(m > 0.0, dm, 0.0))
        w_new = jnp.maximum(0.0, w + params.toxicity_growth * jnp.maximum(m, params.tumor0)
                            + params.dose_effect * (dose - 0.5) + eps_w)
        p_death = death_probability(m, w, m_new, w_new, params.hazard_intercept)
        dies = jax.random.uniform(k_death, (), jnp.float32) < p_death
        # At the horizon everything is frozen; after death only M and W move on.
        frozen = state.month >= params.horizon
        alive = state.alive & (frozen | ~dies)
        new = CancerState(
            tumor=jnp.where(frozen, m, m_new).astype(jnp.float32),
            toxicity=jnp.where(frozen, w, w_new).astype(jnp.float32),
            alive=alive,
            month=jnp.where(frozen, state.month, state.month + 1),
            months_lived=state.months_lived + (alive & ~frozen).astype(jnp.int32),
        )
        return self._result(new, params)

    def _scale(self, x: jax.Array, params: CancerParams) -> jax.Array:
        return 2.0 * jnp.clip(x, 0.0, params.state_bound) / params.state_bound - 1.0

    def policy_input(self, obs: jax.Array, params: CancerParams) -> jax.Array:
        # Per coordinate, so that XLA keeps the rollout loop free of copies.
        return jnp.stack([self._scale(obs[..., 0], params),
                          self._scale(obs[..., 1], params)], axis=-1)

    def action_from_output(self, output: jax.Array) -> jax.Array:
        return jax.nn.sigmoid(output)

    def sensorimotor(self, obs: jax.Array, action: jax.Array,
                     params: CancerParams) -> jax.Array:
        return jnp.concatenate([self.policy_input(obs, params), 2.0 * action - 1.0], axis=-1)

    def outcome(self, final: CancerState, params: CancerParams) -> CancerOutcome:
        del params
        return CancerOutcome(
            alive=final.alive,
            months_lived=final.months_lived,
            final_sum=final.tumor + final.toxicity,
        )

    def prefers(self, a: CancerOutcome, b: CancerOutcome) -> jax.Array:
        if self.preference == "final_sum":
            return a.final_sum < b.final_sum
        both = a.alive & b.alive
        neither = ~a.alive & ~b.alive
        return jnp.where(
            both, a.final_sum < b.final_sum,
            jnp.where(neither, a.months_lived > b.months_lived, a.alive),
        )

    def score(self, outcome: CancerOutcome, params: CancerParams) -> jax.Array:
        """A scalar trajectory score consistent with :meth:`prefers` (larger is
        better): ``−(M + W)_final``; with ``preference="survival"`` a death
        scores ``−DEATH_PENALTY − (months short of the horizon)`` instead, so
        survival comes first and, among the dead, later deaths."""
        mine = -outcome.final_sum.astype(jnp.float32)
        if self.preference == "final_sum":
            return mine
        short = (params.horizon - outcome.months_lived).astype(jnp.float32)
        return jnp.where(outcome.alive, mine, -DEATH_PENALTY - short)

    def step_score(self, state: CancerState, next_state: CancerState,
                   params: CancerParams) -> jax.Array:
        """The per-step score (optional contract, :mod:`envs.myopic`): the month's
        fall of M + W; a trajectory's sum is ``(M + W)_0 − (M + W)_T``."""
        del params
        return (state.tumor + state.toxicity) - (next_state.tumor + next_state.toxicity)

    def metric(self, outcome: CancerOutcome) -> jax.Array:
        return outcome.final_sum

    def success(self, outcome: CancerOutcome) -> jax.Array:
        return outcome.final_sum < 0.1

    def report(self, outcome: CancerOutcome) -> dict[str, jax.Array]:
        return {"survival": outcome.alive}

    def success_threshold(self) -> tuple[str, float]:
        """M + W < 0.1 (docs/design.md §7)."""
        return ("<", 0.1)

    def sensorimotor_labels(self) -> tuple[tuple[str, int], ...]:
        return (("tumour M", 0), ("toxicity W", 1), ("dose", 2))

    def physical_view(self, states: CancerState, actions: np.ndarray,
                      params: CancerParams) -> PhysicalView:
        """A patient's months: tumour size M, toxicity W and dose D, death marked
        (``scene["death"]``: the first month not alive, or None)."""
        del params
        frames = np.shape(states.tumor)[0]
        n = frames - 1
        dose = np.append(np.asarray(actions)[:n].reshape(n, -1)[:, 0], np.nan)
        alive = np.asarray(states.alive, bool)
        death = int(np.argmin(alive)) if not alive.all() else None
        tumour, toxicity = np.asarray(states.tumor), np.asarray(states.toxicity)
        top = max(1.0, float(np.nanmax(np.concatenate([tumour, toxicity]))))
        return PhysicalView(
            kind="patient",
            time=Series("month", "", np.arange(frames)),
            series=(Series("tumour size M", "", tumour, 0.0, top),
                    Series("toxicity W", "", toxicity, 0.0, top),
                    Series("dose D", "", dose, 0.0, 1.0)),
            scene={"death": death}, sketch=2)

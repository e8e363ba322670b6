"""The IRL baseline: Abbeel & Ng's (2004) projection method (docs/design.md §6).

Inverse RL is given an expert demonstration and matches its *feature
expectations*. Features are APRIL's own sensorimotor ε-means clusters
(docs/design.md §2): the clusters start as those of the expert's trajectories, and each
demonstrated policy's new clusters join them, so the feature set grows as in
APRIL. A trajectory's feature vector ``μ`` (length ``F = K_max + 1``) is::

    μ_j     = Σ_t g_t 1[step t valid, in cluster j] / Z      j < K_max
    μ_K_max = Σ_t g_t 1[step t after the end]      / Z      (terminal slot)

with ``g_t = γ^t``. By default (γ = 1, no terminal feature) ``Z = Σ_{valid t}
g_t`` and ``μ`` is exactly APRIL's behaviour vector, the terminal slot 0. A
policy's ``μ(θ)`` is the mean over K trajectories (K = 11 for a stochastic
env, 1 for a deterministic one). A candidate's steps in private clusters
(states no shared cluster covers) count in no coordinate.

The projection method, one run::

    μ_E  = μ(reference policy)                        (K_E expert trajectories)
    θ_0 ~ N(0, I),  μ̄_0 = μ_0 = μ(θ_0)
    iteration i = 1, 2, …
      w_i = μ_E − μ̄_{i−1}
      θ_i = argmax_θ ⟨w_i, μ(θ)⟩     (es.one_plus_lambda, chain 0 from θ_{i−1})
      μ_i = μ(θ_i)                   (demonstrated: its clusters become shared)
      μ̄_i = μ̄_{i−1} + t_i (μ_i − μ̄_{i−1}),                             (A&N Eq. 3)
            t_i = ⟨μ_i − μ̄_{i−1}, μ_E − μ̄_{i−1}⟩ / ‖μ_i − μ̄_{i−1}‖²  (0 if ‖·‖ = 0)
      record the true performance of θ_i (april_jax.core.evaluate)

``μ̄_i`` is the orthogonal projection of ``μ_E`` on the line through
``μ̄_{i−1}`` and ``μ_i``, so ``‖μ_E − μ̄_i‖`` never increases (``distance``).

Feature vectors are computed against the clusters *after* the trajectories
that created them were committed (every step then lies within ε of a shared
centre): ``μ`` is a fixed map of the current centres, the same map the
policy search scores candidates with, so ``μ(reference) = μ_E`` on the
expert's own noise. Vectors computed earlier are 0 on clusters created later
(docs/design.md §2: archived vectors never change).

Variants (:class:`IRLConfig`), docs/design.md §6 asks for IRL as strong as an honest
reading allows:

* ``discount`` γ < 1: discounted feature expectations (Abbeel & Ng's μ),
  normalised; early states weigh more, so reaching the expert's states
  *sooner* pays.
* ``terminal_feature``: the steps after the trajectory ended (the rest of the
  horizon, in an absorbing state) count in one reserved coordinate, and
  ``Z = Σ_{t < T} g_t``. On mountain car a trajectory ends only at the goal,
  so this is the *goal feature* the paper blames the missing of (its
  mass grows the sooner the top is reached). On cancer it ends only by death,
  so it is a *death feature*: the method then matches the expert's death
  rate (the reference survives about half the time at σ = 0) — it cannot ask
  for better than the expert.
* ``es``: the policy search's :class:`~april_jax.core.es.ESConfig` (budget …).
* ``select="closest"``: record, instead of θ_i, the policy among θ_0 … θ_i
  whose μ is closest to μ_E (Abbeel & Ng's final selection step, using only
  μ_E — no extra expert information).

Interface (shared with the APRIL loop and CMA-ES, so the CLI drives all):
``IRLMethod.init(key, params, runs) -> IRLState`` (leading axis R on every
leaf) and ``IRLMethod.step(state, params) -> (state, Performance)`` with
fields (R, 1), jitted once; :func:`run_irl` is the Python loop.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_bool, check_choice, check_int, check_real, pytree_dataclass
from april_jax.core import es
from april_jax.core.behaviour import behaviour_batch_unchecked as _behaviour_batch_jit
from april_jax.core.behaviour import commit_unchecked as _commit_impl
from april_jax.core.clusters import (
    DEFAULT_CAPACITY,
    DEFAULT_EPS,
    Clusters,
    default_private_capacity,
)
from april_jax.core.evaluate import Performance, default_eval_rollouts, evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout_jit

__all__ = [
    "IRLConfig",
    "IRLMethod",
    "IRLState",
    "SELECT",
    "feature_expectations",
    "project",
    "run_irl",
]

SELECT: tuple[str, ...] = ("last", "closest")
"""Which policy an iteration records: its own θ_i, or the closest to μ_E so far."""

DEFAULT_ES: es.ESConfig = es.ESConfig(popsize=10, budget=200, sigma0=None, restarts=1)
"""APRIL's self-training settings (docs/design.md §4), reused by the policy search."""


@dataclasses.dataclass(frozen=True)
class IRLConfig:
    """Settings of the projection method (hashable: static under jit).

    Attributes:
      es: the policy search (default: APRIL's self-training, budget 200,
        λ = 10, σ0 by the policy's dimension, one restart chain).
      discount: γ in (0, 1]; 1 = undiscounted (the default, docs/design.md §6).
      terminal_feature: add the terminal coordinate (goal on mountain car,
        death on cancer) and normalise over the horizon (module docstring).
      select: ``"last"`` (record θ_i, docs/design.md §6) or ``"closest"``.
      num_trajectories: K, trajectories per policy for μ(θ); ``None``: 11 for
        a stochastic env, 1 for a deterministic one (as APRIL's AEUS).
      expert_trajectories: K_E, expert trajectories behind μ_E; ``None``: K.
      eps: ε of the clusters (docs/design.md §2 default 0.5).
      capacity: K_max, shared cluster capacity (default 128).
      private_capacity: private slots per candidate trajectory; ``None``:
        ``min(64, horizon)``.
      common_random_numbers: the candidates of one ES generation meet the
        same K noise streams (lower-variance comparisons).
      eval_rollouts: rollouts of the recorded performance; ``None``:
        :func:`~april_jax.core.evaluate.default_eval_rollouts` (100 or 1).
    """

    es: es.ESConfig = DEFAULT_ES
    discount: float = 1.0
    terminal_feature: bool = False
    select: str = "last"
    num_trajectories: int | None = None
    expert_trajectories: int | None = None
    eps: float = DEFAULT_EPS
    capacity: int = DEFAULT_CAPACITY
    private_capacity: int | None = None
    common_random_numbers: bool = True
    eval_rollouts: int | None = None

    def __post_init__(self):
        where = "IRLConfig"
        if not isinstance(self.es, es.ESConfig):
            raise ValueError(f"{where}: es must be an es.ESConfig, got {type(self.es).__name__}")
        check_real("discount", self.discount, where, low=0.0, high=1.0, low_open=True)
        for name in ("terminal_feature", "common_random_numbers"):
            check_bool(name, getattr(self, name), where)
        check_choice("select", self.select, SELECT, where)
        for name in ("num_trajectories", "expert_trajectories", "private_capacity", "eval_rollouts"):
            check_int(name, getattr(self, name), 1, where, allow_none=True)
        check_int("capacity", self.capacity, 1, where)
        check_real("eps", self.eps, where, low=0.0, high=math.inf, low_open=True, high_open=True)

    def trajectories(self, env: Any) -> int:
        """K for ``env``."""
        if self.num_trajectories is not None:
            return self.num_trajectories
        return 11 if env.stochastic else 1

    def expert(self, env: Any) -> int:
        """K_E for ``env``."""
        return self.trajectories(env) if self.expert_trajectories is None else self.expert_trajectories

    def rollouts(self, env: Any) -> int:
        """Evaluation rollouts of the recorded performance for ``env``."""
        return default_eval_rollouts(env) if self.eval_rollouts is None else self.eval_rollouts

    def private(self, horizon: int) -> int:
        """Private slots for a horizon T."""
        return default_private_capacity(horizon) if self.private_capacity is None else self.private_capacity


@pytree_dataclass
class IRLState:
    """State of R independent runs (leading axis R on every leaf).

    Attributes:
      theta: (R, n) θ_i, the last policy found (chain 0's start next time).
      report_theta: (R, n) the policy whose performance is recorded (θ_i, or
        the closest to μ_E so far with ``select="closest"``).
      report_distance: (R,) ‖μ_E − μ(report_theta)‖.
      mu_expert: (R, F) μ_E, F = K_max + 1.
      mu_bar: (R, F) μ̄_i.
      mu_last: (R, F) μ_i.
      distance: (R,) ‖μ_E − μ̄_i‖ (non-increasing).
      search_value: (R,) ⟨w_i, μ(θ_i)⟩ as the search scored it (0 at init).
      clusters: the shared clusters (centres (R, K_max, S)).
      iteration: (R,) int32, iterations done.
      key: (R,) typed PRNG keys of the next iteration.
      eval_key: (R,) typed PRNG keys of the evaluation rollouts (fixed).
    """

    theta: jax.Array
    report_theta: jax.Array
    report_distance: jax.Array
    mu_expert: jax.Array
    mu_bar: jax.Array
    mu_last: jax.Array
    distance: jax.Array
    search_value: jax.Array
    clusters: Clusters
    iteration: jax.Array
    key: jax.Array
    eval_key: jax.Array


# --------------------------------------------------------------------------
# The pieces, pure functions
# --------------------------------------------------------------------------


def feature_expectations(assignment: jax.Array, valid: jax.Array, capacity: int,
                         discount: float = 1.0, terminal_feature: bool = False) -> jax.Array:
    """Feature vectors μ of trajectories from their cluster assignments.

    Args:
      assignment: (..., T) int32, each step's cluster (``< capacity``: a
        shared cluster; ``≥ capacity`` or −1: counted nowhere).
      valid: (..., T) bool, the trajectory's steps (a prefix).
      capacity: K_max (static).
      discount: γ in (0, 1] (static).
      terminal_feature: count the steps after the end in slot K_max and
        normalise over the horizon (static).

    Returns:
      (..., K_max + 1) float32; with γ = 1 and no terminal feature, exactly
      the behaviour vector's fractions (counts × 1/#valid).
    """
    t_len = assignment.shape[-1]
    g = jnp.asarray(discount, jnp.float32) ** jnp.arange(t_len, dtype=jnp.float32)   # (T,)
    shared = valid & (assignment >= 0) & (assignment < capacity)
    weight = jnp.broadcast_to(g, assignment.shape)
    index = jnp.where(shared, assignment, capacity + 1)                             # spare bin
    if terminal_feature:
        index = jnp.where(valid, index, capacity)
        norm = jnp.broadcast_to(jnp.sum(g), assignment.shape[:-1])
    else:
        norm = jnp.sum(jnp.where(valid, weight, 0.0), axis=-1)

    def one(idx, wt):
        return jnp.zeros((capacity + 2,), jnp.float32).at[idx].add(wt)[:capacity + 1]

    lead = assignment.shape[:-1]
    sums = jax.vmap(one)(index.reshape(-1, t_len), weight.reshape(-1, t_len)).reshape(
        lead + (capacity + 1,))
    inverse = 1.0 / jnp.maximum(norm, jnp.finfo(jnp.float32).tiny)
    return sums * jnp.asarray(inverse, jnp.float32)[..., None]


def project(mu_bar: jax.Array, mu: jax.Array, mu_expert: jax.Array) -> jax.Array:
    """Abbeel & Ng's projection step (their Eq. 3), vectors (..., F).

        μ̄' = μ̄ + [⟨μ − μ̄, μ_E − μ̄⟩ / ‖μ − μ̄‖²] (μ − μ̄),   μ̄' = μ̄ if μ = μ̄.
    """
    d = mu - mu_bar
    dd = jnp.sum(d * d, axis=-1)
    safe = jnp.where(dd > 0.0, dd, 1.0)
    t = jnp.where(dd > 0.0, jnp.sum(d * (mu_expert - mu_bar), axis=-1) / safe, 0.0)
    return mu_bar + t[..., None] * d


# --------------------------------------------------------------------------
# The method
# --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class IRLMethod:
    """The projection method over R independent runs (hashable: static under jit).

    Attributes:
      env: the environment (static).
      policy: the network.
      config: :class:`IRLConfig`.
      reference_theta: the expert's θ as a tuple of floats (n,); ``None``:
        :func:`april_jax.methods.reference.reference_policy` for the ``params`` given
        to :meth:`init` (read from the cache in ``reference_cache_dir``).
      reference_cache_dir: cache folder when ``reference_theta`` is ``None``.
      points_per_step: x-axis points per :meth:`step` (one IRL iteration = 1).
    """

    name = "IRL"  # the progress line's label (a class attribute, not a field)

    env: Any
    policy: MLPPolicy
    config: IRLConfig = IRLConfig()
    reference_theta: tuple | None = None
    reference_cache_dir: str | None = None
    points_per_step: int = 1

    def __post_init__(self):
        where = "IRLMethod"
        if not isinstance(self.policy, MLPPolicy):
            raise ValueError(f"{where}: policy must be an MLPPolicy, got {type(self.policy).__name__}")
        if self.policy.num_inputs != self.env.obs_dim or self.policy.num_outputs != self.env.action_dim:
            raise ValueError(
                f"{where}: policy has {self.policy.num_inputs} inputs and {self.policy.num_outputs} "
                f"outputs; env {self.env.name!r} needs {self.env.obs_dim} and {self.env.action_dim}")
        if not isinstance(self.config, IRLConfig):
            raise ValueError(f"{where}: config must be an IRLConfig, got {type(self.config).__name__}")
        if self.points_per_step != 1:
            raise ValueError(f"{where}: points_per_step must be 1 (one iteration, one point), "
                             f"got {self.points_per_step!r}")
        if self.reference_theta is not None:
            theta = np.asarray(self.reference_theta, np.float32)
            if theta.shape != (self.policy.num_params,) or not np.all(np.isfinite(theta)):
                raise ValueError(
                    f"{where}: reference_theta must be {self.policy.num_params} finite numbers "
                    f"(the policy's num_params), got shape {theta.shape}")
            object.__setattr__(self, "reference_theta", tuple(float(x) for x in theta))

    # -- Python-level API ------------------------------------------------------

    def init(self, key: jax.Array, params: Any, runs: int) -> IRLState:
        """Expert demonstrations, μ_E, θ_0 ~ N(0, I) and μ̄_0 for R runs.

        Run r uses ``fold_in(key, r)``: its result does not depend on R.
        """
        _check_key(key, "IRLMethod.init")
        check_int("runs", runs, 1, "IRLMethod.init")
        self.env.check_params(params)
        reference = self._reference(params)
        run_keys = jax.vmap(lambda r: jax.random.fold_in(key, r))(jnp.arange(runs, dtype=jnp.uint32))
        return _init_jit(self, run_keys, params, jnp.asarray(reference, jnp.float32))

    def step(self, state: IRLState, params: Any) -> tuple[IRLState, Performance]:
        """One IRL iteration of every run; Performance fields (R, 1). Jittable."""
        return _step_jit(self, state, params)

    def check_state(self, state: IRLState, runs: int | None = None) -> bool:
        """Raise ``RuntimeError`` if a run lost clusters to capacity (never silent).

        ``runs``: only the first ``runs`` count (the driver pads the batch)."""
        dropped = np.asarray(state.clusters.n_dropped)[:runs]
        if np.any(dropped > 0):
            runs = np.flatnonzero(dropped > 0)
            raise RuntimeError(
                f"IRL: the cluster buffer (capacity = {self.config.capacity}) overflowed in "
                f"run(s) {runs.tolist()[:10]} ({int(dropped.max())} clusters dropped); raise "
                f"IRLConfig.capacity or eps (now {self.config.eps})")
        return False

    def _reference(self, params: Any) -> np.ndarray:
        if self.reference_theta is not None:
            return np.asarray(self.reference_theta, np.float32)
        from april_jax.methods.reference import reference_policy  # only when needed

        return reference_policy(self.env, params, cache_dir=self.reference_cache_dir, policy=self.policy)

    # -- traced pieces ---------------------------------------------------------

    def _sizes(self, params):
        horizon = self.env.horizon(params)
        return self.config.capacity, self.config.private(horizon)

    def _mu(self, clusters: Clusters, sm, valid, params):
        """(…, F) feature vectors of trajectories (…, T, S) against ``clusters``."""
        capacity, private = self._sizes(params)
        beh = _behaviour_batch_jit(clusters.centres, clusters.count, sm, valid,
                                   jnp.float32(self.config.eps), private, "fast")
        return feature_expectations(beh.assignment, valid, capacity,
                                    self.config.discount, self.config.terminal_feature)

    def _demonstrate(self, clusters: Clusters, theta, key, params, num: int):
        """Roll θ out ``num`` times, share the new clusters, return (clusters, μ (F,))."""
        _, private = self._sizes(params)
        traj = rollout_jit(self.env, self.policy, theta[None], key, params, num, False, None)
        sm, valid = traj.sensorimotor[0], traj.valid[0]                       # (num, T, S), (num, T)

        def share(cl, inputs):
            s, v = inputs
            beh = _behaviour_batch_jit(cl.centres, cl.count, s[None], v[None],
                                       jnp.float32(self.config.eps), private, "fast")
            return _commit_impl(cl, jax.tree.map(lambda x: x[0], beh)).clusters, None

        clusters, _ = jax.lax.scan(share, clusters, (sm, valid))
        return clusters, jnp.mean(self._mu(clusters, sm, valid, params), axis=0)

    def _init_one(self, key, params, reference):
        k_expert, k_theta, k_demo, k_eval, k_next = jax.random.split(key, 5)
        capacity, _ = self._sizes(params)
        clusters = Clusters(centres=jnp.zeros((capacity, self.env.sensorimotor_dim), jnp.float32),
                            count=jnp.zeros((), jnp.int32), n_dropped=jnp.zeros((), jnp.int32))
        clusters, mu_e = self._demonstrate(clusters, reference, k_expert, params,
                                           self.config.expert(self.env))
        theta = self.policy.init(k_theta)
        clusters, mu0 = self._demonstrate(clusters, theta, k_demo, params,
                                          self.config.trajectories(self.env))
        dist = jnp.linalg.norm(mu_e - mu0)
        return IRLState(theta=theta, report_theta=theta, report_distance=dist, mu_expert=mu_e,
                        mu_bar=mu0, mu_last=mu0, distance=dist,
                        search_value=jnp.zeros((), jnp.float32), clusters=clusters,
                        iteration=jnp.zeros((), jnp.int32), key=k_next, eval_key=k_eval)

    def _step_one(self, state: IRLState, params):
        cfg, env = self.config, self.env
        k_es, k_demo, k_next = jax.random.split(state.key, 3)
        w = state.mu_expert - state.mu_bar                                     # (F,)
        num = cfg.trajectories(env)

        def fitness(thetas, key):                                             # (M, n) -> (M,)
            traj = rollout_jit(env, self.policy, thetas, key, params, num,
                               cfg.common_random_numbers, None)
            mu = self._mu(state.clusters, traj.sensorimotor, traj.valid, params)  # (M, K, F)
            return jnp.mean(mu @ w, axis=-1)

        found = es.one_plus_lambda(fitness, state.theta, k_es, cfg.es)
        clusters, mu = self._demonstrate(state.clusters, found.theta, k_demo, params, num)
        mu_bar = project(state.mu_bar, mu, state.mu_expert)
        dist_i = jnp.linalg.norm(state.mu_expert - mu)
        if cfg.select == "closest":
            better = dist_i < state.report_distance
            report = jnp.where(better, found.theta, state.report_theta)
            report_distance = jnp.where(better, dist_i, state.report_distance)
        else:
            report, report_distance = found.theta, dist_i
        perf = evaluate(env, self.policy, report[None], state.eval_key, params, cfg.rollouts(env))
        new = IRLState(theta=found.theta, report_theta=report, report_distance=report_distance,
                       mu_expert=state.mu_expert, mu_bar=mu_bar, mu_last=mu,
                       distance=jnp.linalg.norm(state.mu_expert - mu_bar),
                       search_value=found.fitness, clusters=clusters,
                       iteration=state.iteration + 1, key=k_next, eval_key=state.eval_key)
        return new, perf


@functools.partial(jax.jit, static_argnums=0)
def _init_jit(method: IRLMethod, run_keys, params, reference):
    return jax.vmap(method._init_one, in_axes=(0, None, None))(run_keys, params, reference)


@functools.partial(jax.jit, static_argnums=0)
def _step_jit(method: IRLMethod, state: IRLState, params):
    return jax.vmap(method._step_one, in_axes=(0, None))(state, params)


def _check_key(key: Any, where: str) -> None:
    if not (isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
            and key.shape == ()):
        raise ValueError(
            f"{where}: key must be a single typed PRNG key from jax.random.key(seed), "
            f"got {getattr(key, 'dtype', type(key))} with shape {jnp.shape(key)}")


def run_irl(env: Any, params: Any, key: jax.Array, runs: int, iterations: int, *,
            config: IRLConfig = IRLConfig(), policy: MLPPolicy | None = None,
            reference_theta: Any = None, reference_cache_dir: str | None = None) -> Performance:
    """R independent runs of ``iterations`` IRL iterations.

    Args:
      env, params: the task.
      key: a typed PRNG key; run r uses ``fold_in(key, r)``.
      runs: R ≥ 1; iterations: ≥ 1 (x-axis points).
      config: :class:`IRLConfig`.
      policy: default ``MLPPolicy.for_env(env)``.
      reference_theta: (n,) the expert; default the cached reference policy.
      reference_cache_dir: where the cached reference lives.

    Returns:
      :class:`~april_jax.core.evaluate.Performance` with fields (R, iterations):
      point i is the recorded policy's true performance after i + 1 iterations.
    """
    check_int("iterations", iterations, 1, "run_irl")
    check_int("runs", runs, 1, "run_irl")
    policy = MLPPolicy.for_env(env) if policy is None else policy
    ref = None if reference_theta is None else tuple(np.asarray(reference_theta, np.float32).tolist())
    method = IRLMethod(env=env, policy=policy, config=config, reference_theta=ref,
                       reference_cache_dir=reference_cache_dir)
    state = method.init(key, params, runs)
    points = []
    for _ in range(iterations):
        state, perf = method.step(state, params)
        method.check_state(state)
        points.append(perf)
    return jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=1), *points)

"""The CMA-ES baseline (``docs/design.md`` §6).

**CMA-ES** (Hansen, *The CMA Evolution Strategy: A Tutorial*, 2016,
arXiv:1604.00772; equation numbers below are the tutorial's). A generation
with mean ``m``, step size ``σ`` and covariance ``C = B diag(D²) Bᵀ``::

    y_k = B (D ⊙ z_k),  x_k = m + σ y_k,  z_k ~ N(0, I),  k = 1 … λ     (38–40)
    ⟨y⟩_w = Σ_{i≤μ} w_i y_{i:λ}      (i:λ = the i-th best candidate)     (41)
    m    ← m + σ ⟨y⟩_w                                   (c_m = 1)       (42)
    p_σ  ← (1 − c_σ) p_σ + √(c_σ(2 − c_σ) μ_eff) C^{-1/2} ⟨y⟩_w          (43)
    p_c  ← (1 − c_c) p_c + h_σ √(c_c(2 − c_c) μ_eff) ⟨y⟩_w               (45)
    C    ← (1 + c_1 δ(h_σ) − c_1 − c_μ) C + c_1 p_c p_cᵀ
           + c_μ Σ_{i≤μ} w_i y_{i:λ} y_{i:λ}ᵀ                            (47)
    σ    ← σ exp((c_σ/d_σ)(‖p_σ‖ / E‖N(0, I)‖ − 1))                      (44)

with the tutorial's defaults (Table 1, Eqs. 49–58, positive weights only,
i.e. no active update): λ = 4 + ⌊3 ln n⌋, μ = ⌊λ/2⌋,
``w_i ∝ ln((λ+1)/2) − ln i`` summing to 1, ``c_σ = (μ_eff+2)/(n+μ_eff+5)``,
``d_σ = 1 + 2 max(0, √((μ_eff−1)/(n+1)) − 1) + c_σ``,
``c_c = (4 + μ_eff/n)/(n + 4 + 2μ_eff/n)``, ``c_1 = 2/((n+1.3)² + μ_eff)``,
``c_μ = min(1 − c_1, 2(1/4 + μ_eff + 1/μ_eff − 2)/((n+2)² + μ_eff))``;
``h_σ = 1`` iff ``‖p_σ‖/√(1 − (1−c_σ)^{2(g+1)}) < (1.4 + 2/(n+1)) E‖N(0, I)‖``
and ``δ(h_σ) = (1 − h_σ) c_c (2 − c_c)``. C is eigendecomposed every
generation (fine for n ≤ 397). pycma 4.x agrees on every constant but one: its
``c_σ`` has ``n + μ_eff + 3`` in the denominator (tests/methods/test_cmaes.py checks
both). :func:`tell` takes the candidates' **ranks** (0 = best), because the
emulated expert only orders them; :func:`ranks_from_fitness` turns values to
be minimised into ranks.

Why not evosax: its CMA-ES does what is needed (it vmaps, and fitness may be
a rank vector), but evosax 0.3.2 pulls flax, orbax-checkpoint, tensorstore,
google-cloud-storage and matplotlib (about 80 packages in a fresh venv) into
what would be a core dependency, and its ``c_μ`` leaves out the tutorial's
``1/4`` term of Eq. (58) (so its defaults match neither the tutorial nor
pycma). The algorithm is ~60 lines of jnp, so it is written here.

**The baseline** (:class:`CMAESMethod`): x0 ~ N(0, I), σ0 = 1; each
generation's λ candidates are rolled out once each (every one counts as a
demonstrated trajectory, one x-axis point) and ranked by the expert's hidden
criterion: the number of others each one beats in the λ×λ ``env.prefers``
matrix, ties broken by index. The best trajectory so far (the first one, then
whichever the expert prefers to it) is tracked, and after each trajectory the
true performance of its policy is recorded (:func:`april_jax.core.evaluate.evaluate`
with one fixed evaluation key per run, so the curve moves only when the best
changes).

It follows the episode interface of :mod:`april_jax.methods.baseline`; the
one-bit (1+1)-ES ablation is :mod:`april_jax.methods.onebit`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_int, check_positive_int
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
    tree_take,
    tree_where,
)

__all__ = [
    "CMAESConfig",
    "CMAESMethod",
    "CMAESRunState",
    "CMAState",
    "ask",
    "init",
    "ranks_from_fitness",
    "run_cmaes",
    "tell",
    "win_count_ranks",
]


# --------------------------------------------------------------------------
# CMA-ES: init / ask / tell
# --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class CMAESConfig:
    """Static settings of a CMA-ES (hashable: a valid static jit argument).

    Attributes:
      num_dims: n, the search space dimension (an integer ≥ 1).
      popsize: λ (an integer ≥ 2); ``None`` gives the default 4 + ⌊3 ln n⌋.

    All other constants are derived from n and λ with the tutorial's defaults
    (module docstring) and exposed as properties (Python floats).
    """

    num_dims: int
    popsize: int | None = None

    def __post_init__(self):
        check_positive_int("num_dims", self.num_dims, "CMAESConfig")
        if self.popsize is None:
            object.__setattr__(self, "popsize", 4 + int(math.floor(3 * math.log(self.num_dims))))
        check_int("popsize", self.popsize, 2, "CMAESConfig")

    @property
    def mu(self) -> int:
        """μ = ⌊λ/2⌋, the number of selected candidates."""
        return self.popsize // 2

    @property
    def weights(self) -> np.ndarray:
        """(μ,) recombination weights, ``∝ ln((λ+1)/2) − ln i``, decreasing, sum 1 (49, 53)."""
        w = math.log((self.popsize + 1) / 2) - np.log(np.arange(1, self.mu + 1))
        return w / w.sum()

    @property
    def mueff(self) -> float:
        """μ_eff = 1 / Σ w_i² (variance effective selection mass)."""
        return float(1.0 / np.sum(self.weights ** 2))

    @property
    def c_sigma(self) -> float:
        """c_σ = (μ_eff + 2)/(n + μ_eff + 5), the step-size path's rate (55)."""
        return (self.mueff + 2) / (self.num_dims + self.mueff + 5)

    @property
    def d_sigma(self) -> float:
        """d_σ = 1 + 2 max(0, √((μ_eff−1)/(n+1)) − 1) + c_σ, the damping (55)."""
        n, mueff = self.num_dims, self.mueff
        return 1 + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1) + self.c_sigma

    @property
    def c_c(self) -> float:
        """c_c = (4 + μ_eff/n)/(n + 4 + 2μ_eff/n), the covariance path's rate (56)."""
        n, mueff = self.num_dims, self.mueff
        return (4 + mueff / n) / (n + 4 + 2 * mueff / n)

    @property
    def c_1(self) -> float:
        """c_1 = 2/((n + 1.3)² + μ_eff), the rank-one learning rate (57)."""
        return 2 / ((self.num_dims + 1.3) ** 2 + self.mueff)

    @property
    def c_mu(self) -> float:
        """c_μ = min(1 − c_1, 2(1/4 + μ_eff + 1/μ_eff − 2)/((n+2)² + μ_eff)), rank-μ rate (58)."""
        n, mueff = self.num_dims, self.mueff
        return min(1 - self.c_1, 2 * (0.25 + mueff + 1 / mueff - 2) / ((n + 2) ** 2 + mueff))

    @property
    def chi_n(self) -> float:
        """E‖N(0, I)‖ ≈ √n (1 − 1/(4n) + 1/(21n²))."""
        n = self.num_dims
        return math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n ** 2))


class CMAState(NamedTuple):
    """The state of one CMA-ES (leading axes: whatever was vmapped).

    Attributes:
      mean: (n,) m, the distribution mean.
      sigma: () σ, the step size.
      cov: (n, n) C, the covariance matrix (symmetric positive definite).
      eigvecs: (n, n) B, C's eigenvectors (columns).
      eigsqrt: (n,) D, the square roots of C's eigenvalues (C = B diag(D²) Bᵀ).
      path_sigma: (n,) p_σ, the conjugate evolution path.
      path_c: (n,) p_c, the evolution path.
      generation: () int32, completed ``tell`` calls.
    """

    mean: jax.Array
    sigma: jax.Array
    cov: jax.Array
    eigvecs: jax.Array
    eigsqrt: jax.Array
    path_sigma: jax.Array
    path_c: jax.Array
    generation: jax.Array


def init(mean: jax.Array, sigma: float | jax.Array, config: CMAESConfig) -> CMAState:
    """A fresh CMA-ES at ``mean`` (n,) with step size ``sigma`` and C = I.

    Raises ``ValueError`` for a wrong shape of ``mean`` or a concrete
    ``sigma <= 0`` (a traced ``sigma`` is not checked).
    """
    n = config.num_dims
    mean = jnp.asarray(mean, jnp.float32)
    if mean.shape != (n,):
        raise ValueError(f"cmaes.init: mean must have shape ({n},), got {mean.shape}")
    if not isinstance(sigma, jax.core.Tracer):
        s = np.asarray(sigma, dtype=float)
        if s.shape != () or not np.isfinite(s) or not s > 0:
            raise ValueError(f"cmaes.init: sigma must be a finite scalar > 0, got {sigma!r}")
    return CMAState(
        mean=mean,
        sigma=jnp.asarray(sigma, jnp.float32),
        cov=jnp.eye(n, dtype=jnp.float32),
        eigvecs=jnp.eye(n, dtype=jnp.float32),
        eigsqrt=jnp.ones((n,), jnp.float32),
        path_sigma=jnp.zeros((n,), jnp.float32),
        path_c=jnp.zeros((n,), jnp.float32),
        generation=jnp.zeros((), jnp.int32),
    )


def ask(state: CMAState, key: jax.Array, config: CMAESConfig) -> jax.Array:
    """Sample the generation's λ candidates ``x_k = m + σ B (D ⊙ z_k)`` (38–40).

    Returns:
      (λ, n) float32 candidates.
    """
    z = jax.random.normal(key, (config.popsize, config.num_dims), jnp.float32)
    y = (z * state.eigsqrt[None, :]) @ state.eigvecs.T
    return state.mean[None, :] + state.sigma * y


def tell(state: CMAState, candidates: jax.Array, ranks: jax.Array,
         config: CMAESConfig) -> CMAState:
    """Update the distribution from the candidates' ranks (0 = best) (41–47).

    Args:
      state: the state ``candidates`` were sampled from.
      candidates: (λ, n) the candidates, as :func:`ask` returned them.
      ranks: (λ,) integers, the rank of each candidate (0 = best). Only the
        order matters; equal ranks are ordered by index.
      config: the :class:`CMAESConfig` (static).

    Returns:
      The next :class:`CMAState` (C symmetrised and eigendecomposed). If the
      update is not finite (σ underflowed long after convergence), the
      distribution is kept unchanged and only ``generation`` advances.
    """
    n, mu = config.num_dims, config.mu
    w = jnp.asarray(config.weights, jnp.float32)
    order = jnp.argsort(jnp.asarray(ranks), stable=True)
    selected = candidates[order[:mu]]  # (μ, n), best first
    y = (selected - state.mean[None, :]) / state.sigma  # (μ, n)
    # The new mean straight from the x's (more accurate than m + σ⟨y⟩_w in float32).
    mean = w @ selected
    y_w = (mean - state.mean) / state.sigma  # (41)

    # C^{-1/2} ⟨y⟩_w = B diag(1/D) Bᵀ ⟨y⟩_w
    inv_sqrt_y = state.eigvecs @ ((state.eigvecs.T @ y_w) / state.eigsqrt)
    cs, cc = config.c_sigma, config.c_c
    p_sigma = (1 - cs) * state.path_sigma + math.sqrt(cs * (2 - cs) * config.mueff) * inv_sqrt_y
    g = state.generation + 1
    norm_ps = jnp.linalg.norm(p_sigma)
    h_sigma = (norm_ps / jnp.sqrt(1 - (1 - cs) ** (2 * g.astype(jnp.float32)))
               < (1.4 + 2 / (n + 1)) * config.chi_n)
    h = h_sigma.astype(jnp.float32)
    p_c = (1 - cc) * state.path_c + h * math.sqrt(cc * (2 - cc) * config.mueff) * y_w

    c1, cmu = config.c_1, config.c_mu
    delta = (1 - h) * cc * (2 - cc)
    rank_one = jnp.outer(p_c, p_c)
    rank_mu = (y * w[:, None]).T @ y
    cov = (1 + c1 * delta - c1 - cmu) * state.cov + c1 * rank_one + cmu * rank_mu  # (47)
    cov = 0.5 * (cov + cov.T)
    sigma = state.sigma * jnp.exp((cs / config.d_sigma) * (norm_ps / config.chi_n - 1))  # (44)

    eigvals, eigvecs = jnp.linalg.eigh(cov)
    eigsqrt = jnp.sqrt(jnp.maximum(eigvals, jnp.finfo(jnp.float32).tiny))
    new = CMAState(mean=mean, sigma=sigma, cov=cov, eigvecs=eigvecs, eigsqrt=eigsqrt,
                   path_sigma=p_sigma, path_c=p_c, generation=g)
    # Long after convergence float32 runs out: σ underflows to 0 and (x − m)/σ
    # turns NaN. A run whose update is not finite keeps its distribution (it
    # stops moving) instead of spreading NaN; only the generation count moves.
    finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(x)) for x in new[:-1]]))
    ok = finite & (sigma > 0)
    kept = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new[:-1], tuple(state[:-1]))
    return CMAState(*kept, generation=g)


def ranks_from_fitness(fitness: jax.Array) -> jax.Array:
    """Ranks (0 = smallest) of values to be *minimised*, ties by index: (λ,) → (λ,) int32."""
    order = jnp.argsort(fitness, stable=True)
    return jnp.zeros(order.shape, jnp.int32).at[order].set(jnp.arange(order.shape[0], dtype=jnp.int32))


def win_count_ranks(beats: jax.Array) -> jax.Array:
    """Ranks (0 = best) from a λ×λ preference matrix, ties by index.

    ``beats[i, j]`` is true where candidate i is strictly preferred to j; a
    candidate's score is the number of others it beats (its row sum).
    Returns (λ,) int32.
    """
    wins = jnp.sum(beats.astype(jnp.int32), axis=1)
    return ranks_from_fitness(-wins)


# --------------------------------------------------------------------------
# The baseline
# --------------------------------------------------------------------------

class CMAESRunState(NamedTuple):
    """The state of :class:`CMAESMethod` (every leaf has a leading run axis R).

    Attributes:
      cma: the :class:`CMAState` of each run.
      key: (R,) PRNG keys, split at every step.
      eval_key: (R,) the fixed evaluation key of each run.
      best_theta: (R, n) the best policy so far.
      best_outcome: the env's outcome of its trajectory, leaves (R,).
      best_perf: its true performance, fields (R,).
      trajectories: (R,) int32, trajectories demonstrated so far.
    """

    cma: CMAState
    key: jax.Array
    eval_key: jax.Array
    best_theta: jax.Array
    best_outcome: Any
    best_perf: Performance
    trajectories: jax.Array


@dataclasses.dataclass(frozen=True)
class CMAESMethod:
    """The CMA-ES baseline as an episode-by-episode method (``docs/design.md`` §6).

    A frozen, hashable description (a valid static jit argument); all
    changing quantities are in the state. Build it with :meth:`for_env`.

    Attributes:
      env: the environment (follows the ``envs`` contract; static).
      policy: the policy network.
      config: the :class:`CMAESConfig` (``num_dims`` = the policy's parameters).
      sigma0: initial step size σ0 (> 0; 1 in ``docs/design.md`` §6).
      eval_rollouts: evaluation rollouts of the best policy's true
        performance (``default_eval_rollouts(env)``: 100 stochastic, 1 not).
    """

    env: Any
    policy: MLPPolicy
    config: CMAESConfig
    sigma0: float = 1.0
    eval_rollouts: int = 1

    def __post_init__(self):
        check_baseline("CMAESMethod", self.env, self.policy, self.sigma0, self.eval_rollouts)
        if not isinstance(self.config, CMAESConfig):
            raise TypeError(f"CMAESMethod: config must be a CMAESConfig, got "
                            f"{type(self.config).__name__}")
        if self.config.num_dims != self.policy.num_params:
            raise ValueError(f"CMAESMethod: config.num_dims must equal the policy's "
                             f"num_params={self.policy.num_params}, got {self.config.num_dims}")

    @classmethod
    def for_env(cls, env: Any, policy: MLPPolicy | None = None, *, popsize: int | None = None,
                sigma0: float = 1.0, eval_rollouts: int | None = None) -> CMAESMethod:
        """The baseline of ``docs/design.md`` §6 for ``env``: the paper's network, default λ, σ0 = 1."""
        policy = MLPPolicy.for_env(env) if policy is None else policy
        if not isinstance(policy, MLPPolicy):
            raise TypeError(f"CMAESMethod: policy must be an MLPPolicy, got {type(policy).__name__}")
        eval_rollouts = default_eval_rollouts(env) if eval_rollouts is None else eval_rollouts
        return cls(env, policy, CMAESConfig(policy.num_params, popsize), sigma0, eval_rollouts)

    @property
    def points_per_step(self) -> int:
        """x-axis points (trajectories) one step produces: λ."""
        return self.config.popsize

    def init(self, key: jax.Array, params: Any, runs: int) -> CMAESRunState:
        """R independent runs: run r uses only its run key ``fold_in(key, r)``.

        Each run key gives x0 ~ N(0, I), the evaluation key and the step key.
        No trajectory is rolled out yet (the first step's first one becomes
        the best).
        """
        check_init("CMAESMethod.init", self, key, params, runs)
        keys = run_keys(key, runs)

        def one(k):
            k_mean, k_eval, k_step = jax.random.split(k, 3)
            cma = init(self.policy.init(k_mean), self.sigma0, self.config)
            return cma, k_eval, k_step

        cma, eval_key, step_key = jax.vmap(one)(keys)
        return CMAESRunState(
            cma=cma, key=step_key, eval_key=eval_key,
            best_theta=jnp.zeros((runs, self.policy.num_params), jnp.float32),
            best_outcome=outcome_zeros(self.env, params, runs),
            best_perf=perf_zeros(self.env, params, self.policy, runs),
            trajectories=jnp.zeros((runs,), jnp.int32),
        )

    def step(self, state: CMAESRunState, params: Any) -> tuple[CMAESRunState, Performance]:
        """One generation of every run: λ trajectories, λ x-axis points.

        Returns the next state and the true performance of the best-so-far
        policy after each of the λ trajectories, fields of shape (R, λ).
        Jittable (``self`` static); inputs are not validated here.

        Rollouts, ranking and tracking are vmapped over the runs; ask and tell
        run one run at a time (``lax.map``), because batched matmuls and
        ``eigh`` round differently for different batch sizes, and on mountain
        car a last-bit difference in θ can change a trajectory: this way run r's
        results are bit for bit the same whatever R is.
        """
        cfg = self.config
        key, k_ask, k_roll = jnp.moveaxis(jax.vmap(lambda k: jax.random.split(k, 3))(state.key), 1, 0)
        thetas = jax.lax.map(lambda a: ask(a[0], a[1], cfg), (state.cma, k_ask))  # (R, λ, n)
        ranks, state, curve = jax.vmap(self._generation, in_axes=(0, 0, 0, None))(
            state, thetas, k_roll, params)
        cma = jax.lax.map(lambda a: tell(a[0], a[1], a[2], cfg), (state.cma, thetas, ranks))
        return state._replace(cma=cma, key=key), curve

    def _generation(self, s: CMAESRunState, thetas: jax.Array, key: jax.Array,
                    params: Any) -> tuple[jax.Array, CMAESRunState, Performance]:
        """One run's generation but for ask/tell: (λ,) ranks, state, curve (λ,)."""
        env, lam = self.env, self.config.popsize
        traj = rollout_jit(env, self.policy, thetas, key, params, 1, False, None)
        outcome = jax.tree.map(lambda x: x[:, 0], traj.outcome)  # leaves (λ,)

        # The expert ranks the generation by win counts in the λ×λ matrix.
        beats = jax.vmap(lambda a: jax.vmap(lambda b: env.prefers(a, b))(outcome))(outcome)
        ranks = win_count_ranks(beats)

        # Best so far, trajectory by trajectory (index -1: the previous best).
        def track(carry, i):
            best_out, best_i, have = carry
            cand = tree_take(outcome, i)
            take = ~have | env.prefers(cand, best_out)
            best_out = tree_where(take, cand, best_out)
            best_i = jnp.where(take, i, best_i)
            return (best_out, best_i, jnp.ones((), bool)), best_i

        have = s.trajectories > 0
        (best_out, best_i, _), idx = jax.lax.scan(
            track, (s.best_outcome, jnp.int32(-1), have), jnp.arange(lam, dtype=jnp.int32))

        perf = evaluate(env, self.policy, thetas, s.eval_key, params, self.eval_rollouts)
        new_best = idx >= 0  # (λ,)
        curve = jax.tree.map(
            lambda c, b: jnp.where(new_best, c[jnp.maximum(idx, 0)], b), perf, s.best_perf)
        best_theta = jnp.where(best_i >= 0, thetas[jnp.maximum(best_i, 0)], s.best_theta)
        best_perf = jax.tree.map(lambda c: c[-1], curve)
        state = s._replace(best_theta=best_theta, best_outcome=best_out, best_perf=best_perf,
                           trajectories=s.trajectories + lam)
        return ranks, state, curve


def run_cmaes(env: Any, params: Any, key: jax.Array, runs: int, trajectories: int, *,
              policy: MLPPolicy | None = None, popsize: int | None = None,
              sigma0: float = 1.0, eval_rollouts: int | None = None) -> Performance:
    """The CMA-ES baseline's curves: best-so-far performance after each trajectory.

    Args:
      env, params: the environment and its params.
      key: master PRNG key (run r's key is ``fold_in(key, r)``).
      runs: R independent runs (≥ 1).
      trajectories: x-axis length (≥ 1); ⌈trajectories/λ⌉ generations run.
      policy, popsize, sigma0, eval_rollouts: see :meth:`CMAESMethod.for_env`.

    Returns:
      :class:`Performance` with fields of shape (R, trajectories).

    Raises:
      TypeError, ValueError: on bad input, before anything compiles.
    """
    check_positive_int("runs", runs, "run_cmaes")
    check_positive_int("trajectories", trajectories, "run_cmaes")
    method = CMAESMethod.for_env(env, policy, popsize=popsize, sigma0=sigma0,
                                 eval_rollouts=eval_rollouts)
    return run_episodes(method, params, key, runs, trajectories)

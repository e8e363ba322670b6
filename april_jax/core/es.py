"""The self-training optimiser: a batched (1+λ)-ES with the 1/5th success rule.

docs/design.md §4 [default]. The paper does not name its optimiser; ours is a
(1+λ)-ES, λ = 10, started from the best demonstration's θ with σ0 scaled by
the policy's dimension (0.5 on mountain car, 5.36 on cancer: :func:`scaled_sigma0`), plus
``restarts`` extra chains started from θ ~ N(0, I), all inside one budget of
fitness evaluations. Every chain is an independent (1+λ)-ES; all chains'
offspring of a generation are evaluated in *one* call of the fitness function,
so a generation is one batched rollout + one batched criterion.

One generation of a chain with parent ``x`` (fitness ``f``) and step ``σ``::

    y_i = x + σ z_i,  z_i ~ N(0, I),  i = 1 … λ
    s   = #{i : f(y_i) ≥ f}            (ties count as successes; > if strict)
    x   ← the best y_i                  if f(best) ≥ f  (> if strict)
    σ   ← σ / c  if s/λ > 1/5,   σ · c  if s/λ < 1/5,   c = 0.85

(Rechenberg's rule with Schwefel's constant, applied every generation.) An
offspring that ties its parent is accepted and counts as a success: without it
a chain whose offspring all map to the same behaviour vector never moves and
σ collapses (docs/design.md §4). ``sigma_min`` is an optional floor (the cure docs/design.md §4
suggests for large budgets).

Budget accounting: the parents are evaluated once (``chains`` evaluations),
then ``generations = (budget − chains) // (chains · λ)`` generations run; the
default budget 200 with 2 chains and λ = 10 uses 2 + 9 · 20 = 182 evaluations
(:attr:`ESConfig.evaluations`). The result is the best parent over the chains.

Everything is a pure function of its inputs and a key: jit- and vmap-able
(the APRIL loop vmaps it over independent runs).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from april_jax._checks import check_bool, check_int, check_real

__all__ = ["ESConfig", "ESResult", "SIGMA0_REFERENCE", "one_plus_lambda",
           "one_plus_lambda_batch", "scaled_sigma0"]

SIGMA0_REFERENCE: tuple[float, int] = (0.5, 37)
"""``(σ0, n)`` anchoring :func:`scaled_sigma0`: σ0 = 0.5 at mountain car's 37
parameters, where it was tuned (docs/design.md §4)."""


def scaled_sigma0(num_params: int) -> float:
    """The default initial step size for a policy of ``num_params`` parameters.

    ``σ0(n) = 0.5 · n / 37``: 0.5 at mountain car's 37 parameters, where it was
    tuned, and in proportion to the policy's dimension elsewhere. An empirical
    rule, not a derivation.

    Args:
      num_params: n, the policy's number of parameters.

    Returns:
      σ0 as a Python float.

    References:
      docs/design.md §4; the study behind the rule: docs/cancer.md ("The step
      size σ0") and docs/deviations.md ("Measurements behind the defaults").
    """
    sigma, n0 = SIGMA0_REFERENCE
    return float(sigma * num_params / n0)


@dataclasses.dataclass(frozen=True)
class ESConfig:
    """Settings of :func:`one_plus_lambda` (hashable: a static jit argument).

    Attributes:
      popsize: λ, offspring per chain and generation (≥ 1).
      budget: fitness evaluations per call, all chains together (≥ the
        parents' evaluation plus one generation: ``chains · (1 + λ)``).
      sigma0: initial step size (> 0); ``None`` (default): by the policy's
        dimension n, :func:`scaled_sigma0` (0.5 at n = 37).
      restarts: extra chains started from θ ~ N(0, I) (≥ 0).
      accept_ties: an offspring equal to its parent counts as a success and
        replaces it (docs/design.md §4 default); ``False`` is the strict ablation.
      factor: the 1/5th rule's constant c in (0, 1).
      sigma_min: floor of σ (≥ 0; 0 = none).
      init_std: standard deviation of the restart chains' θ ~ N(0, init_std² I).
      reevaluate: evaluate each parent again with every generation's offspring
        (on the same call, hence the same keys) and compare with that value,
        not with the parent's first, possibly lucky, evaluation; costs one
        evaluation per chain and generation (for noisy fitness; off by default).
    """

    popsize: int = 10
    budget: int = 200
    sigma0: float | None = None
    restarts: int = 1
    accept_ties: bool = True
    factor: float = 0.85
    sigma_min: float = 0.0
    init_std: float = 1.0
    reevaluate: bool = False

    def __post_init__(self):
        inf = float("inf")
        for name, minimum in (("popsize", 1), ("budget", 1), ("restarts", 0)):
            check_int(name, getattr(self, name), minimum, "ESConfig")
        check_real("sigma0", self.sigma0, "ESConfig", low=0.0, high=inf, low_open=True,
                   high_open=True, allow_none=True)
        check_real("init_std", self.init_std, "ESConfig", low=0.0, high=inf, low_open=True,
                   high_open=True)
        check_real("factor", self.factor, "ESConfig", low=0.0, high=1.0, low_open=True,
                   high_open=True)
        check_real("sigma_min", self.sigma_min, "ESConfig", low=0.0, high=inf, high_open=True)
        for name in ("accept_ties", "reevaluate"):
            check_bool(name, getattr(self, name), "ESConfig")
        need = self.chains * (1 + self.popsize + int(self.reevaluate))
        if self.budget < need:
            raise ValueError(
                f"ESConfig: budget must be >= chains * (1 + popsize) = {need} "
                f"(the parents plus one generation), got {self.budget}")

    @property
    def chains(self) -> int:
        """Chains run side by side: the one from θ0 plus the restarts."""
        return 1 + self.restarts

    @property
    def per_generation(self) -> int:
        """Evaluations per chain and generation (λ, plus the parent's if reevaluated)."""
        return self.popsize + int(self.reevaluate)

    def sigma0_for(self, num_params: int) -> float:
        """σ0 for a policy of ``num_params`` parameters (``sigma0``, or the rule)."""
        return scaled_sigma0(num_params) if self.sigma0 is None else float(self.sigma0)

    @property
    def generations(self) -> int:
        return (self.budget - self.chains) // (self.chains * self.per_generation)

    @property
    def evaluations(self) -> int:
        """Fitness evaluations actually spent (≤ budget)."""
        return self.chains + self.generations * self.chains * self.per_generation


class ESResult(NamedTuple):
    """What :func:`one_plus_lambda` returns (leading axes: whatever was vmapped).

    Attributes:
      theta: (n,) the best final parent over the chains.
      fitness: () its fitness.
      chain: () int32, which chain it came from (0: the one started at θ0).
      sigma: (chains,) final step sizes.
      accepted: (chains,) int32, generations whose best offspring replaced the parent.
      parents: (chains, n) final parents; parent_fitness: (chains,).
      aux: the sum over all fitness calls of the auxiliary counts a fitness
        with ``has_aux=True`` returns, per run (any trailing shape; the APRIL
        loop returns (unconverged solves, non-finite trajectories)); 0 otherwise.
    """

    theta: jax.Array
    fitness: jax.Array
    chain: jax.Array
    sigma: jax.Array
    accepted: jax.Array
    parents: jax.Array
    parent_fitness: jax.Array
    aux: jax.Array


FitnessFn = Callable[[jax.Array, jax.Array], jax.Array]
"""``fitness(thetas (M, n), key) -> (M,)``, to be maximised; jittable."""


def one_plus_lambda(fitness: FitnessFn, theta0: jax.Array, key: jax.Array,
                    config: ESConfig = ESConfig(), has_aux: bool = False) -> ESResult:
    """Maximise ``fitness`` with ``config.chains`` side-by-side (1+λ)-ES chains.

    Args:
      fitness: ``fitness(thetas, key) -> values`` for thetas of shape (M, n),
        M = ``chains · λ`` (or ``chains`` for the parents), larger is better.
        Each call gets a fresh key. NaN counts as −∞.
      theta0: (n,) the start of chain 0 (the best demonstration's θ).
      key: a PRNG key.
      config: :class:`ESConfig` (static).
      has_aux: ``fitness`` returns ``(values, count)``; the counts are summed
        into :attr:`ESResult.aux`.
    """
    def batched(thetas, keys):
        out = fitness(thetas[0], keys[0])
        if has_aux:
            f, a = out
            return jnp.asarray(f)[None], jnp.asarray(a)[None]
        return jnp.asarray(out)[None]

    res = one_plus_lambda_batch(batched, jnp.asarray(theta0)[None], key[None], config, has_aux)
    return jax.tree.map(lambda x: x[0], res)


def one_plus_lambda_batch(fitness, theta0: jax.Array, keys: jax.Array,
                          config: ESConfig = ESConfig(), has_aux: bool = False) -> ESResult:
    """:func:`one_plus_lambda` for R independent runs with one batched fitness call.

    Run r is exactly ``one_plus_lambda(f_r, theta0[r], keys[r])``; the
    difference is that each generation calls ``fitness`` once for all runs,
    ``fitness(thetas (R, M, n), keys (R,)) -> (R, M)`` (``(values, counts
    (R,))`` with ``has_aux``), so the fitness may schedule the runs' work as
    it likes (the APRIL loop solves each run's RankSVM problems in turn: a
    vmapped solver loop would wait for the slowest run at every step).
    """
    theta0 = jnp.asarray(theta0, jnp.float32)
    n_runs, n = theta0.shape
    chains, lam = config.chains, config.popsize

    def start(theta0, key):
        k_init, k_eval, k_loop = jax.random.split(key, 3)
        restart = config.init_std * jax.random.normal(k_init, (chains - 1, n), jnp.float32)
        return (jnp.concatenate([theta0[None, :], restart], axis=0), k_eval,
                jax.random.split(k_loop, config.generations))

    parents, k_eval, gen_keys = jax.vmap(start)(theta0, keys)

    def evaluate(thetas, ks):
        out = fitness(thetas, ks)
        f, aux = out if has_aux else (out, jnp.zeros((n_runs,), jnp.int32))
        f = jnp.asarray(f, jnp.float32)
        return jnp.where(jnp.isnan(f), -jnp.inf, f), jnp.asarray(aux, jnp.int32)

    parent_f, aux0 = evaluate(parents, k_eval)
    sigma = jnp.full((n_runs, chains), config.sigma0_for(n), jnp.float32)
    accepted = jnp.zeros((n_runs, chains), jnp.int32)

    def children_of(parents, sigma, k):
        k_z, k_f = jax.random.split(k)
        z = jax.random.normal(k_z, (chains, lam, n), jnp.float32)
        return parents[:, None, :] + sigma[:, None, None] * z, k_f

    def select(parents, parent_f, sigma, children, f):
        f = f.reshape(chains, lam)
        if config.accept_ties:
            better = f >= parent_f[:, None]
        else:
            better = f > parent_f[:, None]
        wins = jnp.sum(better.astype(jnp.int32), axis=1)  # compare 5·s with λ exactly
        i = jnp.argmax(f, axis=1)
        best_f = jnp.take_along_axis(f, i[:, None], axis=1)[:, 0]
        take = jnp.any(better, axis=1)
        best = jnp.take_along_axis(children, i[:, None, None], axis=1)[:, 0]
        parents = jnp.where(take[:, None], best, parents)
        parent_f = jnp.where(take, best_f, parent_f)
        c = config.factor
        sigma = jnp.where(5 * wins > lam, sigma / c, jnp.where(5 * wins < lam, sigma * c, sigma))
        return parents, parent_f, jnp.maximum(sigma, config.sigma_min), take.astype(jnp.int32)

    def generation(carry, ks):
        parents, parent_f, sigma, accepted, aux = carry
        children, k_f = jax.vmap(children_of)(parents, sigma, ks)
        batch = children.reshape(n_runs, chains * lam, n)
        if config.reevaluate:
            batch = jnp.concatenate([batch, parents], axis=1)
        f, a = evaluate(batch, k_f)
        if config.reevaluate:
            f, parent_f = f[:, :chains * lam], f[:, chains * lam:]
        parents, parent_f, sigma, took = jax.vmap(select)(parents, parent_f, sigma, children, f)
        return (parents, parent_f, sigma, accepted + took, aux + a), None

    (parents, parent_f, sigma, accepted, aux), _ = jax.lax.scan(
        generation, (parents, parent_f, sigma, accepted, aux0), jnp.swapaxes(gen_keys, 0, 1))
    j = jnp.argmax(parent_f, axis=1).astype(jnp.int32)
    pick = jax.vmap(lambda x, i: x[i])
    return ESResult(theta=pick(parents, j), fitness=pick(parent_f, j), chain=j, sigma=sigma,
                    accepted=accepted, parents=parents, parent_fitness=parent_f, aux=aux)

"""Self-training, the first step of an APRIL iteration: the criteria by name, and
CMA-ES as the alternative optimiser (docs/design.md §4).

The loop (:mod:`april_jax.methods.loop`) chooses the criterion by
``APRILConfig.criterion`` through :data:`CRITERIA`, a table of functions with one
signature, and the optimiser by ``APRILConfig.optimizer`` (the (1+λ)-ES of
:mod:`april_jax.core.es`, or :func:`cmaes_search`). To add a criterion, add a
function of that signature and a row to the table (docs/architecture.md, "How to add").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from april_jax.core.es import ESConfig, ESResult
from april_jax.methods import cmaes
from april_jax.ranking import bayes, criteria

__all__ = ["CRITERIA", "Criterion", "cmaes_search", "nonfinite_count"]


def nonfinite_count(sm: jax.Array, valid: jax.Array) -> jax.Array:
    """The number of trajectories with a non-finite sensorimotor value on a valid step.

    Args:
      sm: (..., T, S) sensorimotor vectors.
      valid: (..., T) the steps that belong to the trajectory.

    Returns:
      int32 scalar: the count over every leading axis.
    """
    bad = jnp.any(~jnp.isfinite(sm) & valid[..., None], axis=(-2, -1))
    return jnp.sum(bad, dtype=jnp.int32)


class Criterion(NamedTuple):
    """One row of :data:`CRITERIA`.

    Attributes:
      value: ``(config, ranking, u, posterior, draw_keys) -> (value, unconverged)``,
        batched over runs: ``ranking`` a batched :class:`~april_jax.ranking.archive.Ranking`
        (R, ...), ``u`` (R, M, D) the candidates' behaviour vectors, ``posterior`` the
        runs' Laplace posteriors (or ``None``), ``draw_keys`` (R,) Thompson's draw keys
        (or ``None``); returns the criterion (R, M), higher is better, and the number of
        unconverged solver problems per run (R,) int32.
      posterior: the criterion needs the Laplace posterior of each run's archive.
      draw: the criterion needs one posterior-draw key per run.
    """

    value: Callable[..., tuple[jax.Array, jax.Array]]
    posterior: bool = False
    draw: bool = False


def _aeus(cfg: Any, ranking, u, posterior, draw_keys):
    """AEUS, Eq. (ct): each run's solver loop alone (``aeus_runs="map"``) or vmapped."""
    def one(args):
        val = criteria.aeus(args[0], args[1], cfg.C, cfg.solver, chunk=cfg.aeus_chunk,
                            method=cfg.aeus_method, dedup=cfg.aeus_dedup, warm=cfg.aeus_warm)
        return val.value, jnp.sum(~val.converged, dtype=jnp.int32)

    # Each run's solver loop alone: vmapped, every step would wait for
    # the slowest of all runs' problems (2-3x slower on cancer).
    if cfg.aeus_runs == "map":
        return jax.lax.map(one, (ranking, u))
    return jax.vmap(one)((ranking, u))


def _utility(cfg: Any, ranking, u, posterior, draw_keys):
    """The greedy utility J_t(u) (the ablation): no solver problems."""
    return jax.vmap(criteria.utility)(ranking, u), jnp.zeros(u.shape[0], jnp.int32)


def _eubo(cfg: Any, ranking, u, posterior, draw_keys):
    """EUBO on each run's Laplace posterior (its log expected improvement)."""
    val = jax.vmap(lambda r, uu, p: bayes.eubo(r, uu, posterior=p))(ranking, u, posterior)
    return val.log_improvement, jnp.zeros(u.shape[0], jnp.int32)


def _thompson(cfg: Any, ranking, u, posterior, draw_keys):
    """Thompson sampling: one posterior draw per run, fixed for the whole search."""
    val = jax.vmap(lambda r, uu, kk, p: bayes.thompson(r, uu, kk, posterior=p))(
        ranking, u, draw_keys, posterior)
    return val, jnp.zeros(u.shape[0], jnp.int32)


CRITERIA: dict[str, Criterion] = {
    "aeus": Criterion(_aeus),
    "eubo": Criterion(_eubo, posterior=True),
    "thompson": Criterion(_thompson, posterior=True, draw=True),
    "utility": Criterion(_utility),
}
"""The self-training criteria by ``APRILConfig.criterion`` name."""


def cmaes_search(fitness: Callable, best: jax.Array, keys: jax.Array, es: ESConfig) -> ESResult:
    """CMA-ES as the self-training optimiser (the ablation), batched over runs.

    Args:
      fitness: ``(thetas (R, M, n), keys (R,)) -> (values (R, M), aux (R, 2) int32)``.
      best: (R, n) each run's best policy, the initial mean.
      keys: (R,) each run's search key.
      es: the ES configuration whose ``budget``, ``sigma0_for`` and ``chains`` apply.

    Returns:
      An :class:`~april_jax.core.es.ESResult` of the best candidate seen per run.
    """
    n_runs, n = best.shape
    ccfg = cmaes.CMAESConfig(n)
    lam = ccfg.popsize
    gens = max(1, es.budget // lam)
    state = jax.vmap(lambda m: cmaes.init(m, es.sigma0_for(best.shape[-1]), ccfg))(best)

    def generation(carry, ks):
        st, top, top_f, aux = carry
        k_ask, k_fit = ks[:, 0], ks[:, 1]
        cand = jax.vmap(lambda s_, k_: cmaes.ask(s_, k_, ccfg))(st, k_ask)
        f, a = fitness(cand, k_fit)
        f = jnp.where(jnp.isnan(f), -jnp.inf, f)
        ranks = jax.vmap(lambda x: cmaes.ranks_from_fitness(-x))(f)
        # One run at a time: a vmapped (batched) eigendecomposition inside
        # shard_map stalled on two host devices.
        st = jax.lax.map(lambda x: cmaes.tell(x[0], x[1], x[2], ccfg), (st, cand, ranks))
        i = jnp.argmax(f, axis=1)
        f_i = jnp.take_along_axis(f, i[:, None], axis=1)[:, 0]
        c_i = jnp.take_along_axis(cand, i[:, None, None], axis=1)[:, 0]
        better = f_i > top_f
        top = jnp.where(better[:, None], c_i, top)
        top_f = jnp.where(better, f_i, top_f)
        return (st, top, top_f, aux + a), None

    ks = jax.vmap(lambda k: jax.random.split(k, (gens, 2)))(keys)  # (R, gens, 2)
    init = (state, best, jnp.full((n_runs,), -jnp.inf, jnp.float32),
            jnp.zeros((n_runs, 2), jnp.int32))
    (st, top, top_f, aux), _ = jax.lax.scan(generation, init, jnp.swapaxes(ks, 0, 1))
    chains = es.chains
    return ESResult(theta=top, fitness=top_f, chain=jnp.zeros((n_runs,), jnp.int32),
                    sigma=jnp.broadcast_to(st.sigma[:, None], (n_runs, chains)),
                    accepted=jnp.zeros((n_runs, chains), jnp.int32), parents=None,
                    parent_fitness=None, aux=aux)

"""Fig. 1 of the paper: the artificial active-ranking study, its protocol.

For each dimension d and each run: a target ``w*`` uniform on the L2 unit
sphere, a fixed pool S of 1000 points uniform on the L1 unit sphere (normalised
Laplace draws; ``pool="simplex"``: Dirichlet(1), the ablation), a first point
``u_0`` of S drawn at random. Each iteration a criterion picks a point of S not
queried yet, the noiseless expert compares it with ``u_best`` using ``w*``, the
constraint joins the archive, and the performance is ``⟨u_best, w*⟩``
(``docs/design.md`` §6, ``docs/fig1.md``).

Criteria: AEUS (Eq. (ct), :func:`april_jax.ranking.criteria.aeus` over the
pool), eEUS (10,000 hit-and-run samples of the version space,
:mod:`april_jax.ranking.version_space`), Random, Max-Coord (largest L∞ norm,
without replacement), and issue 21's EUBO and Thompson
(:mod:`april_jax.ranking.bayes`). Runs are batched with vmap; the iteration is
jitted once per (method, dimension).

``benchmarks/paper/fig1_artificial.py`` runs the study (files, resume, the
figure and tables); ``benchmarks/paper/fig1_botorch.py`` and
``benchmarks/speed/pair_cases.py`` rebuild its runs from the same keys.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_choice, check_int
from april_jax.ranking import archive as A
from april_jax.ranking import bayes, criteria
from april_jax.ranking import version_space as V

__all__ = ["ALL_METHODS", "BAYES_METHODS", "METHODS", "POOLS", "POOL_SIZE", "RunState", "init_state",
           "make_problem", "make_step", "run_method"]

METHODS = ("AEUS", "eEUS", "Random", "Max-Coord")
"""The paper's criteria: the default ``--methods``."""
BAYES_METHODS = ("EUBO", "Thompson")
"""Issue 21's Bayesian criteria (``april_jax.ranking.bayes``), by ``--methods``."""
ALL_METHODS = METHODS + BAYES_METHODS
POOL_SIZE = 1000
"""|S|, the pool's size."""
POOLS = ("l1", "simplex")
"""The pools: the L1 unit sphere (the paper's) or the simplex (the ablation)."""


class RunState(NamedTuple):
    """One run of the study: its ranking, the pool points queried, u_best, its key."""

    ranking: A.Ranking
    queried: jax.Array  # (M,) bool
    best: jax.Array  # () int32, pool index of u_best
    samples: jax.Array  # (N, d) version-space samples (eEUS only; else (1, d))
    key: jax.Array


def make_problem(key: jax.Array, dim: int, pool: str) -> tuple[jax.Array, jax.Array]:
    """A run's target and pool: ``w*`` (d,) uniform on the L2 unit sphere, S
    (:data:`POOL_SIZE`, d) uniform on the L1 unit sphere (``pool="l1"``:
    normalised Laplace draws) or on the simplex (``"simplex"``: Dirichlet(1))."""
    k_w, k_s = jax.random.split(key)
    w = jax.random.normal(k_w, (dim,))
    w = w / jnp.linalg.norm(w)
    if pool == "l1":
        s = jax.random.laplace(k_s, (POOL_SIZE, dim))
        s = s / jnp.sum(jnp.abs(s), axis=1, keepdims=True)
    else:
        s = jax.random.dirichlet(k_s, jnp.ones(dim), (POOL_SIZE,))
    return w, s


def init_state(key: jax.Array, pool: jax.Array, iterations: int, num_samples: int,
               with_samples: bool) -> RunState:
    """A run's start: the first point u_0 drawn from ``pool`` (M, d) and ranked,
    capacity ``iterations + 1``; ``num_samples`` version-space samples from the
    unit ball when ``with_samples`` (eEUS), else a (1, d) placeholder."""
    k0, k_ball, k_run = jax.random.split(key, 3)
    first = jax.random.randint(k0, (), 0, POOL_SIZE)
    dim = pool.shape[1]
    ranking = A.add(A.init_ranking(iterations + 1, dim), pool[first], jnp.bool_(False))
    samples = (V.uniform_ball(k_ball, num_samples, dim) if with_samples
               else jnp.zeros((1, dim), jnp.float32))
    return RunState(ranking, jnp.zeros(POOL_SIZE, bool).at[first].set(True),
                    first.astype(jnp.int32), samples, k_run)


def _pick(scores, queried):
    """The unqueried index of largest score; NaN and ±inf scores rank lowest but above queried ones."""
    low = jnp.finfo(scores.dtype).min
    scores = jnp.where(jnp.isfinite(scores), scores, low)
    return jnp.argmax(jnp.where(queried, -jnp.inf, scores)).astype(jnp.int32)


def make_step(method: str, sampler: V.SamplerConfig | None, warm: str = "path"):
    """One comparison for one run: choose, ask the expert, update.

    Returns ``step(state, w_star, pool) -> (state, value)``: the criterion
    ``method`` picks an unqueried point u of ``pool``, the noiseless expert
    compares it with u_best by ``w_star``, the constraint joins the ranking,
    and ``value`` is the new ⟨u_best, w*⟩. ``sampler`` configures eEUS's
    hit-and-run (unused by the other criteria); ``warm`` AEUS's pair solves.
    """

    def step(state: RunState, w_star, pool):
        key, k_sel, k_vs = jax.random.split(state.key, 3)
        u_best = pool[state.best]
        samples = state.samples
        if method == "AEUS":
            scores = criteria.aeus(state.ranking, pool[:, None, :], method="queue", warm=warm).value
            idx = jnp.argmax(jnp.where(state.queried, -jnp.inf, scores)).astype(jnp.int32)
        elif method == "eEUS":
            vs = V.sample_version_space(k_vs, state.ranking.rows(), state.ranking.mask,
                                        samples, sampler)
            samples = vs.samples
            idx = V.select_eeus(samples, pool, u_best, state.queried)
        elif method == "Random":
            idx = V.select_random(k_sel, state.queried)
        elif method == "EUBO":
            post = bayes.laplace(state.ranking)  # once per iteration, shared by the pool
            scores = bayes.eubo(state.ranking, pool[:, None, :], posterior=post).log_improvement
            idx = _pick(scores, state.queried)
        elif method == "Thompson":
            post = bayes.laplace(state.ranking)
            idx = _pick(bayes.thompson(state.ranking, pool[:, None, :], k_sel, posterior=post),
                        state.queried)
        else:
            idx = V.select_max_coord(pool, state.queried)
        u = pool[idx]
        new_wins = u @ w_star > u_best @ w_star
        ranking = A.add(state.ranking, u, new_wins)
        best = jnp.where(new_wins, idx, state.best).astype(jnp.int32)
        new = RunState(ranking, state.queried.at[idx].set(True), best, samples, key)
        return new, pool[best] @ w_star

    return step


def run_method(method: str, dim: int, keys: jax.Array, *, iterations: int, pool: str = "l1",
               warm: str = "path", progress: Callable[[int], object] | None = None):
    """All runs of one (method, dimension) of the study.

    The runs are split over the host devices (``shard_map``; padded with
    copies of the last run to a multiple of the device count, dropped after);
    each device goes through its runs one at a time or in small vmapped groups.

    Args:
      method: one of :data:`ALL_METHODS`.
      dim: the dimension d.
      keys: (runs,) PRNG keys, one per run (the script's
        ``split(fold_in(key(seed), d), runs)``).
      iterations: comparisons per run (< :data:`POOL_SIZE`).
      pool: ``"l1"`` (the paper's) or ``"simplex"``.
      warm: AEUS pair solves, ``"path"`` (the active-set path) or
        ``"archive"`` (FISTA from the archive's solution).
      progress: called with 1 after each iteration (all runs), or None.

    Returns:
      ``(values, (lo, hi))``: ``values`` (runs, iterations) float32, the
      performance ⟨u_best, w*⟩ after each comparison; ``lo``, ``hi`` (runs,)
      the smallest and largest ⟨u, w*⟩ over each run's pool.

    Raises:
      ValueError: an unknown ``method``, ``pool`` or ``warm``, or a bad count.
    """
    check_choice("method", method, ALL_METHODS, "fig1.run_method")
    check_choice("pool", pool, POOLS, "fig1.run_method")
    check_choice("warm", warm, ("path", "archive"), "fig1.run_method")
    check_int("dim", dim, 2, "fig1.run_method")
    check_int("iterations", iterations, 1, "fig1.run_method")
    if iterations >= POOL_SIZE:
        raise ValueError(f"fig1.run_method: iterations must be < the pool size {POOL_SIZE}, "
                         f"got {iterations}")
    progress = progress or (lambda n: None)
    runs = len(keys)
    devices = jax.devices()
    pad = (-runs) % len(devices)
    keys_padded = jnp.concatenate([keys, jnp.repeat(keys[-1:], pad, axis=0)]) if pad else keys
    problems = jax.vmap(lambda k: make_problem(k, dim, pool))(keys_padded)
    w_star, pools = problems
    sampler = V.SamplerConfig()
    with_samples = method == "eEUS"
    init = jax.jit(jax.vmap(lambda k, p: init_state(
        jax.random.fold_in(k, 1), p, iterations, sampler.num_samples, with_samples)))
    state = init(keys_padded, pools)
    one = make_step(method, sampler, warm)
    if method == "eEUS":
        # Runs in small groups: a (runs x samples x pool) batch falls out of
        # cache; lax.map over groups of 4 was 2x faster than one vmap.
        local = lambda s, w, p: jax.lax.map(lambda x: one(*x), (s, w, p), batch_size=4)  # noqa: E731
    elif method == "AEUS":
        # One run at a time, each through the solver's work queue: 7x faster
        # than vmapped chunks over runs (most pair problems converge at once).
        local = lambda s, w, p: jax.lax.map(lambda x: one(*x), (s, w, p))  # noqa: E731
    elif method in ("EUBO", "Thompson"):
        # One run at a time as well: vmapped, the Laplace fit's batched
        # Cholesky inside shard_map stalled on two host devices (as the batched
        # eigendecomposition of CMA-ES did in the loop).
        local = lambda s, w, p: jax.lax.map(lambda x: one(*x), (s, w, p))  # noqa: E731
    else:
        local = jax.vmap(one)
    if len(devices) > 1:
        mesh = jax.make_mesh((len(devices),), ("runs",), axis_types=(jax.sharding.AxisType.Explicit,))
        spec = jax.sharding.PartitionSpec("runs")
        # check_vma=False: the solvers build loop carries from constants (replicated)
        # that become per-run values; every run is independent, so nothing is lost.
        local = jax.shard_map(local, mesh=mesh, in_specs=(spec, spec, spec), out_specs=(spec, spec),
                              check_vma=False)
        sharding = jax.sharding.NamedSharding(mesh, spec)
        state, w_star, pools = jax.device_put((state, w_star, pools), sharding)
    step = jax.jit(local)
    values = np.zeros((runs + pad, iterations), np.float32)
    for it in range(iterations):
        state, value = step(state, w_star, pools)
        values[:, it] = np.asarray(value)
        progress(1)
    scores = np.asarray(pools) @ np.asarray(w_star)[:, :, None]  # (runs, M, 1)
    span = (scores.min(axis=(1, 2))[:runs], scores.max(axis=(1, 2))[:runs])
    return values[:runs], span

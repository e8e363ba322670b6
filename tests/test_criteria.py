"""AEUS against its definition, its closed form, and the greedy utility."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from april_jax import archive as A
from april_jax import criteria, ranksvm


def _ranking(key, n, dim, capacity=16):
    r = A.init_ranking(capacity, dim)
    for i in range(n):
        k1, k2 = jax.random.split(jax.random.fold_in(key, i))
        u = jax.random.dirichlet(k1, jnp.ones(dim))
        r = A.add(r, u, jax.random.bernoulli(k2))
    return r


def test_empty_archive_closed_form():
    r = A.add(A.init_ranking(4, 8), jnp.full(8, 1 / 8), jnp.bool_(False))
    cands = jax.random.dirichlet(jax.random.key(0), jnp.ones(8), (6, 2))
    got = criteria.aeus(r, cands)
    expect = 2 * jnp.sum((cands - 1 / 8) ** 2, axis=-1)
    assert float(jnp.min(jnp.sum((cands - 1 / 8) ** 2, -1))) >= 1 / 100  # in the closed form's range
    np.testing.assert_allclose(got.per_trajectory, expect, rtol=1e-4)
    np.testing.assert_allclose(got.value, expect.mean(-1), rtol=1e-4)


@pytest.mark.parametrize("n, pad", [(3, 0), (9, 5)])
def test_aeus_equals_two_independent_solves(n, pad):
    r = _ranking(jax.random.key(n), n, 10)
    dim = 10 + pad
    cands = jax.random.dirichlet(jax.random.key(7), jnp.ones(dim), (4, 3))
    got = criteria.aeus(r, cands)
    rows, best = r.rows(dim), r.best_vector(dim)
    mask = jnp.concatenate([r.mask, jnp.array([True])])
    for p in range(4):
        ref = []
        for k in range(3):
            u = cands[p, k]
            sp = ranksvm.solve(jnp.concatenate([rows, (u - best)[None]]), mask, 100.0)
            sm = ranksvm.solve(jnp.concatenate([rows, (best - u)[None]]), mask, 100.0)
            ref.append(float(sp.w @ u / sp.objective + sm.w @ best / sm.objective))
        np.testing.assert_allclose(got.per_trajectory[p], ref, rtol=2e-3, atol=1e-6)
    assert bool(jnp.all(got.converged))


def test_aeus_jit_and_vmap_over_runs():
    rs = [_ranking(jax.random.key(i), 5, 6) for i in range(3)]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *rs)
    cands = jax.random.dirichlet(jax.random.key(9), jnp.ones(6), (3, 2, 1))
    batched = jax.jit(jax.vmap(criteria.aeus))(stacked, cands)
    for i, r in enumerate(rs):
        one = criteria.aeus(r, cands[i])
        np.testing.assert_allclose(batched.value[i], one.value, rtol=1e-4)


def test_utility_is_the_archive_solution():
    r = _ranking(jax.random.key(3), 6, 5)
    sol = ranksvm.solve(r.rows(), r.mask, 100.0)
    cands = jax.random.dirichlet(jax.random.key(4), jnp.ones(5), (7, 2))
    np.testing.assert_allclose(criteria.utility(r, cands), (cands @ sol.w).mean(-1),
                               rtol=1e-3, atol=1e-5)


def test_aeus_active_ranking_beats_random_choice():
    """A tiny Fig. 1: choosing queries by AEUS finds better points than at random."""
    dim, pool_size, runs, comparisons = 6, 200, 16, 8

    def problem(key):
        k_w, k_s, k_0 = jax.random.split(key, 3)
        w = jax.random.normal(k_w, (dim,))
        s = jax.random.laplace(k_s, (pool_size, dim))
        return w / jnp.linalg.norm(w), s / jnp.sum(jnp.abs(s), 1, keepdims=True), \
            jax.random.randint(k_0, (), 0, pool_size)

    def study(key, use_aeus):
        w, pool, first = problem(key)
        r = A.add(A.init_ranking(comparisons + 1, dim), pool[first], jnp.bool_(False))
        queried = jnp.zeros(pool_size, bool).at[first].set(True)
        best = first
        for i in range(comparisons):
            if use_aeus:
                score = criteria.aeus(r, pool[:, None, :]).value
            else:
                score = jax.random.uniform(jax.random.fold_in(key, i), (pool_size,))
            idx = jnp.argmax(jnp.where(queried, -jnp.inf, score))
            wins = pool[idx] @ w > pool[best] @ w
            r = A.add(r, pool[idx], wins)
            best = jnp.where(wins, idx, best)
            queried = queried.at[idx].set(True)
        return (pool[best] @ w) / jnp.max(pool @ w)

    keys = jax.random.split(jax.random.key(0), runs)
    active = jax.jit(jax.vmap(lambda k: study(k, True)))(keys)
    passive = jax.jit(jax.vmap(lambda k: study(k, False)))(keys)
    assert float(active.mean()) > float(passive.mean()) + 0.1
    assert float(active.mean()) > 0.8


def test_queue_method_equals_chunked():
    r = _ranking(jax.random.key(5), 7, 8)
    cands = jax.random.dirichlet(jax.random.key(6), jnp.ones(8), (9, 3))
    a = criteria.aeus(r, cands)
    b = criteria.aeus(r, cands, method="queue")
    np.testing.assert_allclose(a.value, b.value, rtol=2e-3)
    assert bool(jnp.all(b.converged))
    for method in ("queue", "chunked"):  # the active-set path: the same criterion
        c = criteria.aeus(r, cands, method=method, warm="path")
        np.testing.assert_allclose(c.value, a.value, rtol=2e-3)
        assert bool(jnp.all(c.converged))
    with pytest.raises(ValueError, match="warm must be one of"):
        criteria.aeus(r, cands, warm="cold")
    with pytest.raises(ValueError, match="method must be 'chunked' or 'queue'"):
        criteria.aeus(r, cands, method="fast")

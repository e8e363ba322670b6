"""The archive: constraints against the best, duplicates, capacity, no retrace."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from april_jax.core import behaviour as B
from april_jax.ranking import archive as A
from april_jax.ranking import ranksvm


def _vec(*xs):
    return jnp.asarray(xs, jnp.float32)


def test_constraints_follow_the_expert_and_the_best_moves():
    r = A.init_ranking(5, 3)
    r = A.add(r, _vec(1, 0, 0), jnp.bool_(False))  # first: best, no constraint
    assert int(r.count) == 1 and int(r.best) == 0 and int(r.n_constraints) == 0
    r = A.add(r, _vec(0, 1, 0), jnp.bool_(True))  # new wins: 1 > 0
    assert int(r.best) == 1 and (int(r.winner[0]), int(r.loser[0])) == (1, 0)
    r = A.add(r, _vec(0, 0, 1), jnp.bool_(False))  # best wins: 1 > 2
    assert int(r.best) == 1 and (int(r.winner[1]), int(r.loser[1])) == (1, 2)
    np.testing.assert_array_equal(r.rows()[:2], [[-1, 1, 0], [0, 1, -1]])
    np.testing.assert_array_equal(r.mask, [True, True, False, False])
    # The stored solution is the archive's own RankSVM optimum.
    cold = ranksvm.solve(r.rows(), r.mask, 100.0)
    np.testing.assert_allclose(r.objective, cold.objective, rtol=1e-4)
    np.testing.assert_allclose(r.alpha, cold.alpha, atol=1e-3)


def test_duplicate_of_best_adds_no_constraint_and_is_counted():
    r = A.init_ranking(4, 2)
    r = A.add(r, _vec(0.5, 0.5), jnp.bool_(False))
    r = A.add(r, _vec(0.5, 0.5), jnp.bool_(True))
    assert int(r.n_constraints) == 0 and int(r.n_duplicates) == 1 and int(r.best) == 0
    assert int(r.count) == 2


def test_full_ranking_is_a_no_op():
    r = A.init_ranking(2, 2)
    r = A.add(r, _vec(1, 0), jnp.bool_(False))
    r = A.add(r, _vec(0, 1), jnp.bool_(True))
    assert bool(r.full)
    again = A.add(r, _vec(0.3, 0.7), jnp.bool_(True))
    jax.tree.map(np.testing.assert_array_equal, again, r)


def test_rows_pad_archived_vectors_with_zeros():
    r = A.init_ranking(3, 2)
    r = A.add(r, _vec(1, 0), jnp.bool_(False))
    r = A.add(r, _vec(0, 1), jnp.bool_(True))
    np.testing.assert_array_equal(r.rows(4)[0], [-1, 1, 0, 0])
    np.testing.assert_array_equal(r.best_vector(4), [0, 1, 0, 0])


def test_ten_additions_trace_once():
    add = jax.jit(chex.assert_max_traces(A.add, n=1))
    r = A.init_ranking(12, 6)
    key = jax.random.key(0)
    for i in range(10):
        u = jax.random.dirichlet(jax.random.fold_in(key, i), jnp.ones(6))
        r = add(r, u, jnp.bool_(i % 2 == 0))
    assert int(r.count) == 10 and int(r.n_constraints) == 9


def test_vmap_over_runs_equals_loop():
    keys = jax.random.split(jax.random.key(1), 3)

    def run(key):
        r = A.init_ranking(6, 4)
        for i in range(5):
            u = jax.random.dirichlet(jax.random.fold_in(key, i), jnp.ones(4))
            r = A.add(r, u, jax.random.bernoulli(jax.random.fold_in(key, 100 + i)))
        return r

    batched = jax.jit(jax.vmap(run))(keys)
    for i, k in enumerate(keys):
        one = run(k)
        jax.tree.map(lambda b, o: np.testing.assert_allclose(b[i], o, rtol=1e-4, atol=1e-4),
                     batched, one)


def test_demonstrate_commits_clusters_and_keeps_old_vectors():
    arch = A.init_archive(4, 5, cluster_capacity=8, sensorimotor_dim=1)
    valid = jnp.ones(4, bool)
    sm1 = jnp.array([[0.0], [0.1], [0.9], [0.95]])
    b1 = B.behaviour(arch.clusters, sm1, valid, 0.5)
    arch = A.demonstrate(arch, jnp.ones(5), b1, jnp.bool_(False))
    assert int(arch.clusters.count) == 2
    np.testing.assert_allclose(arch.ranking.u[0], [0.5, 0.5, 0, 0, 0, 0, 0, 0])
    sm2 = jnp.array([[-0.9], [-0.9], [0.0], [0.05]])
    b2 = B.behaviour(arch.clusters, sm2, valid, 0.5)
    arch = A.demonstrate(arch, 2 * jnp.ones(5), b2, jnp.bool_(True))
    assert int(arch.clusters.count) == 3
    np.testing.assert_allclose(arch.ranking.u[0], [0.5, 0.5, 0, 0, 0, 0, 0, 0])  # unchanged
    np.testing.assert_allclose(arch.ranking.u[1], [0.5, 0, 0.5, 0, 0, 0, 0, 0])
    assert int(arch.ranking.best) == 1
    np.testing.assert_array_equal(arch.best_theta, 2 * jnp.ones(5))


def test_terminal_cluster_layout():
    # u over K_max = 3 clusters and P = 2 private slots; 6 of T = 8 steps valid.
    u = jnp.array([0.5, 0.0, 1 / 3, 1 / 6, 0.0])
    out = A.with_terminal(u, jnp.int32(6), 8, 3)
    np.testing.assert_allclose(out, [0.375, 0.0, 0.25, 0.25, 0.125, 0.0], rtol=1e-6)
    assert float(out.sum()) == pytest.approx(1.0)
    # A trajectory that lived the whole horizon has no terminal mass.
    np.testing.assert_allclose(A.with_terminal(u, jnp.int32(8), 8, 3)[3], 0.0)

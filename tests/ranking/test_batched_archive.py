"""Archives with a leading run axis (what april_jax.run returns), against a plain loop over runs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny_env import Reach

import april_jax
from april_jax.core.clusters import init_clusters
from april_jax.core.es import ESConfig
from april_jax.methods.loop import APRILConfig
from april_jax.ranking import archive as A

ENV = Reach()
RUNS = 3


@pytest.fixture(scope="module")
def res():
    return april_jax.run(ENV, APRILConfig(es=ESConfig(budget=62)), key=0, runs=RUNS,
                         iterations=5, progress=False)


def _run(tree, r):
    return jax.tree.map(lambda x: x[r], tree)


def _ranking_oracle(u, winner, loser, n_constraints, best):
    """Numpy, one run: the constraint rows, their mask and the best vector."""
    mask = np.arange(len(winner)) < n_constraints
    rows = np.where(mask[:, None], u[winner] - u[loser], 0.0)
    return mask, rows, u[max(best, 0)]


def _random_batched_ranking(key, runs=4, capacity=6, dim=5):
    """``runs`` rankings filled with different numbers of random vectors and answers."""
    def one(k, n_add):
        k_u, k_a = jax.random.split(k)
        us = jax.random.uniform(k_u, (capacity, dim))
        wins = jax.random.bernoulli(k_a, 0.5, (capacity,))
        r = A.init_ranking(capacity, dim)
        for i in range(capacity):
            new = A.add(r, us[i], wins[i])
            r = jax.tree.map(lambda a, b: jnp.where(i < n_add, a, b), new, r)
        return r
    keys = jax.random.split(key, runs)
    return jax.vmap(one)(keys, jnp.arange(runs) + 2)


def test_results_best_theta_and_archive_match_a_loop_over_runs(res):
    theta = np.asarray(res.state.archive.theta)
    best = np.asarray(res.state.archive.ranking.best)
    assert res.best_theta.shape == (RUNS, theta.shape[-1])
    assert len(set(best.tolist())) > 1 or RUNS == 1  # the runs' best differ, or the check is weak
    for r in range(RUNS):
        np.testing.assert_array_equal(res.best_theta[r], theta[r, best[r]])
        one = res.archive(r)
        assert jnp.shape(one.ranking.count) == ()
        for got, want in zip(jax.tree.leaves(one), jax.tree.leaves(_run(res.state.archive, r))):
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
        np.testing.assert_array_equal(np.asarray(one.best_theta), theta[r, best[r]])


def test_archive_best_theta_is_per_run_on_the_batched_state(res):
    arch = res.state.archive
    got = np.asarray(arch.best_theta)
    assert got.shape == (RUNS, arch.theta.shape[-1])
    np.testing.assert_array_equal(got, np.asarray(jax.vmap(lambda a: a.best_theta)(arch)))


def test_ranking_views_on_batched_rankings_match_a_loop():
    ranking = _random_batched_ranking(jax.random.key(3))
    runs = ranking.count.shape[0]
    assert len(set(np.asarray(ranking.n_constraints).tolist())) > 1
    mask, rows, best = ranking.mask, ranking.rows(), ranking.best_vector()
    rows8, best8 = ranking.rows(8), ranking.best_vector(8)
    for r in range(runs):
        u = np.asarray(ranking.u[r])
        m, d, b = _ranking_oracle(u, np.asarray(ranking.winner[r]), np.asarray(ranking.loser[r]),
                                  int(ranking.n_constraints[r]), int(ranking.best[r]))
        np.testing.assert_array_equal(np.asarray(mask[r]), m)
        np.testing.assert_allclose(np.asarray(rows[r]), d, rtol=0, atol=0)
        np.testing.assert_array_equal(np.asarray(best[r]), b)
        np.testing.assert_array_equal(np.asarray(rows8[r]), np.pad(d, ((0, 0), (0, 3))))
        np.testing.assert_array_equal(np.asarray(best8[r]), np.pad(b, (0, 3)))
        one = _run(ranking, r)  # the unbatched views agree too
        np.testing.assert_array_equal(np.asarray(one.mask), m)
        np.testing.assert_array_equal(np.asarray(one.rows()), d)
        np.testing.assert_array_equal(np.asarray(one.best_vector()), b)


def test_batched_views_on_the_results_archive_match_a_loop(res):
    ranking = res.state.archive.ranking
    for r in range(RUNS):
        one = res.archive(r).ranking
        np.testing.assert_array_equal(np.asarray(ranking.mask[r]), np.asarray(one.mask))
        np.testing.assert_array_equal(np.asarray(ranking.rows()[r]), np.asarray(one.rows()))
        np.testing.assert_array_equal(np.asarray(ranking.best_vector()[r]),
                                      np.asarray(one.best_vector()))


def test_updates_reject_a_batched_archive(res):
    arch = res.state.archive
    u = jnp.zeros(arch.ranking.dim)
    with pytest.raises(ValueError, match="add: ranking must be one run's"):
        A.add(arch.ranking, u, jnp.bool_(True))
    with pytest.raises(ValueError, match="demonstrate: ranking must be one run's"):
        A.demonstrate(arch, arch.theta[:, 0], None, jnp.bool_(True))


def test_results_archive_rejects_bad_runs_and_archiveless_states(res):
    for bad in (RUNS, -1, 1.0, True, "0"):
        with pytest.raises(ValueError, match=r"r must be an integer in \[0, 3\)"):
            res.archive(bad)
    other = res._replace(state=init_clusters(4, 2))
    with pytest.raises(ValueError, match="has no archive"):
        _ = other.best_theta
    with pytest.raises(ValueError, match="has no archive"):
        other.archive(0)


def test_rows_rejects_a_smaller_dim():
    ranking = _random_batched_ranking(jax.random.key(0), runs=2)
    with pytest.raises(ValueError, match="Ranking.rows: dim must be >= 5"):
        ranking.rows(3)
    with pytest.raises(ValueError, match="Ranking.best_vector: dim must be >= 5"):
        ranking.best_vector(3)

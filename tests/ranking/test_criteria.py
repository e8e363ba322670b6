"""AEUS against its definition, its closed form, and the greedy utility."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from april_jax.ranking import archive as A
from april_jax.ranking import criteria, ranksvm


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

        def compare(i, carry):  # a loop, not unrolled: one AEUS program, not `comparisons` copies
            r, queried, best = carry
            if use_aeus:
                score = criteria.aeus(r, pool[:, None, :]).value
            else:
                score = jax.random.uniform(jax.random.fold_in(key, i), (pool_size,))
            idx = jnp.argmax(jnp.where(queried, -jnp.inf, score))
            wins = pool[idx] @ w > pool[best] @ w
            return A.add(r, pool[idx], wins), queried.at[idx].set(True), jnp.where(wins, idx, best)

        _, _, best = jax.lax.fori_loop(0, comparisons, compare, (r, queried, first))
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
    with pytest.raises(ValueError, match="method must be one of 'chunked', 'queue'"):
        criteria.aeus(r, cands, method="fast")


# ----- AEUS against cvxpy and Eq. (ct) written out -------------------------

#: Float32 allowance on top of the gap tolerance: F, the gap (a sum of
#: non-negative float32 terms over t ≤ 16 rows) and ⟨w, u⟩ / F are rounded to
#: float32, ~1e-5 relative (about 80 ulps) at these sizes.
_FLOAT32 = 1e-5


_add = jax.jit(A.add)


def _cvxpy_primal(rows, C=100.0):
    """w* and F* of (P) by cvxpy + Clarabel in float64 (the primal form, no dual)."""
    cp = pytest.importorskip("cvxpy")
    w = cp.Variable(rows.shape[1])
    problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(w) + C * cp.sum(cp.pos(1 - rows @ w))))
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    assert problem.status == cp.OPTIMAL, problem.status
    return np.asarray(w.value), float(problem.value)


def _archive_and_its_rows(rng, n, dim):
    """A Ranking from n demonstrations and, kept by hand (docs/design.md §1), its rows and u_best."""
    us = rng.dirichlet(np.ones(dim), n).astype(np.float32)
    wins = rng.random(n) < 0.5
    r = A.init_ranking(n + 1, dim)
    rows, best = [], 0
    for i in range(n):
        r = _add(r, jnp.asarray(us[i]), jnp.bool_(wins[i]))
        if i == 0:
            continue
        a, b = (i, best) if wins[i] else (best, i)
        rows.append(us[a].astype(np.float64) - us[b])
        best = i if wins[i] else best
    assert int(r.n_constraints) == n - 1 and int(r.best) == best
    return r, np.array(rows), us[best].astype(np.float64)


@pytest.mark.parametrize("n, pad, method, warm", [
    (6, 0, "chunked", "archive"), (12, 5, "queue", "path")])
def test_aeus_equals_cvxpy_and_eq_ct_within_the_gap_tolerance(n, pad, method, warm):
    """AEUS on a non-empty archive against an oracle that shares no code with it.

    The oracle solves both pair problems — archive + ``u ≻ u_best`` and archive +
    ``u_best ≻ u`` — with cvxpy in float64 and evaluates Eq. (ct),
    ``⟨w+, u⟩/F(w+) + ⟨w−, u_best⟩/F(w−)``, in NumPy.

    The tolerance is what the solver's stopping test guarantees. It stops at a
    duality gap ``g ≤ τ·F̂`` (τ = ``ranksvm.DEFAULT_TOL``), so
    ``F* ≤ F̂ ≤ F* + g`` and, F being 1-strongly convex, ``‖ŵ − w*‖ ≤ √(2g)``.
    Each of the two terms ``⟨w, x⟩/F`` (x = u for w+, u_best for w−) is then off by at most
    ``‖x‖·√(2τ/F*) + |⟨w*, x⟩|·τ/F*``; their sum bounds each trajectory's error.
    The objectives themselves are checked at the tolerance, ``0 ≤ F̂ − F* ≤ τ·F̂``.
    """
    rng = np.random.default_rng(n)
    dim = 10
    r, rows, u_best = _archive_and_its_rows(rng, n, dim)
    big = dim + pad  # candidates with private dimensions, where archived vectors are 0
    rows, u_best = np.pad(rows, ((0, 0), (0, pad))), np.pad(u_best, (0, pad))
    cands = rng.dirichlet(np.ones(big), (4, 3)).astype(np.float32)
    got = criteria.aeus(r, jnp.asarray(cands), method=method, warm=warm)
    assert bool(jnp.all(got.converged))
    tau = ranksvm.DEFAULT_TOL + _FLOAT32

    pair = jax.vmap(lambda u: ranksvm.solve_pair(r.rows(big), r.mask, r.alpha, u - r.best_vector(big),
                                                 warm=warm))(jnp.asarray(cands.reshape(-1, big)))
    expect, bound = np.zeros(cands.shape[:2]), np.zeros(cands.shape[:2])
    for j, u in enumerate(cands.reshape(-1, big).astype(np.float64)):
        w_plus, f_plus = _cvxpy_primal(np.vstack([rows, u - u_best]))
        w_minus, f_minus = _cvxpy_primal(np.vstack([rows, u_best - u]))
        expect.flat[j] = w_plus @ u / f_plus + w_minus @ u_best / f_minus  # Eq. (ct)
        bound.flat[j] = sum(np.linalg.norm(x) * np.sqrt(2 * tau / f) + abs(w @ x) * tau / f
                            for w, x, f in ((w_plus, u, f_plus), (w_minus, u_best, f_minus)))
        for part, f_star in ((pair.plus, f_plus), (pair.minus, f_minus)):
            f_hat = float(part.objective[j])
            assert -_FLOAT32 * f_star <= f_hat - f_star <= tau * f_hat, (j, f_hat, f_star)
    err = np.abs(np.asarray(got.per_trajectory, np.float64) - expect)
    assert np.all(err <= bound), (err / bound).max()
    np.testing.assert_array_less(err.mean(-1), bound.mean(-1))
    np.testing.assert_allclose(got.value, expect.mean(-1), rtol=0, atol=float(bound.max()))

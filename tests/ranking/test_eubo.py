"""The Bayesian criteria (april_jax.ranking.bayes, issue 21): the Laplace fit against an
independent optimiser, its covariance against a NumPy inverse Hessian, EUBO
against Monte Carlo and its closed form, Thompson draws against the posterior,
and both in the APRIL loop on the tiny env."""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny_env import Reach

import april_jax
from april_jax.core.es import ESConfig
from april_jax.core.evaluate import evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.methods.loop import CRITERIA, APRILConfig, APRILMethod
from april_jax.ranking import archive, bayes, criteria

D, N = 6, 10          # ranking dim and capacity (9 rows, 7 of them used)
PRIVATE = 2           # candidates' private dims


def _ranking(seed=0, n_vectors=8, capacity=N, dim=D):
    """A ranking of random vectors with random (partly contradictory) answers."""
    rng = np.random.default_rng(seed)
    r = archive.init_ranking(capacity, dim)
    for i in range(n_vectors):
        u = jnp.asarray(rng.random(dim), jnp.float32)
        r = archive.add(r, u, bool(i == 0 or rng.random() < 0.5))
    return r


def _rows(r):
    return np.asarray(r.rows(), np.float64)[np.asarray(r.mask)]


def _neg_log_posterior(w, rows, sp, s):
    """Eq. (1) written out: −Σ log σ(⟨w, d⟩/s) + ‖w‖²/(2σ_p²), and its gradient."""
    z = rows @ w / s
    f = np.sum(np.logaddexp(0.0, -z)) + w @ w / (2 * sp * sp)
    g = -rows.T @ (1.0 / (1.0 + np.exp(z))) / s + w / (sp * sp)
    return f, g


def _reference(r, sp, s):
    """MAP by scipy (BFGS), covariance as the NumPy inverse of the Hessian there."""
    opt = pytest.importorskip("scipy.optimize")
    rows = _rows(r)
    res = opt.minimize(_neg_log_posterior, np.zeros(r.dim), args=(rows, sp, s), jac=True,
                       method="BFGS", options={"gtol": 1e-9, "maxiter": 10_000})
    assert np.linalg.norm(res.jac) < 1e-7, res  # BFGS may stop on precision loss at the minimum
    w = res.x
    p = 1.0 / (1.0 + np.exp(-(rows @ w) / s))
    hess = np.eye(r.dim) / sp ** 2 + (rows.T * (p * (1 - p))) @ rows / s ** 2
    return w, np.linalg.inv(hess), res.fun


SETTINGS = [(1.0, 0.3), (1.0, 0.1), (3.0, 0.05)]  # (σ_p, s), up to a sharp posterior


@pytest.mark.parametrize("sp, s", SETTINGS)
def test_laplace_map_matches_scipy(sp, s):
    r = _ranking()
    assert int(r.n_constraints) == 7 and r.rows_capacity == 9  # masked rows present
    post = bayes.laplace(r, sp, s)
    w, _, fun = _reference(r, sp, s)
    np.testing.assert_allclose(post.mean, w, atol=2e-4 * max(1.0, np.abs(w).max()))
    np.testing.assert_allclose(post.objective, fun, rtol=1e-5, atol=1e-5)
    assert bool(post.converged) and float(post.grad_norm) < 1e-3


@pytest.mark.parametrize("sp, s", SETTINGS)
def test_laplace_covariance_is_the_inverse_hessian(sp, s):
    r = _ranking()
    post = bayes.laplace(r, sp, s)
    _, cov, _ = _reference(r, sp, s)
    scale = np.abs(cov).max()
    np.testing.assert_allclose(post.covariance(), cov, atol=2e-4 * scale)
    # Private dims: the prior, independent of the rest.
    big = np.zeros((D + PRIVATE, D + PRIVATE))
    big[:D, :D] = cov
    big[D:, D:] = sp ** 2 * np.eye(PRIVATE)
    np.testing.assert_allclose(post.covariance(D + PRIVATE), big, atol=2e-4 * max(scale, sp ** 2))
    x = np.random.default_rng(1).normal(size=(5, D + PRIVATE))
    np.testing.assert_allclose(post.variance(jnp.asarray(x, jnp.float32)),
                               np.einsum("nd,de,ne->n", x, big, x), rtol=2e-3)


def _candidates(seed=2, shape=(4, 3)):
    rng = np.random.default_rng(seed)
    return jnp.asarray(rng.random(shape + (D + PRIVATE,)), jnp.float32)


@pytest.mark.parametrize("sp, s", SETTINGS[:2])
def test_eubo_matches_monte_carlo(sp, s):
    r = _ranking()
    cand = _candidates()
    val = bayes.eubo(r, cand, sp, s)
    w, cov, _ = _reference(r, sp, s)
    n = 1_000_000
    rng = np.random.default_rng(3)
    full = np.zeros((D + PRIVATE, D + PRIVATE))
    full[:D, :D] = cov
    full[D:, D:] = sp ** 2 * np.eye(PRIVATE)
    draws = np.concatenate([w, np.zeros(PRIVATE)]) + rng.standard_normal((n, D + PRIVATE)) \
        @ np.linalg.cholesky(full).T
    u = np.asarray(cand, np.float64).reshape(-1, D + PRIVATE)
    u_best = np.asarray(r.best_vector(D + PRIVATE), np.float64)
    a, b = draws @ u.T, draws @ u_best
    per_draw = np.maximum(a, b[:, None]).reshape(n, *cand.shape[:2]).mean(axis=-1)  # (n, 4)
    mc = per_draw.mean(axis=0)
    se = per_draw.std(axis=0) / math.sqrt(n)
    assert np.all(np.abs(np.asarray(val.value) - mc) < 4 * se + 1e-4), (val.value, mc, se)
    # The parts: value = ⟨μ, u_best⟩ + improvement; log_improvement its log.
    np.testing.assert_allclose(val.value - val.improvement, u_best[:D] @ w, atol=1e-4)
    np.testing.assert_allclose(val.log_improvement, np.log(val.improvement), rtol=1e-5)
    np.testing.assert_allclose(val.improvement, val.per_trajectory.mean(-1), rtol=1e-6)


@pytest.mark.parametrize("n_vectors", [0, 1])
def test_eubo_on_an_empty_ranking_is_its_closed_form(n_vectors):
    sp = 1.7
    r = _ranking(n_vectors=n_vectors)
    assert int(r.n_constraints) == 0
    cand = _candidates()
    u_best = np.asarray(r.best_vector(D + PRIVATE))  # zeros while empty
    expect = sp * np.linalg.norm(np.asarray(cand) - u_best, axis=-1).mean(-1) / math.sqrt(2 * math.pi)
    val = bayes.eubo(r, cand, prior_scale=sp)
    np.testing.assert_allclose(val.value, expect, rtol=1e-5)
    np.testing.assert_allclose(val.improvement, expect, rtol=1e-5)
    post = bayes.laplace(r, prior_scale=sp)
    np.testing.assert_array_equal(post.mean, np.zeros(D))
    np.testing.assert_allclose(post.covariance(), sp ** 2 * np.eye(D), rtol=1e-6)


def test_eubo_of_the_best_itself_and_log_improvement_far_below():
    r = _ranking()
    u_best = r.best_vector(D + PRIVATE)
    val = bayes.eubo(r, u_best[None, None, :])
    np.testing.assert_allclose(val.improvement, [0.0], atol=1e-7)
    assert float(val.log_improvement[0]) == -np.inf
    # log h(z) = log(φ(z) + z Φ(z)) against float64 scipy, down to where float32 h underflows.
    special = pytest.importorskip("scipy.special")
    z = np.concatenate([np.linspace(-35, 5, 401), [-11.999, -12.001, -13.3, -1.0001, -0.9999]])
    ref = np.log(np.exp(-z * z / 2) / math.sqrt(2 * math.pi) + z * special.ndtr(z))
    got = np.asarray(bayes._log_h(jnp.asarray(z, jnp.float32)))
    np.testing.assert_allclose(got, ref, rtol=2e-5, atol=2e-5)
    # Far tail: h ~ φ(z)/z² (Mills ratio), where even float64 underflows.
    zt = np.array([-100.0, -1000.0])
    np.testing.assert_allclose(bayes._log_h(jnp.asarray(zt, jnp.float32)),
                               -zt ** 2 / 2 - 0.5 * math.log(2 * math.pi) - 2 * np.log(-zt),
                               rtol=1e-6)


def test_jit_equals_no_jit_vmap_equals_loop_and_no_retrace():
    rankings = [_ranking(seed) for seed in range(3)]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *rankings)
    cand = jnp.stack([_candidates(seed) for seed in range(3)])      # (3, 4, 3, D')
    keys = jax.random.split(jax.random.key(0), 3)

    def both(r, c, k):
        return bayes.eubo(r, c).value, bayes.thompson(r, c, k)

    chex.clear_trace_counter()
    f = jax.jit(jax.vmap(chex.assert_max_traces(both, n=1)))
    ev, tv = f(batch, cand, keys)
    for i, r in enumerate(rankings):
        e, t = both(r, cand[i], keys[i])
        np.testing.assert_allclose(ev[i], e, rtol=1e-4, atol=1e-5)  # float32, other fusion
        np.testing.assert_allclose(tv[i], t, rtol=1e-4, atol=1e-5)
    # New values, same shapes: no new trace (assert_max_traces raises otherwise).
    batch2 = jax.tree.map(lambda *x: jnp.stack(x), *[_ranking(seed + 10) for seed in range(3)])
    f(batch2, cand + 0.1, jax.random.split(jax.random.key(1), 3))
    # Swept settings are traced leaves: a vmap over the prior scale compiles once.
    g = jax.jit(jax.vmap(lambda sp: bayes.eubo(rankings[0], cand[0], prior_scale=sp).value))
    np.testing.assert_allclose(g(jnp.array([1.0, 2.0]))[1],
                               bayes.eubo(rankings[0], cand[0], prior_scale=2.0).value, rtol=1e-5)


def test_thompson_draws_follow_the_posterior_and_are_shared_by_candidates():
    r = _ranking()
    post = bayes.laplace(r)
    dim = D + PRIVATE
    n = 200_000
    draws = np.asarray(jax.vmap(lambda k: post.sample(k, dim))(
        jax.random.split(jax.random.key(5), n)), np.float64)
    mean = np.concatenate([np.asarray(post.mean), np.zeros(PRIVATE)])
    cov = np.asarray(post.covariance(dim), np.float64)
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(draws.mean(0) - mean) < 5 * sd / math.sqrt(n))
    emp = np.cov(draws, rowvar=False)
    # se of a sample covariance entry: sqrt((σ_ii σ_jj + σ_ij²) / n)
    se = np.sqrt((np.outer(sd ** 2, sd ** 2) + cov ** 2) / n)
    assert np.all(np.abs(emp - cov) < 5 * se + 1e-6)
    # One draw per call, shared by all candidates: value = mean_K ⟨w̃, u⟩ for one w̃,
    # and each candidate's value is what it gets alone with the same key.
    cand = _candidates()
    key = jax.random.key(9)
    val = bayes.thompson(r, cand, key)
    w = post.sample(key, dim)
    np.testing.assert_allclose(val, np.asarray(cand) @ np.asarray(w) @ np.ones(3) / 3, rtol=1e-5)
    for j in range(cand.shape[0]):
        np.testing.assert_allclose(bayes.thompson(r, cand[j:j + 1], key), val[j:j + 1], rtol=1e-6)
    assert not np.allclose(bayes.thompson(r, cand, jax.random.key(10)), val)


@pytest.mark.parametrize("kw, name", [
    (dict(prior_scale=0.0), "prior_scale"), (dict(prior_scale=float("nan")), "prior_scale"),
    (dict(temperature=-1.0), "temperature"), (dict(temperature=float("inf")), "temperature"),
    (dict(newton_steps=0), "newton_steps"), (dict(newton_steps=2.5), "newton_steps"),
    (dict(newton_steps=True), "newton_steps"),
])
def test_bad_settings_are_refused_before_compiling(kw, name):
    r = _ranking()
    with pytest.raises(ValueError, match=name):
        bayes.laplace(r, **kw)
    with pytest.raises(ValueError, match=name):
        bayes.eubo(r, _candidates(), **kw)
    with pytest.raises(ValueError, match=name):
        bayes.thompson(r, _candidates(), jax.random.key(0), **kw)


def test_criteria_reexports_and_loop_names():
    assert criteria.eubo is bayes.eubo and criteria.thompson is bayes.thompson
    assert CRITERIA == ("aeus", "eubo", "thompson", "utility")
    for bad in ("EUBO", "ts", "thompson_sampling", ""):
        with pytest.raises(ValueError, match="criterion must be one of"):
            APRILConfig(criterion=bad)


# ----- in the APRIL loop on the tiny env ----------------------------------

ENV = Reach()
PARAMS = ENV.default_params()
POLICY = MLPPolicy.for_env(ENV)


def test_thompson_draw_is_fixed_within_a_search():
    method = APRILMethod(ENV, POLICY, 3, APRILConfig(es=ESConfig(budget=62), criterion="thompson"))
    state = jax.jit(method.init, static_argnums=2)(jax.random.key(4), PARAMS, 2)
    thetas = jax.vmap(lambda k: POLICY.init(k, (5,)))(jax.random.split(jax.random.key(1), 2))
    draw = jax.random.split(jax.random.key(7), 2)
    fit = method.fitness(state.archive, PARAMS, draw)
    a, _ = fit(thetas, jax.random.split(jax.random.key(2), 2))
    b, _ = fit(thetas, jax.random.split(jax.random.key(3), 2))  # other generation keys
    np.testing.assert_array_equal(a, b)  # Reach is deterministic: only the draw could differ
    # The draw is a function of its key: one archive, one set of candidates
    # and one draw key give the same values; another draw key other values.
    same = jax.tree.map(lambda x: x[:1].repeat(2, 0), state.archive)
    th = thetas[:1].repeat(2, 0)
    c, _ = method.fitness(same, PARAMS, jnp.stack([draw[0], draw[0]]))(
        th, jax.random.split(jax.random.key(2), 2))
    np.testing.assert_array_equal(c[0], c[1])
    d, _ = method.fitness(same, PARAMS, draw)(th, jax.random.split(jax.random.key(2), 2))
    assert not np.array_equal(d[0], d[1])
    with pytest.raises(ValueError, match="draw_keys"):
        method.fitness(state.archive, PARAMS)


@pytest.mark.parametrize("criterion", ["eubo", "thompson"])
def test_loop_learns_with_the_bayesian_criteria(criterion):
    """Like test_loop_learns_on_a_tiny_env: 10 queries clearly beat random policies."""
    thetas = POLICY.init(jax.random.key(123), (2000,))
    random = float(np.mean(evaluate(ENV, POLICY, thetas, jax.random.key(0), PARAMS, 1).value))
    res = april_jax.run(ENV, APRILConfig(es=ESConfig(budget=62), criterion=criterion), key=0,
                        runs=6, iterations=10, progress=False)
    learned = res.value[:, -1]
    assert learned.mean() < 0.35 * random, (learned, random)
    assert np.median(learned) < 0.15, learned
    assert np.all(np.diff(res.value, axis=1) <= 1e-6)
    assert np.all(np.isfinite(np.asarray(res.state.fitness)) | (np.asarray(res.state.fitness) == -np.inf))

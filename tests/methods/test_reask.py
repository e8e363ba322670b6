"""``promotion="surprise"`` (april_jax/methods/reask.py): re-ask an answer the posterior finds improbable."""

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny_env import Reach

from april_jax.core.es import ESConfig
from april_jax.core.policy import MLPPolicy
from april_jax.methods import reask
from april_jax.methods.experts import EQUAL, NO, SKIP, YES
from april_jax.methods.loop import APRILConfig, APRILMethod
from april_jax.ranking import archive as archive_lib
from april_jax.ranking import bayes, ranksvm

CODES = (YES, NO, EQUAL, SKIP)


def _plain_decide(codes, p_yes, alpha):
    """The rule as written in its docstring, one answer at a time (plain Python)."""
    first = codes[0]
    p_first = p_yes if first == YES else 1.0 - p_yes
    if first not in (YES, NO) or p_first >= alpha:
        return first, 1
    votes = {YES: int(first == YES), NO: int(first == NO)}
    for j, c in enumerate(codes[1:], start=2):
        if c in votes:
            votes[c] += 1
            if votes[c] == 2:
                return c, j
    return SKIP, len(codes)


def test_decide_is_the_rule_written_out():
    decide = jax.jit(reask.decide, static_argnums=2)
    for codes in itertools.product(CODES, repeat=3):
        for p in (0.01, 0.09, 0.5, 0.91, 0.99):
            code, asked = decide(jnp.asarray(codes, jnp.int32), jnp.float32(p), 0.1)
            assert (int(code), int(asked)) == _plain_decide(list(codes), p, 0.1), (codes, p)


def _ranking(seed, d=6, n=9):
    """A ranking of n random vectors with the constraints of a hidden linear utility."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(0.0, 1.0, (n, d)).astype(np.float32)
    u /= u.sum(axis=1, keepdims=True)
    w_true = rng.normal(size=d)
    r = archive_lib.init_ranking(n, d)
    best = None
    for i in range(n):
        wins = best is None or float(u[i] @ w_true) > float(u[best] @ w_true)
        r = archive_lib.add(r, jnp.asarray(u[i]), jnp.asarray(wins), 100.0, ranksvm.SolverConfig())
        best = i if wins else best
    return r, u, rng


@pytest.mark.parametrize("seed", [3, 4])
def test_model_yes_is_the_logistic_of_the_scipy_map_at_the_fitted_temperature(seed):
    """σ(⟨μ, d⟩ / s) with μ the minimiser of Eq. (1) of april_jax/ranking/bayes.py written
    out and minimised by SciPy (float64), s the temperature fit_temperature keeps."""
    from scipy.optimize import minimize

    r, u, rng = _ranking(seed)
    s = float(bayes.fit_temperature(r, bayes_factor=3.0)[1])
    k = int(r.n_constraints)
    rows = np.stack([u[int(r.winner[c])] - u[int(r.loser[c])] for c in range(k)]).astype(np.float64)

    def psi(w):  # −Σ log σ(⟨w, d⟩ / s) + ‖w‖² / 2
        z = rows @ w / s
        return np.sum(np.logaddexp(0.0, -z)) + 0.5 * w @ w

    mu = minimize(psi, np.zeros(u.shape[1]), method="BFGS", options={"gtol": 1e-10}).x
    for _ in range(4):
        d = rng.uniform(0, 1, u.shape[1]) - u[int(r.best)]
        want = 1.0 / (1.0 + np.exp(-(d @ mu) / s))
        got = float(reask.model_yes(r, jnp.asarray(d, jnp.float32), 3.0))
        assert abs(got - want) < 1e-3, (got, want)


def test_a_deterministic_expert_keeps_every_answer_and_pays_for_each_surprise():
    """Under a perfect deterministic expert a re-ask repeats the first answer, so the
    surprise rule archives what the paper's rule archives, query for query, and only the
    answer count differs: one more for each surprising answer, the first query's never."""
    env = Reach()
    params = env.default_params()
    base = APRILConfig(es=ESConfig(budget=22), num_trajectories=2, eval_rollouts=2, best="posterior")
    cfg = dataclasses.replace(base, promotion="surprise", promotion_alpha=0.499)
    paper = APRILMethod(env, MLPPolicy.for_env(env), 6, base)
    surprise = APRILMethod(env, MLPPolicy.for_env(env), 6, cfg)
    a = paper.init(jax.random.key(5), params, 3)
    b = surprise.init(jax.random.key(5), params, 3)
    step_a, step_b = jax.jit(paper.step), jax.jit(surprise.step)
    for _ in range(6):
        a, _ = step_a(a, params)
        b, perf = step_b(b, params)
        np.testing.assert_array_equal(a.archive.ranking.best, b.archive.ranking.best)
        np.testing.assert_array_equal(a.archive.ranking.winner, b.archive.ranking.winner)
        np.testing.assert_array_equal(perf.extras["answers"][:, 0], b.answers)
    answers = np.asarray(b.answers)
    assert np.all(answers >= 6) and np.all(answers <= 6 + 5)
    assert answers.sum() > 18  # with α = 0.499 some answer went against the posterior's lean

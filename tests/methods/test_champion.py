"""The posterior the best's rules score with (april_jax.methods.champion.posterior): a perfect
expert's answers in a low-dimensional behaviour space leave the last winner on top; answers
that conflict are weighed at a higher temperature, and a lone wrong one is outvoted."""

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.methods import champion
from april_jax.ranking import archive, bayes

_POSTERIOR = jax.jit(champion.posterior)


def test_answers_that_agree_keep_the_last_winner_on_top():
    """A perfect expert's chain of answers (a linear utility in 8 dimensions, 20 vectors,
    10 seeds): the posterior mean meets every constraint, so the top stored vector is the
    last winner (mountain car's 128 dimensions are another matter: docs/robustness.md)."""
    for seed in range(10):
        rng = np.random.default_rng(seed)
        utility = rng.normal(size=8)
        r = archive.init_ranking(21, 8)
        best = None
        for i in range(20):
            x = rng.random(8)
            x /= x.sum()
            yes = i == 0 or bool(x @ utility > best @ utility)
            r = archive.add(r, jnp.asarray(x, jnp.float32), jnp.bool_(yes))
            best = x if yes else best
        post = _POSTERIOR(r)
        rows = np.asarray(r.rows(), np.float64)[np.asarray(r.mask)]
        mean = np.asarray(post.mean, np.float64)
        assert np.all(rows @ mean > 0), seed
        util = np.asarray(r.u, np.float64)[: int(r.count)] @ mean
        assert int(np.argmax(util)) == int(r.best), seed


def test_answers_that_conflict_are_weighed_and_one_wrong_answer_is_outvoted():
    """u1 ≻ u0, u1 ≻ u2 (near u0), then a wrong "yes" for u3 = u0 over u1: no w meets all
    three, the fitted temperature is above the sharpest, and u1 stays on top."""
    r = archive.init_ranking(5, 3)
    u = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0.1], [1.0, 0, 0]])
    for x, wins in zip(u, (True, True, False, True)):
        r = archive.add(r, jnp.asarray(x, jnp.float32), jnp.bool_(wins))
    assert int(r.best) == 3
    post = _POSTERIOR(r)
    _, temp, _ = bayes.fit_temperature(r, bayes_factor=champion.BAYES_FACTOR)
    assert float(temp) > bayes.TEMPERATURES[0]
    util = u @ np.asarray(post.mean, np.float64)
    assert int(np.argmax(util)) == 1 and util[1] > util[3]


def test_an_empty_ranking_gives_the_prior():
    post = champion.posterior(archive.init_ranking(4, 3))
    np.testing.assert_array_equal(post.mean, np.zeros(3))


def test_confident_overturns_the_last_winner_only_beyond_its_threshold():
    """The example above: the posterior's top (u1) against the last winner (u3). P(u1 ≻ u3)
    = Φ(m / √v), m and v from the posterior's mean and dense covariance (NumPy): an α
    that makes 1 − α fall just below P overturns, one just above keeps the last winner."""
    import math

    r = archive.init_ranking(5, 3)
    u = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0.1], [1.0, 0, 0]])
    for x, wins in zip(u, (True, True, False, True)):
        r = archive.add(r, jnp.asarray(x, jnp.float32), jnp.bool_(wins))
    post = champion.posterior(r)
    uj = jnp.asarray(np.pad(u, ((0, 1), (0, 0))), jnp.float32)  # row 4 is empty
    mean = np.asarray(post.mean, np.float64)
    cov = np.asarray(post.covariance(), np.float64)
    x = u[1] - u[3]
    p = 0.5 * (1.0 + math.erf((x @ mean) / math.sqrt(2.0 * (x @ cov @ x))))
    assert 0.5 < p < 1.0, p
    assert int(champion.confident_best(r, uj, post, 1.0 - p + 0.02)) == 1
    assert int(champion.confident_best(r, uj, post, 1.0 - p - 0.02)) == 3

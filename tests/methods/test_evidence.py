"""``promotion="evidence"``'s rule against the posterior written out in plain Python."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from april_jax.methods import evidence
from april_jax.methods.experts import EQUAL, NO, SKIP, YES

GRID = [0.005 + 0.01 * i for i in range(50)]  # the documented grid, written out


def _pair_likelihood(answers, eps):
    """Σ_truth Π P(a | truth, ε) (P(answers | ε) over the truth's prior ½); equal and
    skip answers weigh nothing."""
    total = 0.0
    for truth in (YES, NO):
        p = 1.0
        for a in answers:
            if a in (YES, NO):
                p *= (1 - eps) if a == truth else eps
        total += p
    return total


def _reference(codes, past, alpha):
    """The rule as docs/design.md states it, one answer at a time (plain floats)."""
    prior = [math.prod(_pair_likelihood(pair, e) for pair in past) for e in GRID]

    def p_yes(answers):
        y = sum(a == YES for a in answers)
        n = sum(a == NO for a in answers)
        if y == n:  # the two truths are symmetric: exactly ½, not rounded either way
            return 0.5
        num = sum(w * (1 - e) ** y * e ** n for w, e in zip(prior, GRID))
        other = sum(w * e ** y * (1 - e) ** n for w, e in zip(prior, GRID))
        return num / (num + other)

    if codes[0] != YES:
        return codes[0], 1
    asked = 1
    while True:
        p = p_yes(codes[:asked])
        if p >= 1 - alpha:
            return YES, asked
        if p < 0.5:
            return NO, asked
        if asked == len(codes):
            return SKIP, asked
        asked += 1


def _loglik(pairs):
    return np.array([sum(math.log(_pair_likelihood(p, e)) for p in pairs) for e in GRID])


PASTS = {
    "none": [],
    "ten agreements": [(YES, YES)] * 10,
    "three disagreements": [(YES, NO, NO), (YES, NO, YES), (YES, YES, NO)],
}
SEQUENCES = [(NO, YES, YES), (YES, YES, YES), (YES, YES, NO), (YES, NO, NO), (YES, NO, YES),
             (EQUAL, YES, YES), (SKIP, NO, NO), (YES, SKIP, YES), (YES, YES, YES, YES, YES)]


def test_the_grid_is_the_documented_one():
    np.testing.assert_allclose(evidence.FLIP_GRID, GRID, rtol=1e-6)


@pytest.mark.parametrize("past", list(PASTS))
@pytest.mark.parametrize("alpha", [0.1, 0.05])
def test_decide_follows_the_posterior_written_out(past, alpha):
    pairs = PASTS[past]
    for seq in SEQUENCES:
        ref_code, ref_asked = _reference(list(seq), pairs, alpha)
        code, asked, after = evidence.decide(jnp.asarray(seq, jnp.int32),
                                             jnp.asarray(_loglik(pairs), jnp.float32), alpha)
        assert (int(code), int(asked)) == (ref_code, ref_asked), (past, alpha, seq)
        want = _loglik(pairs + [tuple(seq[:ref_asked])])
        # float32 sums of logs: ~1e-6 of the largest |log| (≤ 10 × 5.3 here).
        np.testing.assert_allclose(np.asarray(after), want, rtol=0, atol=1e-4)


def test_closed_forms_of_the_uniform_prior():
    """With no earlier pair the prior is uniform on (0, ½): P(yes | y yes in a row) is
    ∫(1−ε)^y / ∫[(1−ε)^y + ε^y], 3/4, 7/8 and 15/16 for y = 1, 2, 3 (the grid is the
    midpoint rule, close to 1e-4)."""
    for y, closed in ((1, 0.75), (2, 0.875), (3, 0.9375)):
        alpha = 1 - closed
        seq = jnp.asarray([YES] * y, jnp.int32)
        zero = jnp.zeros(50, jnp.float32)
        # Just above the closed form the rule is undecided after y answers; just below, it promotes.
        assert int(evidence.decide(seq, zero, alpha - 2e-3)[0]) == SKIP
        assert int(evidence.decide(seq, zero, alpha + 2e-3)[0]) == YES


def test_a_no_is_taken_at_once_and_teaches_nothing_about_epsilon():
    loglik = jnp.asarray(_loglik(PASTS["three disagreements"]), jnp.float32)
    code, asked, after = evidence.decide(jnp.asarray([NO, YES, YES], jnp.int32), loglik, 0.1)
    assert (int(code), int(asked)) == (NO, 1)
    np.testing.assert_allclose(np.asarray(after), np.asarray(loglik), atol=1e-6)


def test_an_expert_who_never_contradicts_himself_is_soon_believed_at_once():
    loglik = jnp.zeros(50, jnp.float32)
    costs = []
    for _ in range(12):
        code, asked, loglik = evidence.decide(jnp.asarray([YES, YES, YES], jnp.int32), loglik, 0.1)
        assert int(code) == YES
        costs.append(int(asked))
    assert costs[0] == 3 and costs[-1] == 1 and costs == sorted(costs, reverse=True)

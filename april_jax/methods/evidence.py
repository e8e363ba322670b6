"""Promotion on evidence: a "yes" promotes once the answers make it probable.

The paper promotes a new demonstration on one "yes" (docs/design.md §1). A
person, or an emulated expert that flips answers, is wrong a fraction ε of the
time, and a promotion on a wrong "yes" can demote a good champion for good.
``APRILConfig(promotion="evidence")`` asks a "yes" again, on the same pair,
until the posterior probability that the new demonstration is better,

    P(yes | a_1 … a_k) = Σ_ε p(ε | earlier pairs) (1 − ε)^y ε^n
                         / Σ_ε p(ε | earlier pairs) [(1 − ε)^y ε^n + ε^y (1 − ε)^n]

(y "yes" and n "no" among the k answers, each flipped independently with
probability ε, the truth "yes" or "no" equally likely a priori), reaches
``1 − α`` (promote) or falls below 1/2 (reject), or ``max_asks`` answers are
spent (undecided: nothing archived). A "no" is taken at once: a wrong
rejection loses one proposal, a wrong promotion the champion.

ε is never given: its posterior over :data:`FLIP_GRID` (uniform prior) is
updated after every pair by that pair's likelihood ``Σ_truth Π P(a_i | truth,
ε)`` (over the truth's prior ½); a pair asked once carries no information
about ε (the sum is 1 for every ε), a pair answered "yes" then "no" is evidence of ε > 0.
Answers other than "yes" and "no" (equal, skip) among the repeats are counted
and carry no weight. The references: Sheng, Provost & Ipeirotis (KDD 2008) on
repeated labelling; Akrour et al. (ICML 2014, *Programming by Feedback*) on
inferring the user's competence; the design and its measurements are
docs/design.md §1 "Remedies for a noisy world" and docs/robustness.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.methods.experts import NO, SKIP, YES

__all__ = ["FLIP_GRID", "decide"]

FLIP_GRID = np.linspace(0.005, 0.495, 50, dtype=np.float32)
"""The flip rates ε of the posterior (a uniform prior on these 50 points of (0, ½))."""


def decide(codes: jax.Array, flip_loglik: jax.Array, alpha: float):
    """The evidence rule on one run's answers to one pair (jittable, one run).

    Args:
      codes: (A,) int32 answer codes, the first the query's answer and the
        others what the expert answers when asked again (A >= 1).
      flip_loglik: (G,) the log-likelihood of each ε of :data:`FLIP_GRID`
        given the run's earlier pairs (zeros at the start).
      alpha: the rule's α in (0, ½): promote at ``P(yes | answers) ≥ 1 − α``.

    Returns:
      ``(code, asked, flip_loglik)``: the answer the archive takes (``YES``:
      promote; ``NO``; the first answer when it is neither; ``SKIP``:
      undecided after A answers), the answers used (the first ``asked`` of
      ``codes``), and ``flip_loglik`` with this pair's answers added.
    """
    n = codes.shape[-1]
    eps = jnp.asarray(FLIP_GRID)
    right, wrong = jnp.log1p(-eps), jnp.log(eps)

    def pair_loglik(asked):  # (G, 2): log P(the first `asked` answers | ε, truth no / yes)
        on = jnp.arange(n) < asked
        yes = (on & (codes == YES)).sum()
        no = (on & (codes == NO)).sum()
        return jnp.stack([no * right + yes * wrong, yes * right + no * wrong], -1)

    def log_odds(asked):  # log P(yes | answers) / P(no | answers): exactly 0 when y = n
        joint = pair_loglik(asked) + flip_loglik[:, None]
        return jax.nn.logsumexp(joint[:, 1]) - jax.nn.logsumexp(joint[:, 0])

    threshold = float(np.log((1.0 - alpha) / alpha))  # P(yes) ≥ 1 − α
    first = codes[0]
    decided = first != YES
    code, asked = first, jnp.int32(1)
    for j in range(n):
        odds = log_odds(asked)
        promote, reject = odds >= threshold, odds < 0.0
        now = ~decided & (promote | reject)
        code = jnp.where(now, jnp.where(promote, YES, NO), code)
        decided = decided | now
        if j < n - 1:
            asked = asked + (~decided).astype(jnp.int32)
    code = jnp.where(decided, code, SKIP).astype(jnp.int32)
    loglik = flip_loglik + jax.nn.logsumexp(pair_loglik(asked), axis=-1)
    return code, asked, loglik.astype(jnp.float32)

"""Re-asking a surprising answer (``APRILConfig(promotion="surprise")``).

An answer the model finds improbable is either a mistake or news. The rule asks
it again, on the same pair, only then: the first answer stands unless the
model's probability of that answer, before it is added, is below
``promotion_alpha``; a surprising answer is asked again until "yes" or "no" has
two votes (at most ``max_asks`` answers, undecided: nothing archived, like a
skip). A perfect expert pays an answer each time the model was confidently
wrong and keeps its answer; an expert who flips an answer with probability ε
has a surprising mistake outvoted with probability about 1 − 2ε.

The model is the posterior of ``best="posterior"`` (:func:`april_jax.methods.champion.posterior`:
Laplace, at the temperature s the answers make most probable), and the probability
of "the new demonstration is better" is the fitted model's own,

    P(yes) = σ(⟨μ, d⟩ / s),

μ the posterior's mean and d the new demonstration's behaviour vector minus the
best's, in the archive's layout. The posterior *predictive* probability, which
averages the likelihood over the Laplace covariance (MacKay's σ(m / √(s² + πv/8))),
was tried first and never found an answer surprising at α = 0.1 (21 runs × 40
queries of mountain car with 20 % of the answers flipped, docs/robustness.md):
the prior's variance along the coordinates no answer has touched dominates v, so
every prediction stays near ½.

References: Sheng, Provost & Ipeirotis (KDD 2008), repeated labelling; MacKay
(1992), the evidence framework for classification networks (the predictive
approximation tried first); the design and its measurements: docs/design.md §1 "Remedies for a noisy world"
and docs/robustness.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from april_jax.core.behaviour import commit
from april_jax.methods.experts import NO, SKIP, YES
from april_jax.ranking import archive as archive_lib
from april_jax.ranking import bayes

__all__ = ["decide", "model_yes", "p_yes"]


def model_yes(ranking, d: jax.Array, bayes_factor: float) -> jax.Array:
    """() σ(⟨μ, d⟩ / s): the fitted posterior's probability of "yes" for the difference d (one run).

    Args:
      ranking: the run's ranking before the answer.
      d: (D,) the new behaviour vector minus the best's.
      bayes_factor: ``APRILConfig.bayes_factor`` (:func:`april_jax.ranking.bayes.fit_temperature`).
    """
    post, temperature, _ = bayes.fit_temperature(ranking, bayes_factor=bayes_factor)
    return jax.nn.sigmoid((d @ post.mean) / temperature)


def p_yes(arch, behaviour, horizon: int | None, bayes_factor: float) -> jax.Array:
    """() :func:`model_yes` of a new demonstration against the archive's best (one run).

    Args:
      arch: the run's archive before the answer (the best's fresh row first, under
        ``champion="fresh"``).
      behaviour: the new trajectory's :class:`~april_jax.core.behaviour.Behaviour`
        against ``arch.clusters``.
      horizon: the env's horizon when the archive has a terminal cluster, else None.
      bayes_factor: ``APRILConfig.bayes_factor`` (:func:`april_jax.ranking.bayes.fit_temperature`).
    """
    u = commit(arch.clusters, behaviour).u
    ranking = arch.ranking
    if horizon is not None and ranking.dim == arch.clusters.capacity + 1:
        u = archive_lib.with_terminal(u, behaviour.n_valid, horizon, arch.clusters.capacity)
    return model_yes(ranking, u[:ranking.dim] - ranking.u[jnp.maximum(ranking.best, 0)], bayes_factor)


def decide(codes: jax.Array, p_yes: jax.Array, alpha: float):
    """The surprise rule on one run's answers to one pair (jittable, one run).

    Args:
      codes: (A,) int32 answer codes: the query's answer, then what the expert
        answers when asked again (A >= 2).
      p_yes: () the model's probability of "yes" before the answer (:func:`p_yes`).
      alpha: in (0, ½): the first answer is surprising when the model gives it a
        probability below ``alpha``.

    Returns:
      ``(code, asked)``: the answer the archive takes (the first, unless it was a
      surprising "yes" or "no": then the first of "yes" and "no" to get two votes,
      ``SKIP`` if neither does within A answers) and the answers used.
    """
    n = codes.shape[-1]
    first = codes[0]
    p_first = jnp.where(first == YES, p_yes, 1.0 - p_yes)
    surprising = ((first == YES) | (first == NO)) & (p_first < alpha)
    code, asked, decided = first, jnp.int32(1), ~surprising
    yes = (first == YES).astype(jnp.int32)
    no = (first == NO).astype(jnp.int32)
    for j in range(1, n):
        asked = asked + (~decided).astype(jnp.int32)
        yes = yes + (~decided & (codes[j] == YES)).astype(jnp.int32)
        no = no + (~decided & (codes[j] == NO)).astype(jnp.int32)
        now = ~decided & ((yes >= 2) | (no >= 2))
        code = jnp.where(now, jnp.where(yes >= 2, YES, NO), code)
        decided = decided | now
    return jnp.where(decided, code, SKIP).astype(jnp.int32), asked

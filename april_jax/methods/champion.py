"""Which archived demonstration is the best after an answer (``APRILConfig.best``).

The paper's best is the last demonstration the expert preferred (docs/design.md §1),
which the loop's archive already tracks. The other rules re-choose it after every
answer, among the archived policies:

- ``"utility"``: the stored behaviour of highest ⟨w, u⟩ under the RankSVM's w
  (:func:`april_jax.ranking.archive.utility_best`).
- ``"expected"``: the policy whose mean behaviour over fresh rollouts, the same keys
  for every policy (common random numbers), has the highest ⟨w, ū⟩, w the RankSVM's.
- ``"posterior"``: the same with w the mean of a Laplace posterior that weighs every
  answer under the noise level the answers make most probable
  (:func:`april_jax.ranking.bayes.fit_temperature`): a lone answer the others
  contradict is outvoted rather than fitted.
- ``"confident"``: the last winner, unless the posterior of ``"posterior"`` puts
  another policy ahead of it with probability ``≥ 1 − promotion_alpha``,
  ``P(⟨w, ū_j − ū_best⟩ > 0) = Φ(m / √v)`` under the Laplace posterior; then that
  policy (the one of highest posterior mean utility). A "yes" promotes at once, as in
  the paper, and accumulated answers can dethrone a champion a wrong "yes" put there.

The design and its measurements: docs/design.md §1 "Remedies for a noisy world" and
docs/robustness.md (issue 28).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from april_jax.core.rollout import rollout_jit
from april_jax.ranking import archive as archive_lib
from april_jax.ranking import bayes

__all__ = ["BAYES_FACTOR", "choose", "confident_best", "mean_behaviours", "posterior", "with_best"]

BAYES_FACTOR = 3.0
"""The default ``APRILConfig.bayes_factor``: the posterior's temperature is the lowest whose
evidence is within a factor 3 of the highest (:func:`april_jax.ranking.bayes.fit_temperature`):
a noisier model must be supported beyond "barely worth mentioning" (Jeffreys' scale)."""


def mean_behaviours(method, arch, params, key) -> jax.Array:
    """(N, D) each archived policy's mean behaviour vector over fresh rollouts (one run).

    Every archived θ is rolled out ``method.best_rollouts`` times with the same keys
    (common random numbers) and its trajectories placed among the archive's clusters as
    a self-training candidate's are; rows ``≥`` the count are rolled out from θ = 0 too
    (:func:`~april_jax.ranking.archive.scored_best` masks them).

    Args:
      method: the :class:`~april_jax.methods.loop.APRILMethod`.
      arch: one run's archive.
      params: the env's params.
      key: the query's ``score`` stream (:func:`april_jax.core.keys.streams`).
    """
    traj = rollout_jit(method.env, method.policy, arch.theta, key, params, method.best_rollouts,
                       True, None)
    beh = method.behaviour(arch.clusters, traj.sensorimotor, traj.valid, params, batched=True)
    u = beh.u
    if method.config.terminal_cluster:
        u = archive_lib.with_terminal(u, beh.n_valid, method.env.horizon(params),
                                      method.config.cluster_capacity)
    return jnp.mean(u[..., :arch.ranking.dim], axis=-2)


def posterior(ranking, bayes_factor: float = BAYES_FACTOR) -> bayes.Laplace:
    """The Laplace posterior the posterior rules score with (one run): the fit of
    :func:`april_jax.ranking.bayes.fit_temperature` with ``bayes_factor``
    (``APRILConfig.bayes_factor``, default :data:`BAYES_FACTOR`)."""
    return bayes.fit_temperature(ranking, bayes_factor=bayes_factor)[0]


def choose(method, arch, params, key) -> jax.Array | None:
    """() int32 the best row of ``arch`` under ``method.config.best``; None for the paper's
    rule (the archive's own last winner stands).

    Args:
      method, arch, params, key: as :func:`mean_behaviours` (``arch`` after the answer).
    """
    rule = method.config.best
    ranking = arch.ranking
    if rule == "last_winner":
        return None
    if rule == "utility":
        return archive_lib.utility_best(ranking)
    if rule == "expected":
        return archive_lib.scored_best(ranking, method.expected_scores(arch, params, key))
    u = mean_behaviours(method, arch, params, key)
    post = posterior(ranking, method.config.bayes_factor)
    if rule == "posterior":
        return archive_lib.scored_best(ranking, u @ post.mean)
    return confident_best(ranking, u, post, method.config.promotion_alpha)


def confident_best(ranking, u, post: bayes.Laplace, alpha: float) -> jax.Array:
    """() int32 ``best="confident"``'s best (one run): the row of highest posterior mean
    utility if ``P(⟨w, u_top − u_best⟩ > 0) = Φ(m / √v) ≥ 1 − alpha`` under ``post``, else
    the ranking's best (the last winner).

    Args:
      ranking: the run's ranking after the answer.
      u: (N, D) the archived policies' behaviour vectors (:func:`mean_behaviours`).
      post: the Laplace posterior (:func:`posterior`).
      alpha: in (0, ½), ``APRILConfig.promotion_alpha``.
    """
    top = archive_lib.scored_best(ranking, u @ post.mean)
    b = jnp.maximum(ranking.best, 0)
    x = u[jnp.maximum(top, 0)] - u[b]
    sd = jnp.sqrt(post.variance(x))
    ahead = jax.scipy.stats.norm.cdf((x @ post.mean) / jnp.maximum(sd, 1e-12))
    overturn = (top >= 0) & (top != ranking.best) & (ahead >= 1.0 - alpha)
    return jnp.where(overturn, top, ranking.best).astype(jnp.int32)


def with_best(arch, best):
    """``arch`` with its ranking's best row set to ``best`` (unchanged for None)."""
    if best is None:
        return arch
    return dataclasses.replace(arch, ranking=dataclasses.replace(arch.ranking, best=best))

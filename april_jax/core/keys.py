"""Every random stream of an APRIL run, derived from the run's key in one place.

The batched loop (:mod:`april_jax.methods.loop`), the session of a person
(:mod:`april_jax.person.session`) and the replay of its log all derive their
keys here, so that a session is run 0 of the batched run and a log replays bit
for bit (docs/design.md §1). Three derivations, each the only one of its kind:

* :func:`runs` — the runs of a batch: run r's key is ``runs(key, R)[r]``,
  which does not depend on R (JAX's partitionable threefry);
* :func:`start` — iteration 0 of a run, from the run's key: θ0, the first
  demonstration, the evaluations of the run, and the key of query 1;
* :func:`streams` — one query, from the run's key at that query: the
  self-training, the demonstration, the emulated expert, Thompson's
  posterior draw, the rollouts that score the archived policies
  (``best="expected"``), the expert's repeated answers
  (``promotion="evidence"``), and the run's key at the next query.
"""

from __future__ import annotations

from typing import NamedTuple

import jax

from april_jax._checks import check_int

__all__ = ["Start", "Streams", "runs", "start", "streams"]


def runs(key: jax.Array, n: int) -> jax.Array:
    """The keys of ``n`` runs of a batch, (n,): ``split(key, n)``.

    Raises:
      ValueError: ``n`` is not an integer >= 1.
    """
    check_int("n", n, 1, "keys.runs")
    return jax.random.split(key, n)


class Start(NamedTuple):
    """The keys of a run's iteration 0 (:func:`start`).

    Attributes:
      theta: θ0 ~ N(0, I), the first demonstrated policy.
      demo: the rollout of the first demonstration.
      eval: every recorded evaluation of the run's best policy (fixed for the run).
      run: the run's key at query 1 (what :func:`streams` takes).
    """

    theta: jax.Array
    demo: jax.Array
    eval: jax.Array
    run: jax.Array


def start(key: jax.Array) -> Start:
    """The keys of a run's iteration 0 from the run's key: ``split(key, 4)``."""
    theta, demo, eval_, run = jax.random.split(key, 4)
    return Start(theta=theta, demo=demo, eval=eval_, run=run)


class Streams(NamedTuple):
    """The keys of one query (:func:`streams`).

    Attributes:
      next: the run's key at the next query (a skip moves on to it too).
      es: the self-training search (the (1+λ)-ES or CMA-ES).
      demo: the rollout of the demonstration shown to the expert.
      expert: the emulated expert's answer (a noisy expert's coin, a
        Boltzmann teacher's draw).
      draw: Thompson sampling's posterior draw, fixed for the whole search
        (``criterion="thompson"``).
      score: the rollouts of every archived policy whose mean behaviour is
        scored (``APRILConfig.best="expected"``; one key for all the policies
        of a query: common random numbers).
      reask: the emulated expert's answers when a pair is asked again
        (``APRILConfig.promotion="evidence"``; split once per repeated answer).

    The seven are ``split(key, 7)``: no consumer derives its key from another's.
    The first five equal ``split(key, 5)`` (the scheme before the last two
    streams existed), so adding them moved no earlier result.
    With JAX's partitionable threefry ``split(k, n)[i]`` is ``fold_in(k, i)``
    whatever ``n`` is, so keys taken by ``fold_in`` beside a ``split`` of the
    same parent collide (an earlier scheme's expert key was the search's);
    deriving every stream here, from one ``split``, rules that out.
    """

    next: jax.Array
    es: jax.Array
    demo: jax.Array
    expert: jax.Array
    draw: jax.Array
    score: jax.Array
    reask: jax.Array


def streams(key: jax.Array) -> Streams:
    """The keys of one query from the run's key at that query.

    Args:
      key: one run's key (a scalar key; ``vmap`` it over runs).

    Returns:
      :class:`Streams`: ``next, es, demo, expert, draw, score, reask = split(key, 7)``.
    """
    nxt, es, demo, expert, draw, score, reask = jax.random.split(key, 7)
    return Streams(next=nxt, es=es, demo=demo, expert=expert, draw=draw, score=score,
                   reask=reask)

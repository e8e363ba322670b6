"""The work queue: many problems, a fixed number of slots, no waiting.

A vmapped batch runs until its slowest member stops; :func:`work_queue` instead
iterates ``slots`` FISTA problems together and loads the next problem into a
slot as soon as its problem stops, so every problem takes exactly the steps it
would alone (docs/ranksvm.md, "The work queue"). The pair solvers use it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from april_jax.ranking.ranksvm import finish, fista
from april_jax.ranking.ranksvm.config import SolverConfig
from april_jax.ranking.ranksvm.problem import unscale

__all__ = ["work_queue"]


def work_queue(load, n: int, config: SolverConfig, slots: int, refill: int, count=None):
    """Solve ``n`` problems ``slots`` at a time; a stopped problem's slot takes the next.

    A vmapped batch runs until its slowest member stops, so with iteration counts
    that vary by 2× inside a batch half of the work is wasted. Here the batch is a
    set of slots: after every block, stopped problems are written out; once
    ``refill // 2`` slots are empty, up to ``refill`` of them are loaded with the
    next problems. With ``config.finish_rounds``, the problems left unconverged
    then go through the exact finish, ``slots`` at a time.

    Args:
      load: ``load(idx)`` returns the batched
        :class:`~april_jax.ranking.ranksvm.problem.Problem` and ``(len(idx), t)``
        warm starts of problems ``idx`` (an ``int32`` vector).
      n: static number of problems.
      config: static solver settings.
      slots: static number of problems iterated together (at most ``n``).
      refill: static maximum number of slots loaded at once.
      count: dynamic, ``≤ n`` (default ``n``): only problems ``0 … count−1``
        are solved; the outputs of the others stay zero (not converged).

    Returns:
      The batched ``(α, Qα, iterations, converged)`` of all ``n``, each
      problem having taken exactly the steps it would alone.
    """
    width = min(slots, n)
    refill = min(refill, width)
    threshold = max(1, refill // 2)
    block = jax.vmap(lambda p, s: fista.block(p, s, config.check_every, config.restart))
    running = jax.vmap(lambda s: fista.running(s, config))

    def fetch(idx):
        p, alpha0 = load(idx)
        return p, jax.vmap(fista.start)(p, alpha0)

    count = jnp.asarray(n if count is None else count, jnp.int32)
    first = jnp.arange(width, dtype=jnp.int32)
    problems, states = fetch(jnp.minimum(first, n - 1))
    t, dtype = states.b.shape[1], states.b.dtype
    out = (jnp.zeros((n, t), dtype), jnp.zeros((n, t), dtype), jnp.zeros(n, jnp.int32), jnp.zeros(n, bool))
    slot = jnp.where(first < count, first, n)  # the problem in each slot; n = empty

    def load_into(args):
        problems, states, slot, nxt = args
        empty = slot >= n
        pos = jnp.argsort(jnp.logical_not(empty), stable=True)[:refill]  # empty slots first
        new = nxt + jnp.arange(refill, dtype=jnp.int32)
        ok = empty[pos] & (new < count)
        fresh_p, fresh_s = fetch(jnp.minimum(new, n - 1))
        target = jnp.where(ok, pos, width)  # out of range: dropped

        def put(old, value):
            return old.at[target].set(value, mode="drop")

        problems = jax.tree_util.tree_map(put, problems, fresh_p)
        states = jax.tree_util.tree_map(put, states, fresh_s)
        slot = put(slot, new)
        return problems, states, slot, nxt + jnp.sum(ok, dtype=jnp.int32)

    def body(carry):
        problems, states, slot, nxt, out = carry
        # Only running problems advance (a warm start may already be converged).
        advance = running(states)
        states = jax.tree_util.tree_map(
            lambda new, old: jnp.where(advance.reshape((-1,) + (1,) * (new.ndim - 1)), new, old),
            block(problems, states),
            states,
        )
        stop = jnp.logical_not(running(states)) & (slot < n)
        result = jax.vmap(fista.outcome)(problems, states)
        where = jnp.where(stop, slot, n)
        out = tuple(o.at[where].set(r, mode="drop") for o, r in zip(out, result))
        slot = jnp.where(stop, n, slot)
        # Refill once enough slots are empty (every refill costs the same few
        # dozen small gathers and scatters, whatever the number of slots filled).
        refilling = (nxt < count) & (jnp.sum(slot >= n) >= threshold)
        problems, states, slot, nxt = jax.lax.cond(
            refilling, load_into, lambda a: a, (problems, states, slot, nxt)
        )
        return problems, states, slot, nxt, out

    init = (problems, states, slot, jnp.minimum(jnp.int32(width), count), out)
    *_, out = jax.lax.while_loop(lambda c: jnp.any(c[2] < n), body, init)
    if config.finish_rounds:
        out = _finish_queue(load, out, count, width, config.finish_rounds)
    return out


def _finish_queue(load, out, count, width: int, rounds: int):
    """The exact finish (:func:`~april_jax.ranking.ranksvm.finish.finish`) on
    the queue's unconverged problems, ``width`` at a time (a loop that runs
    zero times when every problem converged)."""
    alpha, q_alpha, k, done = out
    n = alpha.shape[0]
    todo = ~done & (jnp.arange(n) < count)
    order = jnp.argsort(~todo, stable=True).astype(jnp.int32)  # the unconverged first
    n_todo = jnp.sum(todo, dtype=jnp.int32)
    finish_batch = jax.vmap(lambda p, b, qb: finish.finish(p, b, qb, jnp.zeros((), bool), rounds))

    def body(c):
        start, alpha, q_alpha, done = c
        pos = start + jnp.arange(width, dtype=jnp.int32)
        idx = order[jnp.minimum(pos, n - 1)]
        p, _ = load(idx)
        b = jnp.where(p.real, alpha[idx] / p.scale, 0.0)
        b, qb, ok = finish_batch(p, b, jax.vmap(jnp.matmul)(p.q, b))
        new_alpha, new_qa = jax.vmap(unscale)(p, b, qb)
        target = jnp.where(pos < n_todo, idx, n)  # out of range: dropped
        return (start + width, alpha.at[target].set(new_alpha, mode="drop"),
                q_alpha.at[target].set(new_qa, mode="drop"), done.at[target].set(ok, mode="drop"))

    _, alpha, q_alpha, done = jax.lax.while_loop(
        lambda c: c[0] < n_todo, body, (jnp.zeros((), jnp.int32), alpha, q_alpha, done))
    return alpha, q_alpha, k, done

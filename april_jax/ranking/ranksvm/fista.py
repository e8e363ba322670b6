"""FISTA on the scaled dual: accelerated projected gradient with restarts.

The iteration on a :class:`~april_jax.ranking.ranksvm.problem.Problem`
``min ½βᵀQ̃β − sᵀβ`` over the box ``0 ≤ β ≤ upper`` (docs/design.md §3: step
``1/L``, ``L ≥ λ_max``, the projection a clip), O'Donoghue–Candès restarts
and the relative duality-gap test (docs/ranksvm.md, "FISTA"). The loop itself
is the caller's: :func:`start` makes the state, :func:`block` takes
``check_every`` steps, :func:`running` says whether to go on and
:func:`outcome` reads the best iterate off the state, so the same steps run in
one problem's ``while_loop`` (``single.iterate``) and in the work queue
(``queue.work_queue``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from april_jax.ranking.ranksvm.config import SolverConfig
from april_jax.ranking.ranksvm.problem import Problem, measure, unscale

__all__ = ["State", "block", "outcome", "running", "start"]

Array = jax.Array


class State(NamedTuple):
    """FISTA's state on one problem, and the best iterate so far."""

    k: Array  # int32, steps taken
    b: Array  # β_k
    qb: Array  # Q̃β_k
    b_prev: Array  # β_{k−1}
    qb_prev: Array
    theta: Array  # FISTA's θ_k
    best_b: Array  # the iterate with the smallest relative gap so far
    best_qb: Array
    best_ratio: Array
    ref_ratio: Array  # the relative gap at its last halving
    since: Array  # steps since that halving
    done: Array  # the gap test passed at the last check
    best_done: Array  # ... and at the best iterate


def start(p: Problem, alpha0) -> State:
    """The state at the warm start ``alpha0`` (``(t,)``, clipped into the box)."""
    b = jnp.clip(jnp.where(p.real, alpha0 / p.scale, 0.0), 0.0, p.upper)
    qb = p.q @ b
    ratio, done = measure(p, b, qb)
    zero = jnp.zeros((), jnp.int32)
    return State(zero, b, qb, b, qb, jnp.ones((), b.dtype), b, qb, ratio, ratio, zero, done, done)


def block(p: Problem, s: State, check_every: int, restart: str) -> State:
    """``check_every`` FISTA steps (unrolled), then the restart and gap tests.

    One matrix-vector product per step: the extrapolated point's gradient uses
    ``Q̃y = Q̃β_k + m (Q̃β_k − Q̃β_{k−1})`` (``m`` the momentum), so only ``Q̃β_{k+1}``
    is computed. The restart test (a reduction, costly next to a step at these
    sizes) and the gap test run on the last step of the block.

    Args:
      p: the problem.
      s: the state before the block.
      check_every: static number of steps.
      restart: static, one of ``RESTARTS``.

    Returns:
      The state after the block.
    """
    b, qb, b_prev, qb_prev, theta = s.b, s.qb, s.b_prev, s.qb_prev, s.theta
    for j in range(check_every):
        theta_next = 0.5 * (1.0 + jnp.sqrt(1.0 + 4.0 * theta * theta))
        momentum = (theta - 1.0) / theta_next
        y = b + momentum * (b - b_prev)
        qy = qb + momentum * (qb - qb_prev)
        b_next = jnp.clip(y - p.step * (qy - p.scale), 0.0, p.upper)
        qb_next = p.q @ b_next
        if j == check_every - 1 and restart != "none":
            if restart == "gradient":
                # O'Donoghue & Candès: restart when the step opposes the momentum.
                reset = jnp.vdot(y - b_next, b_next - b) > 0.0
            else:
                f_next = 0.5 * jnp.vdot(b_next, qb_next) - jnp.vdot(p.scale, b_next)
                f_now = 0.5 * jnp.vdot(b, qb) - jnp.vdot(p.scale, b)
                reset = f_next > f_now
            theta_next = jnp.where(reset, jnp.ones_like(theta_next), theta_next)
        b, qb, b_prev, qb_prev, theta = b_next, qb_next, b, qb, theta_next
    ratio, done = measure(p, b, qb)
    better = ratio < s.best_ratio
    halved = ratio <= 0.5 * s.ref_ratio
    return State(
        k=s.k + check_every,
        b=b,
        qb=qb,
        b_prev=b_prev,
        qb_prev=qb_prev,
        theta=theta,
        best_b=jnp.where(better, b, s.best_b),
        best_qb=jnp.where(better, qb, s.best_qb),
        best_ratio=jnp.where(better, ratio, s.best_ratio),
        ref_ratio=jnp.where(halved, ratio, s.ref_ratio),
        since=jnp.where(halved, 0, s.since + check_every),
        done=done,
        best_done=jnp.where(better, done, s.best_done),
    )


def running(s: State, config: SolverConfig):
    """Whether FISTA goes on: under ``max_iter``, the gap test not passed, and
    the relative gap halved within the last ``patience`` steps."""
    return (s.k < config.max_iter) & jnp.logical_not(s.done) & (s.since < config.patience)


def outcome(p: Problem, s: State):
    """``(α, Qα, iterations, converged)`` of the best iterate."""
    alpha, q_alpha = unscale(p, s.best_b, s.best_qb)
    return alpha, q_alpha, s.k, s.best_done

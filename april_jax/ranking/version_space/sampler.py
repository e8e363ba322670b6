"""Warm starts and the sampler of the artificial study.

The study adds one constraint per iteration, so the previous iteration's
samples (uniform on the old ``V``) that satisfy *all* current constraints
strictly are uniform on the new ``V``; ``C`` chain starts are drawn among them
by systematic resampling (distinct points when there are at least ``C``,
balanced repeats otherwise). If none does, the new ``V`` holds less than about
1/N of the old one (rare for a noiseless expert: the true ``w*`` lies in a part
holding a fraction ``p`` of ``V`` with probability ``p``, so with i.i.d. samples
this happens with probability at most about ``2/(e N)`` per query), and a
guaranteed fallback is used: the max-margin direction ``ŵ`` of the cone
(:func:`~april_jax.ranking.version_space.max_margin.max_margin_direction`) gives
the centre ``c = ½ ŵ``, and each start is a previous sample ``x`` moved toward
``c`` past the point where the segment enters ``V``:

    λ* = max( max_{i: a_i < 0} −a_i / (⟨c, d_i⟩ − a_i),  (‖x‖ − 1)₊ / (‖x‖ − ½) ),
    start = (1 − λ) x + λ c,   λ = (1 + λ*)/2 ∈ [½, 1),

with ``a_i = ⟨d_i, x⟩``. The start is strictly inside ``V``: each halfspace
constraint is affine along the segment, positive at ``c`` and non-negative from
``λ*`` on, so positive beyond it, and ``‖start‖ ≤ (1 − λ)‖x‖ + λ/2 < 1``. The
starts stay as diverse as the previous samples, but they are not yet
``Uniform(V)``: only the steps of that call spread them (``used_fallback`` says
when). When no strictly feasible point is found (contradictory constraints:
``V`` is empty or flat, or thinner than ``fallback_iters`` resolves), ``empty``
is set; nothing raises.

:func:`sample_version_space` is one iteration of the study: the warm starts,
then :func:`~april_jax.ranking.version_space.hit_and_run.hit_and_run` steps.

References:
  Akrour, Schoenauer & Sebag (2012), section "Validation of the approximate
  expected utility of selection" (Fig. 1); ``docs/design.md`` §6.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from april_jax._checks import check_int, float_dtype
from april_jax.ranking.version_space.geometry import active_rows, check_constraints, check_matrix
from april_jax.ranking.version_space.hit_and_run import check_directions, run_chains
from april_jax.ranking.version_space.max_margin import max_margin_of_rows

__all__ = [
    "FALLBACK_RADIUS",
    "Restart",
    "SamplerConfig",
    "VersionSpaceSample",
    "restart_points",
    "sample_version_space",
]

Array = jax.Array

#: Radius of the fallback centre ``c = FALLBACK_RADIUS · ŵ`` (strictly inside the
#: ball, so contracted starts are too).
FALLBACK_RADIUS = 0.5


class Restart(NamedTuple):
    """Chain starts for a new version space (:func:`restart_points`).

    Attributes:
      points: ``(C, d)`` starts, strictly inside ``V`` unless ``empty``.
      num_feasible: ``()`` int32, previous samples strictly inside the new ``V``.
      used_fallback: ``()`` bool, none was, so the starts were contracted toward
        the max-margin centre.
      empty: ``()`` bool, the fallback found no strictly feasible point either:
        ``V`` is empty or flat (contradictory constraints), or thinner than the
        fallback resolves; the starts (and any samples) are then meaningless.
    """

    points: Array
    num_feasible: Array
    used_fallback: Array
    empty: Array


class VersionSpaceSample(NamedTuple):
    """N samples of ``Uniform(V)`` (:func:`sample_version_space`).

    Attributes:
      samples: ``(N, d)``, ``N = num_chains · samples_per_chain``.
      num_feasible, used_fallback, empty: from the :class:`Restart`.
      num_degenerate, num_infeasible: from the
        :class:`~april_jax.ranking.version_space.hit_and_run.HitAndRunResult`.
    """

    samples: Array
    num_feasible: Array
    used_fallback: Array
    empty: Array
    num_degenerate: Array
    num_infeasible: Array


@dataclasses.dataclass(frozen=True)
class SamplerConfig:
    """Static settings of :func:`sample_version_space` (hashable; they fix shapes
    and loop lengths).

    Each call runs ``num_chains`` chains from warm starts for ``burn_in`` steps,
    then records every ``thin``-th state ``samples_per_chain`` times:
    ``burn_in + thin · samples_per_chain`` steps, ``N = num_chains ·
    samples_per_chain`` samples.

    The defaults (N = C = 10,000 chains of one record each, 11 steps per call:
    1.1·10⁵ chain-steps) rely on the warm starts being ``Uniform(V)`` already
    (the previous samples that satisfy the new constraint): the steps only have
    to separate repeated starts and decorrelate the population, and one chain
    per sample keeps every lineage apart. Hit-and-run needs of the order of
    ``d`` steps to forget a linear functional, so fewer, longer chains (many
    correlated records each) are the weaker use of the budget. The measurements
    behind this choice are in ``docs/fig1.md`` ("Implementation");
    ``tests/ranking/test_version_space.py`` checks the default against exact rejection
    samples (within 2×).

    Attributes:
      num_chains: C, parallel chains.
      samples_per_chain: K, recorded states per chain.
      burn_in: steps before the first record.
      thin: steps between records (and before the first one).
      directions: one of
        :data:`~april_jax.ranking.version_space.hit_and_run.DIRECTIONS`.
      fallback_iters: iterations of the max-margin solver in the fallback.
    """

    num_chains: int = 10_000
    samples_per_chain: int = 1
    burn_in: int = 10
    thin: int = 1
    directions: str = "shared"
    fallback_iters: int = 200

    def __post_init__(self):
        where = "SamplerConfig"
        check_int("num_chains", self.num_chains, 1, where)
        check_int("samples_per_chain", self.samples_per_chain, 1, where)
        check_int("burn_in", self.burn_in, 0, where)
        check_int("thin", self.thin, 1, where)
        check_int("fallback_iters", self.fallback_iters, 1, where)
        check_directions(self.directions, where)

    @property
    def num_samples(self) -> int:
        """N = num_chains · samples_per_chain."""
        return self.num_chains * self.samples_per_chain

    @property
    def num_steps(self) -> int:
        """Hit-and-run steps per chain and call."""
        return self.burn_in + self.thin * self.samples_per_chain


def _run_if(pred: Array, fn, default):
    """``fn()`` if ``pred`` else ``default``, as a while loop of at most one trip.

    Under ``vmap`` a ``lax.cond`` on a batched predicate becomes a select that
    runs both branches for every member; a batched while loop runs its body only
    while some member's predicate holds, so the fallback costs nothing in a
    batch where no run needs it.
    """
    return lax.while_loop(lambda s: s[0], lambda s: (jnp.zeros_like(s[0]), fn()), (pred, default))[1]


def _systematic(key: Array, num: int, size: Array) -> Array:
    """``num`` systematic-resampling positions in ``[0, size)`` (``size`` traced)."""
    offset = jax.random.uniform(key, ())
    pos = jnp.floor((jnp.arange(num) + offset) * size.astype(jnp.float32) / num).astype(jnp.int32)
    return jnp.clip(pos, 0, jnp.maximum(size - 1, 0))


def _restart(key, previous, rows, active, num_chains, fallback_iters) -> Restart:
    previous = jnp.asarray(previous, rows.dtype)
    num_prev = previous.shape[0]
    a = previous @ rows.T  # (P, t_max)
    act = active[None, :]
    strict = (jnp.sum(previous * previous, axis=1) < 1.0) & jnp.all(jnp.where(act, a > 0, True), axis=1)
    num_feasible = jnp.sum(strict, dtype=jnp.int32)
    used_fallback = num_feasible == 0
    # Systematic picks among the strictly feasible samples, or, for the
    # fallback, among all of them.
    (order,) = jnp.nonzero(strict, size=num_prev, fill_value=0)
    order = jnp.where(used_fallback, jnp.arange(num_prev), order)
    size = jnp.where(used_fallback, jnp.int32(num_prev), num_feasible)
    index = order[_systematic(key, num_chains, size)]
    x = previous[index]  # (C, d)

    def fallback():
        # Contract x toward c = ½ ŵ past the point where the segment enters V.
        mm = max_margin_of_rows(rows, active, fallback_iters)
        centre = FALLBACK_RADIUS * mm.point
        a_x = a[index]  # (C, t_max)
        gap = (rows @ centre)[None, :] - a_x  # ⟨c, d_i⟩ − a_i, > 0 when c is strictly feasible
        lam_half = jnp.where(act & (a_x < 0) & (gap > 0), -a_x / jnp.where(gap > 0, gap, 1.0), 0.0)
        norm_x = jnp.linalg.norm(x, axis=1)
        lam_ball = jnp.where(norm_x > 1.0, (norm_x - 1.0) / (norm_x - FALLBACK_RADIUS), 0.0)
        lam_star = jnp.maximum(jnp.max(lam_half, axis=1), lam_ball)
        return centre, mm.feasible, (1.0 + lam_star) / 2.0

    nothing = (jnp.zeros(rows.shape[1], rows.dtype), jnp.ones((), bool), jnp.zeros(num_chains, rows.dtype))
    centre, found, lam = _run_if(used_fallback, fallback, nothing)
    points = x + lam[:, None] * (centre[None, :] - x)  # lam = 0 (x itself) unless used_fallback
    return Restart(points, num_feasible, used_fallback, used_fallback & ~found)


@functools.partial(jax.jit, static_argnames=("num_chains", "fallback_iters"))
def _restart_points(key, previous, diffs, mask, *, num_chains, fallback_iters):
    rows, active = active_rows(diffs, mask, float_dtype(previous))
    return _restart(key, previous, rows, active, num_chains, fallback_iters)


def restart_points(
    key: Array,
    previous: Array,
    diffs: Array,
    mask: Array,
    num_chains: int,
    *,
    fallback_iters: int = 200,
) -> Restart:
    """Strictly feasible chain starts for ``V`` from the previous samples.

    The previous samples that satisfy every active constraint strictly (and
    ``‖w‖ < 1``) are ``Uniform(V)`` if the previous ones were uniform on a
    superset; ``num_chains`` of them are drawn by systematic resampling. If none
    qualifies, previous samples are contracted toward the max-margin centre
    (see the module docstring), which is strictly inside ``V`` whenever
    :func:`~april_jax.ranking.version_space.max_margin.max_margin_direction`
    finds a strictly feasible direction; otherwise ``empty`` is set.

    Args:
      key: a PRNG key.
      previous: ``(P, d)`` samples of the previous version space (first
        iteration: :func:`~april_jax.ranking.version_space.geometry.uniform_ball`).
      diffs: ``(t_max, d)`` constraint rows, the new one included.
      mask: ``(t_max,)`` bool, the real rows.
      num_chains: C (static, >= 1).
      fallback_iters: iterations of the max-margin solver (static, >= 1).

    Returns:
      A :class:`Restart` with ``points`` ``(C, d)``.

    Raises:
      ValueError: a wrong shape, a non-boolean mask or a bad static setting.
    """
    where = "restart_points"
    _, d = check_constraints(diffs, mask, where)
    check_matrix("previous", previous, where, cols=d)
    check_int("num_chains", num_chains, 1, where)
    check_int("fallback_iters", fallback_iters, 1, where)
    return _restart_points(key, previous, diffs, mask, num_chains=num_chains, fallback_iters=fallback_iters)


@functools.partial(jax.jit, static_argnames=("config",))
def _sample_version_space(key, diffs, mask, previous, *, config):
    rows, active = active_rows(diffs, mask, float_dtype(previous))
    k_start, k_run = jax.random.split(key)
    rs = _restart(k_start, previous, rows, active, config.num_chains, config.fallback_iters)
    hr = run_chains(
        k_run, rows, active, rs.points, config.samples_per_chain, config.thin, config.burn_in,
        config.directions == "shared",
    )
    samples = hr.samples.reshape(config.num_samples, rows.shape[1])
    return VersionSpaceSample(samples, rs.num_feasible, rs.used_fallback, rs.empty,
                              hr.num_degenerate, hr.num_infeasible)


def sample_version_space(
    key: Array,
    diffs: Array,
    mask: Array,
    previous: Array,
    config: SamplerConfig = SamplerConfig(),
) -> VersionSpaceSample:
    """N samples of ``Uniform(V)``: warm restarts, then hit-and-run.

    One iteration of the study: ``restart_points`` from the previous samples,
    ``burn_in`` steps, then ``samples_per_chain`` records ``thin`` steps apart.
    Feed ``samples`` back as ``previous`` once the next constraint is added.

    Args:
      key: a PRNG key.
      diffs: ``(t_max, d)`` constraint rows.
      mask: ``(t_max,)`` bool, the real rows.
      previous: ``(P, d)`` the previous iteration's samples (first iteration:
        :func:`~april_jax.ranking.version_space.geometry.uniform_ball`).
      config: a :class:`SamplerConfig` (static).

    Returns:
      A :class:`VersionSpaceSample`; ``samples`` is ``(config.num_samples, d)``.

    Raises:
      ValueError: a wrong shape, a non-boolean mask, or ``config`` not a
        :class:`SamplerConfig`.
    """
    where = "sample_version_space"
    _, d = check_constraints(diffs, mask, where)
    check_matrix("previous", previous, where, cols=d)
    if not isinstance(config, SamplerConfig):
        raise ValueError(f"{where}: config must be a SamplerConfig, got {type(config).__name__}")
    return _sample_version_space(key, diffs, mask, previous, config=config)

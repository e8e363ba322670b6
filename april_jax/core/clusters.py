"""The archive's sensorimotor clusters: ε-means, the leader algorithm (``docs/design.md`` §2).

A trajectory is summarised by the fraction of its time steps spent in each
sensorimotor cluster (:mod:`april_jax.core.behaviour`). The clusters come from
the *leader algorithm* (ε-means): the steps of a trajectory are visited in time
order, and step t, with sensorimotor vector x_t, is compared with every
representative (centre) that exists when it is seen,

    j*  = argmin_j ‖x_t − c_j‖          (ties: the lowest index)
    x_t joins c_{j*}                      if ‖x_t − c_{j*}‖ < ε,
    x_t becomes a new centre (joins it)   otherwise.

Centres never move. Distances are Euclidean, compared as squared distances
(‖x − c‖² < ε², in float32, the same formula in every code path, so the
fast and the sequential passes agree bit for bit).

Shared and private centres. The archive owns a fixed-capacity buffer of shared
centres, :class:`Clusters`. A *candidate* trajectory met during self-training
is assigned against those centres, and the centres it creates go into its own
private buffer (capacity ``private_capacity``, static): they extend the
behaviour space with new dimensions that archived vectors are 0 on, which is
what lets ``w+`` reward novelty. Only the *demonstrated* trajectory's private
centres become shared (:func:`april_jax.core.behaviour.commit`).

Speed (``docs/design.md`` §2). A straight ``lax.scan`` over the T steps
(``method="scan"``, the reference) is T tiny sequential steps. The default
``method="fast"`` gives the identical result with three parallel passes:

1. every step's nearest archive centre, for all T steps at once (a running
   minimum over the centres in use: the T × count distances, no sequential
   dependence). A step within ε of an archive centre can never create a
   centre; only the *far* steps (distance ≥ ε to every archive centre) can;
2. a loop over *creations*, not over time: the next private centre is the
   earliest far step not within ε of any private centre created so far (all
   of which were created before it, so all of them existed when it was
   seen). Each iteration is one vectorised O(T·S) pass; the loop runs
   n_private + 1 times, typically a handful, instead of T;
3. every step's nearest private centre among those created at a step
   s_i ≤ t — a step near an archive centre may still be nearer to a private
   centre created *earlier*, but never joins one created later. The final
   assignment is the argmin over the archive centres and those private
   centres (ties: lowest index, archive before private).

``benchmarks/speed/throughput_behaviour.py`` measures the two on the paper's shapes.

Overflow (fixed shapes, never silent). When a valid step is at distance ≥ ε
from every existing centre but the private buffer is full, it creates no
centre: it joins its nearest existing centre (even though that is ≥ ε away)
and is counted in ``n_overflow``.

References:
  Akrour, Schoenauer & Sebag (2012), the behavioural representation;
  ``docs/design.md`` §2; Hartigan (1975), *Clustering Algorithms*, the leader
  algorithm.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from april_jax._checks import check_int, pytree_dataclass

__all__ = [
    "DEFAULT_CAPACITY",
    "DEFAULT_EPS",
    "DEFAULT_PRIVATE_CAPACITY",
    "METHODS",
    "UNASSIGNED",
    "Clusters",
    "LeaderPass",
    "check_clusters",
    "default_private_capacity",
    "init_clusters",
    "leader_pass",
]

DEFAULT_EPS: float = 0.5
"""ε of the leader algorithm [default, ``docs/design.md`` §2]."""

DEFAULT_CAPACITY: int = 128
"""K_max, the archive's shared cluster capacity [default, ``docs/design.md`` §2]."""

DEFAULT_PRIVATE_CAPACITY: int = 64
"""Private slots per candidate trajectory (the horizon, if shorter)."""

METHODS: tuple[str, ...] = ("fast", "scan")
"""The two implementations of the leader pass; they give identical results."""

UNASSIGNED: int = -1
"""Assignment index of an invalid step (and of a committed step whose centre was dropped)."""


@pytree_dataclass
class Clusters:
    """The archive's shared ε-means centres: a fixed-capacity buffer.

    Attributes:
      centres: (K_max, S) float32. Rows ``0 … count−1`` are the centres in
        order of creation; the rest are zero and unused. K_max (the capacity)
        and S (the sensorimotor dimension) are static, read from the shape.
      count: () int32, number of centres in use, ``0 ≤ count ≤ K_max``.
      n_dropped: () int32, would-be shared centres lost to capacity since
        :func:`init_clusters`: private centres of committed trajectories that
        did not fit in the buffer, plus committed steps that overflowed their
        trajectory's private buffer (each would have founded a centre had there
        been room, so this bounds the loss from above). 0 in a healthy run.
    """

    centres: jax.Array
    count: jax.Array
    n_dropped: jax.Array

    @property
    def capacity(self) -> int:
        """K_max, the static number of slots."""
        return self.centres.shape[-2]

    @property
    def dim(self) -> int:
        """S, the sensorimotor dimension."""
        return self.centres.shape[-1]

    @property
    def mask(self) -> jax.Array:
        """(…, K_max) bool, slot j holds a centre (``j < count``)."""
        count = jnp.asarray(self.count)
        slots = jnp.arange(self.capacity).reshape((1,) * count.ndim + (self.capacity,))
        return slots < count[..., None]

    @property
    def overflow(self) -> jax.Array:
        """() bool, some centre was ever lost to capacity (``n_dropped > 0``)."""
        return self.n_dropped > 0


class LeaderPass(NamedTuple):
    """One trajectory's leader pass against the shared centres (:func:`leader_pass`).

    Attributes:
      private_centres: (P, S) the centres the trajectory created, in order of
        creation; rows ``>= n_private`` are zero.
      private_step: (P,) int32, the time step that created each one (−1 unused).
      n_private: () int32, number of private centres, ``0 <= n_private <= P``.
      n_overflow: () int32, valid steps that found the private buffer full.
      assignment: (T,) int32, each step's cluster: archive slot j, ``K_max + i``
        for private centre i, :data:`UNASSIGNED` for an invalid step.
    """

    private_centres: jax.Array
    private_step: jax.Array
    n_private: jax.Array
    n_overflow: jax.Array
    assignment: jax.Array


def check_clusters(clusters: Any, where: str) -> None:
    """Raise unless ``clusters`` is one unbatched :class:`Clusters`.

    Raises:
      TypeError: ``clusters`` is not a :class:`Clusters`.
      ValueError: it carries batch axes (``centres`` not (K_max, S)).
    """
    if not isinstance(clusters, Clusters):
        raise TypeError(f"{where}: clusters must be a Clusters, got {type(clusters).__name__}")
    if jnp.ndim(clusters.centres) != 2 or jnp.ndim(clusters.count) != 0:
        raise ValueError(
            f"{where}: clusters must be unbatched (centres (K_max, S), count ()), got "
            f"centres {jnp.shape(clusters.centres)} and count {jnp.shape(clusters.count)};"
            " vmap over batched archives"
        )


def default_private_capacity(horizon: int) -> int:
    """Private slots for a horizon T: ``min(64, T)`` (``docs/design.md`` §2).

    Raises:
      ValueError: ``horizon`` is not an integer >= 1.
    """
    horizon = check_int("horizon", horizon, 1, "default_private_capacity")
    return min(DEFAULT_PRIVATE_CAPACITY, horizon)


def init_clusters(capacity: int, dim: int) -> Clusters:
    """An empty cluster buffer.

    Args:
      capacity: K_max ≥ 1, the number of shared centres it can hold (static).
      dim: S ≥ 1, the sensorimotor dimension.

    Returns:
      ``Clusters`` with zero centres (K_max, S), ``count = 0``, ``n_dropped = 0``.

    Raises:
      ValueError: ``capacity`` or ``dim`` is not an integer >= 1.
    """
    capacity = check_int("capacity", capacity, 1, "init_clusters")
    dim = check_int("dim", dim, 1, "init_clusters")
    return Clusters(
        centres=jnp.zeros((capacity, dim), jnp.float32),
        count=jnp.zeros((), jnp.int32),
        n_dropped=jnp.zeros((), jnp.int32),
    )


def _sq_dist(x: jax.Array, c: jax.Array) -> jax.Array:
    """‖x − c‖² over the last axis (broadcasting), in plain IEEE float32.

    ``((x₀−c₀)² + (x₁−c₁)²) + (x₂−c₂)² …``, each operation rounded once, as
    NumPy computes it. Two details keep every code path bit-identical:

    * the sum is written out coordinate by coordinate, in a fixed order (XLA
      also vectorises this far better than a reduction over a minor axis of
      size S = 3);
    * each square goes through ``max(·, 0)``, a no-op on its value that stops
      XLA's CPU backend from contracting ``a·a + b`` into a fused
      multiply-add, which rounds differently and is applied differently in
      differently fused code (the scan and the fast path would then disagree
      on steps within an ulp of ε, or of a tie).
    """
    total = None
    for i in range(x.shape[-1]):
        diff = x[..., i] - c[..., i]
        square = jnp.maximum(diff * diff, 0.0)
        total = square if total is None else total + square
    return total


_CHUNK = 16
"""Centres per iteration of the fast path's nearest-centre loop (unrolled)."""


def _nearest(sm: jax.Array, centres: jax.Array, n_used: jax.Array,
             born: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Nearest centre of every step among ``j < n_used`` (and ``born_j ≤ t``).

    Computes, for all t at once, ``m_t = min_j ‖x_t − c_j‖²`` and the lowest
    ``j`` attaining it, over the centres in use. The centres are visited in
    index order as a running minimum — a later centre wins only if strictly
    nearer, so ties go to the lowest index, exactly as ``argmin`` — with
    ``_CHUNK`` centres unrolled per loop iteration (one elementwise fusion over
    T, no reduction) and the loop stopping after the last chunk in use: an
    archive holding 25 of its 128 slots costs 2 chunks, not 8.

    Args:
      sm: (T, S) steps.
      centres: (K, S) candidate centres.
      n_used: () int32, centres ``0 … n_used − 1`` are in use.
      born: optional (K,) int32; centre j counts for step t only if ``born_j ≤ t``.

    Returns:
      ``(m, j)``, (T,) float32 (``+inf`` where no centre counts) and (T,) int32.
    """
    k_max = centres.shape[0]
    t_len = sm.shape[0]
    chunk = min(_CHUNK, k_max)
    n_chunks = -(-k_max // chunk)
    pad = n_chunks * chunk - k_max
    if pad:
        centres = jnp.pad(centres, ((0, pad), (0, 0)))
        if born is not None:
            born = jnp.pad(born, (0, pad), constant_values=t_len)
    ts = jnp.arange(t_len, dtype=jnp.int32)

    def more(carry):
        i, _, _ = carry
        return (i < n_chunks) & (i * chunk < n_used)

    def visit_chunk(carry):
        i, best, best_j = carry
        lo = i * chunk
        block = lax.dynamic_slice_in_dim(centres, lo, chunk, axis=0)      # (chunk, S)
        if born is not None:
            block_born = lax.dynamic_slice_in_dim(born, lo, chunk)
        for offset in range(chunk):
            j = lo + offset
            counts = j < n_used
            if born is not None:
                counts = counts & (block_born[offset] <= ts)
            d = jnp.where(counts, _sq_dist(sm, block[offset][None, :]), jnp.inf)
            nearer = d < best
            best = jnp.where(nearer, d, best)
            best_j = jnp.where(nearer, j, best_j)
        return i + 1, best, best_j

    init = (
        jnp.zeros((), jnp.int32),
        jnp.full((t_len,), jnp.inf, sm.dtype),
        jnp.zeros((t_len,), jnp.int32),
    )
    _, best, best_j = lax.while_loop(more, visit_chunk, init)
    return best, best_j


def _leader_scan(centres, count, sm, valid, eps, private_capacity):
    """Reference: the leader rule applied step by step (``lax.scan`` over T)."""
    k_max = centres.shape[0]
    t_len, s_dim = sm.shape
    eps2 = eps * eps
    in_use = jnp.arange(k_max) < count
    slots = jnp.arange(private_capacity)

    def step(carry, inputs):
        priv, born, n_priv, n_over = carry
        t, x, v = inputs
        d_arch = jnp.where(in_use, _sq_dist(x[None, :], centres), jnp.inf)
        d_priv = jnp.where(slots < n_priv, _sq_dist(x[None, :], priv), jnp.inf)
        d = jnp.concatenate([d_arch, d_priv])
        nearest = jnp.argmin(d).astype(jnp.int32)
        far = v & (d[nearest] >= eps2)
        create = far & (n_priv < private_capacity)
        over = far & (n_priv >= private_capacity)
        slot = jnp.minimum(n_priv, private_capacity - 1)
        priv = priv.at[slot].set(jnp.where(create, x, priv[slot]))
        born = born.at[slot].set(jnp.where(create, t, born[slot]))
        a = jnp.where(create, k_max + n_priv, jnp.where(v, nearest, UNASSIGNED))
        carry = (priv, born, n_priv + create.astype(jnp.int32), n_over + over.astype(jnp.int32))
        return carry, a

    init = (
        jnp.zeros((private_capacity, s_dim), sm.dtype),
        jnp.full((private_capacity,), -1, jnp.int32),
        jnp.zeros((), jnp.int32),
        jnp.zeros((), jnp.int32),
    )
    ts = jnp.arange(t_len, dtype=jnp.int32)
    (priv, born, n_priv, n_over), assignment = lax.scan(step, init, (ts, sm, valid))
    return priv, born, n_priv, n_over, assignment.astype(jnp.int32)


def _leader_fast(centres, count, sm, valid, eps, private_capacity):
    """The same result from parallel passes (module docstring, steps 1–3)."""
    k_max = centres.shape[0]
    s_dim = sm.shape[1]
    eps2 = eps * eps

    # 1. Archive centres exist for every step: one distance matrix.
    arch_min, arch_arg = _nearest(sm, centres, count)            # (T,), (T,)
    uncovered = valid & (arch_min >= eps2)                       # far from the archive

    # 2. Creations in order: the earliest uncovered step founds the next centre
    #    and covers every step within ε of it (all later, since it is the earliest).
    def has_next(carry):
        uncovered, _, _, n_priv = carry
        return jnp.any(uncovered) & (n_priv < private_capacity)

    def create_next(carry):
        uncovered, priv, born, n_priv = carry
        s = jnp.argmax(uncovered).astype(jnp.int32)
        x = sm[s]
        priv = priv.at[n_priv].set(x)
        born = born.at[n_priv].set(s)
        uncovered = uncovered & (_sq_dist(sm, x[None, :]) >= eps2)
        uncovered = uncovered.at[s].set(False)                   # terminates even if ε ≤ 0
        return uncovered, priv, born, n_priv + 1

    init = (
        uncovered,
        jnp.zeros((private_capacity, s_dim), sm.dtype),
        jnp.full((private_capacity,), -1, jnp.int32),
        jnp.zeros((), jnp.int32),
    )
    uncovered, priv, born, n_priv = lax.while_loop(has_next, create_next, init)
    # Still uncovered: far from every centre, after the buffer filled up.
    n_over = jnp.sum(uncovered, dtype=jnp.int32)

    # 3. Private centre i competes for step t only if created at s_i <= t.
    priv_min, priv_arg = _nearest(sm, priv, n_priv, born)
    # argmin over [archive, private]: ties go to the archive (lower index).
    assignment = jnp.where(priv_min < arch_min, k_max + priv_arg, arch_arg)
    assignment = jnp.where(valid, assignment, UNASSIGNED).astype(jnp.int32)
    return priv, born, n_priv, n_over, assignment


def leader_pass(centres: jax.Array, count: jax.Array, sm: jax.Array, valid: jax.Array,
                eps: jax.Array, private_capacity: int, method: str) -> LeaderPass:
    """The leader rule over one trajectory (traceable; inputs are not validated).

    Args:
      centres: (K_max, S) the shared centres, ``count`` of them in use.
      count: () int32.
      sm: (T, S) the steps, in the centres' dtype.
      valid: (T,) bool, which steps belong to the trajectory.
      eps: () ε, in the centres' dtype.
      private_capacity: P, the private slots (static).
      method: ``"fast"`` (the parallel passes) or ``"scan"`` (the sequential
        reference), static; both give identical results.

    Returns:
      A :class:`LeaderPass`.
    """
    leader = _leader_fast if method == "fast" else _leader_scan
    return LeaderPass(*leader(centres, count, sm, valid, eps, private_capacity))

"""Sensorimotor ε-means clusters and behaviour vectors (SPEC §2).

A trajectory is summarised by the fraction of its time steps spent in each
sensorimotor cluster. The clusters come from the *leader algorithm*
(ε-means): the steps of a trajectory are visited in time order, and step t,
with sensorimotor vector x_t, is compared with every representative (centre)
that exists when it is seen,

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
centres become shared, through :func:`commit`.

Layout of a behaviour vector ``u`` (:class:`Behaviour`), length
``K_max + private_capacity``::

    u[j]          j < K_max   fraction of valid steps in archive cluster j
                              (0 for j >= clusters.count)
    u[K_max + i]  i < P       fraction of valid steps in private cluster i
                              (0 for i >= n_private)

so ``Σ_j u_j = 1`` whenever the trajectory has a valid step (all zeros if it
has none). Archived vectors have length K_max; pad them with P zeros to
compare them with a candidate's.

Speed (SPEC §2). A straight ``lax.scan`` over the T steps (:func:`behaviour`
with ``method="scan"``, the reference) is T tiny sequential steps. The default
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

``benchmarks/throughput_behaviour.py`` measures the two on the paper's shapes.

Overflow (fixed shapes, never silent). When a valid step is at distance ≥ ε
from every existing centre but the private buffer is full, it creates no
centre: it joins its nearest existing centre (even though that is ≥ ε away)
and is counted in ``Behaviour.n_overflow``. When a committed trajectory's
private centres do not all fit in the archive buffer, the ones that fit are
stored, the rest are dropped and counted in ``Clusters.n_dropped``; nothing
is ever written past capacity or wrapped around. The loop turns
``Clusters.overflow`` into an error.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from april_jax._checks import check_int, pytree_dataclass

__all__ = [
    "DEFAULT_CAPACITY",
    "DEFAULT_EPS",
    "DEFAULT_PRIVATE_CAPACITY",
    "METHODS",
    "UNASSIGNED",
    "Behaviour",
    "Clusters",
    "Committed",
    "behaviour",
    "behaviour_batch",
    "commit",
    "default_private_capacity",
    "init_clusters",
]

DEFAULT_EPS: float = 0.5
"""ε of the leader algorithm [default, SPEC §2]."""

DEFAULT_CAPACITY: int = 128
"""K_max, the archive's shared cluster capacity [default, SPEC §2]."""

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


@pytree_dataclass
class Behaviour:
    """A trajectory's behaviour against an archive, with its private clusters.

    Shapes are for one trajectory; :func:`behaviour_batch` prepends the batch
    axes (e.g. (P, K)) to every field.

    Attributes:
      u: (K_max + P,) float32, the behaviour vector: fraction of valid steps
        in each archive cluster, then in each private cluster (layout in the
        module docstring). L1 norm 1 if ``n_valid ≥ 1``, else all zeros.
      assignment: (T,) int32, the cluster of each step in the same layout
        (archive slot j, or ``K_max + i`` for private centre i);
        :data:`UNASSIGNED` (−1) for invalid steps.
      private_centres: (P, S) float32, the centres this trajectory created, in
        order of creation; rows ``≥ n_private`` are zero.
      private_step: (P,) int32, the time step that created each private centre
        (it is that step's own sensorimotor vector); −1 for unused rows.
      n_private: () int32, number of private centres, ``0 ≤ n_private ≤ P``.
      n_overflow: () int32, valid steps that would have created a centre but
        found the private buffer full; each joined its nearest existing centre
        although it is at distance ≥ ε.
      n_valid: () int32, number of valid steps (the denominator of ``u``).
    """

    u: jax.Array
    assignment: jax.Array
    private_centres: jax.Array
    private_step: jax.Array
    n_private: jax.Array
    n_overflow: jax.Array
    n_valid: jax.Array

    @property
    def private_capacity(self) -> int:
        """P, the static number of private slots."""
        return self.private_centres.shape[-2]

    @property
    def archive_capacity(self) -> int:
        """K_max of the archive this behaviour was computed against."""
        return self.u.shape[-1] - self.private_capacity

    @property
    def overflow(self) -> jax.Array:
        """bool, the private buffer was too small (``n_overflow > 0``)."""
        return self.n_overflow > 0


@pytree_dataclass
class Committed:
    """What :func:`commit` returns.

    Attributes:
      clusters: the archive's clusters with the trajectory's private centres
        appended at slots ``count … count + n_private − 1``.
      u: (K_max,) float32, the trajectory's behaviour vector in the new
        archive's layout (its private fractions moved to their shared slots).
      assignment: (T,) int32, each step's cluster in the new archive's layout;
        −1 for invalid steps and for steps whose centre did not fit.
    """

    clusters: Clusters
    u: jax.Array
    assignment: jax.Array


# --------------------------------------------------------------------------
# Validation (Python level, before anything compiles)
# --------------------------------------------------------------------------


def _check_eps(eps: Any, where: str) -> None:
    """ε must be a scalar; when it is concrete, finite and > 0."""
    if jnp.ndim(eps) != 0:
        raise ValueError(f"{where}: eps must be a scalar, got shape {jnp.shape(eps)}")
    if isinstance(eps, jax.core.Tracer):
        return
    value = float(np.asarray(eps))
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(f"{where}: eps must be a finite number > 0, got {value}")


def _check_clusters(clusters: Any, where: str) -> None:
    if not isinstance(clusters, Clusters):
        raise TypeError(f"{where}: clusters must be a Clusters, got {type(clusters).__name__}")
    if jnp.ndim(clusters.centres) != 2 or jnp.ndim(clusters.count) != 0:
        raise ValueError(
            f"{where}: clusters must be unbatched (centres (K_max, S), count ()), got "
            f"centres {jnp.shape(clusters.centres)} and count {jnp.shape(clusters.count)};"
            " vmap over batched archives"
        )


def _check_trajectory(clusters: Clusters, sm: Any, valid: Any, batched: bool,
                      where: str) -> None:
    s_dim = clusters.dim
    sm_shape, valid_shape = jnp.shape(sm), jnp.shape(valid)
    expected = "(..., T, S)" if batched else "(T, S)"
    if (len(sm_shape) < 2 if batched else len(sm_shape) != 2) or sm_shape[-1] != s_dim:
        raise ValueError(
            f"{where}: sm must have shape {expected} with S = {s_dim} (the clusters' "
            f"dimension), got {sm_shape}"
        )
    if sm_shape[-2] < 1:
        raise ValueError(f"{where}: sm needs T >= 1 time steps, got shape {sm_shape}")
    if tuple(valid_shape) != tuple(sm_shape[:-1]):
        raise ValueError(
            f"{where}: valid must have shape sm.shape[:-1] = {tuple(sm_shape[:-1])}, "
            f"got {tuple(valid_shape)}"
        )
    if jnp.result_type(valid) != jnp.bool_:
        raise ValueError(f"{where}: valid must be a boolean mask, got dtype {jnp.result_type(valid)}")
    if not jnp.issubdtype(jnp.result_type(sm), jnp.floating):
        raise ValueError(f"{where}: sm must be floating point, got dtype {jnp.result_type(sm)}")


def _check_method(method: Any, where: str) -> None:
    if method not in METHODS:
        raise ValueError(f"{where}: method must be one of {METHODS}, got {method!r}")


def default_private_capacity(horizon: int) -> int:
    """Private slots for a horizon T: ``min(64, T)`` (SPEC §2)."""
    horizon = check_int("horizon", horizon, 1, "default_private_capacity")
    return min(DEFAULT_PRIVATE_CAPACITY, horizon)


def _resolve_private_capacity(private_capacity: Any, horizon: int, where: str) -> int:
    if private_capacity is None:
        return min(DEFAULT_PRIVATE_CAPACITY, horizon)
    return check_int("private_capacity", private_capacity, 1, where)


# --------------------------------------------------------------------------
# Construction
# --------------------------------------------------------------------------


def init_clusters(capacity: int, dim: int) -> Clusters:
    """An empty cluster buffer.

    Args:
      capacity: K_max ≥ 1, the number of shared centres it can hold (static).
      dim: S ≥ 1, the sensorimotor dimension.

    Returns:
      ``Clusters`` with zero centres (K_max, S), ``count = 0``, ``n_dropped = 0``.
    """
    capacity = check_int("capacity", capacity, 1, "init_clusters")
    dim = check_int("dim", dim, 1, "init_clusters")
    return Clusters(
        centres=jnp.zeros((capacity, dim), jnp.float32),
        count=jnp.zeros((), jnp.int32),
        n_dropped=jnp.zeros((), jnp.int32),
    )


# --------------------------------------------------------------------------
# The leader pass: shared pieces
# --------------------------------------------------------------------------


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


def _fractions(assignment: jax.Array, valid: jax.Array, n_slots: int) -> tuple[jax.Array, jax.Array]:
    """u_j = #{valid t : a_t = j} · (1 / max(#valid, 1)) in float32, and #valid.

    Written as a product with the reciprocal because that is what XLA turns a
    division by a scalar into anyway; stated explicitly, the rounding is
    well defined (and reproducible in NumPy).
    """
    index = jnp.where(valid, assignment, n_slots)                # invalid -> a spare bin
    counts = jnp.bincount(index, length=n_slots + 1)[:n_slots]
    n_valid = jnp.sum(valid, dtype=jnp.int32)
    inverse = 1.0 / jnp.maximum(n_valid, 1).astype(jnp.float32)
    return counts.astype(jnp.float32) * inverse, n_valid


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


def _behaviour_impl(centres, count, sm, valid, eps, private_capacity, method):
    sm = sm.astype(centres.dtype)
    eps = jnp.asarray(eps, centres.dtype)
    leader = _leader_fast if method == "fast" else _leader_scan
    priv, born, n_priv, n_over, assignment = leader(
        centres, count, sm, valid, eps, private_capacity
    )
    u, n_valid = _fractions(assignment, valid, centres.shape[0] + private_capacity)
    return Behaviour(
        u=u,
        assignment=assignment,
        private_centres=priv,
        private_step=born,
        n_private=n_priv,
        n_overflow=n_over,
        n_valid=n_valid,
    )


@functools.partial(jax.jit, static_argnames=("private_capacity", "method"))
def _behaviour_jit(centres, count, sm, valid, eps, private_capacity, method):
    return _behaviour_impl(centres, count, sm, valid, eps, private_capacity, method)


@functools.partial(jax.jit, static_argnames=("private_capacity", "method"))
def _behaviour_batch_jit(centres, count, sm, valid, eps, private_capacity, method):
    lead = sm.shape[:-2]
    t_len, s_dim = sm.shape[-2:]
    one = functools.partial(
        _behaviour_impl, private_capacity=private_capacity, method=method
    )
    flat = jax.vmap(one, in_axes=(None, None, 0, 0, None))(
        centres, count, sm.reshape((-1, t_len, s_dim)), valid.reshape((-1, t_len)), eps
    )
    return jax.tree.map(lambda leaf: leaf.reshape(lead + leaf.shape[1:]), flat)


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------


def behaviour(
    clusters: Clusters,
    sm: jax.Array,
    valid: jax.Array,
    eps: float | jax.Array = DEFAULT_EPS,
    *,
    private_capacity: int | None = None,
    method: str = "fast",
) -> Behaviour:
    """The leader pass of one trajectory against the archive's clusters.

    Steps are visited in time order; valid step t joins the nearest centre
    that exists when it is seen (archive centres, then the private centres
    created at earlier steps) if ``‖x_t − c‖ < ε``, and otherwise founds a new
    private centre. Invalid steps are skipped entirely. The archive is not
    modified (see :func:`commit`).

    Args:
      clusters: the archive's shared centres (K_max, S), unbatched.
      sm: (T, S) float, the sensorimotor vectors, each coordinate in [−1, 1].
      valid: (T,) bool, which steps belong to the trajectory.
      eps: ε > 0, a scalar; traced (one may ``vmap`` over it), checked when
        concrete.
      private_capacity: P ≥ 1 private slots (static); default ``min(64, T)``.
      method: ``"fast"`` (default) or ``"scan"`` (the sequential reference);
        static; both give identical results.

    Returns:
      :class:`Behaviour`, with ``u`` of length ``K_max + P``.

    Raises:
      ValueError: on a shape mismatch, a non-boolean mask, ε ≤ 0, P < 1 or an
        unknown method.
    """
    where = "behaviour"
    _check_clusters(clusters, where)
    _check_trajectory(clusters, sm, valid, batched=False, where=where)
    _check_eps(eps, where)
    _check_method(method, where)
    private_capacity = _resolve_private_capacity(private_capacity, jnp.shape(sm)[-2], where)
    return _behaviour_jit(
        clusters.centres, clusters.count, sm, valid, jnp.asarray(eps, jnp.float32),
        private_capacity=private_capacity, method=method,
    )


def behaviour_batch(
    clusters: Clusters,
    sm: jax.Array,
    valid: jax.Array,
    eps: float | jax.Array = DEFAULT_EPS,
    *,
    private_capacity: int | None = None,
    method: str = "fast",
) -> Behaviour:
    """:func:`behaviour` for a batch of trajectories against one archive.

    Every trajectory is assigned independently against the same shared
    centres, with its own private buffer.

    Args:
      clusters: the archive's shared centres, unbatched (vmap this function
        over independent runs).
      sm: (..., T, S) float, e.g. (P, K, T, S) for P policies × K trajectories.
      valid: (..., T) bool.
      eps, private_capacity, method: as in :func:`behaviour`.

    Returns:
      :class:`Behaviour` whose fields carry the leading axes of ``sm``, e.g.
      ``u`` of shape (P, K, K_max + P_priv).
    """
    where = "behaviour_batch"
    _check_clusters(clusters, where)
    _check_trajectory(clusters, sm, valid, batched=True, where=where)
    _check_eps(eps, where)
    _check_method(method, where)
    private_capacity = _resolve_private_capacity(private_capacity, jnp.shape(sm)[-2], where)
    return _behaviour_batch_jit(
        clusters.centres, clusters.count, sm, valid, jnp.asarray(eps, jnp.float32),
        private_capacity=private_capacity, method=method,
    )


def _commit_impl(clusters: Clusters, beh: Behaviour) -> Committed:
    k_max = clusters.capacity
    p_cap = beh.private_capacity
    count = clusters.count
    slots = jnp.arange(p_cap, dtype=jnp.int32)
    target = count + slots                                       # shared slot of private i
    fits = (slots < beh.n_private) & (target < k_max)
    target = jnp.where(fits, target, k_max)                      # k_max: dropped by mode="drop"
    n_fit = jnp.sum(fits, dtype=jnp.int32)

    centres = clusters.centres.at[target].set(
        beh.private_centres.astype(clusters.centres.dtype), mode="drop"
    )
    # Archive part first (slots >= count are 0 there), then the private fractions.
    u = beh.u[:k_max].at[target].add(beh.u[k_max:], mode="drop")

    a = beh.assignment
    is_private = a >= k_max
    private_index = jnp.clip(a - k_max, 0, p_cap - 1)
    moved = jnp.where(fits[private_index], target[private_index], UNASSIGNED)
    assignment = jnp.where(is_private, moved, a).astype(jnp.int32)

    new = Clusters(
        centres=centres,
        count=count + n_fit,
        n_dropped=clusters.n_dropped + (beh.n_private - n_fit) + beh.n_overflow,
    )
    return Committed(clusters=new, u=u, assignment=assignment)


_commit_jit = jax.jit(_commit_impl)


def commit(clusters: Clusters, behaviour: Behaviour) -> Committed:
    """Share a demonstrated trajectory's private centres (SPEC §2, §1 step 2).

    ``behaviour`` must have been computed by :func:`behaviour` against these
    very ``clusters``. Its private centre i moves to the shared slot
    ``count + i`` and its fraction ``u[K_max + i]`` with it:

        centres'[count + i] = private_centres[i],   i < n_private
        u'[j]               = u[j]                  j < count
        u'[count + i]       = u[K_max + i]
        count'              = count + n_private

    ``u'`` is the leader pass of the trajectory when its new centres are
    shared as they are created (the classical online ε-means over the
    archive), i.e. the same vector the candidate was scored with, in the
    archive's layout. Note that it is *not* in general what a new pass of the
    same trajectory against the grown archive would give: there, an early
    step could join a centre that the trajectory only created later.

    Existing slots are never touched, so vectors archived earlier keep their
    meaning and are 0 on the new dimensions.

    Overflow: private centres beyond K_max are dropped (never written, never
    wrapped), their steps get assignment −1 and their mass is missing from
    ``u'``; they and the behaviour's ``n_overflow`` steps are added to
    ``n_dropped``. The loop turns ``clusters.overflow`` into an error.

    Args:
      clusters: the archive's shared centres (K_max, S), unbatched.
      behaviour: one trajectory's :class:`Behaviour` (unbatched).

    Returns:
      :class:`Committed` with the new clusters, ``u'`` (K_max,) and the
      per-step assignment in the new layout.
    """
    where = "commit"
    _check_clusters(clusters, where)
    if not isinstance(behaviour, Behaviour):
        raise TypeError(f"{where}: behaviour must be a Behaviour, got {type(behaviour).__name__}")
    if jnp.ndim(behaviour.u) != 1 or jnp.ndim(behaviour.private_centres) != 2:
        raise ValueError(
            f"{where}: behaviour must be one trajectory's (u of shape (K_max + P,)), got "
            f"u {jnp.shape(behaviour.u)}; index the batch first"
        )
    if behaviour.archive_capacity != clusters.capacity or behaviour.private_centres.shape[-1] != clusters.dim:
        raise ValueError(
            f"{where}: behaviour was computed for K_max = {behaviour.archive_capacity}, "
            f"S = {behaviour.private_centres.shape[-1]}; the clusters have K_max = "
            f"{clusters.capacity}, S = {clusters.dim}"
        )
    return _commit_jit(clusters, behaviour)

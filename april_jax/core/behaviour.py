"""Behaviour vectors: a trajectory as the fractions of its steps in each cluster.

A trajectory is summarised by the fraction of its time steps spent in each
sensorimotor cluster (``docs/design.md`` §2). The clusters and the leader pass
that assigns steps to them (ε-means, with shared and private centres) live in
:mod:`april_jax.core.clusters`; this module turns a pass into a vector and
shares a demonstrated trajectory's new centres (:func:`commit`).

Layout of a behaviour vector ``u`` (:class:`Behaviour`), length
``K_max + private_capacity``::

    u[j]          j < K_max   fraction of valid steps in archive cluster j
                              (0 for j >= clusters.count)
    u[K_max + i]  i < P       fraction of valid steps in private cluster i
                              (0 for i >= n_private)

so ``Σ_j u_j = 1`` whenever the trajectory has a valid step (all zeros if it
has none). Archived vectors have length K_max; pad them with P zeros to
compare them with a candidate's.

Overflow (fixed shapes, never silent). A valid step that would create a centre
when the private buffer is full joins its nearest existing centre and is
counted in ``Behaviour.n_overflow``. When a committed trajectory's private
centres do not all fit in the archive buffer, the ones that fit are stored,
the rest are dropped and counted in ``Clusters.n_dropped``; nothing is ever
written past capacity or wrapped around. The loop turns ``Clusters.overflow``
into an error.

The cluster buffer's names (:class:`~april_jax.core.clusters.Clusters`,
:func:`~april_jax.core.clusters.init_clusters`, the defaults) are re-exported
here, so ``from april_jax.core import behaviour`` reaches all of them.

References:
  Akrour, Schoenauer & Sebag (2012), the behavioural representation;
  ``docs/design.md`` §2.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_choice, check_int, check_real, pytree_dataclass
from april_jax.core.clusters import (
    DEFAULT_CAPACITY,
    DEFAULT_EPS,
    DEFAULT_PRIVATE_CAPACITY,
    METHODS,
    UNASSIGNED,
    Clusters,
    check_clusters,
    default_private_capacity,
    init_clusters,
    leader_pass,
)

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
    "behaviour_batch_unchecked",
    "behaviour_unchecked",
    "commit",
    "commit_unchecked",
    "default_private_capacity",
    "init_clusters",
]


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
    """ε must be a scalar; when it is concrete, a finite real number > 0."""
    if jnp.ndim(eps) != 0:
        raise ValueError(f"{where}: eps must be a scalar, got shape {jnp.shape(eps)}")
    if isinstance(eps, jax.core.Tracer):
        return
    check_real("eps", float(np.asarray(eps)), where, low=0.0, low_open=True,
               high=math.inf, high_open=True)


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


def _resolve_private_capacity(private_capacity: Any, horizon: int, where: str) -> int:
    if private_capacity is None:
        return min(DEFAULT_PRIVATE_CAPACITY, horizon)
    return check_int("private_capacity", private_capacity, 1, where)


# --------------------------------------------------------------------------
# The vector from a leader pass
# --------------------------------------------------------------------------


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


def _behaviour_impl(centres, count, sm, valid, eps, private_capacity, method):
    sm = sm.astype(centres.dtype)
    eps = jnp.asarray(eps, centres.dtype)
    priv, born, n_priv, n_over, assignment = leader_pass(
        centres, count, sm, valid, eps, private_capacity, method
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
def behaviour_unchecked(centres: jax.Array, count: jax.Array, sm: jax.Array, valid: jax.Array,
                        eps: jax.Array, private_capacity: int, method: str) -> Behaviour:
    """:func:`behaviour` on the raw arrays, jitted, without validation.

    For code that has validated its inputs once and calls this inside a traced
    loop (the APRIL loop, IRL).

    Args:
      centres, count: the archive's ``Clusters.centres`` (K_max, S) and ``count``.
      sm: (T, S) float steps; valid: (T,) bool.
      eps: () float32 ε.
      private_capacity: P (static); method: one of :data:`METHODS` (static).

    Returns:
      :class:`Behaviour`, as :func:`behaviour`.
    """
    return _behaviour_impl(centres, count, sm, valid, eps, private_capacity, method)


@functools.partial(jax.jit, static_argnames=("private_capacity", "method"))
def behaviour_batch_unchecked(centres: jax.Array, count: jax.Array, sm: jax.Array,
                              valid: jax.Array, eps: jax.Array, private_capacity: int,
                              method: str) -> Behaviour:
    """:func:`behaviour_batch` on the raw arrays, jitted, without validation.

    Args:
      centres, count: the archive's ``Clusters.centres`` (K_max, S) and ``count``.
      sm: (..., T, S) float steps; valid: (..., T) bool.
      eps: () float32 ε.
      private_capacity: P (static); method: one of :data:`METHODS` (static).

    Returns:
      :class:`Behaviour` whose fields carry the leading axes of ``sm``.
    """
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
      TypeError: ``clusters`` is not a :class:`Clusters`.
      ValueError: on a shape mismatch, a non-boolean mask, ε ≤ 0, P < 1 or an
        unknown method.
    """
    where = "behaviour"
    check_clusters(clusters, where)
    _check_trajectory(clusters, sm, valid, batched=False, where=where)
    _check_eps(eps, where)
    check_choice("method", method, METHODS, where)
    private_capacity = _resolve_private_capacity(private_capacity, jnp.shape(sm)[-2], where)
    return behaviour_unchecked(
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

    Raises:
      TypeError, ValueError: as :func:`behaviour`.
    """
    where = "behaviour_batch"
    check_clusters(clusters, where)
    _check_trajectory(clusters, sm, valid, batched=True, where=where)
    _check_eps(eps, where)
    check_choice("method", method, METHODS, where)
    private_capacity = _resolve_private_capacity(private_capacity, jnp.shape(sm)[-2], where)
    return behaviour_batch_unchecked(
        clusters.centres, clusters.count, sm, valid, jnp.asarray(eps, jnp.float32),
        private_capacity=private_capacity, method=method,
    )


def commit_unchecked(clusters: Clusters, beh: Behaviour) -> Committed:
    """:func:`commit` without validation and without its own ``jit``.

    For traced code (a ``lax.scan`` over demonstrations) whose inputs are known
    to be one trajectory's :class:`Behaviour` against these very ``clusters``.
    """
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


_commit_jit = jax.jit(commit_unchecked)


def commit(clusters: Clusters, behaviour: Behaviour) -> Committed:
    """Share a demonstrated trajectory's private centres (``docs/design.md`` §2, §1 step 2).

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

    Raises:
      TypeError: ``clusters`` or ``behaviour`` of the wrong type.
      ValueError: a batched behaviour, or one computed for other clusters.
    """
    where = "commit"
    check_clusters(clusters, where)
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

"""The archive: demonstrations, the expert's ranking constraints, the best one.

docs/design.md §1: the state of a run is the demonstrated behaviour vectors
``u_0 … u_t``, the ranking constraints between them, the index of the best
demonstration, the sensorimotor clusters, and the policy parameters behind each
demonstration. Everything has a fixed capacity (a count and a mask), so the
tenth iteration compiles nothing new, and every update is a pure function.

Two layers:

* :class:`Ranking` — vectors, constraints, best index and the archive's own
  RankSVM solution (its dual ``alpha``, the warm start of every AEUS problem).
  On its own it is the state of the artificial active-ranking study (Fig. 1).
* :class:`Archive` — a ranking plus the policy parameters of each demonstration
  and the shared sensorimotor clusters: the state of an APRIL run.

Constraint ``i`` says ``u[winner_i] ≻ u[loser_i]``; its row is
``u[winner_i] − u[loser_i]``.

Batched archives. :func:`april_jax.run` returns every run's archive stacked
(``res.state.archive``: each leaf with a leading run axis R). The read-only
views (:attr:`Ranking.mask`, :meth:`Ranking.rows`, :meth:`Ranking.best_vector`,
:attr:`Archive.best_theta`) work on any leading batch axes and return them
first; the updates (:func:`add`, :func:`demonstrate`) take one run (``vmap``
them) and raise on a batched one. ``res.archive(r)`` is run r's archive. A demonstration after the first adds one
constraint against the best so far — unless its vector equals the best's
(docs/design.md §4 "Duplicates"): then it carries no information, no constraint is added
(a zero row would add a constant C to every later F) and ``n_duplicates``
counts it.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from april_jax._checks import check_positive_int, pytree_dataclass
from april_jax.core.behaviour import Behaviour, commit
from april_jax.core.clusters import Clusters, init_clusters
from april_jax.ranking import ranksvm


def _take(x: jax.Array, i: jax.Array) -> jax.Array:
    """``x[..., i, :]`` per batch member: x (..., N, k), i (...) → (..., k)."""
    return jnp.take_along_axis(x, i[..., None, None], axis=-2)[..., 0, :]


def _pad_last(x: jax.Array, dim: int | None, have: int, where: str) -> jax.Array:
    if dim is None or dim == have:
        return x
    if dim < have:
        raise ValueError(f"{where}: dim must be >= {have}, got {dim}")
    return jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, dim - have)])


def _check_unbatched(ranking: Ranking, where: str) -> None:
    shape = jnp.shape(ranking.count)
    if shape != ():
        raise ValueError(
            f"{where}: ranking must be one run's (count of shape ()), got a batch of shape "
            f"{shape}; vmap over the runs, or take one run with Results.archive(r)")


@pytree_dataclass
class Ranking:
    """Demonstrated vectors and the expert's answers (fixed capacity N).

    Attributes:
      u: (N, D) float32 behaviour vectors; rows ``≥ count`` are zero.
      count: () int32, vectors stored.
      winner, loser: (N − 1,) int32, constraint i says ``u[winner] ≻ u[loser]``.
      n_constraints: () int32, constraints stored (rows ``≥`` it are masked).
      best: () int32, index of the best vector so far (−1 while empty).
      alpha: (N − 1,) the archive's RankSVM dual solution (0 on masked rows).
      objective: () the archive's RankSVM primal value F(w).
      n_duplicates: () int32, vectors equal to the best's that added nothing.
    """

    u: jax.Array
    count: jax.Array
    winner: jax.Array
    loser: jax.Array
    n_constraints: jax.Array
    best: jax.Array
    alpha: jax.Array
    objective: jax.Array
    n_duplicates: jax.Array

    @property
    def capacity(self) -> int:
        return self.u.shape[-2]

    @property
    def dim(self) -> int:
        return self.u.shape[-1]

    @property
    def rows_capacity(self) -> int:
        """The constraint rows' room (N − 1 unless made larger for ties)."""
        return self.winner.shape[-1]

    @property
    def mask(self) -> jax.Array:
        """(..., rows) bool, the real constraint rows (any leading batch axes)."""
        n = self.n_constraints[..., None]
        return jnp.arange(self.rows_capacity).reshape((1,) * (n.ndim - 1) + (-1,)) < n

    @property
    def full(self) -> jax.Array:
        """() bool, no room for another vector."""
        return self.count >= self.capacity

    def rows(self, dim: int | None = None) -> jax.Array:
        """(..., N − 1, dim) constraint rows ``u[winner] − u[loser]`` (0 where masked).

        ``dim`` ≥ D pads with zeros: archived vectors are 0 on the private
        dimensions of candidate trajectories (docs/design.md §2).
        """
        def pick(i):
            return jnp.take_along_axis(self.u, i[..., None], axis=-2)

        d = jnp.where(self.mask[..., None], pick(self.winner) - pick(self.loser), 0.0)
        return _pad_last(d, dim, self.dim, "Ranking.rows")

    def best_vector(self, dim: int | None = None) -> jax.Array:
        """(..., dim) the best vector, zero-padded to ``dim``."""
        u = _take(self.u, jnp.maximum(self.best, 0))
        return _pad_last(u, dim, self.dim, "Ranking.best_vector")


def init_ranking(capacity: int, dim: int, rows: int | None = None) -> Ranking:
    """An empty ranking of ``capacity`` vectors of length ``dim``.

    ``rows``: room for constraints, default ``capacity − 1`` (one per vector
    after the first); a tie (:func:`add` with ``tie``) takes two, and a
    vector stored without a constraint (:func:`redemonstrate_best`) none, so
    fewer rows than vectors can do. A vector added with no room left for its
    constraint is stored without one.
    """
    check_positive_int("capacity", capacity, "init_ranking")
    check_positive_int("dim", dim, "init_ranking")
    if capacity < 2:
        raise ValueError(f"init_ranking: capacity must be an integer >= 2, got {capacity}")
    t = capacity - 1
    if rows is not None:
        check_positive_int("rows", rows, "init_ranking")
        t = rows
    return Ranking(
        u=jnp.zeros((capacity, dim), jnp.float32),
        count=jnp.int32(0),
        winner=jnp.zeros(t, jnp.int32),
        loser=jnp.zeros(t, jnp.int32),
        n_constraints=jnp.int32(0),
        best=jnp.int32(-1),
        alpha=jnp.zeros(t, jnp.float32),
        objective=jnp.float32(0.0),
        n_duplicates=jnp.int32(0),
    )


def add(ranking: Ranking, u_new: jax.Array, new_wins: jax.Array, C=100.0,
        config: ranksvm.SolverConfig = ranksvm.SolverConfig(), tie=False) -> Ranking:
    """Append ``u_new`` and the expert's answer; re-solve the archive's RankSVM.

    The first vector becomes the best with no constraint. Later ones add the
    constraint ``u_new ≻ u_best`` if ``new_wins`` else ``u_best ≻ u_new``, and
    become the best if they win — except a duplicate of the best (equal
    vectors), which adds no constraint and is counted. Adding to a full
    ranking is a no-op (check :attr:`Ranking.full` beforehand; the loop
    raises). Pure; jit- and vmap-able.

    Args:
      ranking: the current :class:`Ranking`.
      u_new: (D,) the new demonstration's behaviour vector.
      new_wins: () bool, the expert's answer "``u_new`` beats ``u_best``".
      C: RankSVM soft-margin weight.
      tie: () bool, the answer is "equal": both constraints ``u_new ≻ u_best``
        and ``u_best ≻ u_new`` are added (``new_wins`` is ignored, the best
        stays). Without room for two more rows the vector is stored with no
        constraint.
    """
    _check_unbatched(ranking, "add")
    i = ranking.count
    room = i < ranking.capacity
    first = i == 0
    u_best = ranking.best_vector()
    duplicate = ~first & jnp.all(u_new == u_best)
    j = ranking.n_constraints
    rows = ranking.rows_capacity
    add_constraint = room & ~first & ~duplicate & (j < rows)
    tie = jnp.asarray(tie, bool)
    tie_room = j + 1 < rows
    add_constraint = add_constraint & (~tie | tie_room)
    new_wins = jnp.asarray(new_wins, bool) & ~tie
    win = jnp.where(new_wins, i, ranking.best)
    lose = jnp.where(new_wins, ranking.best, i)
    jw = jnp.minimum(j, rows - 1)
    winner = jnp.where(add_constraint, ranking.winner.at[jw].set(win), ranking.winner)
    loser = jnp.where(add_constraint, ranking.loser.at[jw].set(lose), ranking.loser)
    add_second = add_constraint & tie
    jw2 = jnp.minimum(j + 1, rows - 1)
    winner = jnp.where(add_second, winner.at[jw2].set(lose), winner)
    loser = jnp.where(add_second, loser.at[jw2].set(win), loser)
    u = jnp.where(room, ranking.u.at[jnp.minimum(i, ranking.capacity - 1)].set(u_new), ranking.u)
    best = jnp.where(room & (first | (add_constraint & new_wins)), i, ranking.best)
    new = dataclasses.replace(
        ranking,
        u=u,
        count=jnp.where(room, i + 1, i),
        winner=winner,
        loser=loser,
        n_constraints=j + add_constraint.astype(jnp.int32) + add_second.astype(jnp.int32),
        best=best.astype(jnp.int32),
        n_duplicates=ranking.n_duplicates + (room & duplicate).astype(jnp.int32),
    )
    # Re-solve warm from the previous solution (the new row starts at 0);
    # without a new constraint the problem is unchanged and so is the solution.
    sol = ranksvm.solve(new.rows(), new.mask, C, new.alpha, config=config)
    return dataclasses.replace(
        new,
        alpha=jnp.where(add_constraint, sol.alpha.astype(jnp.float32), ranking.alpha),
        objective=jnp.where(add_constraint, sol.objective.astype(jnp.float32),
                            ranking.objective))


def scored_best(ranking: Ranking, score: jax.Array) -> jax.Array:
    """() int32: the stored vector of highest ``score`` (N,), keeping the best on a tie.

    The current best is kept when it ties the maximum (no churn while every
    score is equal, e.g. ``w = 0`` before the first constraint); rows ``≥
    count`` never win; −1 while the ranking is empty.
    """
    _check_unbatched(ranking, "scored_best")
    score = jnp.where(jnp.arange(ranking.capacity) < ranking.count, score, -jnp.inf)
    top = jnp.argmax(score).astype(jnp.int32)
    keep = (ranking.best >= 0) & (score[jnp.maximum(ranking.best, 0)] >= score[top])
    return jnp.where(ranking.count > 0, jnp.where(keep, ranking.best, top), -1).astype(jnp.int32)


def weights(ranking: Ranking) -> jax.Array:
    """(D,) the archive's RankSVM solution ``w = rowsᵀ α`` (unbatched)."""
    _check_unbatched(ranking, "weights")
    return ranking.alpha @ ranking.rows()


def utility_best(ranking: Ranking) -> jax.Array:
    """() int32: the stored vector of highest learned utility ``⟨w, u_i⟩``.

    ``w`` (:func:`weights`) is the archive's own RankSVM solution, so the soft
    margin can outvote a single answer that contradicts the others (issue 20's
    ``APRILConfig(best="utility")``). Ties keep the current best
    (:func:`scored_best`); −1 while the ranking is empty.
    """
    _check_unbatched(ranking, "utility_best")
    return scored_best(ranking, ranking.u @ weights(ranking))


@pytree_dataclass
class Archive:
    """The state of one APRIL run (docs/design.md §1).

    Attributes:
      ranking: the demonstrated behaviour vectors (length K_max, the shared
        cluster capacity) and the expert's constraints.
      theta: (N, n) policy parameters of each demonstration.
      clusters: the shared sensorimotor clusters.
    """

    ranking: Ranking
    theta: jax.Array
    clusters: Clusters

    @property
    def best_theta(self) -> jax.Array:
        """(..., n) the best demonstration's policy parameters (any leading batch axes)."""
        return _take(self.theta, jnp.maximum(self.ranking.best, 0))


def init_archive(capacity: int, num_params: int, cluster_capacity: int,
                 sensorimotor_dim: int, terminal: bool = False,
                 rows: int | None = None) -> Archive:
    """An empty archive for ``capacity`` demonstrations.

    ``terminal``: behaviour vectors get one more coordinate after the
    clusters, the *terminal cluster* (docs/design.md §5 ablation): see :func:`with_terminal`.
    ``rows``: room for constraints (:func:`init_ranking`).
    """
    check_positive_int("num_params", num_params, "init_archive")
    return Archive(
        ranking=init_ranking(capacity, cluster_capacity + int(bool(terminal)), rows),
        theta=jnp.zeros((capacity, num_params), jnp.float32),
        clusters=init_clusters(cluster_capacity, sensorimotor_dim),
    )


def with_terminal(u: jax.Array, n_valid: jax.Array, horizon: int, k_max: int) -> jax.Array:
    """Insert the terminal cluster at position ``k_max`` of behaviour vectors.

    The terminal-cluster reading (docs/design.md §5 ablation) normalises over the
    horizon T instead of the valid steps: each cluster's fraction is scaled
    by ``n_valid / T`` and the steps after the trajectory ended (death, the
    goal) count in one reserved coordinate ``(T − n_valid) / T``, placed
    right after the K_max archive clusters (so candidates' private
    dimensions stay last). ``u``: (..., K_max [+ P]), ``n_valid``: (...).
    """
    f = (n_valid.astype(u.dtype) / horizon)[..., None]
    term = 1.0 - f
    return jnp.concatenate([u[..., :k_max] * f, term, u[..., k_max:] * f], axis=-1)


def demonstrate(archive: Archive, theta: jax.Array, behaviour: Behaviour,
                new_wins: jax.Array, C=100.0,
                config: ranksvm.SolverConfig = ranksvm.SolverConfig(),
                horizon: int | None = None, tie=False) -> Archive:
    """Add a demonstration (docs/design.md §1 steps 2–3) to the archive.

    Its private clusters become shared (``behaviour.commit``), its vector is
    re-expressed in the archive's layout and ranked against the best.

    Args:
      archive: the current :class:`Archive`.
      theta: (n,) the demonstrated policy's parameters.
      behaviour: the demonstrated trajectory's :class:`Behaviour` against
        ``archive.clusters`` (unbatched).
      new_wins: () bool, the expert's answer; ignored for the first one.
      tie: () bool, the answer "equal" (:func:`add`).
      horizon: T, needed (static) when the archive has a terminal cluster
        (:func:`init_archive` with ``terminal=True``).
    """
    _check_unbatched(archive.ranking, "demonstrate")
    u, clusters = _commit(archive, behaviour, horizon, "demonstrate")
    return Archive(ranking=add(archive.ranking, u, new_wins, C, config, tie),
                   theta=_put_theta(archive, theta), clusters=clusters)


def _commit(archive: Archive, behaviour: Behaviour, horizon, where: str):
    """The trajectory's vector in the archive's layout, and the clusters it extends."""
    committed = commit(archive.clusters, behaviour)
    u = committed.u
    if archive.ranking.dim == archive.clusters.capacity + 1:
        if horizon is None:
            raise ValueError(f"{where}: an archive with a terminal cluster needs the horizon")
        u = with_terminal(u, behaviour.n_valid, horizon, archive.clusters.capacity)
    return u, committed.clusters


def _put_theta(archive: Archive, theta: jax.Array) -> jax.Array:
    """``archive.theta`` with ``theta`` in the next vector's row (unchanged when full)."""
    i = jnp.minimum(archive.ranking.count, archive.ranking.capacity - 1)
    return jnp.where(~archive.ranking.full, archive.theta.at[i].set(theta), archive.theta)


def redemonstrate_best(archive: Archive, behaviour: Behaviour,
                       horizon: int | None = None) -> Archive:
    """Store a fresh demonstration of the best policy as a new row that becomes the best.

    ``APRILConfig(champion="fresh")`` (docs/design.md §1 "Remedies for a noisy
    world"): the expert compares the new demonstration with a fresh rollout
    of the best policy, so that rollout, not the best's older one, is what the
    next constraint (:func:`demonstrate`) ranks the new demonstration
    against. No constraint is added; the row's θ is the best's. Without room
    the archive is unchanged.

    Args:
      archive: one run's archive.
      behaviour: the fresh trajectory's :class:`Behaviour` against
        ``archive.clusters`` (unbatched).
      horizon: T, needed with a terminal cluster (:func:`demonstrate`).
    """
    _check_unbatched(archive.ranking, "redemonstrate_best")
    u, clusters = _commit(archive, behaviour, horizon, "redemonstrate_best")
    r = archive.ranking
    i = jnp.minimum(r.count, r.capacity - 1)
    room = ~r.full
    ranking = dataclasses.replace(
        r, u=jnp.where(room, r.u.at[i].set(u), r.u), count=jnp.where(room, r.count + 1, r.count),
        best=jnp.where(room, i, r.best).astype(jnp.int32))
    return Archive(ranking=ranking, theta=_put_theta(archive, archive.best_theta),
                   clusters=clusters)


__all__ = ["Archive", "Ranking", "add", "demonstrate", "init_archive", "init_ranking",
           "redemonstrate_best", "scored_best", "utility_best", "weights", "with_terminal"]

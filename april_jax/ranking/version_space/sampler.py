"""Version-space sampling and the eEUS baseline of the artificial ranking study.

Paper: section "Validation of the approximate expected utility of selection"
(Fig. 1); SPEC §6 "Artificial active-ranking test".

The version space. Constraint ``i`` says ``a_i ≻ b_i`` and has the row
``d_i = u_{a_i} − u_{b_i}``; the utilities consistent with every constraint are

    V = { w ∈ R^d : ‖w‖₂ ≤ 1,  ⟨w, d_i⟩ ≥ 0 for every active row i },

a polyhedral cone cut by the unit ball. Constraints are stored with fixed shapes:
``diffs`` is ``(t_max, d)`` and the bool ``mask`` ``(t_max,)`` says which rows are
real. Masked rows are zeroed before anything else (they may hold NaN), and an
all-zero row (a tie, "no information") constrains nothing; *active* means
"unmasked and non-zero" throughout.

The expected utility of selection (the paper's Eq. (eus), Viappiani & Boutilier's
EUS with the two version spaces ``V± = V ∩ {±⟨w, u − u_best⟩ > 0}`` weighted by
their probabilities) is, for ``w`` uniform on ``V``,

    EUS(u) = E_w[ max(⟨w, u⟩, ⟨w, u_best⟩) ],

and eEUS estimates it with N = 10,000 samples of ``w`` (:func:`eeus`).

Sampling ``V`` (:func:`hit_and_run`). Rejection from the ball dies as
constraints accumulate (``V`` shrinks geometrically: an answer that splits it
evenly halves it), so chains of hit-and-run are used: from the current ``x``
pick a direction ``e``, intersect the line ``x + s e`` with ``V`` and move to a
uniform point of that chord. With ``‖e‖ = 1``, ``b = ⟨x, e⟩``,
``g_i = ⟨d_i, e⟩`` and ``a_i = ⟨d_i, x⟩``:

    ball:       s² + 2bs + ‖x‖² − 1 ≤ 0  ⇔  s ∈ [−b − √(b² − ‖x‖² + 1), −b + √(…)]
    halfspace:  a_i + s g_i ≥ 0          ⇔  s ≥ −a_i/g_i if g_i > 0,
                                             s ≤ −a_i/g_i if g_i < 0

(``g_i = 0``: no bound), so the chord is ``[lo, hi]`` with ``lo`` the largest lower
and ``hi`` the smallest upper bound, and ``s = lo + U (hi − lo)``. The uniform
distribution on ``V`` is invariant for *every fixed* direction (it is uniform on
each chord), so any direction law keeps it stationary. The default draws one
direction uniform on the sphere per step and shares it between all chains of
a call (``directions="shared"``): the chains still move independently (each
draws its own ``s`` on its own chord), the projections ``g = D e`` cost one
matrix-vector product instead of a ``(C, d) × (d, t_max)`` product, and one
direction instead of ``C`` is drawn, which is what dominates the cost on a CPU
(threefry normals). ``directions="independent"`` gives every chain its own
direction; tests check both against closed forms.

The running margins ``a = D x`` are updated incrementally (``a ← a + s g``) and
``‖x‖²`` is recomputed each step. Float32 rounding lets a sample sit about
``1e-7`` outside a face it lies on; the chord formulas hold for any ``x``, so a
point just outside is pulled back in on its next move, and such steps are
counted in ``num_infeasible``.

Warm starts (:func:`restart_points`). The study adds one constraint per
iteration, so the previous iteration's samples (uniform on the old ``V``) that
satisfy *all* current constraints strictly are uniform on the new ``V``;
``C`` chain starts are drawn among them by systematic resampling (distinct
points when there are at least ``C``, balanced repeats otherwise). If none
does, the new ``V`` holds less than about 1/N of the old one (rare for a
noiseless expert: the true ``w*`` lies in a part holding a fraction ``p`` of
``V`` with probability ``p``, so with i.i.d. samples this happens with
probability at most about ``2/(e N)`` per query), and a guaranteed fallback is
used: :func:`max_margin_direction` finds the max-margin direction ``ŵ`` of the
cone (the minimum-norm point of the convex hull of the unit normals
``d_i/‖d_i‖``; by Gordan's alternative it is non-zero exactly when the cone has
an interior, and then ``⟨ŵ, d_i⟩ > 0`` for every ``i``), and each start is a
previous sample ``x`` moved toward the centre ``c = ½ ŵ`` past the point where
the segment enters ``V``:

    λ* = max( max_{i: a_i < 0} −a_i / (⟨c, d_i⟩ − a_i),  (‖x‖ − 1)₊ / (‖x‖ − ½) ),
    start = (1 − λ) x + λ c,   λ = (1 + λ*)/2 ∈ [½, 1),

which is strictly inside ``V``: each halfspace constraint is affine along the
segment, positive at ``c`` and non-negative from ``λ*`` on, so positive beyond
it, and ``‖start‖ ≤ (1 − λ)‖x‖ + λ/2 < 1``. The
starts stay as diverse as the previous samples, but they are not yet
``Uniform(V)``: only the steps of that call spread them (``used_fallback``
says when). When no strictly feasible
point is found (contradictory constraints: ``V`` is empty or flat, or thinner
than ``fallback_iters`` resolves), ``empty`` is set; nothing raises.

Selection rules of the study: :func:`select_eeus` (argmax of eEUS),
:func:`select_random` and :func:`select_max_coord` (largest ``‖u‖_∞``); all
exclude the points already queried and return ``-1`` when none is left.

Everything here handles *one* run; batch runs with ``jax.vmap``, or with
``jax.lax.map(..., batch_size=2)``, which keeps each run's arrays in cache
and made :func:`select_eeus` about twice as fast as ``vmap`` over 101 runs on a
2-core CPU. Shapes and static settings are validated eagerly with
``ValueError``; nothing raises inside ``jit``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from april_jax._checks import check_int, float_dtype

__all__ = [
    "DEFAULT_CHUNK",
    "DIRECTIONS",
    "FALLBACK_RADIUS",
    "HitAndRunResult",
    "MaxMargin",
    "Restart",
    "SamplerConfig",
    "VersionSpaceSample",
    "eeus",
    "hit_and_run",
    "max_margin_direction",
    "restart_points",
    "sample_version_space",
    "select_eeus",
    "select_max_coord",
    "select_random",
    "uniform_ball",
]

Array = jax.Array

#: Direction laws of :func:`hit_and_run`: one uniform direction per step shared
#: by all chains, or one per chain and step. Both keep ``Uniform(V)`` invariant.
DIRECTIONS = ("shared", "independent")

#: Radius of the fallback centre ``c = FALLBACK_RADIUS · ŵ`` (strictly inside the
#: ball, so contracted starts are too).
FALLBACK_RADIUS = 0.5

#: Default block of samples in :func:`eeus`: blocks of about this many samples
#: keep the ``(block, M)`` utilities in cache (measured: 1.6 s instead of 3.6 s
#: per iteration for 101 runs at N = 10,000, M = 1,000, d = 100).
DEFAULT_CHUNK = 1000


# --------------------------------------------------------------------------- #
# Records.
# --------------------------------------------------------------------------- #


class HitAndRunResult(NamedTuple):
    """What :func:`hit_and_run` returns.

    Attributes:
      samples: ``(C, K, d)``, chain ``c``'s state after its ``k``-th recorded step
        (every ``thin``-th step after the burn-in).
      num_degenerate: ``()`` int32, chain-steps whose chord was empty or of zero
        length, so the chain stayed where it was (a point at a vertex, or a
        start outside ``V`` whose line misses it).
      num_infeasible: ``()`` int32, chain-steps that began at a point violating
        an active constraint or the ball (rounding at a face, or a bad start).
    """

    samples: Array
    num_degenerate: Array
    num_infeasible: Array


class MaxMargin(NamedTuple):
    """The max-margin (Chebyshev) direction of the cone ``{w : ⟨w, d_i⟩ ≥ 0}``.

    Attributes:
      point: ``(d,)``, a unit vector ``ŵ`` maximising ``min_i ⟨ŵ, d_i⟩/‖d_i‖`` (as
        found in the iterations allowed); zeros when no row is active.
      margin: ``()``, ``min_i ⟨ŵ, d_i⟩/‖d_i‖`` over the active rows, the sine of
        the angle from ``ŵ`` to the nearest face (1 with no active row).
      feasible: ``()`` bool, ``⟨ŵ, d_i⟩ > 0`` for every active row, i.e.
        ``½ ŵ`` is strictly inside ``V``.
    """

    point: Array
    margin: Array
    feasible: Array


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
      num_degenerate, num_infeasible: from the :class:`HitAndRunResult`.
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

    Why the defaults (N = C = 10,000 chains of one record each, 11 steps per
    call: 1.1·10⁵ chain-steps). The warm starts are already ``Uniform(V)`` (the
    previous samples that satisfy the new constraint), so the steps only have
    to separate repeated starts and decorrelate the population; one chain per
    sample keeps every lineage apart. Measured along 100-query eEUS studies
    (queries chosen with a long-run reference sampler; 10⁵ reference samples
    at t = 5, 20, 50, 99), the RMS error over the pool of
    ``eEUS(u) − eEUS(u_best)`` was 0.8–1.4× that of 10,000 independent samples
    at d = 10, 1.05–2.0× at d = 20, 1.0–2.4× at d = 50 and 1.1–2.6× at d = 100
    (an effective sample size of about N/ratio²), worst at t = 5, when the
    first even splits of the ball leave many repeated starts. At half the cost
    (5000 chains × 2 records 5 steps apart) it was 1.05–3.1×, with a 7× spike
    at d = 100 just after a query that kept ~1 % of ``V``; 1000 chains × 10
    records (6·10⁴ chain-steps) gave 2.4–3.8× at d = 100. Hit-and-run needs of
    the order of ``d`` steps to forget a linear functional, so fewer, longer
    chains (many correlated records each) are the weaker use of the budget.
    ``tests/test_version_space.py`` checks the default against exact rejection
    samples (within 2×).

    Attributes:
      num_chains: C, parallel chains.
      samples_per_chain: K, recorded states per chain.
      burn_in: steps before the first record.
      thin: steps between records (and before the first one).
      directions: one of :data:`DIRECTIONS`.
      fallback_iters: iterations of :func:`max_margin_direction` in the fallback.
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
        _check_directions(self.directions, where)

    @property
    def num_samples(self) -> int:
        """N = num_chains · samples_per_chain."""
        return self.num_chains * self.samples_per_chain

    @property
    def num_steps(self) -> int:
        """Hit-and-run steps per chain and call."""
        return self.burn_in + self.thin * self.samples_per_chain


# --------------------------------------------------------------------------- #
# Validation (eager, before anything is traced).
# --------------------------------------------------------------------------- #


def _check_directions(directions: Any, where: str) -> None:
    if directions not in DIRECTIONS:
        raise ValueError(f"{where}: directions must be one of {DIRECTIONS}, got {directions!r}")


def _check_matrix(name: str, x: Any, where: str, cols: int | None = None) -> tuple[int, int]:
    shape = np.shape(x)
    if len(shape) != 2 or shape[0] < 1 or shape[1] < 1:
        raise ValueError(
            f"{where}: {name} must be a (rows, d) matrix with rows, d >= 1, got shape {shape}"
        )
    if cols is not None and shape[1] != cols:
        raise ValueError(f"{where}: {name} must have d={cols} columns, got shape {shape}")
    return shape


def _check_bool_vector(name: str, x: Any, n: int, where: str) -> None:
    if np.shape(x) != (n,):
        raise ValueError(f"{where}: {name} must have shape ({n},), got {np.shape(x)}")
    if jnp.result_type(x) != jnp.bool_:
        raise ValueError(f"{where}: {name} must be boolean, got dtype {jnp.result_type(x)}")


def _check_constraints(diffs: Any, mask: Any, where: str) -> tuple[int, int]:
    t, d = _check_matrix("diffs", diffs, where)
    _check_bool_vector("mask", mask, t, where)
    return t, d


# --------------------------------------------------------------------------- #
# Building blocks.
# --------------------------------------------------------------------------- #


def _active_rows(diffs: Array, mask: Array, dtype) -> tuple[Array, Array]:
    """Rows with the masked ones zeroed (NaN-safe) and the active-row mask."""
    rows = jnp.where(mask[:, None], jnp.asarray(diffs), 0).astype(dtype)
    active = mask & jnp.any(rows != 0, axis=1)
    return rows, active


def uniform_ball(key: Array, num: int, dim: int, dtype=jnp.float32) -> Array:
    """``num`` exact samples of the uniform law on the unit ``dim``-ball, ``(num, dim)``.

    ``w = U^{1/d} z/‖z‖`` with ``z ~ N(0, I)``, ``U ~ U(0, 1)``: the direction is
    uniform and ``P(‖w‖ ≤ r) = r^d``. This is ``V`` before any constraint, the
    ``previous`` samples of the study's first iteration.
    """
    check_int("num", num, 1, "uniform_ball")
    check_int("dim", dim, 1, "uniform_ball")
    k_dir, k_rad = jax.random.split(key)
    z = jax.random.normal(k_dir, (num, dim), dtype)
    radius = jax.random.uniform(k_rad, (num, 1), dtype) ** (1.0 / dim)
    return radius * z / jnp.linalg.norm(z, axis=1, keepdims=True)


def _direction(key: Array, rows: Array, num_chains: int, dim: int, shared: bool, dtype):
    """A unit direction ``e`` and its projections ``g = D e``: ``(d,), (t_max,)`` when
    shared, else ``(C, d), (C, t_max)``."""
    z = jax.random.normal(key, (dim,) if shared else (num_chains, dim), dtype)
    e = z / jnp.linalg.norm(z, axis=-1, keepdims=True)
    return e, e @ rows.T


def _step(state, key: Array, rows: Array, active: Array, shared: bool):
    """One hit-and-run step of all chains (see the module docstring).

    ``state`` carries this step's direction ``(e, g)``, drawn at the end of the
    previous step (it does not depend on the chains).
    """
    x, a, e, g, n_degenerate, n_infeasible = state
    num_chains, dim = x.shape
    k_dir, k_s = jax.random.split(key)
    e_row = e[None, :] if shared else e  # (1 or C, d)
    g_row = g[None, :] if shared else g  # (1 or C, t_max)
    # Ball: s² + 2bs + c ≤ 0, roots from the cancellation-free pair (q, c/q).
    b = x @ e if shared else jnp.sum(x * e, axis=1)
    c = jnp.sum(x * x, axis=1) - 1.0
    disc = b * b - c
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    q = -(b + jnp.where(b >= 0, root, -root))
    other = jnp.where(q != 0, c / jnp.where(q != 0, q, 1.0), 0.0)
    lo = jnp.minimum(q, other)
    hi = jnp.maximum(q, other)
    # Halfspaces: a_i + s g_i ≥ 0 bounds s below by −a_i/g_i where g_i > 0 and
    # above where g_i < 0. As multiply-adds: min_i (a_i m_i + c_i) with
    # m_i = ±1/g_i on the rows that bound that side and (m_i, c_i) = (0, +∞) elsewhere.
    act = active[None, :]
    inv_g = 1.0 / jnp.where(g_row != 0, g_row, 1.0)
    up = act & (g_row > 0)
    down = act & (g_row < 0)
    lower = -jnp.min(a * jnp.where(up, inv_g, 0.0) + jnp.where(up, 0.0, jnp.inf), axis=1)
    upper = jnp.min(a * jnp.where(down, -inv_g, 0.0) + jnp.where(down, 0.0, jnp.inf), axis=1)
    lo = jnp.maximum(lo, lower)
    hi = jnp.minimum(hi, upper)
    moves = (disc >= 0) & (hi > lo)
    u = jax.random.uniform(k_s, (num_chains,), x.dtype)
    s = jnp.where(moves, lo + u * (hi - lo), 0.0)
    # a_i < 0 on a row that bounds this line shows as lower > 0 or upper < 0.
    infeasible = (c > 0) | (lower > 0) | (upper < 0)
    x = x + s[:, None] * e_row
    a = a + s[:, None] * g_row
    e, g = _direction(k_dir, rows, num_chains, dim, shared, x.dtype)
    return (
        x, a, e, g,
        n_degenerate + jnp.sum(~moves, dtype=jnp.int32),
        n_infeasible + jnp.sum(infeasible, dtype=jnp.int32),
    )


def _run_chains(key, rows, active, start, num_records, thin, burn_in, shared) -> HitAndRunResult:
    x = jnp.asarray(start, rows.dtype)
    num_chains, dim = x.shape
    zero = jnp.zeros((), jnp.int32)
    k_first, key = jax.random.split(key)
    e, g = _direction(k_first, rows, num_chains, dim, shared, x.dtype)
    state = (x, x @ rows.T, e, g, zero, zero)

    def one(i, state):
        return _step(state, jax.random.fold_in(key, i), rows, active, shared)

    state = lax.fori_loop(0, burn_in, one, state)

    def record(state, j):
        first = burn_in + j * thin
        state = lax.fori_loop(first, first + thin, one, state)
        return state, state[0]

    state, states = lax.scan(record, state, jnp.arange(num_records))
    return HitAndRunResult(jnp.swapaxes(states, 0, 1), state[4], state[5])


@functools.partial(jax.jit, static_argnames=("num_records", "thin", "burn_in", "shared"))
def _hit_and_run(key, diffs, mask, start, *, num_records, thin, burn_in, shared):
    rows, active = _active_rows(diffs, mask, float_dtype(start))
    return _run_chains(key, rows, active, start, num_records, thin, burn_in, shared)


def hit_and_run(
    key: Array,
    diffs: Array,
    mask: Array,
    start: Array,
    num_steps: int,
    *,
    thin: int = 1,
    burn_in: int = 0,
    directions: str = "shared",
) -> HitAndRunResult:
    """Parallel hit-and-run chains on ``V = {‖w‖ ≤ 1, ⟨w, d_i⟩ ≥ 0}``.

    Each step draws a direction ``e`` uniform on the sphere (shared by all
    chains, or one per chain), intersects the line ``x + s e`` with the ball and
    the active halfspaces in closed form (module docstring) and moves to
    ``s ~ U[lo, hi)``. An empty or zero-length chord leaves the chain in place.

    Args:
      key: a PRNG key.
      diffs: ``(t_max, d)`` constraint rows ``d_i`` (masked rows may hold anything).
      mask: ``(t_max,)`` bool, the real rows.
      start: ``(C, d)`` strictly feasible starts (e.g. :func:`restart_points`);
        a start outside ``V`` moves into it once its line meets ``V``
        (``num_infeasible`` counts the steps until then).
      num_steps: steps after the burn-in, a multiple of ``thin`` (static, >= 1).
      thin: record every ``thin``-th state (static, >= 1).
      burn_in: unrecorded steps first (static, >= 0).
      directions: one of :data:`DIRECTIONS` (static).

    Returns:
      A :class:`HitAndRunResult`; ``samples`` is ``(C, num_steps // thin, d)``.
    """
    where = "hit_and_run"
    _, d = _check_constraints(diffs, mask, where)
    _check_matrix("start", start, where, cols=d)
    check_int("num_steps", num_steps, 1, where)
    check_int("thin", thin, 1, where)
    check_int("burn_in", burn_in, 0, where)
    _check_directions(directions, where)
    if num_steps % thin:
        raise ValueError(f"{where}: num_steps ({num_steps}) must be a multiple of thin ({thin})")
    return _hit_and_run(
        key, diffs, mask, start, num_records=num_steps // thin, thin=thin, burn_in=burn_in,
        shared=directions == "shared",
    )


# --------------------------------------------------------------------------- #
# A strictly feasible point: the max-margin direction.
# --------------------------------------------------------------------------- #


def _project_simplex(v: Array, active: Array) -> Array:
    """Euclidean projection of ``v`` onto ``{α ≥ 0, Σα = 1, α_i = 0 off active}``."""
    n = v.shape[0]
    z = jnp.where(active, v, -jnp.inf)
    s = -jnp.sort(-z)  # descending; inactive entries last
    valid = jnp.isfinite(s)
    cums = jnp.cumsum(jnp.where(valid, s, 0.0))
    k = jnp.arange(1, n + 1, dtype=v.dtype)
    ok = valid & (s * k > cums - 1.0)
    rho = jnp.maximum(jnp.max(jnp.where(ok, jnp.arange(1, n + 1), 0)), 1)
    theta = (cums[rho - 1] - 1.0) / rho.astype(v.dtype)
    return jnp.where(active, jnp.maximum(v - theta, 0.0), 0.0)


def _max_margin(rows: Array, active: Array, num_iters: int) -> MaxMargin:
    """FISTA (with gradient restarts) on ``min_{α ∈ simplex} ½‖Nᵀα‖²``."""
    dtype = rows.dtype
    norms = jnp.linalg.norm(rows, axis=1)
    unit = jnp.where(active[:, None], rows / jnp.where(active, norms, 1.0)[:, None], 0.0)
    gram = unit @ unit.T
    lipschitz = jnp.maximum(jnp.max(jnp.sum(jnp.abs(gram), axis=1)), 1.0)  # Gershgorin bound
    count = jnp.sum(active)
    alpha0 = jnp.where(active, 1.0 / jnp.maximum(count, 1).astype(dtype), 0.0)

    def margin_of(alpha):
        q_alpha = gram @ alpha
        norm = jnp.sqrt(jnp.maximum(alpha @ q_alpha, 0.0))
        worst = jnp.min(jnp.where(active, q_alpha, jnp.inf))
        return jnp.where(norm > 0, worst / jnp.where(norm > 0, norm, 1.0), -jnp.inf)

    def body(_, state):
        alpha, prev, momentum, best, best_margin = state
        nxt = (1.0 + jnp.sqrt(1.0 + 4.0 * momentum * momentum)) / 2.0
        y = alpha + ((momentum - 1.0) / nxt) * (alpha - prev)
        new = _project_simplex(y - (gram @ y) / lipschitz, active)
        restart = jnp.dot(y - new, new - alpha) > 0
        margin = margin_of(new)
        better = margin > best_margin
        return (
            new,
            alpha,
            jnp.where(restart, jnp.ones((), dtype), nxt),
            jnp.where(better, new, best),
            jnp.where(better, margin, best_margin),
        )

    state = (alpha0, alpha0, jnp.ones((), dtype), alpha0, margin_of(alpha0))
    best = lax.fori_loop(0, num_iters, body, state)[3]
    z = unit.T @ best
    norm = jnp.linalg.norm(z)
    point = jnp.where(norm > 0, z / jnp.where(norm > 0, norm, 1.0), 0.0)
    point = jnp.where(count > 0, point, 0.0)
    cosines = unit @ point
    margin = jnp.where(count > 0, jnp.min(jnp.where(active, cosines, jnp.inf)), jnp.ones((), dtype))
    feasible = jnp.all(jnp.where(active, rows @ point > 0, True))
    return MaxMargin(point, margin, feasible)


@functools.partial(jax.jit, static_argnames=("num_iters",))
def _max_margin_direction(diffs, mask, *, num_iters):
    rows, active = _active_rows(diffs, mask, float_dtype(diffs))
    return _max_margin(rows, active, num_iters)


def max_margin_direction(diffs: Array, mask: Array, num_iters: int = 200) -> MaxMargin:
    """The direction deepest inside the cone ``{w : ⟨w, d_i⟩ ≥ 0}``.

    With unit normals ``n_i = d_i/‖d_i‖`` and ``z* = argmin {‖z‖ : z ∈ conv{n_i}}``
    (dual: ``min_{α ∈ simplex} ½ αᵀ(N Nᵀ)α``, ``z = Nᵀα``, solved by FISTA),
    ``ŵ = z*/‖z*‖`` maximises ``min_i ⟨ŵ, n_i⟩`` over unit vectors and
    ``⟨z*, n_i⟩ ≥ ‖z*‖² > 0`` for all ``i`` whenever the cone has an interior;
    ``z* = 0`` exactly when it has none (Gordan). The best iterate of
    ``num_iters`` is returned, with ``feasible`` checked on the rows themselves.

    Args:
      diffs: ``(t_max, d)`` constraint rows.
      mask: ``(t_max,)`` bool, the real rows.
      num_iters: FISTA iterations (static, >= 1).

    Returns:
      A :class:`MaxMargin`.
    """
    _check_constraints(diffs, mask, "max_margin_direction")
    check_int("num_iters", num_iters, 1, "max_margin_direction")
    return _max_margin_direction(diffs, mask, num_iters=num_iters)


# --------------------------------------------------------------------------- #
# Warm starts and the sampler of the study.
# --------------------------------------------------------------------------- #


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
        mm = _max_margin(rows, active, fallback_iters)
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
    rows, active = _active_rows(diffs, mask, float_dtype(previous))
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
    (module docstring), which is strictly inside ``V`` whenever
    :func:`max_margin_direction` finds a strictly feasible direction; otherwise
    ``empty`` is set.

    Args:
      key: a PRNG key.
      previous: ``(P, d)`` samples of the previous version space (first
        iteration: :func:`uniform_ball`).
      diffs: ``(t_max, d)`` constraint rows, the new one included.
      mask: ``(t_max,)`` bool, the real rows.
      num_chains: C (static, >= 1).
      fallback_iters: iterations of the max-margin solver (static, >= 1).

    Returns:
      A :class:`Restart` with ``points`` ``(C, d)``.
    """
    where = "restart_points"
    _, d = _check_constraints(diffs, mask, where)
    _check_matrix("previous", previous, where, cols=d)
    check_int("num_chains", num_chains, 1, where)
    check_int("fallback_iters", fallback_iters, 1, where)
    return _restart_points(key, previous, diffs, mask, num_chains=num_chains, fallback_iters=fallback_iters)


@functools.partial(jax.jit, static_argnames=("config",))
def _sample_version_space(key, diffs, mask, previous, *, config):
    rows, active = _active_rows(diffs, mask, float_dtype(previous))
    k_start, k_run = jax.random.split(key)
    rs = _restart(k_start, previous, rows, active, config.num_chains, config.fallback_iters)
    hr = _run_chains(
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
        :func:`uniform_ball`).
      config: a :class:`SamplerConfig` (static).

    Returns:
      A :class:`VersionSpaceSample`; ``samples`` is ``(config.num_samples, d)``.
    """
    where = "sample_version_space"
    _, d = _check_constraints(diffs, mask, where)
    _check_matrix("previous", previous, where, cols=d)
    if not isinstance(config, SamplerConfig):
        raise ValueError(f"{where}: config must be a SamplerConfig, got {type(config).__name__}")
    return _sample_version_space(key, diffs, mask, previous, config=config)


# --------------------------------------------------------------------------- #
# eEUS and the selection rules.
# --------------------------------------------------------------------------- #


def _check_pool(pool: Any, u_best: Any, where: str) -> tuple[int, int]:
    m, d = _check_matrix("pool", pool, where)
    if np.shape(u_best) != (d,):
        raise ValueError(f"{where}: u_best must have shape ({d},), got {np.shape(u_best)}")
    return m, d


@functools.partial(jax.jit, static_argnames=("chunk_size",))
def _eeus(samples, pool, u_best, *, chunk_size):
    dtype = jnp.promote_types(float_dtype(samples), float_dtype(pool))
    samples = jnp.asarray(samples, dtype)
    pool = jnp.asarray(pool, dtype)
    u_best = jnp.asarray(u_best, dtype)
    num = samples.shape[0]

    def block_sum(w):  # (n, d) -> (M,): Σ_w max(<w, u>, <w, u_best>)
        return jnp.sum(jnp.maximum(w @ pool.T, (w @ u_best)[:, None]), axis=0)

    if chunk_size >= num:
        return block_sum(samples) / num
    blocks = samples.reshape(num // chunk_size, chunk_size, samples.shape[1])
    total, _ = lax.scan(lambda acc, w: (acc + block_sum(w), None), jnp.zeros(pool.shape[0], dtype), blocks)
    return total / num


def eeus(samples: Array, pool: Array, u_best: Array, *, chunk_size: int | None = None) -> Array:
    """Empirical expected utility of selection of every pool point, ``(M,)``.

        eEUS(u) = (1/N) Σ_n max(⟨w_n, u⟩, ⟨w_n, u_best⟩),   w_n ~ Uniform(V),

    the paper's Eq. (eus) estimated with N samples: ``max`` picks the utility
    of whichever of ``u`` and ``u_best`` wins under ``w``. One ``(N, d) × (d, M)``
    product.

    Args:
      samples: ``(N, d)`` samples of the version space.
      pool: ``(M, d)`` candidate points.
      u_best: ``(d,)`` the current best point.
      chunk_size: static, a divisor of N: the samples are processed
        ``chunk_size`` at a time (a ``lax.scan``), so that no ``(N, M)`` matrix
        is formed (under ``jax.vmap`` over R runs that would be ``R · N · M``
        floats). Default: the largest divisor of N up to :data:`DEFAULT_CHUNK`
        (all N at once if that divisor is below a tenth of it).

    Returns:
      ``(M,)`` eEUS values.
    """
    where = "eeus"
    n, d = _check_matrix("samples", samples, where)
    _check_matrix("pool", pool, where, cols=d)
    _check_pool(pool, u_best, where)
    return _eeus(samples, pool, u_best, chunk_size=_resolve_chunk(chunk_size, n, where))


def _resolve_chunk(chunk_size: Any, n: int, where: str) -> int:
    if chunk_size is None:  # the largest divisor of n up to DEFAULT_CHUNK, if not tiny
        best = max(c for c in range(1, min(n, DEFAULT_CHUNK) + 1) if n % c == 0)
        return best if best >= DEFAULT_CHUNK // 10 else n
    check_int("chunk_size", chunk_size, 1, where)
    if chunk_size < n and n % chunk_size:
        raise ValueError(f"{where}: chunk_size ({chunk_size}) must divide the number of samples ({n})")
    return min(chunk_size, n)


def _argmax_unqueried(scores: Array, queried_mask: Array) -> Array:
    """Index of the largest unqueried score (lowest on ties), -1 if none is left."""
    scores = jnp.where(queried_mask, -jnp.inf, scores)
    index = jnp.argmax(scores).astype(jnp.int32)
    return jnp.where(jnp.all(queried_mask), jnp.int32(-1), index)


@functools.partial(jax.jit, static_argnames=("chunk_size", "screen", "finalists"))
def _select_eeus(samples, pool, u_best, queried_mask, *, chunk_size, screen, finalists):
    if screen is None:
        return _argmax_unqueried(_eeus(samples, pool, u_best, chunk_size=chunk_size), queried_mask)
    num, dim = samples.shape
    coarse = samples.reshape(screen, num // screen, dim)[:, 0]  # every (N/screen)-th sample
    rough = jnp.where(queried_mask, -jnp.inf, _eeus(coarse, pool, u_best, chunk_size=screen))
    _, top = lax.top_k(rough, finalists)
    fine = _eeus(samples, pool[top], u_best, chunk_size=chunk_size)
    fine = jnp.where(queried_mask[top], -jnp.inf, fine)
    best = top[jnp.argmax(fine)].astype(jnp.int32)
    return jnp.where(jnp.all(queried_mask), jnp.int32(-1), best)


def select_eeus(
    samples: Array,
    pool: Array,
    u_best: Array,
    queried_mask: Array,
    *,
    chunk_size: int | None = None,
    screen: int | None = None,
    finalists: int = 64,
) -> Array:
    """eEUS criterion: the unqueried pool point of largest :func:`eeus`.

    With ``screen=None`` (default) every pool point is scored with all N
    samples, an ``N × M × d`` product. With ``screen = n`` the argmax is taken in
    two stages: every ``(N/n)``-th sample scores the whole pool, and only its
    ``finalists`` best unqueried points are scored with all N samples, about
    ``(n + finalists·N/M)/N`` of the work. The result is the exact argmax
    whenever that argmax is among the finalists (ties among the finalists: the
    best-ranked by the screen).

    Args:
      samples, pool, u_best, chunk_size: as in :func:`eeus`.
      queried_mask: ``(M,)`` bool, the points already queried (excluded).
      screen: static; ``None`` or a divisor of N, the samples of the first stage.
      finalists: static, ``1 <= finalists <= M``, the points scored in full.

    Returns:
      ``()`` int32 index into ``pool`` (ties: the lowest), ``-1`` if every point
      has been queried.
    """
    where = "select_eeus"
    n, d = _check_matrix("samples", samples, where)
    m, _ = _check_matrix("pool", pool, where, cols=d)
    _check_pool(pool, u_best, where)
    _check_bool_vector("queried_mask", queried_mask, m, where)
    chunk_size = _resolve_chunk(chunk_size, n, where)
    if screen is not None:
        check_int("screen", screen, 1, where)
        if n % screen:
            raise ValueError(f"{where}: screen ({screen}) must divide the number of samples ({n})")
        check_int("finalists", finalists, 1, where)
        if finalists > m:
            raise ValueError(f"{where}: finalists must be <= the pool size {m}, got {finalists}")
    return _select_eeus(
        samples, pool, u_best, queried_mask, chunk_size=chunk_size, screen=screen, finalists=finalists
    )


@jax.jit
def _select_random(key, queried_mask):
    return _argmax_unqueried(jax.random.uniform(key, queried_mask.shape), queried_mask)


@jax.jit
def _select_max_coord(pool, queried_mask):
    return _argmax_unqueried(jnp.max(jnp.abs(pool), axis=1), queried_mask)


def select_random(key: Array, queried_mask: Array) -> Array:
    """Random criterion: a pool index uniform among the unqueried points.

    The argmax of i.i.d. uniforms over the unqueried points (uniform by symmetry).

    Args:
      key: a PRNG key.
      queried_mask: ``(M,)`` bool, the points already queried (excluded).

    Returns:
      ``()`` int32 index, ``-1`` if every point has been queried.
    """
    shape = np.shape(queried_mask)
    if len(shape) != 1 or shape[0] < 1:
        raise ValueError(f"select_random: queried_mask must have shape (M,) with M >= 1, got {shape}")
    _check_bool_vector("queried_mask", queried_mask, shape[0], "select_random")
    return _select_random(key, queried_mask)


def select_max_coord(pool: Array, queried_mask: Array) -> Array:
    """Max-Coord criterion: the unqueried point of largest ``‖u‖_∞`` (without replacement).

    Args:
      pool: ``(M, d)`` candidate points.
      queried_mask: ``(M,)`` bool, the points already queried (excluded).

    Returns:
      ``()`` int32 index (ties: the lowest), ``-1`` if every point has been queried.
    """
    m, _ = _check_matrix("pool", pool, "select_max_coord")
    _check_bool_vector("queried_mask", queried_mask, m, "select_max_coord")
    return _select_max_coord(pool, queried_mask)

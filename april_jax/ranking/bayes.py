"""A Bayesian acquisition family: a Laplace posterior on w, EUBO and Thompson.

AEUS (:mod:`april_jax.ranking.criteria`) approximates the expected utility of
selection with a RankSVM solution and 1/F. This module reads the same
quantity the modern way (issue 21; Lin et al. 2022, BoTorch's
``AnalyticExpectedUtilityOfBestOption``): a posterior over the utility
weights ``w`` learned from the expert's answers, and the expected utility of
the better of two options under it.

Model. Constraint ``i`` of a :class:`~april_jax.ranking.archive.Ranking` has the row
``d_i = u[winner_i] − u[loser_i]`` (masked rows are absent). The answers are
Bradley–Terry (logistic) comparisons and the prior is an isotropic Gaussian::

    P(winner_i ≻ loser_i | w) = σ(⟨w, d_i⟩ / s),       w ~ N(0, σ_p² I)

with ``s`` the ``temperature`` and ``σ_p`` the ``prior_scale``. Logistic
rather than probit: it is the answer model of the fallible teachers
(:class:`april_jax.methods.experts.BoltzmannExpert`, B-Pref's ``SimTeacher``
in :mod:`april_jax.methods.experts`), on the utility instead of the env's score, and it
is log-concave, so Newton's method on the MAP needs no line search in practice
(tests/ranking/test_eubo.py: converged in 20 steps up to σ_p / s = 60).
Only the ratio ``σ_p / s`` changes which candidate a criterion prefers:
scaling both by c scales ``w``, EUBO and every Thompson value by c.

Laplace approximation (:func:`laplace`). The negative log-posterior ::

    ψ(w) = −Σ_i log σ(⟨w, d_i⟩ / s) + ‖w‖² / (2 σ_p²)                  (1)

is strictly convex; its minimiser lies in the span of the rows, ``w =
(σ_p²/s) Dᵀ a``, so the Newton steps run in the t-dimensional space of the
margins ``z = D w / s`` (t ≤ N − 1 rows, t ≪ D): this is Rasmussen &
Williams' Algorithm 3.1 for GP classification with the linear kernel
``K = σ_p² D Dᵀ / s²`` — every step one t×t Cholesky of the well-conditioned
``B = I + W^½ K W^½``, ``W = diag(π_i (1 − π_i))``, ``π = σ(z)``. A fixed
number of steps from ``z = 0`` (static, so the shapes never change); the
record reports the gradient norm of (1) at the result. The Laplace
covariance is the inverse Hessian of (1) at the MAP, in Woodbury form::

    Σ = (σ_p⁻² I + Rᵀ R)⁻¹ = σ_p² I − σ_p⁴ Qᵀ Q,    R = W^½ D / s,  Q = L⁻¹ R,
    L Lᵀ = I + σ_p² R Rᵀ (= B)                                          (2)

so ``Var⟨w, x⟩ = σ_p² ‖x‖² − σ_p⁴ ‖Q x‖²`` costs one (t × D) product per
vector and Σ itself is never formed. Candidates' private dimensions
(``D' > D``, where archived vectors are 0) have no rows: there the posterior
is the prior, N(0, σ_p²) per coordinate, independent of the rest. With no
constraint (an empty or one-vector ranking) the posterior is the prior.

Cost of a fit: ``steps × O(t² D + t³)`` (the Gram matrix once, O(t² D)); of
EUBO after it, O(t D' + D') per trajectory; of a Thompson draw, O(t D').

All settings are validated at the Python boundary (a TypeError or
ValueError naming the setting and its range) before anything compiles;
``prior_scale`` and ``temperature`` may be arrays, traced too (swept under
``vmap``: a concrete array is checked, a traced one cannot be), ``newton_steps``
is static.
"""

from __future__ import annotations

import math
import numbers
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular
from jax.scipy.special import erfcx

from april_jax._checks import check_int, check_real, pytree_dataclass
from april_jax.ranking.archive import Ranking
from envs.base import check_concrete

PRIOR_SCALE = 1.0
"""Default σ_p: a unit Gaussian prior on each utility weight."""
TEMPERATURE = 0.1
"""Default s: a utility difference of 0.1 is answered the right way 73% of the time."""
NEWTON_STEPS = 20
"""Default Newton steps of the MAP (quadratic convergence; 20 is ample for t ≤ 80)."""


def _positive(name: str, value, where: str) -> None:
    """A finite number > 0: a Python or NumPy number, or an array (checked where concrete)."""
    if hasattr(value, "shape") and not isinstance(value, numbers.Number):
        check_concrete(name, value, minimum=0.0, strict=True, where=where)
    else:
        check_real(name, value, where, low=0.0, high=math.inf, low_open=True, high_open=True)


def _check(where: str, ranking, candidates, prior_scale, temperature, newton_steps,
           posterior=None) -> int:
    if not isinstance(ranking, Ranking):
        raise TypeError(f"{where}: ranking must be an april_jax.ranking.archive.Ranking, got "
                        f"{type(ranking).__name__}")
    if candidates is not None and (jnp.ndim(candidates) < 2
                                   or jnp.shape(candidates)[-1] < ranking.dim):
        raise ValueError(f"{where}: candidates must have shape (..., K, D') with D' >= the "
                         f"ranking's dimension {ranking.dim}, got {jnp.shape(candidates)}")
    if posterior is not None and not isinstance(posterior, Laplace):
        raise TypeError(f"{where}: posterior must be a Laplace (bayes.laplace(ranking)) or None, "
                        f"got {type(posterior).__name__}")
    _positive("prior_scale", prior_scale, where)
    _positive("temperature", temperature, where)
    return check_int("newton_steps", newton_steps, 1, where)


@pytree_dataclass
class Laplace:
    """The Laplace posterior N(mean, Σ) on ``w`` (Eq. (2) of the module docstring).

    Attributes (leading axes: any batch of rankings):
      mean: (..., D) the MAP of Eq. (1).
      factor: (..., t, D) ``Q = L⁻¹ W^½ D / s``; ``Σ = σ_p² I − σ_p⁴ QᵀQ``.
      chol: (..., t, t) ``L``, the Cholesky factor of ``I + σ_p² R Rᵀ``.
      prior_scale: (...) σ_p.
      objective: (...) ψ at the MAP (Eq. (1), without constants).
      grad_norm: (...) ‖∇ψ‖ at the MAP: the fit's residual.
      converged: (...) bool, ``grad_norm ≤ tol``.
    """

    mean: jax.Array
    factor: jax.Array
    chol: jax.Array
    prior_scale: jax.Array
    objective: jax.Array
    grad_norm: jax.Array
    converged: jax.Array

    @property
    def dim(self) -> int:
        return self.mean.shape[-1]

    def variance(self, x: jax.Array) -> jax.Array:
        """(...,) ``Var⟨w, x⟩ = xᵀ Σ x`` for x (..., D'), D' ≥ D (unbatched posterior).

        Float32 cancellation: the two terms of Eq. (2) lose about
        ``eps · σ_p² ‖x‖² / Var`` relative accuracy; clipped at 0.
        """
        s2 = self.prior_scale ** 2
        qx = x[..., :self.dim] @ self.factor.T
        return jnp.maximum(s2 * jnp.sum(x * x, axis=-1) - s2 * s2 * jnp.sum(qx * qx, axis=-1), 0.0)

    def covariance(self, dim: int | None = None) -> jax.Array:
        """(dim, dim) Σ, dense (for tests and small D; unbatched posterior)."""
        dim = self.dim if dim is None else dim
        s2 = self.prior_scale ** 2
        q = jnp.pad(self.factor, ((0, 0), (0, dim - self.dim)))
        return s2 * jnp.eye(dim, dtype=q.dtype) - s2 * s2 * q.T @ q

    def sample(self, key: jax.Array, dim: int | None = None) -> jax.Array:
        """(dim,) one draw of w ~ N(mean, Σ), zero-padded mean on dims ≥ D.

        Matheron's rule (the perturbation form of Eq. (2)): with
        ``w0 ~ N(0, σ_p² I)`` and ``e ~ N(0, I_t)``,
        ``w0 − σ_p² Rᵀ B⁻¹ (R w0 + e)`` has covariance exactly Σ; with
        ``Q = L⁻¹R`` it is ``w0 − σ_p² Qᵀ (Q w0 + L⁻¹ e)``, O(t D').
        """
        dim = self.dim if dim is None else dim
        k_w, k_e = jax.random.split(key)
        t = self.factor.shape[-2]
        sp = self.prior_scale
        w0 = sp * jax.random.normal(k_w, (dim,), self.mean.dtype)
        e = jax.random.normal(k_e, (t,), self.mean.dtype)
        v = self.factor @ w0[:self.dim] + solve_triangular(self.chol, e, lower=True)
        delta = w0.at[:self.dim].add(-sp * sp * (self.factor.T @ v))
        return delta.at[:self.dim].add(self.mean)


def laplace(ranking: Ranking, prior_scale=PRIOR_SCALE, temperature=TEMPERATURE,
            newton_steps: int = NEWTON_STEPS, tol: float = 1e-3) -> Laplace:
    """The Laplace posterior on ``w`` from one ranking's constraints (module docstring).

    Args:
      ranking: one run's :class:`~april_jax.ranking.archive.Ranking` (vmap for a batch);
        any count, an empty one included (the posterior is then the prior).
      prior_scale: σ_p > 0 of the prior N(0, σ_p² I).
      temperature: s > 0 of the likelihood σ(⟨w, d⟩ / s).
      newton_steps: Newton steps from ``w = 0`` (static, ≥ 1).
      tol: gradient-norm threshold of ``converged`` (> 0).
    Returns:
      :class:`Laplace` at the ranking's dimension D.
    Raises:
      TypeError: ``ranking`` not a Ranking; a setting not a number (a bool, a string).
      ValueError: a setting out of its range (or NaN); ``newton_steps`` not an integer >= 1.
    """
    newton_steps = _check("laplace", ranking, None, prior_scale, temperature, newton_steps)
    _positive("tol", tol, "laplace")
    rows = ranking.rows()                              # (t, D), 0 on masked rows
    mask = ranking.mask.astype(rows.dtype)
    sp = jnp.asarray(prior_scale, rows.dtype)
    s = jnp.asarray(temperature, rows.dtype)
    t = rows.shape[0]
    eye = jnp.eye(t, dtype=rows.dtype)
    k = (sp / s) ** 2 * (rows @ rows.T)                # prior covariance of z = D w / s

    def curvature(z):
        p = jax.nn.sigmoid(z)
        return mask * p * (1.0 - p), mask * (1.0 - p)  # W, ∇_z log-likelihood

    def newton(_, z):                                  # Rasmussen & Williams, Alg. 3.1
        w, g = curvature(z)
        sw = jnp.sqrt(w)
        chol = jnp.linalg.cholesky(eye + sw[:, None] * k * sw[None, :])
        b = w * z + g
        c = solve_triangular(chol, sw * (k @ b), lower=True)
        a = b - sw * solve_triangular(chol.T, c, lower=False)
        return k @ a, a

    def step(i, carry):
        return newton(i, carry[0])

    z, a = jax.lax.fori_loop(0, newton_steps, step, (jnp.zeros(t, rows.dtype),
                                                      jnp.zeros(t, rows.dtype)))
    mean = (sp * sp / s) * (a @ rows)                  # w = (σ_p²/s) Dᵀ a, so z = D w / s
    w, g = curvature(z)
    r = jnp.sqrt(w)[:, None] * rows / s
    chol = jnp.linalg.cholesky(eye + sp * sp * (r @ r.T))
    factor = solve_triangular(chol, r, lower=True)
    # ∇ψ(w) = w/σ_p² − Dᵀ g / s = Dᵀ (a − g) / s; ψ's prior term ‖w‖²/(2σ_p²) = aᵀKa/2.
    res = a - g
    grad_norm = jnp.sqrt(jnp.maximum(res @ (k @ res), 0.0)) / sp
    objective = jnp.sum(mask * jax.nn.softplus(-z)) + 0.5 * (a @ (k @ a))
    return Laplace(mean=mean, factor=factor, chol=chol, prior_scale=sp, objective=objective,
                   grad_norm=grad_norm, converged=grad_norm <= tol)


TEMPERATURES = tuple(float(t) for t in 10.0 ** np.linspace(-3.0, 1.0, 13))
"""The temperatures s that :func:`fit_temperature` chooses among (σ_p = 1): 10⁻³ to 10, 13
points, from answers that every fitted margin must satisfy to answers barely above chance."""


def log_evidence(posterior: Laplace) -> jax.Array:
    """(...) Laplace's approximation of the log marginal likelihood of the answers.

    ``log p(answers | σ_p, s) ≈ −ψ(ŵ) − ½ log|B|`` (Rasmussen & Williams, Eq. 3.32, in
    the margins' space: ψ of Eq. (1) at the MAP and ``B = L Lᵀ`` of Eq. (2)); 0 with no
    constraint. It compares settings fitted to the same answers: a temperature too low
    pays in ``ψ`` for an answer the others contradict, one too high in the likelihood
    of the answers that agree.

    Args:
      posterior: a :func:`laplace` fit (any batch).
    Returns:
      The log evidence, one per fit.
    """
    if not isinstance(posterior, Laplace):
        raise TypeError(f"log_evidence: posterior must be a Laplace (bayes.laplace(ranking)), "
                        f"got {type(posterior).__name__}")
    diag = jnp.diagonal(posterior.chol, axis1=-2, axis2=-1)
    return -posterior.objective - jnp.sum(jnp.log(diag), axis=-1)


def fit_temperature(ranking: Ranking, temperatures=TEMPERATURES, prior_scale=PRIOR_SCALE,
                    newton_steps: int = NEWTON_STEPS,
                    bayes_factor: float = 1.0) -> tuple[Laplace, jax.Array, jax.Array]:
    """The Laplace posterior at the temperature the answers make most probable (type-II ML).

    Each temperature s of ``temperatures`` is fitted (:func:`laplace`) and scored by its
    :func:`log_evidence`; the fit of the highest evidence is returned, or with
    ``bayes_factor`` B > 1 the fit of the *lowest* temperature whose evidence is within
    log B of the highest (the sharpest noise level the answers do not reject by a Bayes
    factor of B: the expert is trusted until the answers say otherwise). The answers' noise is
    thus inferred from the answers themselves, never set per env: answers that only a
    large ``‖w‖`` can all satisfy favour a higher temperature, under which a lone answer
    that contradicts the others is outvoted rather than fitted (issue 28's remedy 1).
    With no constraint every evidence is 0 and the first temperature is kept (the
    posterior is then the prior).

    Args:
      ranking: one run's :class:`~april_jax.ranking.archive.Ranking` (vmap for a batch).
      temperatures: the candidate temperatures, a non-empty sequence of numbers > 0.
      prior_scale: σ_p > 0 (only σ_p / s matters to the order of the fits' utilities).
      newton_steps: Newton steps per fit (static, ≥ 1).
      bayes_factor: B ≥ 1 (1: the highest evidence).
    Returns:
      ``(posterior, temperature, log_evidence)``: the chosen :class:`Laplace`, its
      temperature (), and every temperature's log evidence (G,).
    Raises:
      TypeError, ValueError: as :func:`laplace`; ``temperatures`` empty or not > 0.
    """
    grid = np.asarray(temperatures, dtype=np.float64).reshape(-1)
    if grid.size == 0 or not np.all(np.isfinite(grid)) or np.any(grid <= 0):
        raise ValueError(f"fit_temperature: temperatures must be a non-empty sequence of finite "
                         f"numbers > 0, got {temperatures!r}")
    newton_steps = _check("fit_temperature", ranking, None, prior_scale, 1.0, newton_steps)
    check_real("bayes_factor", bayes_factor, "fit_temperature", low=1.0, high=math.inf,
               high_open=True)
    temps = jnp.asarray(grid, jnp.float32)
    fits = jax.vmap(lambda s: laplace(ranking, prior_scale, s, newton_steps))(temps)
    ev = log_evidence(fits)
    near = ev >= jnp.max(ev) - math.log(bayes_factor)
    i = jnp.argmin(jnp.where(near, temps, jnp.inf))
    return jax.tree.map(lambda x: x[i], fits), temps[i], ev


class EUBOValue(NamedTuple):
    """EUBO of candidates with what it is made of (leading axes: candidates).

    Attributes:
      value: (...,) the mean over the K trajectories of E[max(⟨w, u⟩, ⟨w, u_best⟩)].
      improvement: (...,) its part that depends on the candidate,
        ``value − E⟨w, u_best⟩``: the mean over K of E[(⟨w, u − u_best⟩)⁺].
      log_improvement: (...,) ``log(improvement)``, computed without
        underflow (−inf only where every trajectory equals the best); the
        same order as ``value`` with full float resolution far below the
        best (the loop ranks by it, as BoTorch's LogEI does).
      per_trajectory: (..., K) E[(⟨w, u − u_best⟩)⁺] of each trajectory.
    """

    value: jax.Array
    improvement: jax.Array
    log_improvement: jax.Array
    per_trajectory: jax.Array


_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def _log_h(z: jax.Array) -> jax.Array:
    """``log(φ(z) + z Φ(z))`` for any z, without underflow (h is E[(Z + z)⁺], Z ~ N(0, 1)).

    ``z ≥ −1``: directly. ``−12 ≤ z < −1``: ``h = φ(z) (1 + z √(π/2) erfcx(−z/√2))``
    (relative error ~ eps z²). ``z < −12``: the asymptotic series
    ``h = φ(z) z⁻² (1 − 3 z⁻² + 15 z⁻⁴ − 105 z⁻⁶ + 945 z⁻⁸)`` (relative
    error < 2e-7). The switch at −12 also keeps away from
    ``jax.scipy.special.erfcx``'s float32 gap (jax 0.10.2: it returns 0 for
    arguments in [9.195, 9.419], i.e. z ≈ −13).
    """
    log_phi = -0.5 * z * z - _LOG_SQRT_2PI
    direct = jnp.log(jnp.maximum(jnp.exp(log_phi) + z * jax.scipy.stats.norm.cdf(z),
                                 jnp.finfo(z.dtype).tiny))
    zm = jnp.clip(z, -12.0, -1.0)
    mid = log_phi + jnp.log(jnp.maximum(1.0 + zm * math.sqrt(math.pi / 2) * erfcx(-zm / math.sqrt(2.0)),
                                        jnp.finfo(z.dtype).tiny))
    zi = 1.0 / jnp.minimum(z, -12.0) ** 2
    tail = log_phi + jnp.log(zi) + jnp.log1p(zi * (-3.0 + zi * (15.0 + zi * (-105.0 + 945.0 * zi))))
    return jnp.where(z >= -1.0, direct, jnp.where(z >= -12.0, mid, tail))


def eubo(ranking: Ranking, candidates: jax.Array, prior_scale=PRIOR_SCALE,
         temperature=TEMPERATURE, newton_steps: int = NEWTON_STEPS,
         posterior: Laplace | None = None) -> EUBOValue:
    """EUBO of candidates against the best demonstration, in closed form.

    For a trajectory's behaviour ``u`` and the best demonstration ``u_best``,
    under the Laplace posterior w ~ N(μ, Σ) the difference
    ``⟨w, u⟩ − ⟨w, u_best⟩ = ⟨w, x⟩``, ``x = u − u_best``, is Gaussian with
    mean ``m = ⟨μ, x⟩`` and variance ``v = xᵀΣx`` (Eq. (2)), so with
    ``E[max(a, b)] = E[b] + E[(a − b)⁺]`` and ``ς = √v``::

        EUBO(u) = ⟨μ, u_best⟩ + m Φ(m/ς) + ς φ(m/ς)     (= ⟨μ, u_best⟩ + m⁺ if ς = 0)

    exact under the Gaussian posterior; the only approximation is Laplace's
    (the logistic posterior replaced by the Gaussian at its mode). A
    candidate's value is the mean over its K trajectories. With no
    constraint, μ = 0 and Σ = σ_p² I: ``EUBO = σ_p ‖u − u_best‖ / √(2π)``,
    like AEUS's ``2‖u − u_best‖²`` the behaviour most unlike the best first.

    Args:
      ranking: one run's :class:`~april_jax.ranking.archive.Ranking` (vmap for a batch).
      candidates: (..., K, D') behaviour vectors, ``D' ≥ ranking.dim``
        (archived vectors are 0 on the candidates' private dimensions, where
        the posterior is the prior).
      prior_scale, temperature, newton_steps: the posterior's settings
        (:func:`laplace`); ignored with ``posterior``.
      posterior: the ranking's :func:`laplace`, when already fitted (the loop
        fits it once per query, outside the self-training search).
    Returns:
      :class:`EUBOValue`.
    Raises:
      TypeError, ValueError: as :func:`laplace`; ``candidates`` of the wrong
        shape, ``posterior`` not a :class:`Laplace`.

    Cost: the fit (:func:`laplace`), then O(t D') per trajectory.
    """
    _check("eubo", ranking, candidates, prior_scale, temperature, newton_steps, posterior)
    if posterior is None:
        posterior = laplace(ranking, prior_scale, temperature, newton_steps)
    dim = candidates.shape[-1]
    u_best = ranking.best_vector(dim)
    x = candidates - u_best.reshape((1,) * (candidates.ndim - 1) + (dim,))
    m = x[..., :posterior.dim] @ posterior.mean
    sd = jnp.sqrt(posterior.variance(x))
    pos = sd > 0
    z = m / jnp.where(pos, sd, 1.0)
    per = jnp.where(pos, m * jax.scipy.stats.norm.cdf(z) + sd * jax.scipy.stats.norm.pdf(z),
                    jnp.maximum(m, 0.0))
    log_per = jnp.where(pos, jnp.log(jnp.where(pos, sd, 1.0)) + _log_h(z),
                        jnp.log(jnp.maximum(m, 0.0)))
    k = candidates.shape[-2]
    improvement = jnp.mean(per, axis=-1)
    return EUBOValue(value=u_best[:posterior.dim] @ posterior.mean + improvement,
                     improvement=improvement,
                     log_improvement=jax.nn.logsumexp(log_per, axis=-1) - math.log(k),
                     per_trajectory=per)


def thompson(ranking: Ranking, candidates: jax.Array, key: jax.Array,
             prior_scale=PRIOR_SCALE, temperature=TEMPERATURE,
             newton_steps: int = NEWTON_STEPS, posterior: Laplace | None = None) -> jax.Array:
    """Thompson sampling: ``⟨w̃, u⟩`` for one posterior draw w̃, mean over K.

    One draw ``w̃ ~ N(μ, Σ)`` (:meth:`Laplace.sample`, O(t D')) per call,
    shared by every candidate: within one self-training search the key must
    stay fixed, so that all candidates are ranked by the same utility. The
    draw covers the private dimensions too (prior draws there); a private
    slot is a different new cluster for each trajectory, so these weights
    say, consistently within the call, whether visiting a first, second, …
    new cluster is good.

    Args:
      ranking, candidates, prior_scale, temperature, newton_steps, posterior:
        as :func:`eubo`.
      key: the draw's key (``jax.random.key``).
    Returns:
      (...,) the candidates' values.
    Raises:
      TypeError, ValueError: as :func:`eubo`; ``key`` not one PRNG key.
    """
    _check("thompson", ranking, candidates, prior_scale, temperature, newton_steps, posterior)
    dtype, shape = getattr(key, "dtype", None), jnp.shape(key) if hasattr(key, "shape") else None
    if not ((dtype is not None and jnp.issubdtype(dtype, jax.dtypes.prng_key) and shape == ())
            or (dtype == jnp.uint32 and shape == (2,))):  # a typed key, or a raw one
        raise TypeError(f"thompson: key must be one PRNG key (jax.random.key(seed)), got {key!r}")
    if posterior is None:
        posterior = laplace(ranking, prior_scale, temperature, newton_steps)
    w = posterior.sample(key, candidates.shape[-1])
    return jnp.mean(candidates @ w, axis=-1)


__all__ = ["EUBOValue", "Laplace", "TEMPERATURES", "eubo", "fit_temperature", "laplace",
           "log_evidence", "thompson"]

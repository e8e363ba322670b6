"""RankSVM on rows of large norm (N(0, 9) entries), against cvxpy in float64.

A user's env with unnormalised sensorimotor vectors gives such rows. Before
the exact active-set finish, float32 FISTA stopped at its cap on them
(``converged=False``, objective off by up to 1.8e-2 relative).
"""

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from april_jax import ranksvm

C = 100.0
TOL = ranksvm.DEFAULT_TOL


def _cvxpy(rows):
    """F* of (P) and its w, in float64 (Clarabel); skips the test without cvxpy."""
    cp = pytest.importorskip("cvxpy")
    w = cp.Variable(rows.shape[1])
    prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(w) + C * cp.sum(cp.pos(1 - rows @ w))))
    prob.solve(solver=cp.CLARABEL)
    return prob.value, w.value


def _rows(seed, t, d):
    return np.random.default_rng(seed).normal(0.0, 3.0, (t, d)).astype(np.float32)


# t ≤ D: the float32 margins can be certified (see the module docstring of
# ranksvm and benchmarks/ranksvm_large_norm.py for t > D, not separable, where
# the solver reports converged=False, in float64 too when t ≫ D).
CASES = [(3, 30), (10, 30), (30, 30), (30, 100), (60, 100), (30, 400), (60, 400)]


@pytest.mark.parametrize("t,d", CASES)
def test_solve_converges_on_large_norm_rows(t, d):
    rows = _rows(t * 1000 + d, t, d)
    sol = ranksvm.solve(jnp.asarray(rows), jnp.ones(t, bool), C)
    f_star, w_star = _cvxpy(np.float64(rows))
    assert bool(sol.converged)
    # The duality-gap guarantee: objective within gap of F*, gap ≤ tol·F.
    assert float(sol.gap) <= TOL * float(sol.objective)
    assert abs(float(sol.objective) - f_star) <= TOL * f_star + 1e-6 * f_star
    assert float(sol.dual_objective) <= f_star * (1 + 1e-6)
    # F is 1-strongly convex: ‖w − w*‖ ≤ sqrt(2·gap) (plus float32 rounding of w).
    err = np.linalg.norm(np.float64(sol.w) - w_star)
    assert err <= np.sqrt(2 * float(sol.gap)) + 1e-4 * np.linalg.norm(w_star)


def test_finish_off_reproduces_the_failure():
    """With ``finish_rounds=0`` (FISTA alone) the t = 60, D = 400 problem stops unconverged."""
    rows = _rows(60 * 1000 + 400, 60, 400)
    sol = ranksvm.solve(jnp.asarray(rows), jnp.ones(60, bool), C,
                        config=ranksvm.SolverConfig(finish_rounds=0))
    assert not bool(sol.converged)
    assert float(sol.gap) > TOL * float(sol.objective)


def test_masked_rows_and_warm_start_on_large_norm_rows():
    """Masked rows (here NaN) stay out; a warm start from a nearby problem converges too."""
    rows = _rows(7, 40, 120)
    mask = np.arange(40) < 33
    bad = rows.copy()
    bad[33:] = np.nan
    f_star, _ = _cvxpy(np.float64(rows[:33]))
    cold = ranksvm.solve(jnp.asarray(bad), jnp.asarray(mask), C)
    warm = ranksvm.solve(jnp.asarray(bad), jnp.asarray(mask), C,
                         alpha0=jnp.where(jnp.asarray(mask), 1e-3, 0.0))
    for sol in (cold, warm):
        assert bool(sol.converged)
        assert abs(float(sol.objective) - f_star) <= 2 * TOL * f_star
        assert np.all(np.asarray(sol.alpha)[33:] == 0)


@pytest.mark.parametrize("seed", [11, 12])
def test_more_rows_than_dimensions_never_claims_a_wrong_optimum(seed):
    """t > D, not separable: float32's margins round by more than the tolerance
    allows (about eps·Σ|Q_ij α_j| ≈ 1e-2 here), and with more free rows than
    dimensions the dual's solution is not unique. Converged or not, the
    record is honest: ``converged`` implies the objective is within the
    tolerance, and the gap bounds the error either way (float32 and float64)."""
    rows = _rows(seed, 60, 30)
    f_star, _ = _cvxpy(np.float64(rows))
    with jax.enable_x64(True):
        sol64 = ranksvm.solve(jnp.asarray(np.float64(rows)), jnp.ones(60, bool), C)
    sol32 = ranksvm.solve(jnp.asarray(rows), jnp.ones(60, bool), C)
    # float32's slack: F's own rounding, C·Σ_i eps·Σ_j|Q_ij α_j| ≈ 1e-3·F here.
    for sol, slack in ((sol32, 1e-3), (sol64, 1e-9)):
        obj, gap = float(sol.objective), float(sol.gap)
        if bool(sol.converged):
            assert gap <= TOL * obj
        assert obj - f_star <= gap + slack * f_star
        assert f_star - float(sol.dual_objective) >= -slack * f_star


@pytest.mark.parametrize("warm", ranksvm.WARM_STARTS)
def test_pairs_converge_on_large_norm_rows(warm):
    """AEUS's pair problems (work queue) on a large-norm archive, against cvxpy."""
    t, d, n = 30, 100, 5
    archive = _rows(3, t, d)
    new = _rows(4, n, d)
    mask = jnp.ones(t, bool)
    base = ranksvm.solve(jnp.asarray(archive), mask, C)
    pairs = ranksvm.solve_pairs(jnp.asarray(archive), mask, base.alpha, jnp.asarray(new), C,
                                slots=4, refill=2, warm=warm)
    for sign, part in ((1.0, pairs.plus), (-1.0, pairs.minus)):
        assert np.all(np.asarray(part.converged))
        for i in range(n):
            f_star, _ = _cvxpy(np.float64(np.vstack([archive, sign * new[i]])))
            assert abs(float(part.objective[i]) - f_star) <= TOL * f_star + 1e-6 * f_star


def test_finish_rounds_is_validated():
    with pytest.raises(ValueError, match="finish_rounds must be an int >= 0"):
        ranksvm.SolverConfig(finish_rounds=-1)
    with pytest.raises(ValueError, match="finish_rounds"):
        ranksvm.SolverConfig(finish_rounds=1.5)

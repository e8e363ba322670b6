"""RankSVM on rows of large norm (N(0, 9) entries), against cvxpy in float64.

A user's env with unnormalised sensorimotor vectors gives such rows. Before
the exact active-set finish, float32 FISTA stopped at its cap on them
(``converged=False``, objective off by up to 1.8e-2 relative). With more rows
than dimensions, not separable, FISTA and the finish stay unconverged (float64
too when t ≫ D); the D-space fallback (``SolverConfig.fallback_steps``) then
certifies them.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from april_jax.ranking import ranksvm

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


# t ≤ D: FISTA and the finish certify these (t > D, not separable, below).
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
                        config=ranksvm.SolverConfig(finish_rounds=0, fallback_steps=0))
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
    """t > D, not separable, FISTA and the finish alone (``fallback_steps=0``):
    float32's t-space margins round by more than the tolerance allows (about
    eps·Σ|Q_ij α_j| ≈ 1e-2 here), and with more free rows than dimensions the
    dual's solution is not unique. Converged or not, the record is honest:
    ``converged`` implies the objective is within the tolerance, and the gap
    bounds the error either way (float32 and float64)."""
    rows = _rows(seed, 60, 30)
    f_star, _ = _cvxpy(np.float64(rows))
    config = ranksvm.SolverConfig(fallback_steps=0)
    with jax.enable_x64(True):
        sol64 = ranksvm.solve(jnp.asarray(np.float64(rows)), jnp.ones(60, bool), C, config=config)
    sol32 = ranksvm.solve(jnp.asarray(rows), jnp.ones(60, bool), C, config=config)
    # float32's slack: F's own rounding, C·Σ_i eps·Σ_j|Q_ij α_j| ≈ 1e-3·F here.
    for sol, slack in ((sol32, 1e-3), (sol64, 1e-9)):
        obj, gap = float(sol.objective), float(sol.gap)
        if bool(sol.converged):
            assert gap <= TOL * obj
        assert obj - f_star <= gap + slack * f_star
        assert f_star - float(sol.dual_objective) >= -slack * f_star


# t > D, not separable: the D-space fallback's problems (issue 17).
WIDE = [(60, 30, 0), (60, 30, 1), (100, 30, 0), (200, 50, 0)]


def _check_against_cvxpy(sol, rows, f_star, w_star):
    """``sol`` solves the real ``rows`` (the first ``len(rows)``; any others are masked)."""
    t = len(rows)
    obj, gap = float(sol.objective), float(sol.gap)
    assert bool(sol.converged)
    assert gap <= TOL * obj
    assert abs(obj - f_star) <= TOL * f_star + 1e-6 * f_star
    assert float(sol.dual_objective) <= f_star * (1 + 1e-6)
    # The record describes its own w: F(w) and the margins, in D-space.
    w = np.float64(sol.w)
    assert abs(float(ranksvm.primal_objective(w, rows, np.ones(t, bool), C)) - obj) <= 1e-6 * obj
    np.testing.assert_allclose(np.float64(sol.margins)[:t], rows @ w, rtol=1e-5, atol=1e-4)
    alpha = np.float64(sol.alpha)[:t]
    assert np.all((alpha >= 0) & (alpha <= C))
    # F is 1-strongly convex: ‖w − w*‖ ≤ sqrt(2·(F(w) − F*)) ≤ sqrt(2·gap).
    assert np.linalg.norm(w - w_star) <= np.sqrt(2 * gap) + 1e-4 * np.linalg.norm(w_star)


@pytest.mark.parametrize("t,d,seed", WIDE)
def test_more_rows_than_dimensions_converge_in_float32(t, d, seed):
    rows = _rows(1000 * t + d + seed, t, d)
    before = ranksvm.solve(jnp.asarray(rows), jnp.ones(t, bool), C,
                           config=ranksvm.SolverConfig(fallback_steps=0))
    assert not bool(before.converged)  # FISTA and the finish alone do not certify it
    sol = ranksvm.solve(jnp.asarray(rows), jnp.ones(t, bool), C)
    assert sol.objective.dtype == jnp.float32
    assert int(sol.iterations) == int(before.iterations)  # FISTA's steps; the fallback's are not counted
    _check_against_cvxpy(sol, np.float64(rows), *_cvxpy(np.float64(rows)))


@pytest.mark.parametrize("t,d,seed", [(100, 30, 0), (200, 50, 0)])
def test_more_rows_than_dimensions_converge_in_float64(t, d, seed):
    """t ≫ D: FISTA and the finish stay unconverged in float64 too (the dual is
    degenerate); the fallback reaches the tolerance."""
    rows = np.float64(_rows(1000 * t + d + seed, t, d))
    with jax.enable_x64(True):
        x = jnp.asarray(rows)
        before = ranksvm.solve(x, jnp.ones(t, bool), C, config=ranksvm.SolverConfig(fallback_steps=0))
        sol = ranksvm.solve(x, jnp.ones(t, bool), C)
        assert sol.objective.dtype == jnp.float64
        assert not bool(before.converged)
        _check_against_cvxpy(sol, rows, *_cvxpy(rows))


def test_fallback_on_masked_rows_and_with_fewer_rows_than_dimensions():
    """Masked rows (NaN) stay out of the fallback; with t ≤ D (forced: FISTA
    capped, no finish) its t × t Newton system certifies the optimum too."""
    rows = _rows(100_030, 100, 30)
    bad = np.vstack([rows, np.full((12, 30), np.nan, np.float32)])
    mask = np.arange(112) < 100
    sol = ranksvm.solve(jnp.asarray(bad), jnp.asarray(mask), C)
    _check_against_cvxpy(sol, np.float64(rows), *_cvxpy(np.float64(rows)))
    assert np.all(np.asarray(sol.alpha)[100:] == 0) and np.all(np.asarray(sol.margins)[100:] == 0)
    narrow = _rows(5, 20, 60)
    capped = ranksvm.SolverConfig(max_iter=64, finish_rounds=0)
    alone = ranksvm.solve(jnp.asarray(narrow), jnp.ones(20, bool), C,
                          config=ranksvm.SolverConfig(max_iter=64, finish_rounds=0, fallback_steps=0))
    assert not bool(alone.converged)
    sol = ranksvm.solve(jnp.asarray(narrow), jnp.ones(20, bool), C, config=capped)
    _check_against_cvxpy(sol, np.float64(narrow), *_cvxpy(np.float64(narrow)))


def _assert_same_solution(x, y):
    """The fallback on and off are two differently compiled programs: XLA may fuse
    and order their reductions differently (and does, with the CPU's vector width),
    so equal maths gives results a few float32 ulps apart (8e-8 relative was seen on
    an AMD EPYC). 64 ulps of float32 (64 * 1.19e-7 = 7.6e-6) relative to the
    quantity's scale admits that reordering over the 60-term sums here and still
    fails on any real change of solution (which moves the objective by far more)."""
    x, y = np.asarray(x), np.asarray(y)
    if x.dtype == bool or np.issubdtype(x.dtype, np.integer):
        np.testing.assert_array_equal(x, y)
        return
    eps = np.finfo(np.float32).eps
    scale = max(float(np.max(np.abs(y), initial=0.0)), 1.0)
    np.testing.assert_allclose(x, y, rtol=64 * eps, atol=64 * eps * scale)


def test_fallback_leaves_converged_problems_unchanged():
    """A problem FISTA converges keeps its solution (to float32 reordering), alone
    and in a vmapped batch beside a problem that needs the fallback."""
    rng = np.random.default_rng(0)
    easy = rng.dirichlet(np.ones(30), (60, 2)).astype(np.float32)
    easy = easy[:, 0] - easy[:, 1]  # behaviour-like rows: differences on the simplex
    hard = _rows(60_030, 60, 30)
    batch = jnp.asarray(np.stack([easy, hard, 0.5 * easy]))
    mask = jnp.ones((3, 60), bool)
    off = ranksvm.SolverConfig(fallback_steps=0)
    for args in ((jnp.asarray(easy), mask[0]),):
        a, b = ranksvm.solve(*args, C), ranksvm.solve(*args, C, config=off)
        assert bool(a.converged)
        for x, y in zip(a, b):
            _assert_same_solution(x, y)
    on = jax.vmap(lambda d, m: ranksvm.solve(d, m, C))(batch, mask)
    alone = jax.vmap(lambda d, m: ranksvm.solve(d, m, C, config=off))(batch, mask)
    assert np.asarray(on.converged).tolist() == [True, True, True]
    assert np.asarray(alone.converged).tolist() == [True, False, True]
    for x, y in zip(on, alone):
        _assert_same_solution(np.asarray(x)[[0, 2]], np.asarray(y)[[0, 2]])


def test_fallback_vmap_equals_loop_and_jit_equals_no_jit():
    problems = [_rows(60_030, 60, 30), _rows(60_031, 60, 30), _rows(9, 60, 30)]
    mask = jnp.ones(60, bool)
    cs = jnp.asarray([100.0, 100.0, 20.0])
    batched = jax.vmap(ranksvm.solve)(jnp.asarray(np.stack(problems)), jnp.ones((3, 60), bool), cs)
    for i, rows in enumerate(problems):
        single = ranksvm.solve(jnp.asarray(rows), mask, cs[i])
        assert bool(single.converged) and bool(batched.converged[i])
        np.testing.assert_allclose(float(batched.objective[i]), float(single.objective), rtol=TOL)
        np.testing.assert_allclose(np.asarray(batched.w[i]), np.asarray(single.w), rtol=1e-3, atol=1e-3)
    # Eagerly (every loop a Python loop) on a small problem that needs the fallback.
    rows = jnp.asarray(_rows(5, 16, 6))
    cfg = ranksvm.SolverConfig(max_iter=64, finish_rounds=0)
    assert not bool(ranksvm.solve(rows, jnp.ones(16, bool), C,
                                  config=ranksvm.SolverConfig(max_iter=64, finish_rounds=0,
                                                              fallback_steps=0)).converged)
    jitted = jax.jit(lambda r: ranksvm.solve(r, jnp.ones(16, bool), C, config=cfg))(rows)
    with jax.disable_jit():
        eager = ranksvm.solve(rows, jnp.ones(16, bool), C, config=cfg)
    assert bool(jitted.converged) and bool(eager.converged)
    np.testing.assert_allclose(float(eager.objective), float(jitted.objective), rtol=TOL)
    np.testing.assert_allclose(np.asarray(eager.w), np.asarray(jitted.w), rtol=1e-3, atol=1e-3)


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
    with pytest.raises(ValueError, match="finish_rounds must be an integer >= 0"):
        ranksvm.SolverConfig(finish_rounds=-1)
    with pytest.raises(ValueError, match="finish_rounds"):
        ranksvm.SolverConfig(finish_rounds=1.5)


def test_fallback_steps_is_validated():
    with pytest.raises(ValueError, match="fallback_steps must be an integer >= 0"):
        ranksvm.SolverConfig(fallback_steps=-1)
    for bad in (2.0, True, "40"):
        with pytest.raises(ValueError, match="SolverConfig: fallback_steps"):
            ranksvm.SolverConfig(fallback_steps=bad)
    assert ranksvm.SolverConfig(fallback_steps=0).fallback_steps == 0

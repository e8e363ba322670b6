"""Tests for april_jax.ranking.ranksvm: against an independent QP solver, closed forms,
KKT conditions and invariances (masking, vmap, warm starts, no retracing)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32

from april_jax.ranking import ranksvm
from april_jax.ranking.ranksvm import single


def _cvxpy():
    """cvxpy, or a skip of the test that asked: only the comparisons with the
    independent solver need it, not the closed forms, invariances and checks."""
    return pytest.importorskip("cvxpy")


C = 100.0
REL_ERR = 1e-4  # the accuracy the solver promises at its default tolerance


# --------------------------------------------------------------------------- #
# Problem generators and the reference solver.
# --------------------------------------------------------------------------- #


def behaviours(rng, n, dim, lo=5, hi=20):
    """``n`` behaviour-like vectors: sparse, on the simplex (docs/design.md §2)."""
    u = np.zeros((n, dim))
    for k in range(n):
        m = int(rng.integers(min(lo, dim), min(hi, dim) + 1))
        idx = rng.choice(dim, m, replace=False)
        u[k, idx] = rng.dirichlet(np.ones(m))
    return u


def behaviour_rows(rng, t, dim, pool=41):
    """Rows ``u_a − u_b`` for random pairs ``a ≠ b`` from a pool of behaviours."""
    u = behaviours(rng, pool, dim)
    a = rng.integers(0, pool, t)
    b = (a + rng.integers(1, pool, t)) % pool
    return u[a] - u[b]


def gaussian_rows(rng, t, dim):
    """Gaussian rows of unit expected norm."""
    return rng.standard_normal((t, dim)) / np.sqrt(dim)


def reference(diffs, c=C):
    """F* and w* of problem (P) by cvxpy + Clarabel in float64 (the primal form)."""
    cp = _cvxpy()
    diffs = np.asarray(diffs, np.float64)
    w = cp.Variable(diffs.shape[1])
    hinge = cp.sum(cp.pos(1 - diffs @ w)) if diffs.shape[0] else 0
    problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(w) + c * hinge))
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    return problem.value, w.value


def reference_dual(diffs, c=C):
    """α* of the dual box QP by cvxpy + Clarabel in float64."""
    cp = _cvxpy()
    diffs = np.asarray(diffs, np.float64)
    q = diffs @ diffs.T
    a = cp.Variable(diffs.shape[0])
    problem = cp.Problem(
        cp.Maximize(cp.sum(a) - 0.5 * cp.quad_form(a, cp.psd_wrap(q))), [a >= 0, a <= c]
    )
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    return np.clip(a.value, 0.0, c)


def pad(diffs, capacity, dim, rng=None, garbage=0.0):
    """Embed ``(t, d)`` rows in a ``(capacity, dim)`` buffer; the rest is masked."""
    t, d = diffs.shape
    out = np.full((capacity, dim), garbage, np.float32)
    out[:, d:] = 0.0  # extra columns are zero for every row (they are not garbage)
    out[:t, :d] = diffs
    mask = np.zeros(capacity, bool)
    mask[:t] = True
    if rng is not None:
        perm = rng.permutation(capacity)
        out, mask = out[perm], mask[perm]
    return jnp.asarray(out), jnp.asarray(mask)


def rel_err(value, ref):
    return abs(float(value) - ref) / abs(ref)


def assert_kkt(sol, diffs, mask, w_ref, c=C, tol=ranksvm.DEFAULT_TOL):
    """Box feasibility, masking, w = Dᵀα, the gap identity and its bound on ‖w − w*‖."""
    alpha = np.asarray(sol.alpha, np.float64)
    mask = np.asarray(mask)
    rows = np.where(mask[:, None], np.asarray(diffs, np.float64), 0.0)
    assert np.all(alpha >= 0.0) and np.all(alpha <= c)
    assert np.all(alpha[~mask] == 0.0)
    w = np.asarray(sol.w, np.float64)
    scale = 1.0 + np.abs(alpha) @ np.abs(rows)
    np.testing.assert_array_less(np.abs(w - alpha @ rows), 1e-5 * scale)
    # margins are ⟨w, d_i⟩ on real rows
    np.testing.assert_allclose(
        np.asarray(sol.margins)[mask], (rows @ w)[mask], rtol=1e-4, atol=1e-4 * (1 + np.abs(w).sum())
    )
    f, g, gap = float(sol.objective), float(sol.dual_objective), float(sol.gap)
    assert gap >= 0.0
    assert g <= f + 1e-6 * abs(f)
    assert abs((f - g) - gap) <= 1e-5 * max(1.0, abs(f))
    assert gap <= tol * abs(f) * 1.0001 + 1e-7
    # The objective is F at the returned w, up to float32 rounding: evaluated here
    # independently, in float64 and in D-space from the float32 w (whose rounding,
    # weighted by C in the hinge, is most of the difference).
    f_direct = 0.5 * w @ w + c * np.sum(np.maximum(0.0, 1.0 - rows @ w)[mask])
    assert abs(f_direct - f) <= REL_ERR * max(1.0, abs(f))
    f_helper = float(ranksvm.primal_objective(jnp.asarray(w), jnp.asarray(rows), jnp.asarray(mask), c))
    assert abs(f_helper - f_direct) <= 1e-4 * max(1.0, abs(f))
    # F is 1-strongly convex: ½‖w − w*‖² ≤ F(w) − F* ≤ gap.
    assert np.linalg.norm(w - w_ref) <= np.sqrt(2.0 * gap * 1.01) + 1e-4 * (1 + np.linalg.norm(w_ref))
    # Complementary slackness against the reference margins: rows the optimum
    # leaves strictly outside the margin carry no weight, rows strictly inside
    # carry full weight (up to what the gap allows).
    m_ref = rows @ w_ref
    slack = np.sqrt(2.0 * gap * 1.01) * np.linalg.norm(rows, axis=1) + 1e-3
    outside = mask & (m_ref > 1.0 + 2 * slack)
    inside = mask & (m_ref < 1.0 - 2 * slack)
    budget = gap / np.maximum(slack, 1e-12) + 1e-3 * c
    assert np.all(alpha[outside] <= budget[outside])
    assert np.all(c - alpha[inside] <= budget[inside])


solve_batch = jax.jit(jax.vmap(ranksvm.solve))


# --------------------------------------------------------------------------- #
# Against the reference.
# --------------------------------------------------------------------------- #

# (t, D, kind): t ∈ [1, 128], D ∈ [2, 1024]
RANDOM_CASES = [
    (1, 2, "gauss"),
    (1, 1024, "behav"),
    (3, 2, "gauss"),
    (17, 5, "behav"),
    (40, 200, "behav"),
    (64, 64, "gauss"),
    (100, 10, "gauss"),
    (128, 1024, "behav"),
    (128, 300, "gauss"),
    (90, 25, "behav"),
    (25, 1000, "gauss"),
    (128, 40, "behav"),
]


def _random_problems():
    rng = np.random.default_rng(0)
    out = []
    for t, d, kind in RANDOM_CASES:
        rows = behaviour_rows(rng, t, d) if kind == "behav" else gaussian_rows(rng, t, d)
        out.append(rows)
    return out


def test_random_problems_match_cvxpy():
    problems = _random_problems()
    padded = [pad(p, 128, 1024) for p in problems]
    diffs = jnp.stack([x for x, _ in padded])
    masks = jnp.stack([m for _, m in padded])
    sols = solve_batch(diffs, masks)
    assert bool(jnp.all(sols.converged))
    for i, rows in enumerate(problems):
        f_ref, w_ref = reference(rows)
        sol = jax.tree_util.tree_map(lambda x: x[i], sols)
        assert rel_err(sol.objective, f_ref) <= REL_ERR, RANDOM_CASES[i]
        assert_kkt(sol, diffs[i], masks[i], np.pad(w_ref, (0, 1024 - w_ref.shape[0])))


def _hard_cases():
    rng = np.random.default_rng(1)
    cases = {}
    cases["nearly identical behaviours"] = behaviour_rows(rng, 40, 100) * 1e-4
    near = behaviours(rng, 1, 100)
    jitter = near + 1e-3 * np.abs(rng.standard_normal((41, 100))) * (near > 0)
    jitter /= jitter.sum(1, keepdims=True)
    cases["tiny differences, hinge active"] = jitter[1:] - jitter[:1]
    cases["more constraints than dimensions"] = behaviour_rows(rng, 128, 6, pool=10)
    half = behaviour_rows(rng, 32, 100)
    cases["contradictory pairs"] = np.concatenate([half, -half[:20]])
    cases["duplicated rows"] = np.concatenate([half, half, half[:10]])
    zeros = behaviour_rows(rng, 40, 100)
    zeros[::3] = 0.0
    cases["zero rows"] = zeros
    cases["mixed scales"] = behaviour_rows(rng, 40, 100) * np.exp(rng.uniform(-4, 1, (40, 1)))
    return cases


def test_hard_cases_match_cvxpy():
    cases = _hard_cases()
    names = list(cases)
    padded = [pad(cases[n], 128, 100) for n in names]
    diffs = jnp.stack([x for x, _ in padded])
    masks = jnp.stack([m for _, m in padded])
    sols = solve_batch(diffs, masks)
    for i, name in enumerate(names):
        f_ref, w_ref = reference(cases[name])
        sol = jax.tree_util.tree_map(lambda x: x[i], sols)
        assert bool(sol.converged), name
        assert rel_err(sol.objective, f_ref) <= REL_ERR, name
        assert_kkt(sol, diffs[i], masks[i], np.pad(w_ref, (0, 100 - w_ref.shape[0])))


def test_gap_vanishes_at_the_reference_optimum():
    rng = np.random.default_rng(2)
    rows = behaviour_rows(rng, 30, 60)
    alpha_ref = reference_dual(rows)
    f_ref, _ = reference(rows)
    start = jnp.asarray(alpha_ref, jnp.float32)
    sol = ranksvm.solve(jnp.asarray(rows, jnp.float32), jnp.ones(30, bool), alpha0=start)
    assert int(sol.iterations) == 0 and bool(sol.converged)
    assert float(sol.gap) <= 1e-5 * f_ref
    assert rel_err(sol.objective, f_ref) <= 1e-5
    assert rel_err(sol.dual_objective, f_ref) <= 1e-5


def test_float32_floor_is_reported_not_hidden():
    # Large-norm separable rows: F* ≈ 0.1 and C·(rounding of w) is ~1e-3 of it, so
    # float32 cannot certify 1e-4. The solver must stop and say so, not run to
    # max_iter or claim convergence; float64 then solves it.
    rng = np.random.default_rng(3)
    rows = rng.standard_normal((40, 200))
    f_ref, _ = reference(rows)
    sol = ranksvm.solve(jnp.asarray(rows, jnp.float32), jnp.ones(40, bool))
    assert int(sol.iterations) < ranksvm.SolverConfig().max_iter
    assert (not bool(sol.converged)) or rel_err(sol.objective, f_ref) <= REL_ERR
    assert float(sol.objective) >= f_ref * (1 - 1e-5)  # still a valid upper bound
    enable_x64 = getattr(jax, "enable_x64", None)
    if enable_x64 is None:  # older jax
        from jax.experimental import enable_x64
    with enable_x64(True):
        sol64 = ranksvm.solve(jnp.asarray(rows, jnp.float64), jnp.ones(40, bool))
        assert sol64.objective.dtype == jnp.float64
        assert bool(sol64.converged)
        assert rel_err(sol64.objective, f_ref) <= REL_ERR


# --------------------------------------------------------------------------- #
# Closed forms.
# --------------------------------------------------------------------------- #


def one_constraint(d, c=C):
    """Closed form for t = 1. The dual is max_α α − ½α²s on [0, C], s = ‖d‖², so
    α* = min(1/s, C) (α* = C when s = 0) and w* = α* d. If s ≥ 1/C the margin is
    α*s = 1: no hinge, F* = ½α*²s = 1/(2s). Otherwise α* = C, the margin Cs < 1 and
    F* = ½C²s + C(1 − Cs) = C − ½C²s (F* = C for d = 0)."""
    s = float(d @ d)
    alpha = c if s == 0.0 else min(1.0 / s, c)
    f = 1.0 / (2.0 * s) if s >= 1.0 / c else c - 0.5 * c * c * s
    return alpha, alpha * d, f


def test_one_constraint_closed_form():
    rng = np.random.default_rng(4)
    direction = rng.standard_normal(7)
    direction /= np.linalg.norm(direction)
    norms = [0.0, 1e-3, 0.05, 0.0999, 0.1001, 0.5, 1.0, 3.0, 40.0]  # 1/C = 0.01 = 0.1²
    ds = np.stack([n * direction for n in norms]).astype(np.float32)
    # t = 1 inside a capacity of 4 (three masked rows of garbage).
    diffs = np.full((len(norms), 4, 7), 1e6, np.float32)
    diffs[:, 2] = ds
    mask = np.zeros((len(norms), 4), bool)
    mask[:, 2] = True
    sols = solve_batch(jnp.asarray(diffs), jnp.asarray(mask))
    assert bool(jnp.all(sols.converged))
    for i, d in enumerate(ds.astype(np.float64)):
        alpha, w, f = one_constraint(d)
        np.testing.assert_allclose(float(sols.alpha[i, 2]), alpha, rtol=1e-4)
        np.testing.assert_allclose(np.asarray(sols.w[i]), w, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(float(sols.objective[i]), f, rtol=1e-5)
        assert float(sols.alpha[i, [0, 1, 3]].sum()) == 0.0


def test_pair_on_empty_archive_is_the_spec_identity():
    # docs/design.md §1: with no constraints, AEUS = ⟨w+,u⟩/F(w+) + ⟨w−,u_b⟩/F(w−) = 2‖u − u_b‖²
    # whenever ‖u − u_b‖² ≥ 1/C.
    rng = np.random.default_rng(5)
    u = behaviours(rng, 6, 30)
    u_best = u[0]
    archive = jnp.asarray(rng.standard_normal((8, 30)), jnp.float32)  # all masked
    mask = jnp.zeros(8, bool)
    new = jnp.asarray(u[1:] - u_best, jnp.float32)
    pair = jax.vmap(ranksvm.solve_pair, in_axes=(None, None, None, 0))(archive, mask, None, new)
    aeus = (jnp.sum(pair.plus.w * u[1:], -1) / pair.plus.objective
            + pair.minus.w @ u_best / pair.minus.objective)
    expected = 2.0 * np.sum((u[1:] - u_best) ** 2, -1)
    assert np.all(expected >= 1.0 / C)
    np.testing.assert_allclose(np.asarray(aeus), expected, rtol=1e-4)
    many = ranksvm.solve_pairs(archive, mask, None, new, slots=2, refill=1)
    aeus_many = (jnp.sum(many.plus.w * u[1:], -1) / many.plus.objective
                 + many.minus.w @ u_best / many.minus.objective)
    np.testing.assert_allclose(np.asarray(aeus_many), expected, rtol=1e-4)


# --------------------------------------------------------------------------- #
# Invariances.
# --------------------------------------------------------------------------- #


def test_masking_invariance():
    rng = np.random.default_rng(6)
    rows = behaviour_rows(rng, 20, 50)
    f_ref, _ = reference(rows)
    base = ranksvm.solve(jnp.asarray(rows, jnp.float32), jnp.ones(20, bool))
    # Same rows at shuffled positions of a larger buffer; the masked rows hold
    # garbage (NaN, inf, huge) that must never matter.
    results = []
    for garbage in (np.nan, np.inf, 1e30, 0.0):
        d, m = pad(rows, 32, 50, rng=np.random.default_rng(7), garbage=garbage)
        results.append(ranksvm.solve(d, m))
    for sol in results:
        assert bool(sol.converged)
        assert np.all(np.isfinite(np.asarray(sol.w)))
        assert rel_err(sol.objective, f_ref) <= REL_ERR
        np.testing.assert_allclose(np.asarray(sol.w), np.asarray(base.w), atol=5e-3 * float(jnp.abs(base.w).max()))
        assert float(jnp.abs(jnp.where(m, 0.0, sol.alpha)).max()) == 0.0
    # Same positions, different garbage: bit-for-bit the same result.
    for sol in results[1:]:
        for a, b in zip(jax.tree_util.tree_leaves(results[0]), jax.tree_util.tree_leaves(sol)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_vmap_equals_loop():
    rng = np.random.default_rng(8)
    diffs, masks = [], []
    for t in (3, 10, 24, 24, 17, 1):
        d, m = pad(behaviour_rows(rng, t, 40), 24, 40, rng=rng, garbage=7.0)
        diffs.append(d)
        masks.append(m)
    diffs, masks = jnp.stack(diffs), jnp.stack(masks)
    cs = jnp.asarray([100.0, 10.0, 100.0, 1.0, 50.0, 100.0])
    batched = jax.vmap(ranksvm.solve)(diffs, masks, cs)
    for i in range(len(cs)):
        single = ranksvm.solve(diffs[i], masks[i], cs[i])
        assert int(single.iterations) == int(batched.iterations[i])
        assert bool(single.converged) == bool(batched.converged[i])
        np.testing.assert_allclose(float(batched.objective[i]), float(single.objective), rtol=1e-5)
        np.testing.assert_allclose(np.asarray(batched.w[i]), np.asarray(single.w), rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(np.asarray(batched.alpha[i]), np.asarray(single.alpha), rtol=1e-4, atol=1e-4)


def test_warm_start_equals_cold_start():
    rng = np.random.default_rng(9)
    rows = jnp.asarray(behaviour_rows(rng, 30, 80), jnp.float32)
    mask = jnp.ones(30, bool)
    cold = ranksvm.solve(rows, mask)
    # From the cold solution: already converged, nothing to do.
    again = ranksvm.solve(rows, mask, alpha0=cold.alpha)
    assert int(again.iterations) == 0 and bool(again.converged)
    # w = Dᵀα from the same α, in the warm start's program vs the cold solve's.
    assert_close_f32(again.w, cold.w)
    # From elsewhere (out of the box too: it is clipped): the same optimum.
    for start in (jnp.full(30, C), jnp.asarray(rng.uniform(-50, 150, 30), jnp.float32)):
        warm = ranksvm.solve(rows, mask, alpha0=start)
        assert bool(warm.converged)
        assert rel_err(warm.objective, float(cold.objective)) <= REL_ERR
        bound = np.sqrt(2 * float(warm.gap)) + np.sqrt(2 * float(cold.gap))
        assert float(jnp.linalg.norm(warm.w - cold.w)) <= bound * 1.01 + 1e-5


def test_solve_pair_matches_augmented_problems():
    rng = np.random.default_rng(10)
    pool = behaviours(rng, 30, 60)
    a = rng.integers(0, 30, 20)
    b = (a + rng.integers(1, 30, 20)) % 30
    archive, amask = pad(pool[a] - pool[b], 24, 60, rng=rng, garbage=np.nan)
    arch = ranksvm.solve(archive, amask, tol=1e-6)
    u_best = pool[0]
    cands = behaviours(rng, 5, 60)
    cands[4] = u_best  # a duplicate of the best: d = 0 is handled too
    new = jnp.asarray(cands - u_best, jnp.float32)
    pair = jax.vmap(ranksvm.solve_pair, in_axes=(None, None, None, 0))(archive, amask, arch.alpha, new)
    gram = ranksvm.gram(archive, amask)
    pair_g = jax.vmap(
        lambda d: ranksvm.solve_pair(archive, amask, arch.alpha, d, archive_gram=gram)
    )(new)
    pair_cold = jax.vmap(ranksvm.solve_pair, in_axes=(None, None, None, 0))(archive, amask, None, new)
    real_rows = np.asarray(archive)[np.asarray(amask)]
    for i in range(len(cands)):
        for sign, part in ((1.0, "plus"), (-1.0, "minus")):
            sol = getattr(pair, part)
            sol_i = jax.tree_util.tree_map(lambda x: x[i], sol)
            aug = np.concatenate([real_rows, sign * np.asarray(new[i])[None]])
            f_ref, w_ref = reference(aug)
            assert bool(sol_i.converged)
            assert sol_i.alpha.shape == (25,)
            assert rel_err(sol_i.objective, f_ref) <= REL_ERR, (i, part)
            full = jnp.concatenate([jnp.where(amask[:, None], archive, 0.0), sign * new[i][None]])
            assert_kkt(sol_i, full, jnp.concatenate([amask, jnp.ones(1, bool)]), w_ref)
            for other in (pair_g, pair_cold):
                o = jax.tree_util.tree_map(lambda x: x[i], getattr(other, part))
                assert rel_err(o.objective, f_ref) <= REL_ERR
    # Many candidates through the work queue: the same problems, the same steps.
    config = ranksvm.SolverConfig()
    one_by_one = jax.vmap(lambda d: ranksvm.solve_pair(archive, amask, arch.alpha, d, config=config))(new)
    for slots, refill in ((3, 2), (64, 16)):
        queued = ranksvm.solve_pairs(archive, amask, arch.alpha, new, slots=slots, refill=refill)
        for part in ("plus", "minus"):
            q, v = getattr(queued, part), getattr(one_by_one, part)
            np.testing.assert_array_equal(np.asarray(q.iterations), np.asarray(v.iterations))
            np.testing.assert_array_equal(np.asarray(q.converged), np.asarray(v.converged))
            np.testing.assert_allclose(np.asarray(q.objective), np.asarray(v.objective), rtol=1e-5)
            np.testing.assert_allclose(np.asarray(q.w), np.asarray(v.w), rtol=1e-4, atol=1e-4)
    # A dynamic count solves only the leading rows, with the same steps.
    m = 3
    part_q = ranksvm.solve_pairs(archive, amask, arch.alpha, new, slots=3, refill=2,
                                 count=jnp.int32(m))
    for part in ("plus", "minus"):
        q, v = getattr(part_q, part), getattr(one_by_one, part)
        np.testing.assert_array_equal(np.asarray(q.iterations[:m]), np.asarray(v.iterations[:m]))
        np.testing.assert_allclose(np.asarray(q.objective[:m]), np.asarray(v.objective[:m]),
                                   rtol=1e-5)
        assert not np.any(np.asarray(q.converged[m:])) and not np.any(np.asarray(q.iterations[m:]))
    # The warm start pays: fewer iterations than the cold pair solves.
    warm_iters = int(pair.plus.iterations.sum() + pair.minus.iterations.sum())
    cold_iters = int(pair_cold.plus.iterations.sum() + pair_cold.minus.iterations.sum())
    assert warm_iters < cold_iters


def test_options_agree():
    rng = np.random.default_rng(11)
    rows = jnp.asarray(behaviour_rows(rng, 25, 50), jnp.float32)
    mask = jnp.ones(25, bool)
    f_ref, _ = reference(np.asarray(rows, np.float64))
    for restart in ranksvm.RESTARTS:
        for precondition in ranksvm.PRECONDITIONERS:
            config = ranksvm.SolverConfig(restart=restart, precondition=precondition, check_every=2)
            sol = ranksvm.solve(rows, mask, config=config)
            assert bool(sol.converged), (restart, precondition)
            assert rel_err(sol.objective, f_ref) <= REL_ERR


def test_c_is_a_dynamic_leaf_and_batched_solves_never_raise():
    rng = np.random.default_rng(12)
    rows = jnp.asarray(behaviour_rows(rng, 12, 30), jnp.float32)
    mask = jnp.ones(12, bool)
    cs = jnp.asarray([1.0, 10.0, 100.0, -1.0, jnp.nan, 0.0])
    sols = jax.jit(jax.vmap(ranksvm.solve, in_axes=(None, None, 0)))(rows, mask, cs)
    for i, c in enumerate([1.0, 10.0, 100.0]):
        f_ref, _ = reference(np.asarray(rows, np.float64), c)
        assert bool(sols.converged[i])
        assert rel_err(sols.objective[i], f_ref) <= REL_ERR
    # Invalid values inside a batch produce a record, never an exception.
    assert sols.objective.shape == (6,)


def test_no_retrace_when_only_values_change():
    rng = np.random.default_rng(13)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def run(diffs, mask, c, tol):
        return ranksvm.solve(diffs, mask, c, tol=tol)

    chex.clear_trace_counter()
    for t in (3, 9, 16):
        d, m = pad(behaviour_rows(rng, t, 20), 16, 20, rng=rng)
        run(d, m, jnp.float32(10.0 * t), jnp.float32(1e-4))
    # The module's own jitted entry point is not re-traced by eager calls either.
    before = single.solve_unchecked._cache_size()
    for t in (4, 11):
        d, m = pad(behaviour_rows(rng, t, 20), 16, 20, rng=rng)
        ranksvm.solve(d, m, 50.0 + t, tol=2e-5)
    assert single.solve_unchecked._cache_size() - before <= 1


# --------------------------------------------------------------------------- #
# Building blocks and validation.
# --------------------------------------------------------------------------- #


def test_lipschitz_bound_is_an_upper_bound():
    rng = np.random.default_rng(14)
    mats = [behaviour_rows(rng, 30, 50), gaussian_rows(rng, 30, 5), np.zeros((30, 4))]
    mats[1][3] = 0.0
    for rows in mats:
        q = rows @ rows.T
        lam = np.linalg.eigvalsh(q)[-1]
        gersh = np.abs(q).sum(1).max()
        for steps in (1, 3, 8):
            bound = float(ranksvm.lipschitz_bound(jnp.asarray(q, jnp.float32), steps))
            assert bound >= lam * (1 - 1e-5) - 1e-6
            assert bound <= gersh * (1 + 1e-5) + 1e-6


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda d, m: ranksvm.solve(d[0], m), "diffs"),
        (lambda d, m: ranksvm.solve(d, m[:-1]), "mask"),
        (lambda d, m: ranksvm.solve(d, m.astype(jnp.int32)), "mask"),
        (lambda d, m: ranksvm.solve(d, m, 0.0), "C"),
        (lambda d, m: ranksvm.solve(d, m, -3.0), "C"),
        (lambda d, m: ranksvm.solve(d, m, float("nan")), "C"),
        (lambda d, m: ranksvm.solve(d, m, jnp.ones(2)), "C"),
        (lambda d, m: ranksvm.solve(d, m, tol=0.0), "tol"),
        (lambda d, m: ranksvm.solve(d, m, atol=-1.0), "atol"),
        (lambda d, m: ranksvm.solve(d, m, alpha0=jnp.zeros(3)), "alpha0"),
        (lambda d, m: ranksvm.solve(d, m, config={"max_iter": 5}), "config"),
        (lambda d, m: ranksvm.solve_gram(d, m), "gram"),
        (lambda d, m: ranksvm.solve_pair(d, m, None, jnp.zeros(3)), "new_diff"),
        (lambda d, m: ranksvm.solve_pair(d, m, jnp.zeros(2), d[0]), "alpha_archive"),
        (lambda d, m: ranksvm.solve_pair(d, m, None, d[0], archive_gram=jnp.eye(3)), "archive_gram"),
        (lambda d, m: ranksvm.solve_pairs(d, m, None, d[0]), "new_diffs"),
        (lambda d, m: ranksvm.solve_pairs(d, m, None, d, slots=0), "slots"),
        (lambda d, m: ranksvm.solve_pairs(d, m, None, d, refill=1.5), "refill"),
        (lambda d, m: ranksvm.solve_pairs(d, m, None, d, C=-1.0), "C"),
    ],
)
def test_invalid_arguments_raise_value_error(call, match):
    diffs = jnp.ones((4, 6), jnp.float32)
    mask = jnp.ones(4, bool)
    with pytest.raises(ValueError, match=match):
        call(diffs, mask)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"max_iter": 0}, "max_iter"),
        ({"check_every": 2.0}, "check_every"),
        ({"lipschitz_steps": 0}, "lipschitz_steps"),
        ({"patience": True}, "patience"),
        ({"restart": "sometimes"}, "restart"),
        ({"precondition": "cholesky"}, "precondition"),
    ],
)
def test_invalid_config_raises_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ranksvm.SolverConfig(**kwargs)


def test_non_numbers_raise_type_error():
    diffs, mask = jnp.ones((4, 6), jnp.float32), jnp.ones(4, bool)
    with pytest.raises(TypeError, match="solve: C must be a real number"):
        ranksvm.solve(diffs, mask, "100")
    with pytest.raises(TypeError, match="solve_pairs: tol must be a real number"):
        ranksvm.solve_pairs(diffs, mask, None, diffs, tol=True)
    with pytest.raises(TypeError, match="SolverConfig: path_tolerance must be a real number"):
        ranksvm.SolverConfig(path_tolerance=True)


# --------------------------------------------------------------------------- #
# The active-set path (warm="path").
# --------------------------------------------------------------------------- #


def _l1_pool(rng, n, dim):
    """Fig. 1's pool: points uniform on the L1 unit sphere."""
    s = rng.laplace(size=(n, dim))
    return s / np.abs(s).sum(1, keepdims=True)


def _active_archive(rng, dim, t, capacity, duplicate=False, contradict=False, pad_dim=None):
    """An archive built as Fig. 1 builds it: each new point against the best so far.

    ``pad_dim``: embed the rows, the pool and the best in that many coordinates
    (the extra ones zero, as the loop pads behaviour vectors), so that problems
    of several sizes share one compiled program.
    """
    w_star = rng.standard_normal(dim)
    pool = _l1_pool(rng, 400, dim)
    best, rows = 0, []
    for i in rng.permutation(np.arange(1, 400))[:t]:
        wins = pool[i] @ w_star > pool[best] @ w_star
        rows.append(pool[i] - pool[best] if wins else pool[best] - pool[i])
        best = i if wins else best
    rows = np.array(rows)
    if duplicate:
        rows[-1] = rows[0]  # the same constraint twice
    if contradict:
        rows[-2] = -rows[1]  # a ≻ b and b ≻ a
    width = dim if pad_dim is None else pad_dim
    archive, mask = pad(rows, capacity, width, rng=rng, garbage=np.nan)
    pool = np.pad(pool, ((0, 0), (0, width - dim)))
    return archive, mask, pool, pool[best]


# Every case of the reference test in one (capacity, dimension): the largest case's t + 3
# rows and its dim (the solver's masked rows and zero coordinates are the loop's own padding),
# so the four cases compile the solver's programs once instead of four times.
_PATH_CAPACITY, _PATH_DIM = 43, 50


@pytest.mark.parametrize("dim,t,duplicate,contradict", [
    (10, 6, False, False), (10, 40, False, False), (50, 30, False, False), (20, 25, True, True),
])
def test_path_warm_start_matches_the_reference(dim, t, duplicate, contradict):
    """warm="path" gives the augmented problems' optimum (cvxpy), converged, and
    the same values as the FISTA warm start; it needs far fewer FISTA steps."""
    rng = np.random.default_rng(100 + dim + t)
    assert t + 3 <= _PATH_CAPACITY and dim <= _PATH_DIM
    archive, amask, pool, u_best = _active_archive(rng, dim, t, _PATH_CAPACITY, duplicate,
                                                   contradict, pad_dim=_PATH_DIM)
    arch = ranksvm.solve(archive, amask)
    cands = pool[rng.choice(len(pool), 40, replace=False)]
    cands[0] = u_best  # d = 0: the new constraint's hinge is constant, β = C
    new = jnp.asarray(cands - u_best, jnp.float32)
    path = ranksvm.solve_pairs(archive, amask, arch.alpha, new, warm="path")
    fista = ranksvm.solve_pairs(archive, amask, arch.alpha, new)
    real_rows = np.asarray(archive)[np.asarray(amask)]
    for part, sign in (("plus", 1.0), ("minus", -1.0)):
        p, f = getattr(path, part), getattr(fista, part)
        assert np.all(np.asarray(p.converged))
        np.testing.assert_allclose(np.asarray(p.objective), np.asarray(f.objective), rtol=2 * REL_ERR)
        for i in (0, 1, 2, 3):  # against the independent solver
            aug = np.concatenate([real_rows, sign * np.asarray(new[i])[None]])
            f_ref, w_ref = reference(aug)
            sol = jax.tree_util.tree_map(lambda x: x[i], p)
            assert rel_err(sol.objective, f_ref) <= REL_ERR, (part, i)
            full = jnp.concatenate([jnp.where(amask[:, None], archive, 0.0), sign * new[i][None]])
            assert_kkt(sol, full, jnp.concatenate([amask, jnp.ones(1, bool)]), w_ref)
    steps_path = int(path.plus.iterations.sum() + path.minus.iterations.sum())
    steps_fista = int(fista.plus.iterations.sum() + fista.minus.iterations.sum())
    assert steps_path < 0.2 * steps_fista, (steps_path, steps_fista)


def test_path_warm_start_single_pair_and_fallbacks():
    """solve_pair(warm="path") equals solve_pairs's; a cold archive (alpha None)
    and a path capped at one step still converge to the optimum."""
    rng = np.random.default_rng(7)
    # The reference test's shapes: its solve and solve_pairs(warm="path") programs serve here too.
    archive, amask, pool, u_best = _active_archive(rng, 20, 15, _PATH_CAPACITY, pad_dim=_PATH_DIM)
    arch = ranksvm.solve(archive, amask)
    new = jnp.asarray(pool[:40] - u_best, jnp.float32)
    many = ranksvm.solve_pairs(archive, amask, arch.alpha, new, warm="path")
    one = jax.vmap(lambda d: ranksvm.solve_pair(archive, amask, arch.alpha, d, warm="path"))(new)
    short = ranksvm.solve_pairs(archive, amask, arch.alpha, new, warm="path",
                                config=ranksvm.SolverConfig(path_steps=1, path_free=2))
    cold = ranksvm.solve_pairs(archive, amask, None, new, warm="path")
    for part in ("plus", "minus"):
        ref = np.asarray(getattr(many, part).objective)
        for other in (one, short, cold):
            o = getattr(other, part)
            assert np.all(np.asarray(o.converged))
            np.testing.assert_allclose(np.asarray(o.objective), ref, rtol=2 * REL_ERR)
    with pytest.raises(ValueError, match="warm"):
        ranksvm.solve_pairs(archive, amask, arch.alpha, new, warm="exact")
    with pytest.raises(ValueError, match="path_free"):
        ranksvm.SolverConfig(path_free=0)
    with pytest.raises(ValueError, match="path_tolerance"):
        ranksvm.SolverConfig(path_tolerance=0.7)

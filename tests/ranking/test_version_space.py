"""Version-space sampling, eEUS and the selection rules of the artificial study.

References: closed forms (uniform-ball radial law, half-ball centroid), an exact
2-D EUS by quadrature over the circular sector, NumPy formulas, and the
invariants (feasibility, masking, exclusion of queried points, determinism,
vmap = loop, jit = no-jit).
"""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from april_jax.ranking import version_space as vs

# Small static settings shared by the tests, so that each compiles once.
SMALL = vs.SamplerConfig(num_chains=500, samples_per_chain=8, burn_in=20, thin=5)


def _ks_distance(samples: np.ndarray, cdf) -> float:
    """sup |F_n − F| of a one-dimensional sample against a CDF."""
    x = np.sort(samples)
    n = x.size
    f = cdf(x)
    return float(max(np.max(np.arange(1, n + 1) / n - f), np.max(f - np.arange(n) / n)))


def _random_constraints(key, t, d, w_star):
    """``t`` rows ``d_i`` with ``⟨w*, d_i⟩ > 0`` (a noiseless expert's answers)."""
    pairs = np.array(jax.random.laplace(key, (t, 2, d)), np.float64)
    pairs /= np.abs(pairs).sum(axis=2, keepdims=True)
    diffs = pairs[:, 0] - pairs[:, 1]
    return np.where((diffs @ w_star)[:, None] >= 0, diffs, -diffs).astype(np.float32)


# --------------------------------------------------------------------------- #
# Feasibility and masking.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("directions", vs.DIRECTIONS)
def test_every_sample_is_in_the_version_space(directions):
    d, t = 6, 12
    w_star = np.ones(d) / math.sqrt(d)
    diffs = _random_constraints(jax.random.key(0), t, d, w_star)
    mask = np.arange(t) < 9
    cfg = SMALL if directions == "shared" else vs.SamplerConfig(500, 8, 20, 5, directions="independent")
    prev = vs.uniform_ball(jax.random.key(1), 4000, d)
    out = vs.sample_version_space(jax.random.key(2), diffs, mask, prev, cfg)
    w = np.asarray(out.samples, np.float64)
    assert w.shape == (cfg.num_samples, d)
    assert not bool(out.used_fallback) and not bool(out.empty)
    # float32 rounding only: a sample may sit ~1e-7 outside a face it lies on
    assert (w @ diffs[mask].astype(np.float64).T).min() >= -1e-6
    assert np.linalg.norm(w, axis=1).max() <= 1 + 1e-6
    # the masked rows are not constraints: some samples violate them
    assert (w @ diffs[~mask].T).min() < 0
    assert int(out.num_feasible) > 0
    assert int(out.num_infeasible) <= 1e-3 * cfg.num_chains * cfg.num_steps


def test_masked_rows_never_matter():
    d, t = 4, 6
    diffs = _random_constraints(jax.random.key(3), t, d, np.ones(d) / 2)
    mask = np.array([True, False, True, False, True, False])
    garbage = diffs.copy()
    garbage[~mask] = np.array([np.nan, np.inf, -1e30, 7.0], np.float32)
    zeroed = diffs.copy()
    zeroed[~mask] = 0.0
    prev = vs.uniform_ball(jax.random.key(4), 3000, d)
    a = vs.sample_version_space(jax.random.key(5), garbage, mask, prev, SMALL)
    b = vs.sample_version_space(jax.random.key(5), zeroed, mask, prev, SMALL)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert np.isfinite(np.asarray(a.samples)).all()
    mm_a = vs.max_margin_direction(garbage, mask)
    mm_b = vs.max_margin_direction(zeroed, mask)
    np.testing.assert_array_equal(mm_a.point, mm_b.point)


def test_zero_rows_constrain_nothing():
    """A tie row (d_i = 0) is no constraint: the ball is sampled as without it."""
    d = 3
    diffs = np.zeros((2, d), np.float32)
    out = vs.sample_version_space(
        jax.random.key(6), diffs, np.array([True, True]), vs.uniform_ball(jax.random.key(7), 4000, d), SMALL
    )
    assert not bool(out.used_fallback)
    np.testing.assert_allclose(np.asarray(out.samples).mean(0), 0.0, atol=0.03)


# --------------------------------------------------------------------------- #
# Coverage and uniformity against closed forms.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("directions", vs.DIRECTIONS)
@pytest.mark.parametrize("d", [2, 3])
def test_unconstrained_samples_are_uniform_in_the_ball(d, directions):
    """From a single point (the centre), the chains reach Uniform(ball):
    P(‖w‖ ≤ r) = r^d, and the direction is uniform (d=2: the angle; d=3: by
    Archimedes, the height w_3/‖w‖ is U(−1, 1), and the azimuth is uniform)."""
    diffs = np.zeros((1, d), np.float32)
    start = np.zeros((2000, d), np.float32)
    res = vs.hit_and_run(
        jax.random.key(8), diffs, np.array([False]), start, 40, thin=20, burn_in=30, directions=directions
    )
    w = np.asarray(res.samples, np.float64).reshape(-1, d)
    r = np.linalg.norm(w, axis=1)
    tol = 0.03  # KS distance; the 1e-3 critical value for 2000 i.i.d. points is 0.044
    assert _ks_distance(r, lambda x: x**d) < tol
    if d == 2:
        angle = np.arctan2(w[:, 1], w[:, 0])
        assert _ks_distance(angle, lambda x: (x + np.pi) / (2 * np.pi)) < tol
    else:
        assert _ks_distance(w[:, 2] / r, lambda x: (x + 1) / 2) < tol
        azimuth = np.arctan2(w[:, 1], w[:, 0])
        assert _ks_distance(azimuth, lambda x: (x + np.pi) / (2 * np.pi)) < tol
    assert int(res.num_degenerate) == 0 and int(res.num_infeasible) == 0


def test_uniform_ball_is_exact():
    w = np.asarray(vs.uniform_ball(jax.random.key(40), 20_000, 4), np.float64)
    r = np.linalg.norm(w, axis=1)
    assert r.max() <= 1 + 1e-6
    assert _ks_distance(r, lambda x: x**4) < 0.015
    np.testing.assert_allclose(w.mean(0), 0.0, atol=0.015)


def test_an_infeasible_start_is_pulled_into_the_version_space():
    """The chord formulas hold for any point: from outside V the chain moves to
    the part of its line inside V, and such steps are counted."""
    diffs = np.array([[1.0, 0.0], [0.0, 1.0]], np.float32)  # quarter disc
    start = np.tile(np.array([[-0.3, 0.4]], np.float32), (200, 1))  # violates row 0
    res = vs.hit_and_run(jax.random.key(41), diffs, np.array([True, True]), start, 20)
    w = np.asarray(res.samples)[:, -1]
    assert int(res.num_infeasible) > 0
    assert (w @ diffs.T).min() >= -1e-6 and np.linalg.norm(w, axis=1).max() <= 1 + 1e-6


def test_warm_started_default_sampler_is_close_to_iid_accuracy():
    """The study's pipeline with the default SamplerConfig, one constraint added
    per call, against exact rejection samples: the RMS error of eEUS(u) −
    eEUS(u_best) over a pool stays within 2× of what 10,000 i.i.d. samples give."""
    d, t = 8, 6
    w_star = np.asarray(jax.random.normal(jax.random.key(42), (d,)), np.float64)
    w_star /= np.linalg.norm(w_star)
    diffs = _random_constraints(jax.random.key(43), t, d, w_star)
    cfg = vs.SamplerConfig()
    samples = vs.uniform_ball(jax.random.key(44), cfg.num_samples, d)
    for i in range(t):
        out = vs.sample_version_space(jax.random.fold_in(jax.random.key(45), i), diffs, np.arange(t) <= i, samples, cfg)
        samples = out.samples
        assert not bool(out.used_fallback)
    exact = []
    for i in range(12):
        ball = np.asarray(vs.uniform_ball(jax.random.fold_in(jax.random.key(46), i), 500_000, d))
        exact.append(ball[(ball @ diffs.T >= 0).all(1)])
    exact = np.concatenate(exact)
    assert exact.shape[0] > 20_000
    rng = np.random.default_rng(6)
    lap = rng.laplace(size=(300, d))
    pool = lap / np.abs(lap).sum(1, keepdims=True)
    u_best = pool[int(np.argmax(pool @ w_star))]
    gain = lambda w: np.maximum(w @ (pool - u_best).T, 0.0)  # eEUS(u) − eEUS(u_best) per sample
    ref = gain(exact)
    err = np.sqrt(np.mean((gain(np.asarray(samples, np.float64)).mean(0) - ref.mean(0)) ** 2))
    iid = np.sqrt(np.mean(ref.var(0) * (1 / cfg.num_samples + 1 / exact.shape[0])))
    assert err < 2.0 * iid


def half_ball_centroid(d: int) -> float:
    """Distance from the centre to the centroid of the unit d-half-ball.

    The first coordinate of Uniform(ball) has density ∝ (1 − x²)^{(d−1)/2}, so

        E[x | x ≥ 0] = ∫₀¹ x (1−x²)^{(d−1)/2} dx / ∫₀¹ (1−x²)^{(d−1)/2} dx
                     = (1/(d+1)) / (½ B(½, (d+1)/2))
                     = Γ(d/2 + 1) / (√π Γ(d/2 + 3/2)),

    using ((d+1)/2) Γ((d+1)/2) = Γ((d+3)/2). d = 1, 2, 3 give 1/2, 4/(3π), 3/8.
    """
    return math.exp(math.lgamma(d / 2 + 1) - math.lgamma(d / 2 + 1.5)) / math.sqrt(math.pi)


def test_half_ball_centroid_formula():
    assert half_ball_centroid(1) == pytest.approx(0.5)
    assert half_ball_centroid(2) == pytest.approx(4 / (3 * math.pi))
    assert half_ball_centroid(3) == pytest.approx(3 / 8)
    x = (np.arange(200_000) + 0.5) / 200_000  # midpoint quadrature of the two integrals
    for d in (4, 5, 10):
        dens = (1 - x**2) ** ((d - 1) / 2)
        assert half_ball_centroid(d) == pytest.approx(np.sum(x * dens) / np.sum(dens), rel=1e-6)


@pytest.mark.parametrize("d", [2, 5])
def test_one_halfspace_mean_is_the_half_ball_centroid(d):
    normal = np.asarray(jax.random.normal(jax.random.key(9), (d,)), np.float64)
    axis = normal / np.linalg.norm(normal)
    diffs = (3.0 * axis[None, :]).astype(np.float32)  # the row's length does not matter
    prev = vs.uniform_ball(jax.random.key(10), 4000, d)
    out = vs.sample_version_space(jax.random.key(11), diffs, np.array([True]), prev, SMALL)
    w = np.asarray(out.samples, np.float64)
    mean = w.mean(0)
    along = mean @ axis
    assert along == pytest.approx(half_ball_centroid(d), abs=0.015)
    np.testing.assert_allclose(mean - along * axis, 0.0, atol=0.02)


# --------------------------------------------------------------------------- #
# eEUS against the exact EUS of a 2-D circular sector.
# --------------------------------------------------------------------------- #


def exact_eus_2d(diffs: np.ndarray, pool: np.ndarray, u_best: np.ndarray, grid: int = 200_000) -> np.ndarray:
    """EUS(u) = E[max(⟨w, u⟩, ⟨w, u_best⟩)] for w uniform on a 2-D version space.

    In 2-D, V = {r ≤ 1, θ in the feasible arc} is a circular sector. With
    w = r ω(θ) the integrand is r·max(⟨ω, u⟩, ⟨ω, u_best⟩) and the area element
    r dr dθ, so the radial factor is ∫₀¹ r² dr / ∫₀¹ r dr = (1/3)/(1/2) = 2/3 and

        EUS(u) = (2/3) · mean_{θ uniform on the arc} max(⟨ω(θ), u⟩, ⟨ω(θ), u_best⟩),

    the angular mean taken by midpoint quadrature over the feasible angles.
    """
    theta = -np.pi + 2 * np.pi * (np.arange(grid) + 0.5) / grid
    omega = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    omega = omega[np.all(omega @ diffs.T >= 0, axis=1)]
    utility = np.maximum(omega @ pool.T, (omega @ u_best)[:, None])
    return (2.0 / 3.0) * utility.mean(axis=0)


def test_eeus_matches_exact_eus_on_a_2d_sector():
    rng = np.random.default_rng(0)
    lap = rng.laplace(size=(200, 2))
    pool = (lap / np.abs(lap).sum(1, keepdims=True)).astype(np.float32)
    w_star = np.array([0.6, 0.8])
    diffs = np.zeros((4, 2), np.float32)
    diffs[:3] = _random_constraints(jax.random.key(12), 3, 2, w_star)
    mask = np.array([True, True, True, False])
    u_best = pool[int(np.argmax(pool @ w_star))]
    # the sector's opening angle, to make sure the test is not trivial
    theta = np.linspace(-np.pi, np.pi, 100_001)
    omega = np.stack([np.cos(theta), np.sin(theta)], 1)
    opening = np.mean(np.all(omega @ diffs[:3].T >= 0, axis=1)) * 2 * np.pi
    assert 0.05 < opening < np.pi
    prev = vs.uniform_ball(jax.random.key(13), 4000, 2)
    out = vs.sample_version_space(jax.random.key(14), diffs, mask, prev, SMALL)
    got = np.asarray(vs.eeus(out.samples, pool, u_best), np.float64)
    ref = exact_eus_2d(diffs[:3].astype(np.float64), pool.astype(np.float64), u_best.astype(np.float64))
    # Monte-Carlo error: the per-point std of max(...) is < 0.4; a few thousand
    # effective samples give a standard error below 0.005.
    np.testing.assert_allclose(got, ref, atol=0.02)
    assert np.corrcoef(got, ref)[0, 1] > 0.99


def test_eeus_formula_and_chunking():
    rng = np.random.default_rng(1)
    samples = rng.normal(size=(600, 5)).astype(np.float32)
    pool = rng.normal(size=(40, 5)).astype(np.float32)
    u_best = pool[3]
    ref = np.mean(np.maximum(samples @ pool.T, (samples @ u_best)[:, None]), axis=0)
    np.testing.assert_allclose(vs.eeus(samples, pool, u_best), ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(vs.eeus(samples, pool, u_best, chunk_size=100), ref, rtol=1e-5, atol=1e-6)
    # u_best itself scores E⟨w, u_best⟩, and nothing scores below it
    got = np.asarray(vs.eeus(samples, pool, u_best))
    assert got[3] == pytest.approx(float(np.mean(samples @ u_best)), abs=1e-6)
    assert np.all(got >= got[3] - 1e-6)


# --------------------------------------------------------------------------- #
# Warm starts and the fallback.
# --------------------------------------------------------------------------- #


def test_restart_draws_distinct_feasible_previous_samples():
    d = 3
    diffs = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], np.float32)  # quarter ball
    prev = np.asarray(vs.uniform_ball(jax.random.key(15), 4000, d))
    strict = (prev @ diffs.T > 0).all(1) & (np.linalg.norm(prev, axis=1) < 1)
    mask = np.array([True, True])
    rs = vs.restart_points(jax.random.key(16), prev, diffs, mask, 500)
    assert int(rs.num_feasible) == strict.sum() and not bool(rs.used_fallback)
    pts = np.asarray(rs.points)
    assert (pts @ diffs.T > 0).all()
    assert len({tuple(p) for p in pts}) == 500  # at least 500 feasible: no repeats
    feasible_set = {tuple(p) for p in prev[strict]}
    assert all(tuple(p) in feasible_set for p in pts)
    # fewer feasible samples than chains: balanced repeats (counts differ by <= 1)
    few = np.concatenate([prev[strict][:7], -np.abs(prev[:50])])
    rs = vs.restart_points(jax.random.key(17), few, diffs, mask, 500)
    assert int(rs.num_feasible) == 7
    _, counts = np.unique(np.asarray(rs.points), axis=0, return_counts=True)
    assert counts.size == 7 and counts.max() - counts.min() <= 1


def test_fallback_gives_strictly_feasible_diverse_starts():
    """No previous sample satisfies the new constraint (a thin new region): the
    starts are previous samples contracted toward the max-margin centre."""
    d = 4
    w_star = np.array([1.0, 0.5, -0.2, 0.1]) / np.linalg.norm([1.0, 0.5, -0.2, 0.1])
    old = _random_constraints(jax.random.key(18), 6, d, w_star)
    prev = vs.sample_version_space(
        jax.random.key(19), old, np.ones(6, bool), vs.uniform_ball(jax.random.key(20), 4000, d), SMALL
    ).samples
    # a thin new cone around w*: w must be within a few degrees of w*
    basis = np.linalg.qr(np.column_stack([w_star, np.eye(d)[:, :3]]))[0][:, 1:]
    thin = np.concatenate([w_star[None, :] * 0.01 + basis.T, w_star[None, :] * 0.01 - basis.T])
    diffs = np.concatenate([old, thin]).astype(np.float32)
    mask = np.ones(diffs.shape[0], bool)
    assert not ((np.asarray(prev) @ diffs.T > 0).all(1)).any()
    rs = vs.restart_points(jax.random.key(21), prev, diffs, mask, 300)
    assert bool(rs.used_fallback) and not bool(rs.empty) and int(rs.num_feasible) == 0
    pts = np.asarray(rs.points, np.float64)
    assert (pts @ diffs.T.astype(np.float64)).min() > 0
    assert np.linalg.norm(pts, axis=1).max() < 1
    assert len({tuple(p) for p in np.asarray(rs.points)}) > 250
    out = vs.sample_version_space(jax.random.key(22), diffs, mask, prev, SMALL)
    assert bool(out.used_fallback) and not bool(out.empty)
    w = np.asarray(out.samples, np.float64)
    assert (w @ diffs.T.astype(np.float64)).min() >= -1e-6
    cosines = (w @ w_star) / np.linalg.norm(w, axis=1)
    assert cosines.min() > 0.99  # inside the thin cone


def test_fallback_in_a_batch_equals_the_fallback_alone():
    """Under vmap the fallback runs only while some run needs it; a batch that
    mixes a run needing it with one that does not gives the per-run results."""
    d = 3
    prev = np.asarray(vs.uniform_ball(jax.random.key(47), 500, d))
    prev = prev[prev[:, 0] < 0]  # none satisfies w_1 > 0
    diffs = np.array([[[1.0, 0.0, 0.0]], [[-1.0, 0.0, 0.0]]], np.float32)
    mask = np.ones((2, 1), bool)
    keys = jax.random.split(jax.random.key(48), 2)
    batched = jax.vmap(lambda k, dd, m: vs.restart_points(k, prev, dd, m, 64))(keys, diffs, mask)
    np.testing.assert_array_equal(batched.used_fallback, [True, False])
    for r in range(2):
        single = vs.restart_points(keys[r], prev, diffs[r], mask[r], 64)
        np.testing.assert_allclose(batched.points[r], single.points, atol=1e-6)
        assert (np.asarray(single.points) @ diffs[r].T > 0).all()


def test_max_margin_direction_is_the_deepest_direction():
    d = 5
    w_star = np.ones(d) / math.sqrt(d)
    diffs = _random_constraints(jax.random.key(23), 8, d, w_star)
    mm = vs.max_margin_direction(diffs, np.ones(8, bool), num_iters=2000)
    assert bool(mm.feasible)
    unit = diffs / np.linalg.norm(diffs, axis=1, keepdims=True)
    point = np.asarray(mm.point, np.float64)
    assert np.linalg.norm(point) == pytest.approx(1.0, abs=1e-5)
    assert float(mm.margin) == pytest.approx((unit @ point).min(), abs=1e-5)
    # no feasible direction among many random ones is deeper
    rng = np.random.default_rng(2)
    cand = rng.normal(size=(200_000, d))
    cand /= np.linalg.norm(cand, axis=1, keepdims=True)
    best_random = (cand @ unit.T).min(1).max()
    assert float(mm.margin) >= best_random - 1e-4
    assert float(mm.margin) > 0
    # and no constraint: margin 1 at the ball's centre
    none = vs.max_margin_direction(diffs, np.zeros(8, bool))
    assert bool(none.feasible) and float(none.margin) == 1.0
    np.testing.assert_array_equal(none.point, 0.0)


@pytest.mark.parametrize(
    "rows",
    [
        [[1.0, 0.5, 0.0], [-1.0, -0.5, 0.0]],  # u ≻ v and v ≻ u: V is a flat slab
        [[1.0, 0.0, 0.0], [-0.5, 0.8, 0.0], [-0.5, -0.8, 0.0]],  # positively spanning
    ],
)
def test_contradictory_constraints_are_flagged_not_raised(rows):
    diffs = np.array(rows, np.float32)
    mask = np.ones(len(rows), bool)
    assert not bool(vs.max_margin_direction(diffs, mask).feasible)
    out = vs.sample_version_space(jax.random.key(24), diffs, mask, vs.uniform_ball(jax.random.key(25), 4000, 3), SMALL)
    assert bool(out.used_fallback) and bool(out.empty)
    assert np.isfinite(np.asarray(out.samples)).all()


# --------------------------------------------------------------------------- #
# Selection rules.
# --------------------------------------------------------------------------- #


def test_random_never_picks_a_queried_point_and_is_uniform():
    queried = np.ones(30, bool)
    free = np.array([2, 11, 17, 29])
    queried[free] = False
    keys = jax.random.split(jax.random.key(26), 8000)
    picks = np.asarray(jax.vmap(lambda k: vs.select_random(k, queried))(keys))
    assert set(np.unique(picks)) == set(free)
    counts = np.array([(picks == i).sum() for i in free])
    assert np.abs(counts - 2000).max() < 5 * math.sqrt(2000 * 0.75)
    assert int(vs.select_random(jax.random.key(0), np.ones(30, bool))) == -1
    one = np.ones(30, bool)
    one[5] = False
    assert int(vs.select_random(jax.random.key(1), one)) == 5


def test_max_coord_picks_the_largest_linf_norm_among_the_rest():
    rng = np.random.default_rng(3)
    pool = rng.laplace(size=(50, 6)).astype(np.float32)
    pool /= np.abs(pool).sum(1, keepdims=True)
    queried = np.zeros(50, bool)
    linf = np.abs(pool).max(1)
    order = []
    for _ in range(50):  # without replacement: the descending L∞ order
        i = int(vs.select_max_coord(pool, queried))
        assert not queried[i]
        assert linf[i] == linf[~queried].max()
        order.append(i)
        queried[i] = True
    np.testing.assert_array_equal(order, np.argsort(-linf, kind="stable"))
    assert int(vs.select_max_coord(pool, queried)) == -1


def test_select_eeus_is_the_masked_argmax():
    rng = np.random.default_rng(4)
    samples = rng.normal(size=(300, 4)).astype(np.float32)
    pool = rng.normal(size=(25, 4)).astype(np.float32)
    u_best = pool[0]
    scores = np.asarray(vs.eeus(samples, pool, u_best))
    queried = np.zeros(25, bool)
    for _ in range(25):
        i = int(vs.select_eeus(samples, pool, u_best, queried))
        assert not queried[i] and scores[i] == scores[~queried].max()
        queried[i] = True
    assert int(vs.select_eeus(samples, pool, u_best, queried)) == -1


def test_screened_select_eeus_is_exact_when_the_argmax_is_a_finalist():
    rng = np.random.default_rng(5)
    samples = rng.normal(size=(400, 4)).astype(np.float32)
    pool = rng.normal(size=(60, 4)).astype(np.float32)
    u_best = pool[0]
    full = np.asarray(vs.eeus(samples, pool, u_best))
    rough = np.asarray(vs.eeus(samples[::4], pool, u_best))
    hits = 0
    for _trial in range(20):
        queried = rng.random(60) < 0.3
        exact = int(vs.select_eeus(samples, pool, u_best, queried))
        # every point a finalist: always the exact argmax
        assert int(vs.select_eeus(samples, pool, u_best, queried, screen=100, finalists=60)) == exact
        screened = int(vs.select_eeus(samples, pool, u_best, queried, screen=100, finalists=5))
        assert not queried[screened]
        top5 = np.argsort(-np.where(queried, -np.inf, rough), kind="stable")[:5]
        assert screened in top5 and full[screened] == full[top5].max()
        hits += exact in top5
        if exact in top5:
            assert screened == exact
    assert hits > 10
    with pytest.raises(ValueError, match="screen"):
        vs.select_eeus(samples, pool, u_best, np.zeros(60, bool), screen=7)
    with pytest.raises(ValueError, match="finalists"):
        vs.select_eeus(samples, pool, u_best, np.zeros(60, bool), screen=100, finalists=61)


# --------------------------------------------------------------------------- #
# Determinism, vmap = loop, jit = no-jit, no retracing.
# --------------------------------------------------------------------------- #


def _study_inputs(runs: int, d: int = 4, t: int = 5):
    keys = jax.random.split(jax.random.key(27), runs)
    diffs = np.stack([_random_constraints(k, t, d, np.ones(d) / 2) for k in keys])
    mask = np.stack([np.arange(t) < 3 + (r % 2) for r in range(runs)])
    prev = jnp.stack([vs.uniform_ball(jax.random.fold_in(k, 1), 1000, d) for k in keys])
    return keys, diffs, mask, prev


def test_same_key_same_samples_and_different_key_different():
    keys, diffs, mask, prev = _study_inputs(1)
    a = vs.sample_version_space(keys[0], diffs[0], mask[0], prev[0], SMALL)
    b = vs.sample_version_space(keys[0], diffs[0], mask[0], prev[0], SMALL)
    c = vs.sample_version_space(jax.random.key(99), diffs[0], mask[0], prev[0], SMALL)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.samples, c.samples)


def test_vmap_over_runs_equals_a_loop():
    keys, diffs, mask, prev = _study_inputs(3)
    batched = jax.vmap(lambda k, dd, m, p: vs.sample_version_space(k, dd, m, p, SMALL))(keys, diffs, mask, prev)
    for r in range(3):
        single = vs.sample_version_space(keys[r], diffs[r], mask[r], prev[r], SMALL)
        np.testing.assert_allclose(batched.samples[r], single.samples, atol=2e-5)
        for name in ("num_feasible", "used_fallback", "empty"):
            assert getattr(batched, name)[r] == getattr(single, name)
    pool = np.asarray(prev[:, :50])
    queried = np.zeros((3, 50), bool)
    queried[:, ::3] = True
    picks = jax.vmap(vs.select_eeus)(batched.samples, pool, pool[:, 0], queried)
    for r in range(3):
        assert picks[r] == vs.select_eeus(batched.samples[r], pool[r], pool[r, 0], queried[r])
    picks = jax.vmap(vs.select_random)(keys, queried)
    for r in range(3):
        assert picks[r] == vs.select_random(keys[r], queried[r])


def test_jit_equals_no_jit():
    _, diffs, mask, prev = _study_inputs(1)
    start = vs.restart_points(jax.random.key(30), prev[0], diffs[0], mask[0], 16).points
    args = (jax.random.key(31), diffs[0], mask[0], start, 6)
    jitted = vs.hit_and_run(*args, thin=2, burn_in=4)
    with jax.disable_jit():
        plain = vs.hit_and_run(*args, thin=2, burn_in=4)
    np.testing.assert_allclose(jitted.samples, plain.samples, atol=1e-5)
    assert int(jitted.num_degenerate) == int(plain.num_degenerate)


def test_iterations_do_not_retrace():
    """A study iteration (sample, then select) compiles once for all iterations."""
    _, diffs, _, prev = _study_inputs(1, t=12)
    pool = np.asarray(prev[0, :40])

    @jax.jit
    @chex.assert_max_traces(n=1)
    def iteration(key, mask, previous, queried):
        out = vs.sample_version_space(key, diffs[0], mask, previous, SMALL)
        return out.samples, vs.select_eeus(out.samples, pool, pool[0], queried)

    previous = vs.uniform_ball(jax.random.key(28), SMALL.num_samples, 4)
    queried = np.zeros(40, bool)
    for t in range(10):
        previous, pick = iteration(jax.random.key(t), jnp.arange(12) <= t, previous, queried)
        queried[int(pick)] = True


# --------------------------------------------------------------------------- #
# Validation.
# --------------------------------------------------------------------------- #


def test_validation_names_the_parameter():
    diffs = np.zeros((3, 2), np.float32)
    mask = np.ones(3, bool)
    start = np.zeros((4, 2), np.float32)
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="num_steps"):
        vs.hit_and_run(key, diffs, mask, start, 0)
    with pytest.raises(ValueError, match="multiple of thin"):
        vs.hit_and_run(key, diffs, mask, start, 5, thin=2)
    with pytest.raises(ValueError, match="burn_in"):
        vs.hit_and_run(key, diffs, mask, start, 2, burn_in=-1)
    with pytest.raises(ValueError, match="directions"):
        vs.hit_and_run(key, diffs, mask, start, 2, directions="coordinate")
    with pytest.raises(ValueError, match="start"):
        vs.hit_and_run(key, diffs, mask, np.zeros((4, 3)), 2)
    with pytest.raises(ValueError, match="mask"):
        vs.hit_and_run(key, diffs, np.ones(3, np.int32), start, 2)
    with pytest.raises(ValueError, match="mask"):
        vs.hit_and_run(key, diffs, np.ones(2, bool), start, 2)
    with pytest.raises(ValueError, match="diffs"):
        vs.hit_and_run(key, np.zeros(3), mask, start, 2)
    with pytest.raises(ValueError, match="num_chains"):
        vs.SamplerConfig(num_chains=0)
    with pytest.raises(ValueError, match="thin"):
        vs.SamplerConfig(thin=1.5)
    with pytest.raises(ValueError, match="config"):
        vs.sample_version_space(key, diffs, mask, start, config={"num_chains": 3})
    with pytest.raises(ValueError, match="chunk_size"):
        vs.eeus(np.zeros((10, 2)), np.zeros((5, 2)), np.zeros(2), chunk_size=3)
    with pytest.raises(ValueError, match="u_best"):
        vs.eeus(np.zeros((10, 2)), np.zeros((5, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="queried_mask"):
        vs.select_max_coord(np.zeros((5, 2)), np.zeros(4, bool))
    with pytest.raises(ValueError, match="num_iters"):
        vs.max_margin_direction(diffs, mask, num_iters=0)

"""The Laplace log evidence and the temperature it fits (april_jax.ranking.bayes, issue 28):
against the weight-space Laplace formula in NumPy and SciPy, against quadrature in two
dimensions, and what it infers from consistent, flipped and random answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from april_jax.ranking import archive, bayes

# the tests' rankings share a few shapes: compiled once each
_FIT = jax.jit(bayes.fit_temperature, static_argnames=("bayes_factor",))
_LAPLACE = jax.jit(bayes.laplace)


def _ranking(seed, dim, n_vectors, flips=None, utility=None):
    """Random vectors, each answered against the best so far: at random (``utility`` None),
    or by a linear utility with a share ``flips`` of the answers flipped."""
    rng = np.random.default_rng(seed)
    r = archive.init_ranking(n_vectors + 1, dim)
    best = None
    for i in range(n_vectors):
        x = rng.random(dim)
        x /= x.sum()
        if i == 0:
            yes = True
        elif utility is None:
            yes = bool(rng.random() < 0.5)
        else:
            yes = bool(x @ utility > best @ utility) != bool(rng.random() < flips)
        r = archive.add(r, jnp.asarray(x, jnp.float32), jnp.bool_(yes))
        best = x if yes else best
    return r


def _rows(r):
    return np.asarray(r.rows(), np.float64)[np.asarray(r.mask)]


def _weight_space_evidence(r, sp, s):
    """Laplace's log evidence in weight space, written out: the MAP ŵ by SciPy, then
    log p(y | ŵ) − ‖ŵ‖²/(2σ_p²) − ½ log det(I + σ_p² H), H the likelihood's Hessian."""
    opt = pytest.importorskip("scipy.optimize")
    rows = _rows(r)

    def f(w):
        z = rows @ w / s
        g = -rows.T @ (1.0 / (1.0 + np.exp(z))) / s + w / sp ** 2
        return np.sum(np.logaddexp(0.0, -z)) + w @ w / (2 * sp ** 2), g

    res = opt.minimize(f, np.zeros(r.dim), jac=True, method="BFGS",
                       options={"gtol": 1e-10, "maxiter": 10_000})
    w = res.x
    p = 1.0 / (1.0 + np.exp(-(rows @ w) / s))
    hess = (rows.T * (p * (1 - p))) @ rows / s ** 2
    _, logdet = np.linalg.slogdet(np.eye(r.dim) + sp ** 2 * hess)
    return -res.fun - 0.5 * logdet


@pytest.mark.parametrize("sp, s", [(1.0, 0.3), (1.0, 0.05), (2.0, 1.0)])
def test_log_evidence_is_the_weight_space_laplace_formula(sp, s):
    r = _ranking(0, 6, 8)
    assert int(r.n_constraints) == 7 and r.rows_capacity == 8  # a masked row present
    got = float(bayes.log_evidence(bayes.laplace(r, sp, s)))
    want = _weight_space_evidence(r, sp, s)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)
    assert float(bayes.log_evidence(bayes.laplace(archive.init_ranking(4, 3)))) == 0.0


def test_log_evidence_is_close_to_the_integral_in_two_dimensions():
    """∫ Π σ(⟨w, d⟩/s) N(w; 0, I) dw on a grid: Laplace's error is small where the
    posterior is near Gaussian (s ≥ 0.1 here; 0.12 nats at most, measured)."""
    r = _ranking(1, 2, 10)
    rows = _rows(r)
    g = np.linspace(-30.0, 30.0, 1201)
    w = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    for s in (0.1, 0.3, 1.0, 3.0):
        log_f = -np.logaddexp(0.0, -(w @ rows.T) / s).sum(1) - 0.5 * (w * w).sum(1) - np.log(2 * np.pi)
        top = log_f.max()
        exact = top + np.log(np.exp(log_f - top).sum() * (g[1] - g[0]) ** 2)
        got = float(bayes.log_evidence(bayes.laplace(r, 1.0, s)))
        assert abs(got - exact) < 0.2, (s, got, exact)


def test_fit_temperature_returns_the_fit_of_highest_evidence():
    r = _ranking(2, 5, 9, flips=0.2, utility=np.linspace(-1.0, 1.0, 5))
    post, temp, ev = bayes.fit_temperature(r)
    fits = [_LAPLACE(r, 1.0, t) for t in bayes.TEMPERATURES]
    evs = np.array([float(bayes.log_evidence(f)) for f in fits])  # one temperature at a time
    np.testing.assert_allclose(ev, evs, rtol=1e-5, atol=1e-4)
    i = int(np.argmax(evs))
    assert float(temp) == pytest.approx(bayes.TEMPERATURES[i], rel=1e-6)
    np.testing.assert_allclose(post.mean, fits[i].mean, rtol=1e-4, atol=1e-5)
    jitted = _FIT(r)  # another program: float32 reordering
    np.testing.assert_allclose(jitted[0].mean, post.mean, rtol=1e-5, atol=1e-6)
    batch = jax.tree.map(lambda *x: jnp.stack(x), r, _ranking(3, 5, 9))
    vm = jax.vmap(bayes.fit_temperature)(batch)
    np.testing.assert_allclose(vm[2][0], ev, rtol=1e-5, atol=1e-4)  # vmap = one at a time


def test_the_inferred_temperature_follows_the_share_of_wrong_answers():
    """30 answers of a linear utility in 8 dimensions, on 15 paired seeds: the median
    fitted temperature rises with the flip rate, and random answers get the highest one."""
    def median(flips):
        temps = []
        for seed in range(15):
            utility = np.random.default_rng(100 + seed).normal(size=8)
            r = _ranking(seed, 8, 30, flips=flips, utility=utility)
            temps.append(float(_FIT(r)[1]))
        return np.median(temps)

    perfect, tenth, fifth = median(0.0), median(0.1), median(0.2)
    assert perfect < tenth < fifth, (perfect, tenth, fifth)
    assert fifth > 3 * perfect
    assert median(0.5) == pytest.approx(max(bayes.TEMPERATURES))


def test_the_posterior_outvotes_one_wrong_answer():
    """u1 ≻ u0, u1 ≻ u2 (near u0), then a wrong "yes" for u3 = u0 over u1: the posterior
    mean's utility keeps u1 on top (two answers for it against one)."""
    r = archive.init_ranking(5, 3)
    u = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0.1], [1.0, 0, 0]])
    for x, wins in zip(u, (True, True, False, True)):
        r = archive.add(r, jnp.asarray(x, jnp.float32), jnp.bool_(wins))
    assert int(r.best) == 3
    util = u @ np.asarray(_FIT(r)[0].mean, np.float64)
    assert int(np.argmax(util)) == 1 and util[1] > util[3]


def test_a_bayes_factor_keeps_the_sharpest_temperature_the_answers_do_not_reject():
    """With B = 3 the fit is the lowest temperature whose evidence is within log 3 of the
    highest: never above the argmax's, equal to it when nothing else is that close, and
    still higher from 20 % flipped answers than from perfect ones (15 paired seeds)."""
    temps = np.asarray(bayes.TEMPERATURES)
    picked = {0.0: [], 0.2: []}
    for seed in range(15):
        utility = np.random.default_rng(100 + seed).normal(size=8)
        for flips in picked:
            r = _ranking(seed, 8, 30, flips=flips, utility=utility)
            _, t1, ev = _FIT(r)
            _, t3, _ = _FIT(r, bayes_factor=3.0)
            ev = np.asarray(ev, np.float64)
            within = [t for t, e in zip(temps, ev) if e >= ev.max() - np.log(3.0)]
            assert float(t3) == pytest.approx(min(within), rel=1e-6)
            assert float(t3) <= float(t1)
            picked[flips].append(float(t3))
    assert np.median(picked[0.2]) > 3 * np.median(picked[0.0]), picked
    with pytest.raises(ValueError, match=r"bayes_factor must be a real number in \[1.0, inf\)"):
        bayes.fit_temperature(_ranking(0, 3, 3), bayes_factor=0.5)


@pytest.mark.parametrize("temps", [(), (0.1, 0.0), (0.1, float("nan")), (-1.0,)])
def test_bad_temperatures_are_refused(temps):
    with pytest.raises(ValueError, match="temperatures must be a non-empty sequence"):
        bayes.fit_temperature(_ranking(0, 3, 3), temperatures=temps)
    with pytest.raises(TypeError, match="posterior must be a Laplace"):
        bayes.log_evidence("not a fit")

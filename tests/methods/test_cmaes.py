"""Tests of the CMA-ES baseline and the one-bit ablation (april_jax/methods/cmaes.py,
onebit.py, and their shared baseline.py).

The reference is pycma (``cma``, numpy only): the default constants, one
``tell`` from the same candidates, and the median generations-to-target on
sphere, ellipsoid and Rosenbrock in d = 10. Then invariants (weights, C
symmetric positive definite), determinism, jit = no-jit, vmap = a loop, and
the two episode methods on mountain car: deterministic, independent of the
batch, monotone under the expert's order, and bad input rejected before any
compile.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32

import envs
from april_jax.core.evaluate import evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.methods import baseline, cmaes, onebit


def _cma():
    """pycma, or a skip of the test that asked: only the comparisons with pycma
    need it, not the invariances, the loop method and the argument checks."""
    return pytest.importorskip("cma")


D = 10  # the dimension of the pycma comparisons
SEEDS = 7
MAX_GENERATIONS = 1000
TARGET = 1e-8

_ask = jax.jit(cmaes.ask, static_argnums=2)
_tell = jax.jit(cmaes.tell, static_argnums=3)


def _pycma(n, popsize=None, sigma0=1.0, **opts):
    # Plain CSA (pycma would pick TPA for some n) and no active update, as ours.
    cma = _cma()
    options = {"verbose": -9, "seed": 1, "CMA_active": False,
               "AdaptSigma": cma.sigma_adaptation.CMAAdaptSigmaCSA}
    if popsize is not None:
        options["popsize"] = popsize
    options.update(opts)
    return cma.CMAEvolutionStrategy(np.zeros(n), sigma0, options)


# ---------------------------------------------------------------- constants

@pytest.mark.parametrize("n", [5, 10, 37, 397])
def test_default_constants_equal_pycma(n):
    cfg = cmaes.CMAESConfig(n)
    es = _pycma(n)
    sp = es.sp
    assert cfg.popsize == sp.popsize == 4 + math.floor(3 * math.log(n))
    assert cfg.mu == sp.weights.mu == cfg.popsize // 2
    np.testing.assert_allclose(cfg.weights, np.asarray(sp.weights)[:cfg.mu], rtol=1e-12)
    np.testing.assert_allclose(cfg.mueff, sp.weights.mueff, rtol=1e-12)
    np.testing.assert_allclose(cfg.c_c, sp.cc, rtol=1e-12)
    np.testing.assert_allclose(cfg.c_1, sp.c1, rtol=1e-12)
    np.testing.assert_allclose(cfg.c_mu, sp.cmu, rtol=1e-12)
    # c_σ: the tutorial's Eq. (55); pycma 4.x uses n + μ_eff + 3 instead of + 5
    # (and caps it at 1/2, which bites only for n < 4).
    mueff = sp.weights.mueff
    np.testing.assert_allclose(cfg.c_sigma, (mueff + 2) / (n + mueff + 5), rtol=1e-12)
    np.testing.assert_allclose(es.adapt_sigma.cs, (mueff + 2) / (n + mueff + 3), rtol=1e-12)
    # d_σ − c_σ (the damping's own part) agrees.
    np.testing.assert_allclose(cfg.d_sigma - cfg.c_sigma,
                               es.adapt_sigma.damps - es.adapt_sigma.cs, rtol=1e-12)
    np.testing.assert_allclose(cfg.chi_n, sp.chiN if hasattr(sp, "chiN") else es.const.chiN,
                               rtol=1e-12)


def test_spec_population_sizes_and_weights():
    assert cmaes.CMAESConfig(37).popsize == 14
    assert cmaes.CMAESConfig(397).popsize == 21
    for n in (1, 5, 37, 397):
        w = cmaes.CMAESConfig(n).weights
        assert w.sum() == pytest.approx(1.0, abs=1e-12)
        assert np.all(w > 0) and np.all(np.diff(w) < 0)


def test_one_tell_equals_pycma():
    """Same candidates, same ranks, same start: same mean and paths; C to pycma's rounding."""
    n = 6
    cfg = cmaes.CMAESConfig(n)
    es = _pycma(n, sigma0=0.7, seed=3)
    x = np.asarray(es.ask())
    f = np.sum(x ** 2 * np.arange(1, n + 1), axis=1)
    es.tell(list(x), list(f))
    state = _tell(cmaes.init(jnp.zeros(n), 0.7, cfg), jnp.asarray(x, jnp.float32),
                       cmaes.ranks_from_fitness(jnp.asarray(f)), cfg)
    np.testing.assert_allclose(state.mean, es.mean, atol=1e-6)
    np.testing.assert_allclose(state.path_c, es.pc, atol=1e-6)
    # pycma's first C differs from Eq. (47) by an index-linear ~1e-5 diagonal term.
    np.testing.assert_allclose(state.cov, es.sm.C, atol=1e-3)
    assert not np.allclose(state.cov, np.eye(n), atol=1e-2)  # it did learn something


# ----------------------------------------------------- generations to target

def _sphere(x):
    return jnp.sum(x ** 2, axis=-1)


def _ellipsoid(x):
    c = 1e6 ** (jnp.arange(D) / (D - 1))
    return (x ** 2) @ c


def _rosenbrock(x):
    return jnp.sum(100 * (x[..., 1:] - x[..., :-1] ** 2) ** 2 + (1 - x[..., :-1]) ** 2, axis=-1)


FUNCTIONS = {"sphere": (0, "sphere"), "ellipsoid": (1, "elli"),  # and pycma's cma.ff.<name>
             "rosenbrock": (2, "rosen")}
X0 = {"sphere": 0.5, "ellipsoid": 0.5, "rosenbrock": 0.0}
SIGMA0 = 0.5


@jax.jit
def _study(which, x0, keys):
    """Best f per generation, (SEEDS, G), and the final states; one compile for all functions."""
    cfg = cmaes.CMAESConfig(D)

    def f(x):
        return jax.lax.switch(which, [_sphere, _ellipsoid, _rosenbrock], x)

    def run(key):
        def generation(state, k):
            x = cmaes.ask(state, k, cfg)
            fx = f(x)
            return cmaes.tell(state, x, cmaes.ranks_from_fitness(fx), cfg), jnp.min(fx)

        state = cmaes.init(x0, SIGMA0, cfg)
        return jax.lax.scan(generation, state, jax.random.split(key, MAX_GENERATIONS))

    final, best = jax.vmap(run)(keys)
    return best, final


@pytest.fixture(scope="module")
def studies():
    keys = jax.random.split(jax.random.key(2024), SEEDS)
    out = {}
    for name, (which, _) in FUNCTIONS.items():
        best, final = _study(which, jnp.full((D,), X0[name], jnp.float32), keys)
        out[name] = (np.asarray(best), final)
    return out


def _generations_to_target(best):
    hit = best < TARGET
    return np.where(hit.any(axis=1), np.argmax(hit, axis=1) + 1, np.inf)


def _pycma_generations(fn_name, x0):
    cma = _cma()
    fn = getattr(cma.ff, fn_name)
    gens = []
    for seed in range(1, SEEDS + 1):
        es = cma.CMAEvolutionStrategy(np.full(D, x0), SIGMA0, {
            "verbose": -9, "seed": seed, "CMA_active": False, "ftarget": TARGET,
            "tolfun": 0, "tolx": 0, "tolfunhist": 0, "maxiter": MAX_GENERATIONS})
        while not es.stop():
            xs = es.ask()
            es.tell(xs, [fn(x) for x in xs])
        gens.append(es.countiter if es.result.fbest < TARGET else np.inf)
    return np.asarray(gens, float)


@pytest.mark.parametrize("name", list(FUNCTIONS))
def test_generations_to_target_within_pycma_range(studies, name):
    ours = _generations_to_target(studies[name][0])
    theirs = _pycma_generations(FUNCTIONS[name][1], X0[name])
    ratio = np.median(ours) / np.median(theirs)
    print(f"{name}: median generations to f < {TARGET:g}: ours {np.median(ours)}, "
          f"pycma {np.median(theirs)}, ratio {ratio:.2f}")
    assert np.isfinite(np.median(ours)) and np.isfinite(np.median(theirs))
    assert 0.7 <= ratio <= 1.4, (ours, theirs)


def test_covariance_stays_symmetric_positive_definite(studies):
    final = studies["ellipsoid"][1]
    cov = np.asarray(final.cov, np.float64)
    np.testing.assert_array_equal(cov, np.swapaxes(cov, -1, -2))
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    b, d = np.asarray(final.eigvecs, np.float64), np.asarray(final.eigsqrt, np.float64)
    recon = np.einsum("sij,sj,skj->sik", b, d ** 2, b)
    scale = np.max(np.abs(cov), axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(recon / scale, cov / scale, atol=1e-4)
    # It learned the ellipsoid: C's axes ratio (√ of its condition) rose from 1 to
    # the order of the ellipsoid's √1e6 = 1000.
    cond = d.max(axis=1) / d.min(axis=1)
    assert np.all((cond > 100) & (cond < 10000)), cond
    assert np.all(np.isfinite(np.asarray(final.sigma)))


def test_tell_stops_instead_of_nan_after_sigma_underflow():
    cfg = cmaes.CMAESConfig(3)
    state = cmaes.init(jnp.ones(3), 1e-38, cfg)._replace(sigma=jnp.float32(0.0))
    x = jnp.ones((cfg.popsize, 3))
    new = _tell(state, x, jnp.arange(cfg.popsize), cfg)
    for a, b in zip(new[:-1], state[:-1]):
        np.testing.assert_array_equal(a, b)
    assert int(new.generation) == 1


# ------------------------------------------------------------ ask/tell API

def _generations(state, key, cfg, n_gen, jit):
    ask, tell = (_ask, _tell) if jit else (cmaes.ask, cmaes.tell)
    for k in jax.random.split(key, n_gen):
        x = ask(state, k, cfg)
        state = tell(state, x, cmaes.ranks_from_fitness(_sphere(x - 1.0)), cfg)
    return state


def test_same_key_same_result_and_jit_equals_no_jit():
    cfg = cmaes.CMAESConfig(5)
    s0 = cmaes.init(jnp.zeros(5), 1.0, cfg)
    a = _generations(s0, jax.random.key(7), cfg, 4, jit=True)
    b = _generations(s0, jax.random.key(7), cfg, 4, jit=True)
    c = _generations(s0, jax.random.key(8), cfg, 4, jit=True)
    eager = _generations(s0, jax.random.key(7), cfg, 4, jit=False)
    for x, y, z in zip(a, b, eager):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_allclose(x, z, rtol=1e-4, atol=1e-5)
    assert not np.allclose(a.mean, c.mean)


def test_vmap_over_runs_equals_loop():
    cfg = cmaes.CMAESConfig(5)
    means = jax.random.normal(jax.random.key(0), (3, 5))
    keys = jax.random.split(jax.random.key(1), 3)

    def gen(mean, key):
        state = cmaes.init(mean, 0.8, cfg)
        for k in jax.random.split(key, 3):
            x = cmaes.ask(state, k, cfg)
            state = cmaes.tell(state, x, cmaes.ranks_from_fitness(_sphere(x)), cfg)
        return state

    batched = jax.jit(jax.vmap(gen))(means, keys)
    single = jax.jit(gen)
    for r in range(3):
        one = single(means[r], keys[r])
        for x, y in zip(batched, one):
            # A batched eigh (XLA's CPU kernel for a stack of matrices) rounds
            # differently from a single one; after three generations float32
            # entries of order 1 differ by up to ~2e-5 (jax 0.10.2).
            np.testing.assert_allclose(x[r], y, rtol=1e-4, atol=5e-5)


def test_tell_uses_only_the_order():
    """Ranks and any monotone fitness give the same update; the mean is Σ w_i x_{i:λ}."""
    cfg = cmaes.CMAESConfig(4, popsize=6)
    state = cmaes.init(jnp.zeros(4), 1.0, cfg)
    x = _ask(state, jax.random.key(3), cfg)
    f = _sphere(x - 0.3)
    by_rank = _tell(state, x, cmaes.ranks_from_fitness(f), cfg)
    by_exp = _tell(state, x, cmaes.ranks_from_fitness(jnp.exp(3 * f) - 7), cfg)
    for a, b in zip(by_rank, by_exp):
        np.testing.assert_array_equal(a, b)
    order = np.argsort(np.asarray(f))[:cfg.mu]
    np.testing.assert_allclose(by_rank.mean, cfg.weights @ np.asarray(x)[order], rtol=1e-5)
    reversed_ = _tell(state, x, cmaes.ranks_from_fitness(-f), cfg)
    assert not np.allclose(reversed_.mean, by_rank.mean)


def test_win_count_ranks_and_ties_by_index():
    #          0 beats 1, 2;  1 beats 2;  3 beats 2: wins = [2, 1, 0, 1]
    beats = jnp.array([[0, 1, 1, 0], [0, 0, 1, 0], [0, 0, 0, 0], [0, 0, 1, 0]], bool)
    np.testing.assert_array_equal(cmaes.win_count_ranks(beats), [0, 1, 3, 2])
    np.testing.assert_array_equal(cmaes.ranks_from_fitness(jnp.array([2.0, 1.0, 2.0, 0.0])),
                                  [2, 1, 3, 0])


@pytest.mark.parametrize("kwargs, name", [
    ({"num_dims": 0}, "num_dims"), ({"num_dims": 3, "popsize": 1}, "popsize"),
    ({"num_dims": 3, "popsize": 2.5}, "popsize"), ({"num_dims": True}, "num_dims")])
def test_config_rejects_bad_fields(kwargs, name):
    with pytest.raises(ValueError, match=name):
        cmaes.CMAESConfig(**kwargs)


def test_init_rejects_bad_sigma_and_shape():
    cfg = cmaes.CMAESConfig(3)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="sigma"):
            cmaes.init(jnp.zeros(3), bad, cfg)
    with pytest.raises(ValueError, match="mean"):
        cmaes.init(jnp.zeros(4), 1.0, cfg)


# --------------------------------------------------------- episode methods

@pytest.fixture(scope="module")
def mountain_car():
    return envs.make("mountain_car")


def _drive(method, params, key, runs, steps):
    """States after each step and the per-step Performance, via the module's jitted step."""
    state = method.init(key, params, runs)
    states, perfs = [state], []
    for _ in range(steps):
        state, perf = baseline.step_jit(method, state, params)
        states.append(state)
        perfs.append(perf)
    return states, perfs


def _leaves_equal(a, b, run=None):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        if run is not None:
            x = x[run]
        np.testing.assert_array_equal(x, y if run is None else y[run])


def _check_expert_monotone(env, states, outcome_of):
    """The best's outcome never gets worse under the expert's order."""
    for old, new in zip(states[1:], states[2:]):
        assert not np.any(np.asarray(env.prefers(outcome_of(old), outcome_of(new))))


@pytest.fixture(scope="module")
def cma_study(mountain_car):
    env, params = mountain_car
    method = cmaes.CMAESMethod.for_env(env)
    return method, _drive(method, params, jax.random.key(11), 3, 3)


def test_cmaes_method_shapes_deterministic_and_monotone(mountain_car, cma_study):
    env, params = mountain_car
    method, (states, perfs) = cma_study
    assert method.points_per_step == 14 and method.config.num_dims == 37
    assert method.eval_rollouts == 1 and method.sigma0 == 1.0
    for p in perfs:
        assert p.value.shape == (3, 14) and p.success.shape == (3, 14)
    # Same key, fresh states: identical (a second pass hits the compile cache).
    again_states, again_perfs = _drive(method, params, jax.random.key(11), 3, 3)
    _leaves_equal(states[-1], again_states[-1])
    _leaves_equal(perfs, again_perfs)
    # The curve: monotone under the expert (steps to the top never increase here),
    # and each state's best θ really has the recorded performance.
    curve = np.concatenate([np.asarray(p.value) for p in perfs], axis=1)
    assert np.all(np.diff(curve, axis=1) <= 0)
    _check_expert_monotone(env, states, lambda s: s.best_outcome)
    final = states[-1]
    true = evaluate(env, method.policy, final.best_theta, final.eval_key[0], params, 1)
    np.testing.assert_array_equal(true.value, final.best_perf.value)
    np.testing.assert_array_equal(np.asarray(final.trajectories), [42, 42, 42])
    # The search moved: means and step sizes changed.
    assert not np.allclose(final.cma.mean, states[0].cma.mean)
    assert np.all(np.asarray(final.cma.generation) == 3)


def test_cmaes_run_does_not_depend_on_batch_size(mountain_car, cma_study):
    env, params = mountain_car
    method, (states3, perfs3) = cma_study
    states1, perfs1 = _drive(method, params, jax.random.key(11), 1, 3)
    # Run r is a function of its run key fold_in(key, r) alone. R = 1 vs R = 3 are
    # two programs: the values (whole steps) exactly, the CMA state's floats to
    # float32 reordering (another ranking in the search would move them by far more).
    for p1, p3 in zip(perfs1, perfs3):
        np.testing.assert_array_equal(p1.value[0], p3.value[0])
    for a, b in zip(states1[-1].cma, states3[-1].cma):
        assert_close_f32(a[0], b[0])
    np.testing.assert_array_equal(jax.random.key_data(states1[-1].key[0]),
                                  jax.random.key_data(states3[-1].key[0]))


def test_run_cmaes_truncates_and_matches_steps(mountain_car, cma_study):
    env, params = mountain_car
    method, (_, perfs) = cma_study
    out = cmaes.run_cmaes(env, params, jax.random.key(11), 3, 30)
    assert out.value.shape == (3, 30) and out.success.shape == (3, 30)
    manual = np.concatenate([np.asarray(p.value) for p in perfs], axis=1)[:, :30]
    np.testing.assert_array_equal(out.value, manual)


def test_one_bit_method(mountain_car):
    env, params = mountain_car
    method = onebit.OneBitMethod.for_env(env)
    assert method.points_per_step == 1
    states, perfs = _drive(method, params, jax.random.key(5), 3, 12)
    for p in perfs:
        assert p.value.shape == (3, 1)
    # The first step demonstrates x0 itself and asks nothing.
    np.testing.assert_array_equal(states[1].theta, states[0].theta)
    np.testing.assert_array_equal(states[1].sigma, states[0].sigma)
    _check_expert_monotone(env, states, lambda s: s.outcome)
    curve = np.concatenate([np.asarray(p.value) for p in perfs], axis=1)
    assert np.all(np.diff(curve, axis=1) <= 0)
    final = states[-1]
    # σ follows the one-fifth rule: s successes and 11 − s failures from σ0 = 1.
    s = np.asarray(final.successes)
    d = math.sqrt(37 + 1)
    np.testing.assert_allclose(final.sigma, np.exp((0.8 * s - 0.2 * (11 - s)) / d), rtol=1e-4)
    true = evaluate(env, method.policy, final.theta, final.eval_key[0], params, 1)
    np.testing.assert_array_equal(true.value, final.perf.value)
    # Deterministic and independent of the batch size.
    out = onebit.run_one_bit(env, params, jax.random.key(5), 1, 12)
    np.testing.assert_array_equal(out.value[0], curve[0])


def test_cancer_reports_survival_beside_the_metric():
    env, params = envs.make("cancer")
    policy = MLPPolicy(2, 3)  # small: only the plumbing is under test
    out = cmaes.run_cmaes(env, params, jax.random.key(0), 2, 5, policy=policy)
    assert set(out.extras) == {"survival"}
    assert out.value.shape == out.extras["survival"].shape == (2, 5)
    assert np.all((np.asarray(out.extras["survival"]) >= 0) & (np.asarray(out.extras["survival"]) <= 1))
    assert cmaes.CMAESMethod.for_env(env, policy).eval_rollouts == 100


# ------------------------------------------------------------- bad input

@pytest.fixture
def no_compile(monkeypatch):
    """Fail the test if anything gets traced or compiled."""
    def boom(*args, **kwargs):
        raise AssertionError("compiled before validating")
    monkeypatch.setattr(baseline, "step_jit", boom)
    monkeypatch.setattr(baseline, "evaluate", boom)
    for module in (cmaes, onebit):
        monkeypatch.setattr(module, "rollout_jit", boom)
        monkeypatch.setattr(module, "evaluate", boom)


@pytest.mark.parametrize("run", [cmaes.run_cmaes, onebit.run_one_bit])
@pytest.mark.parametrize("kwargs, name", [
    ({"runs": 0}, "runs"), ({"runs": 1.5}, "runs"), ({"trajectories": 0}, "trajectories"),
    ({"sigma0": 0.0}, "sigma0"), ({"sigma0": -1.0}, "sigma0"), ({"eval_rollouts": 0}, "eval_rollouts")])
def test_bad_input_raises_before_compile(no_compile, mountain_car, run, kwargs, name):
    env, params = mountain_car
    args = {"runs": 2, "trajectories": 5, **kwargs}
    runs, trajectories = args.pop("runs"), args.pop("trajectories")
    with pytest.raises(ValueError, match=name):
        run(env, params, jax.random.key(0), runs, trajectories, **args)


def test_bad_popsize_and_method_init_raise_before_compile(no_compile, mountain_car):
    env, params = mountain_car
    with pytest.raises(ValueError, match="popsize"):
        cmaes.run_cmaes(env, params, jax.random.key(0), 2, 5, popsize=1)
    method = cmaes.CMAESMethod.for_env(env)
    with pytest.raises(ValueError, match="runs"):
        method.init(jax.random.key(0), params, 0)
    with pytest.raises(ValueError, match="key"):
        method.init(jax.random.PRNGKey(0), params, 2)
    with pytest.raises(ValueError, match="num_dims"):
        cmaes.CMAESMethod(env, MLPPolicy(2, 9), cmaes.CMAESConfig(10))
    with pytest.raises(ValueError, match="damping"):
        onebit.OneBitMethod.for_env(env, damping=0.0)

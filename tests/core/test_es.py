"""The (1+λ)-ES with the 1/5th success rule (april_jax/core/es.py) against a
plain-Python reference ES that takes the same random numbers.

The reference draws its Gaussian vectors from the same keys (the key schedule
is the only thing it shares with the code under test) and does everything else
itself, one chain at a time in Python: the success count, the tie rule, the
choice of the best offspring, the 1/5th rule in integer arithmetic
(``5·s > λ`` rather than ``s/λ > 0.2``), the σ floor, the budget's generation
count and the final choice over the chains. The ES under test reports each
fitness call's inputs through a callback, so the two are compared generation
by generation, not only at the end.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from april_jax.core.es import ESConfig, one_plus_lambda

N = 5


def sphere(thetas, key):
    return -jnp.sum((thetas - 1.0) ** 2, axis=-1)


def plateaus(thetas, key):
    """Quantised sphere: many offspring tie their parent."""
    return -jnp.floor(2.0 * jnp.sum((thetas - 1.0) ** 2, axis=-1)) / 2.0


def noisy(thetas, key):
    return sphere(thetas, key) + 0.3 * jax.random.normal(key, thetas.shape[:1])


def with_holes(thetas, key):
    """NaN in part of the space (NaN counts as −∞)."""
    return jnp.where(thetas[:, 0] > 1.3, jnp.nan, sphere(thetas, key))


def _generations(budget, chains, per_generation):
    """docs/design.md §4's budget: the parents once, then whole generations of every chain."""
    g = 0
    while chains + (g + 1) * chains * per_generation <= budget:
        g += 1
    return g


def reference_es(fitness, theta0, key, *, popsize, budget, sigma0, restarts, accept_ties,
                 factor, sigma_min, init_std, reevaluate, seen=None):
    """A plain (1+λ)-ES, chain by chain; returns the final state and a per-generation log.

    ``seen``: the batches the ES under test evaluated, call by call. Each must
    equal the reference's own batch (parents, then ``x + σ·z``) to float32
    rounding — XLA draws ``z`` inside a fused program, which moves its last
    bit — and the reference then goes on from the ES's batch, so that a
    last-bit difference cannot flip a comparison and every later call is
    compared from the same state."""
    chains, lam = 1 + restarts, popsize
    per_generation = lam + int(reevaluate)
    generations = _generations(budget, chains, per_generation)

    def same_numbers(batch):
        if seen is None:
            return batch
        g = len(calls)
        assert g < len(seen), f"the ES made {len(seen)} fitness calls, the reference more"
        np.testing.assert_allclose(seen[g], batch, rtol=2e-6, atol=1e-6, err_msg=f"fitness call {g}")
        return np.asarray(seen[g], np.float32)

    def f_of(thetas, k):
        values = np.asarray(fitness(jnp.asarray(thetas), k), np.float32)
        return [-np.inf if np.isnan(v) else float(v) for v in values]

    calls, log = [], []
    k_init, k_eval, k_loop = jax.random.split(key, 3)
    start = np.float32(init_std) * np.asarray(jax.random.normal(k_init, (chains - 1, N), jnp.float32))
    parents = list(same_numbers(np.stack([np.asarray(theta0, np.float32)] + list(start))))
    parent_f = f_of(np.stack(parents), k_eval)
    sigma = [np.float32(sigma0)] * chains
    accepted = [0] * chains
    calls.append(np.stack(parents))
    for ks in jax.random.split(k_loop, generations):
        k_z, k_f = jax.random.split(ks)
        z = np.asarray(jax.random.normal(k_z, (chains, lam, N), jnp.float32))
        children = [[parents[c] + sigma[c] * z[c, i] for i in range(lam)] for c in range(chains)]
        batch = same_numbers(np.stack([y for chain in children for y in chain]
                                      + (list(parents) if reevaluate else [])))
        children = [[batch[c * lam + i] for i in range(lam)] for c in range(chains)]
        calls.append(batch)
        values = f_of(batch, k_f)
        if reevaluate:
            parent_f = values[chains * lam:]
        for c in range(chains):
            fs = values[c * lam:(c + 1) * lam]
            successes = sum((v >= parent_f[c]) if accept_ties else (v > parent_f[c]) for v in fs)
            best = max(range(lam), key=lambda i: (fs[i], -i))  # the first of the best
            if successes:
                parents[c], parent_f[c] = children[c][best], fs[best]
                accepted[c] += 1
            if 5 * successes > lam:
                sigma[c] = sigma[c] / np.float32(factor)
            elif 5 * successes < lam:
                sigma[c] = sigma[c] * np.float32(factor)
            sigma[c] = max(sigma[c], np.float32(sigma_min))
            log.append((c, successes, float(sigma[c])))
    j = max(range(chains), key=lambda c: (parent_f[c], -c))
    return dict(theta=parents[j], fitness=parent_f[j], chain=j, sigma=np.array(sigma),
                accepted=np.array(accepted), parents=np.stack(parents),
                parent_fitness=np.array(parent_f), calls=calls, log=log, generations=generations)


CASES = {
    # fitness, ESConfig; budget 2 + 25·20 = 502: 25 generations
    "sphere": (sphere, dict(budget=502)),
    "sphere, lambda 5, one chain, floor": (sphere, dict(popsize=5, restarts=0, budget=81,
                                                        sigma_min=0.4)),
    "plateaus, ties accepted": (plateaus, dict(budget=302)),
    "plateaus, strict": (plateaus, dict(budget=302, accept_ties=False)),
    "noisy, reevaluated": (noisy, dict(budget=222, reevaluate=True, restarts=1, sigma0=1.0)),
    "NaN holes, two restarts, lambda 20": (with_holes, dict(popsize=20, restarts=2, budget=483,
                                                            factor=0.8, init_std=0.5)),
    "NaN holes, two restarts, lambda 15": (with_holes, dict(popsize=15, restarts=2, budget=363,
                                                            factor=0.8, init_std=0.5)),
}

#: A rate of exactly 1/5 must keep σ for every λ: a float32 mean compared
#: with 0.2 got λ = 15, 25 wrong (3/15 is 0.20000002); es.py compares 5·s
#: with λ in integers. The λ = 15 case meets s = 3 in its third generation.


@pytest.mark.parametrize("name", [
    n for n in CASES])
def test_es_equals_the_plain_python_reference_generation_by_generation(name):
    fitness, changes = CASES[name]
    cfg = ESConfig(**{"sigma0": 0.5, **changes})
    key = jax.random.key(len(name))
    theta0 = np.linspace(-1.0, 0.5, N, dtype=np.float32)
    seen = []

    def recorded(thetas, k):
        jax.debug.callback(lambda x: seen.append(np.asarray(x)), thetas, ordered=True)
        return fitness(thetas, k)

    res = one_plus_lambda(recorded, jnp.asarray(theta0), key, cfg)
    jax.effects_barrier()
    fields = dict(popsize=cfg.popsize, budget=cfg.budget, sigma0=cfg.sigma0, restarts=cfg.restarts,
                  accept_ties=cfg.accept_ties, factor=cfg.factor, sigma_min=cfg.sigma_min,
                  init_std=cfg.init_std, reevaluate=cfg.reevaluate)
    ref = reference_es(fitness, theta0, key, **fields, seen=seen)  # compared call by call
    assert ref["generations"] == cfg.generations
    assert len(seen) == len(ref["calls"]) == 1 + cfg.generations
    np.testing.assert_array_equal(res.sigma, ref["sigma"])
    np.testing.assert_array_equal(res.accepted, ref["accepted"])
    np.testing.assert_array_equal(res.parents, ref["parents"])
    np.testing.assert_array_equal(res.theta, ref["theta"])
    assert int(res.chain) == ref["chain"]
    # the fitness, evaluated inside the ES's program, to its float32 rounding
    np.testing.assert_allclose(res.parent_fitness, ref["parent_fitness"], rtol=1e-6)
    np.testing.assert_allclose(res.fitness, ref["fitness"], rtol=1e-6)


def test_the_reference_runs_cover_every_branch_of_the_rule():
    """The cases above see success rates below, at and above 1/5 (not only 0 and
    1), steps on the σ floor, and strict ties that the tie rule would accept."""
    rates = set()
    for name, (fitness, changes) in CASES.items():
        cfg = ESConfig(**{"sigma0": 0.5, **changes})
        fields = {f: getattr(cfg, f) for f in ("popsize", "budget", "sigma0", "restarts", "accept_ties",
                                               "factor", "sigma_min", "init_std", "reevaluate")}
        ref = reference_es(fitness, np.linspace(-1.0, 0.5, N, dtype=np.float32),
                           jax.random.key(len(name)), **fields)
        rates |= {s / cfg.popsize for _, s, _ in ref["log"]}
        if cfg.sigma_min:
            assert any(sigma == np.float32(cfg.sigma_min) for *_, sigma in ref["log"])
    assert 0.2 in rates
    assert {0.1, 0.3} <= rates, sorted(rates)
    assert any(0 < r < 0.2 for r in rates) and any(0.2 < r < 1 for r in rates)


@pytest.mark.parametrize("lam", [
    5, 10, 15, 20, 25])
def test_a_success_rate_of_exactly_one_fifth_keeps_sigma(lam):
    """Exactly λ/5 offspring of every generation succeed (they tie the parent),
    so the 1/5th rule leaves σ at σ0, generation after generation."""
    def fifth(thetas, key):  # the parents score 0; offspring i of a chain 1 if i < λ/5, else -1
        m = thetas.shape[0]
        if m == 1:
            return jnp.zeros(1)
        return jnp.where(jnp.arange(m) % lam < lam // 5, 1.0, -1.0)

    cfg = ESConfig(popsize=lam, restarts=0, budget=1 + 4 * lam, sigma0=0.5)
    res = one_plus_lambda(fifth, jnp.zeros(N), jax.random.key(0), cfg)
    assert int(res.accepted[0]) == 4 and float(res.fitness) == 1.0
    np.testing.assert_array_equal(res.sigma, [np.float32(0.5)])


def test_one_fifth_rule_by_hand():
    """Two generations, worked out by hand on f(x) = x[0] with λ = 5, one chain.

    With z the first generation's draws, exactly one offspring (s/λ = 1/5) or two
    (2/5 > 1/5) beat the parent depending on the signs of z[:, 0]."""
    key = jax.random.key(11)
    cfg = ESConfig(popsize=5, restarts=0, budget=1 + 5, sigma0=0.5)
    first = lambda th, k: th[:, 0]  # noqa: E731
    res = one_plus_lambda(first, jnp.zeros(N), key, cfg)
    _, _, k_loop = jax.random.split(key, 3)
    k_z, _ = jax.random.split(jax.random.split(k_loop, 1)[0])
    z = np.asarray(jax.random.normal(k_z, (1, 5, N), jnp.float32))[0]
    s = int(np.sum(z[:, 0] >= 0))
    sigma = 0.5 / 0.85 if s > 1 else (0.5 if s == 1 else 0.5 * 0.85)
    np.testing.assert_allclose(float(res.sigma[0]), sigma, rtol=1e-6)
    if s:
        np.testing.assert_allclose(res.theta, 0.5 * z[np.argmax(z[:, 0])], rtol=1e-6)
    else:
        np.testing.assert_array_equal(res.theta, np.zeros(N))

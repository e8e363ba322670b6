"""Tests of the IRL baseline (projection method) and its cached reference policy."""

from __future__ import annotations

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32

import envs
from april_jax.core import es
from april_jax.core.evaluate import evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout_jit
from april_jax.methods import irl, reference

# Small shapes: mountain car cut to 200 steps (the shipped reference reaches the
# top in about 100), a tiny policy search.
TINY_ES = es.ESConfig(popsize=4, budget=26, sigma0=0.5, restarts=1)
TINY = irl.IRLConfig(es=TINY_ES)


def _mountain_car_short():
    env, params = envs.make("mountain_car")
    return env, dataclasses.replace(params, max_steps=200)


def _shipped(name, **changes):
    env, params = envs.make(name)
    params = dataclasses.replace(params, **changes)
    ref = reference.load_reference(env, params)
    assert ref is not None, f"no shipped reference for {name} {changes} at {reference.reference_path(env, params)}"
    return env, params, ref


# --------------------------------------------------------------------------
# Pure pieces against hand-computed values
# --------------------------------------------------------------------------


def test_project_closed_form():
    mu_bar = jnp.array([0.0, 0.0, 0.0])
    mu = jnp.array([2.0, 0.0, 0.0])
    mu_e = jnp.array([1.0, 1.0, 0.0])
    # t = <(2,0,0), (1,1,0)> / 4 = 1/2  ->  (1, 0, 0)
    np.testing.assert_allclose(irl.project(mu_bar, mu, mu_e), [1.0, 0.0, 0.0], atol=1e-7)
    # a second one: mu_bar = (1, 0, 1), mu = (0, 1, 1), mu_E = (0, 0, 0)
    # d = (-1, 1, 0), <d, mu_E - mu_bar> = <(-1,1,0), (-1,0,-1)> = 1, |d|^2 = 2, t = 1/2
    out = irl.project(jnp.array([1.0, 0.0, 1.0]), jnp.array([0.0, 1.0, 1.0]), jnp.zeros(3))
    np.testing.assert_allclose(out, [0.5, 0.5, 1.0], atol=1e-7)
    # mu = mu_bar: no move (and no NaN)
    same = irl.project(mu_e, mu_e, mu)
    np.testing.assert_array_equal(same, mu_e)
    # batched over a leading axis
    batch = irl.project(jnp.stack([mu_bar, mu_bar]), jnp.stack([mu, mu]), jnp.stack([mu_e, mu_e]))
    np.testing.assert_allclose(batch, [[1.0, 0.0, 0.0]] * 2, atol=1e-7)


def test_feature_expectations_by_hand():
    a = jnp.array([[0, 1, 1, -1], [0, 5, 2, 2]], jnp.int32)       # 5 >= capacity: private
    valid = jnp.array([[True, True, True, False], [True, True, True, True]])
    plain = irl.feature_expectations(a, valid, 3)
    np.testing.assert_allclose(plain, [[1 / 3, 2 / 3, 0, 0], [1 / 4, 0, 2 / 4, 0]], rtol=1e-6)
    term = irl.feature_expectations(a, valid, 3, terminal_feature=True)
    np.testing.assert_allclose(term[0], [1 / 4, 2 / 4, 0, 1 / 4], rtol=1e-6)
    np.testing.assert_allclose(term[1], [1 / 4, 0, 2 / 4, 0], rtol=1e-6)
    disc = irl.feature_expectations(a[:1], valid[:1], 3, discount=0.5, terminal_feature=True)
    z = 1 + 0.5 + 0.25 + 0.125
    np.testing.assert_allclose(disc[0], [1 / z, 0.75 / z, 0, 0.125 / z], rtol=1e-6)
    disc_valid = irl.feature_expectations(a[:1], valid[:1], 3, discount=0.5)
    np.testing.assert_allclose(disc_valid[0], [1 / 1.75, 0.75 / 1.75, 0, 0], rtol=1e-6)


# --------------------------------------------------------------------------
# The method on a short mountain car
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_runs():
    env, params = _mountain_car_short()
    _, _, ref = _shipped("mountain_car")
    method = irl.IRLMethod(env=env, policy=MLPPolicy.for_env(env), config=TINY,
                           reference_theta=tuple(ref.theta.tolist()))
    key = jax.random.key(3)
    states, perfs = [], []
    state = method.init(key, params, 3)
    states.append(state)
    for _ in range(4):
        state, perf = method.step(state, params)
        states.append(state)
        perfs.append(perf)
    return method, params, key, states, perfs


def test_distance_to_expert_never_increases(short_runs):
    _, _, _, states, perfs = short_runs
    dist = np.stack([np.asarray(s.distance) for s in states], axis=1)          # (R, I + 1)
    assert dist.shape == (3, 5)
    assert np.all(np.diff(dist, axis=1) <= 1e-6), dist
    assert np.any(dist[:, -1] < dist[:, 0] - 1e-3), dist                     # it does move
    for s in states:   # the distance field is what it says
        np.testing.assert_allclose(s.distance, np.linalg.norm(s.mu_expert - s.mu_bar, axis=-1),
                                   rtol=1e-5, atol=1e-6)
    assert perfs[0].value.shape == (3, 1) and perfs[0].success.shape == (3, 1)
    np.testing.assert_array_equal(states[-1].iteration, [4, 4, 4])


def test_expert_features_and_clusters(short_runs):
    method, params, _, states, _ = short_runs
    s0 = states[0]
    # mu_E: an L1-normalised vector of the shared clusters, terminal slot 0
    np.testing.assert_allclose(np.sum(s0.mu_expert, axis=-1), 1.0, rtol=1e-6)
    np.testing.assert_array_equal(s0.mu_expert[:, -1], 0.0)
    # the clusters grow with every demonstration and nothing was dropped
    counts = np.stack([np.asarray(s.clusters.count) for s in states], axis=1)
    assert np.all(np.diff(counts, axis=1) >= 0) and np.all(counts[:, 0] > 0)
    np.testing.assert_array_equal(states[-1].clusters.n_dropped, 0)
    method.check_state(states[-1])
    full = dataclasses.replace(states[-1], clusters=dataclasses.replace(
        states[-1].clusters, n_dropped=jnp.array([0, 2, 0], jnp.int32)))
    with pytest.raises(RuntimeError, match="capacity"):
        method.check_state(full)
    # the driver pads a batch with extra runs: their trouble is not the study's
    assert method.check_state(full, runs=1) is False
    # the expert's own feature vector, recomputed from scratch, is mu_E (deterministic env)
    env = method.env
    traj = rollout_jit(env, method.policy, jnp.asarray(method.reference_theta)[None],
                       jax.random.key(0), params, 1, False, None)
    mu = method._mu(jax.tree.map(lambda x: x[0], s0.clusters), traj.sensorimotor[0], traj.valid[0], params)
    np.testing.assert_allclose(mu[0], s0.mu_expert[0], atol=1e-6)


def test_determinism_and_runs_independent_of_R(short_runs):
    method, params, key, states, perfs = short_runs
    again = method.init(key, params, 3)
    one = method.init(key, params, 1)
    jax.tree.map(np.testing.assert_array_equal, jax.random.key_data(again.key),
                 jax.random.key_data(states[0].key))
    for i in range(4):
        again, p3 = method.step(again, params)
        one, p1 = method.step(one, params)
        np.testing.assert_array_equal(p3.value, perfs[i].value)
        np.testing.assert_array_equal(again.theta, states[i + 1].theta)
        np.testing.assert_allclose(p1.value[0], perfs[i].value[0])
        np.testing.assert_allclose(one.theta[0], states[i + 1].theta[0], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(one.distance[0], states[i + 1].distance[0], rtol=1e-5, atol=1e-6)


CLOSEST = dataclasses.replace(TINY, select="closest")


@pytest.fixture(scope="module")
def closest_runs():
    """``short_runs`` again (same key, runs, iterations), with ``select="closest"``."""
    env, params = _mountain_car_short()
    _, _, ref = _shipped("mountain_car")
    method = irl.IRLMethod(env=env, policy=MLPPolicy.for_env(env), config=CLOSEST,
                           reference_theta=tuple(ref.theta.tolist()))
    state = method.init(jax.random.key(3), params, 3)
    states, perfs = [state], []
    for _ in range(4):
        state, perf = method.step(state, params)
        states.append(state)
        perfs.append(perf)
    return method, params, ref, states, perfs


def test_select_closest_records_the_policy_closest_to_the_expert(closest_runs):
    """After iteration i the recorded policy is, among θ_0 … θ_i, the one whose
    feature vector μ (as computed at its own iteration) is nearest to μ_E —
    recomputed here in NumPy from the states' θ and μ."""
    method, params, _, states, perfs = closest_runs
    mu_e = np.asarray(states[0].mu_expert, np.float64)
    thetas = np.stack([np.asarray(s.theta) for s in states], axis=1)             # (R, I + 1, n)
    dist = np.stack([np.linalg.norm(mu_e - np.asarray(s.mu_last, np.float64), axis=-1)
                     for s in states], axis=1)                                   # (R, I + 1)
    not_last = moved = 0
    for i, (s, perf) in enumerate(zip(states[1:], perfs), start=1):
        pick = np.argmin(dist[:, :i + 1], axis=1)                                # first of the nearest
        np.testing.assert_array_equal(s.report_theta, thetas[np.arange(3), pick])
        np.testing.assert_allclose(s.report_distance, dist[np.arange(3), pick], rtol=1e-5, atol=1e-6)
        not_last += int(np.sum(pick != i))
        moved += int(np.sum(pick != 0))
        # the recorded performance is that policy's, on the run's evaluation key
        for r in range(3):
            alone = evaluate(method.env, method.policy, jnp.asarray(thetas[r, pick[r]])[None],
                             s.eval_key[r], params, CLOSEST.rollouts(method.env))
            np.testing.assert_allclose(perf.value[r], alone.value, rtol=1e-6)
            np.testing.assert_array_equal(perf.success[r], alone.success)
    # Both cases occur: the closest is an earlier policy, and a later one.
    assert not_last > 0 and moved > 0, (not_last, moved, dist)


def test_select_changes_what_is_recorded_not_the_search(closest_runs, short_runs):
    closest, last = closest_runs[3], short_runs[3]
    # select="closest" vs "last" are two compiled programs: the search's floats to
    # float32 reordering (a flipped decision in it would move them by far more).
    for a, b in zip(closest, last):
        for name in ("theta", "mu_bar", "mu_last", "distance", "search_value"):
            assert_close_f32(getattr(a, name), getattr(b, name), err_msg=name)
    for b in last[1:]:  # "last" records θ_i itself
        np.testing.assert_array_equal(b.report_theta, b.theta)


def test_run_irl_is_the_method_driven_by_hand(closest_runs):
    """run_irl's points are the recorded policies' performances, iteration by
    iteration; on mountain car cut at 200 steps a value is a whole number of
    steps, 200 exactly when the car never reached the top."""
    method, params, ref, _, perfs = closest_runs
    env = method.env
    perf = irl.run_irl(env, params, jax.random.key(3), 3, 4, config=CLOSEST, reference_theta=ref.theta)
    assert perf.value.shape == (3, 4) and perf.success.shape == (3, 4)
    np.testing.assert_array_equal(perf.value, np.concatenate([p.value for p in perfs], axis=1))
    np.testing.assert_array_equal(perf.success, np.concatenate([p.success for p in perfs], axis=1))
    value, success = np.asarray(perf.value), np.asarray(perf.success)
    assert CLOSEST.rollouts(env) == 1  # deterministic: one evaluation rollout
    np.testing.assert_array_equal(value, np.round(value))
    assert np.all((value >= 1) & (value <= 200))
    np.testing.assert_array_equal(value[success == 0], 200)
    assert np.all(value[success == 1] <= 200) and set(np.unique(success)) <= {0.0, 1.0}


# --------------------------------------------------------------------------
# The reference cache
# --------------------------------------------------------------------------

TINY_SEARCH = reference.ReferenceSearch(budget=22, popsize=10, chains=1, rounds=1, seed=1)


def test_reference_cache_round_trip(tmp_path, monkeypatch):
    env, params = envs.make("mountain_car")
    params = dataclasses.replace(params, max_steps=60)
    calls = []
    real = reference.search_reference

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(reference, "search_reference", counting)
    cache = str(tmp_path)
    theta = reference.reference_policy(env, params, cache_dir=cache, search=TINY_SEARCH)
    path = reference.reference_path(env, params, cache)
    assert os.path.basename(path) == "mountain_car_max_steps60.npz"
    assert len(calls) == 1 and os.path.exists(path)
    assert not [f for f in os.listdir(cache) if f.startswith(".tmp_")]       # no leftovers
    with np.load(path, allow_pickle=False) as data:                           # no pickle inside
        assert set(data.files) == {"theta", "meta"}
        meta = json.loads(str(data["meta"]))
        np.testing.assert_array_equal(data["theta"], theta)
    assert meta["env"] == "mountain_car" and meta["params"]["max_steps"] == 60
    assert meta["format_version"] == reference.FORMAT_VERSION
    assert meta["search"]["budget"] == 22 and "value" in meta["measured"]

    # read back: no new search, the same theta
    again = reference.reference_policy(env, params, cache_dir=cache, search=TINY_SEARCH)
    np.testing.assert_array_equal(again, theta)
    assert len(calls) == 1

    # different search settings: the file is stale, searched again
    other = dataclasses.replace(TINY_SEARCH, seed=2)
    assert reference.load_reference(env, params, cache_dir=cache, search=other) is None
    reference.reference_policy(env, params, cache_dir=cache, search=other)
    assert len(calls) == 2

    # a tampered format version is stale too
    meta_old = dict(meta, format_version=0)
    np.savez(path, theta=theta, meta=np.asarray(json.dumps(meta_old)))
    assert reference.load_reference(env, params, cache_dir=cache, search=TINY_SEARCH) is None
    reference.reference_policy(env, params, cache_dir=cache, search=TINY_SEARCH)
    assert len(calls) == 3
    assert reference.load_reference(env, params, cache_dir=cache, search=TINY_SEARCH) is not None

    # regenerate=True always searches; another noise level is another file
    reference.reference_policy(env, params, cache_dir=cache, search=TINY_SEARCH, regenerate=True)
    assert len(calls) == 4


def test_shipped_mountain_car_reference_reaches_the_top():
    env, params, ref = _shipped("mountain_car")
    perf = evaluate(env, MLPPolicy.for_env(env), jnp.asarray(ref.theta)[None], jax.random.key(0), params, 1)
    assert bool(perf.success[0]) and float(perf.value[0]) <= 110, perf
    assert ref.meta["measured"]["value"] == float(perf.value[0])


@pytest.mark.parametrize("noise", [0.0, 0.05, 0.1, 0.2])
def test_shipped_cancer_reference_beats_random(noise):
    env, params, ref = _shipped("cancer", noise_std=noise)
    policy = MLPPolicy.for_env(env)
    key = jax.random.key(7)
    mine = evaluate(env, policy, jnp.asarray(ref.theta)[None], key, params, 400)
    random = evaluate(env, policy, policy.init(jax.random.key(1), (32,)), key, params, 400)
    survival, random_survival = float(mine.extras["survival"][0]), float(jnp.mean(random.extras["survival"]))
    assert survival > random_survival + 0.15, (survival, random_survival)
    assert float(mine.value[0]) < float(jnp.mean(random.value)) - 1.0
    if noise == 0.0:   # "full dose until cured, then none": (0, 0) by month 8, survival ~0.5
        assert float(mine.value[0]) < 0.1 and survival > 0.4, (float(mine.value[0]), survival)


# --------------------------------------------------------------------------
# Bad input: ValueError naming the parameter, before anything compiles
# --------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs, name", [
    ({"discount": 0.0}, "discount"),
    ({"discount": 1.5}, "discount"),
    ({"select": "best"}, "select"),
    ({"num_trajectories": 0}, "num_trajectories"),
    ({"expert_trajectories": 2.5}, "expert_trajectories"),
    ({"eps": -1.0}, "eps"),
    ({"capacity": 0}, "capacity"),
    ({"terminal_feature": 1}, "terminal_feature"),  # a TypeError: not a bool
    ({"es": {"budget": 200}}, "es"),
])
def test_config_rejects_bad_values(kwargs, name):
    with pytest.raises((TypeError, ValueError), match=name):
        irl.IRLConfig(**kwargs)


def test_bad_calls_raise_before_compiling():
    env, params = _mountain_car_short()
    policy = MLPPolicy.for_env(env)
    theta = np.zeros(policy.num_params, np.float32)
    with pytest.raises(ValueError, match="runs"):
        irl.run_irl(env, params, jax.random.key(0), 0, 3, reference_theta=theta)
    with pytest.raises(ValueError, match="iterations"):
        irl.run_irl(env, params, jax.random.key(0), 2, 0, reference_theta=theta)
    with pytest.raises(ValueError, match="reference_theta"):
        irl.IRLMethod(env=env, policy=policy, reference_theta=(0.0, 1.0))
    with pytest.raises(ValueError, match="policy"):
        irl.IRLMethod(env=env, policy=MLPPolicy(3, 4), reference_theta=None)
    method = irl.IRLMethod(env=env, policy=policy, config=TINY, reference_theta=tuple(theta.tolist()))
    with pytest.raises(ValueError, match="key"):
        method.init(0, params, 2)
    with pytest.raises(ValueError, match="runs"):
        method.init(jax.random.key(0), params, -1)
    with pytest.raises(ValueError, match="budget"):
        reference.ReferenceSearch(budget=0)
    with pytest.raises(ValueError, match="regenerate"):
        reference.reference_policy(env, params, regenerate="yes")

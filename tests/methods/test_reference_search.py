"""The reference search's settings per env: rounds, and the warm start of a
noisy level from the noiseless reference (april_jax.methods.reference)."""

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from april_jax.core.policy import MLPPolicy
from april_jax.methods import reference

TINY = reference.ReferenceSearch(budget=22, popsize=10, chains=1, rounds=1, seed=1,
                                 eval_rollouts=8)


def test_rounds_default_by_stochasticity():
    auto = reference.ReferenceSearch()
    assert auto.rounds is None
    assert auto.for_env(envs.make("mountain_car")[0]).rounds == 3
    assert auto.for_env(envs.make("cancer")[0]).rounds == 6
    assert reference.ReferenceSearch(rounds=2).for_env(envs.make("cancer")[0]).rounds == 2


@pytest.mark.parametrize("kwargs, match", [
    ({"rounds": 0}, "rounds must be an integer >= 1"),
    ({"from_noiseless": 1}, "from_noiseless must be None or a bool"),
])
def test_bad_search_settings_name_the_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        reference.ReferenceSearch(**kwargs)


def test_shipped_mountain_car_reference_still_matches_its_metadata():
    env, params = envs.make("mountain_car")
    assert reference.load_reference(env, params) is not None


def test_noisy_search_starts_from_the_noiseless_reference(tmp_path):
    """A (1+λ)-ES never ends below its start, so a warm-started search at σ = 0.1
    scores at least what the noiseless reference scores on the same fitness;
    the cache says where the search started, and a cold search is another file."""
    env, base = envs.make("cancer")
    cache = str(tmp_path)
    shipped = {name: os.path.getmtime(os.path.join(reference.DEFAULT_CACHE_DIR, name))
               for name in os.listdir(reference.DEFAULT_CACHE_DIR)}
    noisy = dataclasses.replace(base, noise_std=0.1)
    theta = reference.reference_policy(env, noisy, cache_dir=cache, search=TINY)  # finds both
    noiseless = reference.load_reference(env, base, cache_dir=cache, search=TINY).theta
    with np.load(reference.reference_path(env, noisy, cache), allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
    assert meta["search"]["start"] == "noiseless reference"
    assert "start" not in json.loads(str(np.load(reference.reference_path(env, base, cache))["meta"]))["search"]
    policy = MLPPolicy.for_env(env)
    k_fit = jax.random.split(jax.random.key(TINY.seed), 3)[0]   # the search's fitness key
    both = jnp.asarray(np.stack([noiseless, theta]))
    start_fit, found_fit = np.asarray(
        reference.reference_fitness(env, policy, both, k_fit, noisy, 8))
    assert found_fit >= start_fit
    np.testing.assert_allclose(meta["measured"]["fitness"], found_fit, rtol=1e-5)
    cold = dataclasses.replace(TINY, from_noiseless=False)
    assert reference.load_reference(env, noisy, cache_dir=cache, search=cold) is None
    # Everything went to the given cache: the shipped files are untouched.
    assert sorted(os.listdir(cache)) == ["cancer.npz", "cancer_noise_std0.1.npz"]
    assert shipped == {name: os.path.getmtime(os.path.join(reference.DEFAULT_CACHE_DIR, name))
                       for name in os.listdir(reference.DEFAULT_CACHE_DIR)}


def test_the_fitness_is_the_envs_own_score_and_an_env_without_one_is_refused():
    """``trajectory_score`` asks the env (``env.score``, as float32); the
    reference fitness is its mean over the rollouts; an env with no score is
    refused before anything compiles."""
    from tiny_env import Reach

    env, params = envs.make("mountain_car")
    o = envs.MountainCarOutcome(jnp.asarray([True, False]), jnp.asarray([120, 1000], jnp.int32),
                                jnp.asarray([0.5, 0.3], jnp.float32))
    s = reference.trajectory_score(env, o, params)
    assert s.dtype == jnp.float32
    np.testing.assert_array_equal(s, env.score(o, params))
    # reached in 120 steps; failed 0.2 short of the goal: below every success
    np.testing.assert_allclose(s, [-120.0, -1200.0], rtol=1e-6)
    assert reference.has_trajectory_score(env) and not reference.has_trajectory_score(Reach())
    with pytest.raises(ValueError, match="score"):
        reference.trajectory_score(Reach(), None, None)
    with pytest.raises(ValueError, match=r"no reference fitness for env 'reach'.*score\(outcome"):
        reference.reference_policy(Reach(), Reach().default_params())

"""Batched rollouts: a plain Python reference, batching invariances, no retrace."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32

import envs
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout, rollout_jit


def _reference(env, policy, theta, traj_key, params):
    """One trajectory stepped in Python with the rollout's key schedule."""
    res = env.reset(traj_key, params)
    sm, valid = [], []
    for t in range(env.horizon(params)):
        out = policy.apply(theta, env.policy_input(res.obs, params))
        action = env.action_from_output(out)
        live = not bool(res.done)
        sm.append(np.asarray(env.sensorimotor(res.obs, action, params)) * live)
        valid.append(live)
        res = env.step(jax.random.fold_in(traj_key, t), res.state, action, params)
    return np.stack(sm), np.array(valid), res.state


def _cancer(noise=0.1):
    env = envs.Cancer()
    return env, envs.CancerParams(noise_std=noise), MLPPolicy.for_env(env, num_hidden=7)


def test_rollout_matches_python_reference():
    env, params, pol = _cancer(0.1)
    thetas = pol.init(jax.random.key(0), (3,)) * 2.0
    key = jax.random.key(42)
    traj = rollout(env, pol, thetas, key, params, num_trajectories=2)
    assert traj.sensorimotor.shape == (3, 2, 12, 3)
    assert traj.valid.shape == (3, 2, 12) and traj.length.shape == (3, 2)
    keys = jax.random.split(key, 6)
    for p in range(3):
        for k in range(2):
            sm, valid, final = _reference(env, pol, thetas[p], keys[p * 2 + k], params)
            np.testing.assert_allclose(traj.sensorimotor[p, k], sm, atol=1e-5)
            np.testing.assert_array_equal(traj.valid[p, k], valid)
            assert int(traj.length[p, k]) == valid.sum()
            np.testing.assert_allclose(traj.final_state.tumor[p, k], final.tumor, atol=1e-5)
            assert bool(traj.outcome.alive[p, k]) == bool(final.alive)
            np.testing.assert_allclose(
                traj.outcome.final_sum[p, k], final.tumor + final.toxicity, atol=1e-5)


def test_mountain_car_rollout_semantics():
    env, params = envs.make("mountain_car")
    pol = MLPPolicy.for_env(env)
    # A policy that pumps energy: output = +big * velocity input.
    wt = pol.unflatten(jnp.zeros(pol.num_params))
    wt = wt._replace(w1=wt.w1.at[1, 0].set(5.0), w2=wt.w2.at[0, 0].set(5.0))
    pump = pol.flatten(wt)
    thetas = jnp.stack([pump, jnp.zeros(pol.num_params)])
    traj = rollout(env, pol, thetas, jax.random.key(0), params)
    assert bool(traj.outcome.reached[0, 0]) and not bool(traj.outcome.reached[1, 0])
    steps = int(traj.outcome.steps[0, 0])
    assert 80 < steps < 200 and int(traj.length[0, 0]) == steps
    assert int(traj.outcome.steps[1, 0]) == 1000 and int(traj.length[1, 0]) == 1000
    # valid is a prefix; the sensorimotor vector is in [-1, 1], actions discrete.
    v = np.asarray(traj.valid[0, 0])
    assert v[:steps].all() and not v[steps:].any()
    sm = np.asarray(traj.sensorimotor)
    assert np.all(np.abs(sm) <= 1.0) and set(np.unique(sm[..., 2])) <= {-1.0, 0.0, 1.0}
    assert float(traj.outcome.max_position[0, 0]) >= 0.5


def test_common_random_numbers_batch_equals_loop():
    env, params, pol = _cancer(0.2)
    thetas = pol.init(jax.random.key(1), (4,))
    key = jax.random.key(9)
    batch = rollout(env, pol, thetas, key, params, 3, common_random_numbers=True)
    for p in range(4):
        one = rollout(env, pol, thetas[p:p + 1], key, params, 3, common_random_numbers=True)
        # 4 policies vs 1 are two programs: to float32 reordering (flags, lengths exactly)
        assert_close_f32(jax.tree.map(lambda o: o[0], one), jax.tree.map(lambda b: b[p], batch))
    # Same policy twice under CRN: identical trajectories; without CRN: not.
    twice = jnp.stack([thetas[0], thetas[0]])
    crn = rollout(env, pol, twice, key, params, 3, common_random_numbers=True)
    np.testing.assert_array_equal(crn.sensorimotor[0], crn.sensorimotor[1])
    ind = rollout(env, pol, twice, key, params, 3)
    assert not np.array_equal(ind.sensorimotor[0], ind.sensorimotor[1])


def test_same_key_same_result_different_key_different_noise():
    env, params, pol = _cancer(0.1)
    thetas = pol.init(jax.random.key(2), (2,))
    a = rollout(env, pol, thetas, jax.random.key(5), params, 4)
    b = rollout(env, pol, thetas, jax.random.key(5), params, 4)
    c = rollout(env, pol, thetas, jax.random.key(6), params, 4)
    jax.tree.map(np.testing.assert_array_equal, a, b)
    assert not np.allclose(a.final_state.tumor + a.final_state.toxicity,
                           c.final_state.tumor + c.final_state.toxicity)


def test_jit_equals_no_jit():
    env = envs.MountainCar()
    params = envs.MountainCarParams(max_steps=30)
    pol = MLPPolicy.for_env(env)
    thetas = pol.init(jax.random.key(3), (3,))
    jitted = rollout(env, pol, thetas, jax.random.key(0), params)
    with jax.disable_jit():
        plain = rollout(env, pol, thetas, jax.random.key(0), params)
    jax.tree.map(lambda x, y: np.testing.assert_allclose(x, y, atol=1e-5), jitted, plain)


def test_no_retrace_when_only_values_change():
    env, params, pol = _cancer(0.0)
    thetas = pol.init(jax.random.key(0), (5,))
    rollout(env, pol, thetas, jax.random.key(0), params, 2)
    before = rollout_jit._cache_size()
    for i in range(3):
        rollout(env, pol, thetas + i, jax.random.key(i),
                dataclasses.replace(params, noise_std=0.05 * i, tumor0=1.0 + i), 2)
    assert rollout_jit._cache_size() == before
    # A new horizon is a new shape: it compiles once more, as it must.
    rollout(env, pol, thetas, jax.random.key(0), dataclasses.replace(params, horizon=6), 2)
    assert rollout_jit._cache_size() == before + 1


def test_rollout_vmaps_over_env_params():
    env, _, pol = _cancer(0.0)
    thetas = pol.init(jax.random.key(0), (2,))
    noise = jnp.array([0.0, 0.1, 0.2])
    f = lambda s: rollout_jit(env, pol, thetas, jax.random.key(1), envs.CancerParams(noise_std=s), 2)
    batched = jax.vmap(f)(noise)
    for i, s in enumerate([0.0, 0.1, 0.2]):
        one = rollout(env, pol, thetas, jax.random.key(1), envs.CancerParams(noise_std=s), 2)
        np.testing.assert_allclose(batched.final_state.tumor[i], one.final_state.tumor, atol=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(thetas=jnp.zeros((3, 36))), r"thetas must have shape \(P, 37\)"),
        (dict(thetas=jnp.zeros(37)), r"thetas must have shape \(P, 37\)"),
        (dict(num_trajectories=0), "num_trajectories must be an integer >= 1"),
        (dict(key=0), "key must be a single typed PRNG key"),
        (dict(policy=MLPPolicy(3, 9)), "policy has 3 inputs"),
    ],
)
def test_bad_input_raises_before_compiling(kwargs, match):
    env, params = envs.make("mountain_car")
    args = dict(env=env, policy=MLPPolicy.for_env(env), thetas=jnp.zeros((3, 37)),
                key=jax.random.key(0), params=params, num_trajectories=1)
    args.update(kwargs)
    before = rollout_jit._cache_size()
    with pytest.raises(ValueError, match=match):
        rollout(**args)
    assert rollout_jit._cache_size() == before


@pytest.mark.parametrize("chunk", [None, 7, 64])
def test_early_exit_equals_plain_scan(chunk):
    env = envs.MountainCar()
    params = envs.MountainCarParams(max_steps=300)
    pol = MLPPolicy.for_env(env)
    wt = pol.unflatten(jnp.zeros(pol.num_params))
    wt = wt._replace(w1=wt.w1.at[1, 0].set(5.0), w2=wt.w2.at[0, 0].set(5.0))
    pump = pol.flatten(wt)[None] + 0.05 * jax.random.normal(jax.random.key(3), (6, pol.num_params))
    for thetas in (pump, pol.init(jax.random.key(0), (6,))):  # all reach the top / most do not
        plain = rollout(env, pol, thetas, jax.random.key(0), params, early_exit_chunk=0)
        early = rollout(env, pol, thetas, jax.random.key(0), params, early_exit_chunk=chunk)
        # the chunked while loop vs the plain scan: two programs, to float32 reordering
        # (steps, flags and lengths exactly: a step more or less would show there)
        assert_close_f32(early, plain)
    assert bool(jnp.all(plain.outcome.reached)) is False
    # invalid steps hold exactly zero
    assert float(jnp.abs(jnp.where(plain.valid[..., None], 0.0, plain.sensorimotor)).max()) == 0.0


def test_env_without_the_contract_is_rejected():
    class NotAnEnv:
        def reset(self, key, params):
            return None

    with pytest.raises(TypeError, match="missing: step, horizon"):
        rollout(NotAnEnv(), MLPPolicy(2, 3), jnp.zeros((1, 13)), jax.random.key(0), None)


def _stepped_states(env, policy, theta, traj_key, params):
    """The state before every step and every action, stepped in Python."""
    res = env.reset(traj_key, params)
    states, actions = [], []
    for t in range(env.horizon(params)):
        action = env.action_from_output(policy.apply(theta, env.policy_input(res.obs, params)))
        states.append(res.state)
        actions.append(np.asarray(action))
        res = env.step(jax.random.fold_in(traj_key, t), res.state, action, params)
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *states), \
        np.stack(actions)


@pytest.mark.parametrize("case", ["mountain_car", "cancer"])
def test_recorded_states_follow_env_step_and_leave_the_trajectory_unchanged(case):
    """``record_states=True`` adds every step's state and action, equal to a
    Python loop over env.step with the same keys; everything else is the
    trajectory without it, to float32 reordering (on mountain car: against the
    early-exit loop)."""
    if case == "mountain_car":
        env, params = envs.MountainCar(), envs.MountainCarParams(max_steps=300)
        pol = MLPPolicy.for_env(env)
        wt = pol.unflatten(jnp.zeros(pol.num_params))
        wt = wt._replace(w1=wt.w1.at[1, 0].set(5.0), w2=wt.w2.at[0, 0].set(5.0))
        thetas = jnp.concatenate([pol.flatten(wt)[None], pol.init(jax.random.key(0), (2,))])
        k, crn = 1, False
    else:
        env, params, pol = _cancer(0.2)
        thetas = pol.init(jax.random.key(1), (2,)) * 2.0
        k, crn = 2, True
    key = jax.random.key(5)
    plain = rollout(env, pol, thetas, key, params, k, crn)
    recorded = rollout(env, pol, thetas, key, params, k, crn, record_states=True)
    assert plain.states is None and plain.actions is None
    # record_states=True is another compiled program: to float32 reordering
    assert_close_f32(recorded._replace(states=None, actions=None), plain)
    if case == "mountain_car":
        assert bool(recorded.outcome.reached[0, 0]) and not bool(jnp.all(recorded.outcome.reached))
    T = env.horizon(params)
    assert recorded.actions.shape == (thetas.shape[0], k, T, env.action_dim)
    keys = jax.random.split(key, k) if crn else jax.random.split(key, thetas.shape[0] * k)
    for p in range(thetas.shape[0]):
        for j in range(k):
            states, actions = _stepped_states(env, pol, thetas[p], keys[j if crn else p * k + j],
                                              params)
            jax.tree.map(lambda a, b: np.testing.assert_allclose(a[p, j], b, rtol=1e-5, atol=1e-6),
                         recorded.states, states)
            np.testing.assert_allclose(recorded.actions[p, j], actions, rtol=1e-5, atol=1e-6)


def test_record_states_must_be_a_bool():
    env, params = envs.make("mountain_car")
    with pytest.raises(TypeError, match="record_states must be True or False"):
        rollout(env, MLPPolicy.for_env(env), jnp.zeros((1, 37)), jax.random.key(0), params,
                record_states=1)

"""The MLP policy: parameter counts, layout, and the batched apply."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from april_jax.core.policy import MLPPolicy


def test_paper_parameter_counts():
    assert MLPPolicy.for_env(envs.MountainCar()).num_params == 37
    assert MLPPolicy.for_env(envs.Cancer()).num_params == 397


def test_flat_layout_round_trip_and_equation():
    pol = MLPPolicy(2, 3)
    theta = jnp.arange(pol.num_params, dtype=jnp.float32) / 10
    wt = pol.unflatten(theta)
    np.testing.assert_array_equal(wt.w1, theta[:6].reshape(2, 3))
    np.testing.assert_array_equal(wt.b1, theta[6:9])
    np.testing.assert_array_equal(wt.w2[:, 0], theta[9:12])
    np.testing.assert_array_equal(wt.b2, theta[12:])
    np.testing.assert_array_equal(pol.flatten(wt), theta)
    x = np.array([0.3, -0.7])
    w1, b1, w2, b2 = (np.asarray(a, float) for a in wt)
    expect = b2[0] + sum(w2[h, 0] * np.tanh(b1[h] + x @ w1[:, h]) for h in range(3))
    np.testing.assert_allclose(pol.apply(theta, jnp.asarray(x, jnp.float32))[0], expect, rtol=1e-6)


@pytest.mark.parametrize("outputs", [1, 2])
def test_apply_batch_equals_loop_of_apply(outputs):
    pol = MLPPolicy(2, 9, outputs)
    thetas = pol.init(jax.random.key(0), (5,))
    x = jax.random.uniform(jax.random.key(1), (5, 2), minval=-1, maxval=1)
    got = pol.apply_batch(pol.batch_major(thetas), x)
    ref = jnp.stack([pol.apply(thetas[i], x[i]) for i in range(5)])
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-6)


def test_bad_configuration_and_theta_shape():
    with pytest.raises(ValueError, match="num_hidden must be an integer >= 1"):
        MLPPolicy(2, 0)
    pol = MLPPolicy(2, 9)
    with pytest.raises(ValueError, match="num_params=37"):
        pol.check_theta(jnp.zeros((4, 36)))

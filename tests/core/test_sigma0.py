"""The self-training step size σ0 follows the policy's dimension (docs/design.md §4)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from april_jax.core.es import ESConfig, one_plus_lambda, scaled_sigma0
from april_jax.core.policy import MLPPolicy


def test_rule_is_half_at_mountain_car_and_grows_in_proportion():
    assert scaled_sigma0(37) == pytest.approx(0.5, rel=1e-12)
    assert scaled_sigma0(397) == pytest.approx(0.5 * 397 / 37, rel=1e-12)
    assert scaled_sigma0(2 * 37) == pytest.approx(1.0, rel=1e-12)
    n_mc = MLPPolicy.for_env(envs.make("mountain_car")[0]).num_params
    n_cancer = MLPPolicy.for_env(envs.make("cancer")[0]).num_params
    assert (n_mc, n_cancer) == (37, 397)  # the paper's networks (docs/design.md §5)
    assert ESConfig().sigma0 is None
    assert ESConfig().sigma0_for(n_mc) == pytest.approx(0.5)
    assert ESConfig(sigma0=0.3).sigma0_for(n_cancer) == 0.3


def test_es_with_the_rule_equals_the_es_with_that_number():
    def fitness(thetas, key):
        del key
        return -jnp.sum((thetas - 1.0) ** 2, axis=-1)

    theta0 = jnp.zeros(20)
    key = jax.random.key(0)
    auto = one_plus_lambda(fitness, theta0, key, ESConfig(budget=60))
    fixed = one_plus_lambda(fitness, theta0, key, ESConfig(budget=60, sigma0=scaled_sigma0(20)))
    for a, b in zip(jax.tree.leaves(auto), jax.tree.leaves(fixed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "1"])
def test_bad_sigma0_names_the_parameter(bad):
    with pytest.raises((TypeError, ValueError), match=r"ESConfig: sigma0 must be a real number in \(0.0, inf\)"):
        ESConfig(sigma0=bad)

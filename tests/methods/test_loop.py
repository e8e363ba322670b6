"""The APRIL loop end to end on a tiny env, plus the ES, driver and checkpoints."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32
from tiny_env import Reach

import april_jax
from april_jax import driver
from april_jax.core import keys as keys_lib
from april_jax.core.es import ESConfig, one_plus_lambda
from april_jax.core.evaluate import evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout
from april_jax.methods.experts import EmulatedExpert, NoisyExpert
from april_jax.methods.loop import APRILConfig, APRILMethod

ENV = Reach()
PARAMS = ENV.default_params()
POLICY = MLPPolicy.for_env(ENV)
CONFIG = APRILConfig(es=ESConfig(budget=62))  # 2 chains x (1 + 3 generations x 10)
QUERIES = 10


def _run(runs, seed=0, queries=QUERIES, config=CONFIG, **kw):
    return april_jax.run(ENV, config, key=seed, runs=runs, iterations=queries,
                         progress=False, **kw)


@pytest.fixture(scope="module")
def six_runs():
    return _run(6)


# ----- the (1+λ)-ES -------------------------------------------------------

def test_es_solves_a_sphere_and_counts_its_budget():
    cfg = ESConfig(budget=2000)
    assert cfg.generations == 99 and cfg.evaluations == 2 + 99 * 20 <= cfg.budget
    calls = []

    def sphere(th, key):
        calls.append(th.shape)
        return -jnp.sum((th - 1.0) ** 2, axis=-1)

    res = jax.jit(lambda k: one_plus_lambda(sphere, jnp.zeros(10), k, cfg))(jax.random.key(0))
    assert calls == [(2, 10), (20, 10)]  # parents once, then one traced generation
    assert float(res.fitness) > -1e-4
    np.testing.assert_allclose(res.theta, 1.0, atol=1e-2)
    assert int(res.accepted.sum()) > 0


def test_es_ties_accepted_vs_strict_on_a_flat_function():
    flat = lambda th, key: jnp.zeros(th.shape[0])  # noqa: E731
    key = jax.random.key(1)
    ties = one_plus_lambda(flat, jnp.zeros(3), key, ESConfig(budget=42, sigma0=0.5))
    strict = one_plus_lambda(flat, jnp.zeros(3), key, ESConfig(budget=42, sigma0=0.5, accept_ties=False))
    g = ESConfig(budget=42).generations
    # Ties: every offspring succeeds, the parent moves, sigma grows by 1/c per generation.
    np.testing.assert_array_equal(ties.accepted, [g, g])
    np.testing.assert_allclose(ties.sigma, 0.5 / 0.85 ** g, rtol=1e-5)
    # Strict: nothing succeeds, nothing moves, sigma shrinks (docs/design.md §4's collapse).
    np.testing.assert_array_equal(strict.accepted, [0, 0])
    np.testing.assert_allclose(strict.sigma, 0.5 * 0.85 ** g, rtol=1e-5)
    np.testing.assert_array_equal(strict.parents[0], np.zeros(3))


def test_es_reevaluation_compares_with_the_parents_fresh_value():
    cfg = ESConfig(budget=200, reevaluate=True)
    assert (cfg.generations, cfg.evaluations) == (9, 200)
    calls = []

    def lucky_first(th, key):  # every value is 0, except the parents' first evaluation
        calls.append(th.shape[0])
        return jnp.full(th.shape[0], 10.0 if th.shape[0] == 2 else 0.0)

    kept = one_plus_lambda(lucky_first, jnp.zeros(3), jax.random.key(0), ESConfig(budget=42))
    fresh = one_plus_lambda(lucky_first, jnp.zeros(3), jax.random.key(0),
                            ESConfig(budget=44, reevaluate=True))
    assert calls == [2, 20, 2, 22]
    np.testing.assert_array_equal(kept.accepted, [0, 0])  # the lucky 10 is never beaten
    assert np.all(np.asarray(fresh.accepted) > 0)  # ties with the fresh 0 are accepted


def test_es_config_rejects_bad_values():
    with pytest.raises(ValueError, match="budget must be >= chains"):
        ESConfig(budget=10)
    with pytest.raises(ValueError, match="popsize"):
        ESConfig(popsize=0)
    with pytest.raises(ValueError, match="sigma0"):
        ESConfig(sigma0=-1.0)
    with pytest.raises(ValueError, match="factor"):
        ESConfig(factor=1.5)


# ----- the loop -----------------------------------------------------------

def test_loop_learns_on_a_tiny_env(six_runs):
    """The expert's criterion after 10 queries clearly beats random policies'."""
    thetas = POLICY.init(jax.random.key(123), (2000,))
    random = float(np.mean(evaluate(ENV, POLICY, thetas, jax.random.key(0), PARAMS, 1).value))
    learned = six_runs.value[:, -1]
    assert six_runs.value.shape == (6, QUERIES)
    assert learned.mean() < 0.35 * random, (learned, random)
    assert np.median(learned) < 0.15
    # The best so far never gets worse under the expert's order (here: the metric).
    assert np.all(np.diff(six_runs.value, axis=1) <= 1e-6)


def test_loop_is_deterministic_and_runs_are_independent_of_batch(six_runs):
    again = _run(6)
    np.testing.assert_array_equal(again.value, six_runs.value)  # one program twice: bit for bit
    alone = _run(1)
    # R = 1 vs R = 6 are two programs: to float32 reordering. A flipped decision in
    # the search (another accepted offspring, another answer) moves a value by far more.
    assert_close_f32(alone.value[0], six_runs.value[0])
    other = _run(6, seed=1)
    assert not np.array_equal(other.value, six_runs.value)


def test_no_retrace_after_the_first_iteration():
    method = APRILMethod(ENV, POLICY, QUERIES, CONFIG)
    counts = []
    driver.drive(method, jax.random.key(3), PARAMS, 1, QUERIES, progress=False,
                 on_step=lambda done, perf, state: counts.append(driver.trace_count(method)))
    assert len(counts) == QUERIES and counts[0] >= 1
    assert counts == [counts[0]] * QUERIES  # traced by the first step at most


def test_archive_grows_by_one_demonstration_per_query(six_runs):
    rk = six_runs.state.archive.ranking
    np.testing.assert_array_equal(rk.count, QUERIES + 1)
    np.testing.assert_array_equal(rk.n_constraints + rk.n_duplicates, QUERIES)
    assert np.all(np.asarray(six_runs.state.queries) == QUERIES)


def test_propose_then_update_equals_step():
    method = APRILMethod(ENV, POLICY, 3, CONFIG)
    state = jax.jit(method.init, static_argnums=2)(jax.random.key(4), PARAMS, 2)
    stepped, perf = jax.jit(method.step)(state, PARAMS)
    proposal = jax.jit(method.propose)(state, PARAMS)
    keys = jax.vmap(lambda k: keys_lib.streams(k).expert)(state.key)
    answer = jax.vmap(method.expert)(keys, proposal.outcome, state.best_outcome)
    updated, perf2 = jax.jit(method.update)(state, proposal, answer, PARAMS)
    # One jitted step vs propose, expert and update jitted apart: two programs, so
    # floats to float32 reordering; counts, answers, indices and keys exactly (a
    # flipped decision would also move the floats by far more than the tolerance).
    assert_close_f32(updated, stepped)
    assert_close_f32(perf2.value, perf.value)


def test_noisy_expert_flips_answers():
    outcome = lambda d: Reach().outcome(  # noqa: E731
        type("S", (), {"x": jnp.float32(d)})(), PARAMS)
    near, far = outcome(0.7), outcome(0.0)
    key = jax.random.key(0)
    assert bool(EmulatedExpert(ENV)(key, near, far))
    assert not bool(NoisyExpert(ENV, 1.0)(key, near, far))
    assert bool(NoisyExpert(ENV, 0.0)(key, near, far))
    flips = jax.vmap(lambda k: NoisyExpert(ENV, 0.3)(k, near, far))(
        jax.random.split(key, 4000))
    assert abs(1 - float(jnp.mean(flips)) - 0.3) < 0.03
    with pytest.raises(ValueError, match="flip"):
        NoisyExpert(ENV, 1.5)


def test_cluster_overflow_is_counted_and_reported():
    cfg = dataclasses.replace(CONFIG, cluster_capacity=2, eps=0.05)
    with pytest.warns(RuntimeWarning, match="cluster_capacity"):
        res = _run(2, config=cfg)
    assert res.health["dropped_clusters"].shape == (2,)
    assert np.all(res.health["dropped_clusters"] > 0)
    # Counted again from scratch: replay each run's demonstrations (Reach is
    # deterministic) through a plain-Python leader pass with a 2-centre buffer.
    arch = res.state.archive
    for r in range(2):
        n_demos = int(arch.ranking.count[r])
        traj = rollout(ENV, POLICY, arch.theta[r, :n_demos], jax.random.key(0), PARAMS)
        sm, valid = np.asarray(traj.sensorimotor[:, 0]), np.asarray(traj.valid[:, 0])
        shared, dropped = [], 0
        for points in (sm[i][valid[i]] for i in range(n_demos)):
            new = []
            for x in points:  # a step within eps of a centre joins it, else founds one
                if not any(np.linalg.norm(x - c) < cfg.eps for c in shared + new):
                    new.append(x)
            room = cfg.cluster_capacity - len(shared)
            shared += new[:room]
            dropped += max(0, len(new) - room)
        assert len(shared) == cfg.cluster_capacity
        assert int(res.health["dropped_clusters"][r]) == dropped, (r, dropped)


def test_health_counts_are_zero_on_a_healthy_run(six_runs):
    assert set(six_runs.health) == {"nonfinite", "dropped_clusters", "unconverged"}
    np.testing.assert_array_equal(six_runs.health["nonfinite"], 0)
    np.testing.assert_array_equal(six_runs.health["dropped_clusters"], 0)


def test_nonfinite_trajectories_are_counted():
    from april_jax.methods.selftraining import nonfinite_count as _nonfinite
    sm = jnp.zeros((3, 4, 2)).at[1, 2, 0].set(jnp.nan).at[2, 3, 1].set(jnp.inf)
    valid = jnp.ones((3, 4), bool).at[2, 3].set(False)  # the inf is past the end
    assert int(_nonfinite(sm, valid)) == 1


def test_bad_input_is_rejected_before_compiling():
    with pytest.raises(ValueError, match="runs"):
        april_jax.run(ENV, CONFIG, key=0, runs=0, iterations=3)
    with pytest.raises(ValueError, match="iterations"):
        april_jax.run(ENV, CONFIG, key=0, runs=1, iterations=0)
    with pytest.raises(ValueError, match="criterion"):
        APRILConfig(criterion="eeus")
    with pytest.raises(ValueError, match="C must"):
        APRILConfig(C=0.0)
    with pytest.raises(ValueError, match="num_trajectories"):
        APRILConfig(num_trajectories=0)
    with pytest.raises(ValueError, match="resume"):
        april_jax.run(ENV, CONFIG, key=0, runs=1, iterations=2, resume=True)


# ----- checkpoints --------------------------------------------------------

class _Stop(Exception):
    pass


def test_interrupted_run_resumes_bit_for_bit(tmp_path, six_runs):
    path = str(tmp_path / "ck.npz")

    def stop_after_4(done, perf, state):
        if done == 4:
            raise _Stop

    with pytest.raises(_Stop):
        _run(6, checkpoint=path, on_step=stop_after_4)
    with np.load(path, allow_pickle=False) as data:  # readable without pickle
        assert int(data["meta:points"]) == 4
    resumed = _run(6, checkpoint=path, resume=True)
    assert_same_results(resumed, six_runs)


def _leaves(tree):
    """Every leaf with its path, PRNG keys as their key data, as numpy arrays."""
    out = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        out[jax.tree_util.keystr(path)] = np.asarray(leaf)
    return out


def assert_same_results(a, b):
    """Bit for bit: every leaf of the final state, and the raw result arrays."""
    assert jax.tree.structure(a.state) == jax.tree.structure(b.state)
    left, right = _leaves(a.state), _leaves(b.state)
    assert list(left) == list(right) and len(left) > 10
    for name in left:
        assert left[name].dtype == right[name].dtype, name
        np.testing.assert_array_equal(left[name], right[name], err_msg=f"state{name}", strict=True)
    np.testing.assert_array_equal(a.value, b.value, strict=True)
    np.testing.assert_array_equal(a.success, b.success, strict=True)
    for field in ("extras", "health"):
        x, y = getattr(a, field), getattr(b, field)
        assert set(x) == set(y), field
        for name in x:
            np.testing.assert_array_equal(x[name], y[name], err_msg=f"{field}[{name}]", strict=True)


def test_the_bit_for_bit_check_sees_one_changed_bit(six_runs):
    """assert_same_results fails on a state that differs in one leaf by one ulp."""
    theta = np.asarray(six_runs.state.archive.theta)
    bumped = theta.copy()
    bumped.flat[7] = np.nextafter(bumped.flat[7], np.float32(np.inf))
    state = dataclasses.replace(six_runs.state, archive=dataclasses.replace(
        six_runs.state.archive, theta=jnp.asarray(bumped)))
    with pytest.raises(AssertionError, match="theta"):
        assert_same_results(six_runs._replace(state=state), six_runs)


def test_resume_refuses_another_configuration(tmp_path):
    path = str(tmp_path / "ck.npz")
    _run(1, checkpoint=path)
    with pytest.raises(ValueError, match="another configuration"):
        _run(1, seed=9, checkpoint=path, resume=True)


def test_runs_split_over_two_devices_give_the_same_results(tmp_path):
    """shard_map over the run axis (2 host devices, padded) = one device.

    The same decisions everywhere; values to float32 rounding (a device's
    smaller batch may vectorise a reduction differently)."""
    import os
    import subprocess
    import sys

    script = """
import jax, numpy as np
assert jax.local_device_count() == 2, jax.devices()
import april_jax
from april_jax.core.es import ESConfig
from close import assert_close_f32
from tiny_env import Reach
cfg = april_jax.APRILConfig(es=ESConfig(budget=42))
one = april_jax.run(Reach(), cfg, key=5, runs=4, iterations=4, progress=False, devices=1)
two = april_jax.run(Reach(), cfg, key=5, runs=3, iterations=4, progress=False, devices=2)
# Two devices vs one (and R = 3 vs 4): other programs, values to float32 reordering
# (a flipped decision would move them by far more); the decisions exactly.
assert_close_f32(two.value, one.value[:3])
np.testing.assert_array_equal(one.state.archive.ranking.best[:3], two.state.archive.ranking.best)
np.testing.assert_array_equal(one.state.archive.ranking.winner[:3], two.state.archive.ranking.winner)
assert two.value.shape == (3, 4) and two.state.archive.ranking.count.shape == (3,)
# A second drive of an equal method on the same devices (another study's noise level,
# another seed) reuses the first one's trace and program: nothing traced again.
# (april_jax.run's method is equal to these: its two drives above traced it once per path.)
from april_jax import driver
method = april_jax.APRILMethod(Reach(), april_jax.MLPPolicy.for_env(Reach()), 4, cfg)
before = driver.trace_count(method)
assert before == 2, before
driver.drive(method, jax.random.key(1), Reach().default_params(), 3, 4, progress=False, devices=2)
again = april_jax.APRILMethod(Reach(), april_jax.MLPPolicy.for_env(Reach()), 4, cfg)
driver.drive(again, jax.random.key(2), Reach().default_params(), 3, 4, progress=False, devices=2)
assert driver.trace_count(again) == before, driver.trace_count(again)
print("ok", one.value[:, -1])
"""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2 " + os.environ["APRIL_TEST_XLA_FLAGS"],
               JAX_PLATFORMS="cpu",  # tiny_env in tests/, above this file; april_jax is installed
               PYTHONPATH=os.pathsep.join([os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                           os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.startswith("ok")


def test_cmaes_as_the_self_training_optimiser():
    """docs/design.md §4's ablation runs through the same loop and still learns."""
    res = _run(3, config=APRILConfig(optimizer="cmaes", es=ESConfig(budget=62)))
    assert res.value.shape == (3, QUERIES) and np.all(np.isfinite(res.value))
    np.testing.assert_array_equal(res.state.archive.ranking.count, QUERIES + 1)
    # Random policies end 0.87 from the target on average (test above).
    assert res.value[:, -1].mean() < 0.2
    assert np.all(res.value[:, -1] <= res.value[:, 0])
    with pytest.raises(ValueError, match="optimizer"):
        APRILConfig(optimizer="adam")


# ----- APRILConfig(best="utility") ----------------------------------------

def _np_utilities(rk):
    """⟨w, u_i⟩ with w = Σ_c α_c (u_winner − u_loser), in plain NumPy (one run)."""
    u = np.asarray(rk.u, np.float64)
    w = np.zeros(u.shape[1])
    for c in range(int(rk.n_constraints)):
        w += float(rk.alpha[c]) * (u[int(rk.winner[c])] - u[int(rk.loser[c])])
    return u[: int(rk.count)] @ w


def test_utility_best_outvotes_one_wrong_answer():
    """u1 ≻ u0; u2 (near u0) loses to u1; then a wrong "yes" for u3 = u0 over
    u1. The last winner is u3; the learned utility, two constraints for u1
    against one, keeps u1 on top. (A cycle of three answers, each one
    against the next, would tie: its soft-margin solution is w = 0.)"""
    from april_jax.ranking import archive as A
    rk = A.init_ranking(5, 3)
    u = jnp.asarray([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0.1], [1.0, 0, 0]])
    for x, wins in zip(u, (True, True, False, True)):
        rk = A.add(rk, x, jnp.bool_(wins))
    assert int(rk.best) == 3  # the last winner
    util = _np_utilities(rk)
    assert util[1] > util[3] + 0.5 and util[1] > util[2]
    assert int(A.utility_best(rk)) == 1 == int(np.argmax(util))
    # Before any constraint w = 0: every utility ties and the best stays.
    one = A.add(A.init_ranking(5, 3), u[1], jnp.bool_(True))
    assert int(A.utility_best(one)) == 0 == int(one.best)
    assert int(A.utility_best(A.init_ranking(5, 3))) == -1


def test_best_utility_in_the_loop_follows_the_learned_utility():
    """With a noisy expert: after every query the best is the archived
    demonstration of highest ⟨w, u⟩ (NumPy), the expert compares with that
    one's outcome, and the recorded value is that one's true performance."""
    cfg = dataclasses.replace(CONFIG, best="utility")
    method = APRILMethod(ENV, POLICY, 6, cfg, expert=NoisyExpert(ENV, 0.3))
    state = jax.jit(method.init, static_argnums=2)(jax.random.key(3), PARAMS, 3)
    step = jax.jit(method.step)
    for _ in range(6):
        state, perf = step(state, PARAMS)
        for r in range(3):
            rk = jax.tree.map(lambda x: x[r], state.archive.ranking)
            util = _np_utilities(rk)
            b = int(rk.best)
            assert util[b] >= util.max() - 1e-5 * max(1.0, abs(util.max()))
            for got, every in zip(jax.tree.leaves(state.best_outcome), jax.tree.leaves(state.outcomes)):
                assert float(got[r]) == float(every[r, b])
            theta = np.asarray(state.archive.theta[r, b])
            ref = evaluate(ENV, POLICY, jnp.asarray(theta)[None], state.eval_key[r], PARAMS, 1)
            # evaluate inside the jitted step (3 runs) vs alone: two programs
            assert_close_f32(perf.value[r, 0], ref.value[0])


def test_best_rule_is_validated_and_last_winner_is_the_default():
    assert APRILConfig().best == "last_winner"
    with pytest.raises(ValueError, match="best must be one of 'last_winner', 'utility'"):
        APRILConfig(best="argmax")

"""B-Pref's simulated teachers (april_jax.methods.experts) and the loop's four answers.

The teachers are checked against a plain-Python B-Pref labeller written out
here (skip, equal, rational or perfect, mistake, equal overrides: the order of
B-Pref's ``get_label``), fed the same two uniforms; the loop's skip, "equal"
and tie against what the archive must hold, and the tie's RankSVM against its
closed form (only ties: w = 0, F = 2C per tie).
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32
from tiny_env import Reach, ReachOutcome, ScoredReach

import april_jax
from april_jax.core.es import ESConfig
from april_jax.methods import experts as teachers
from april_jax.methods.experts import EQUAL, NO, SKIP, YES, BoltzmannExpert, EmulatedExpert, NoisyExpert
from april_jax.methods.loop import APRILConfig

ENV = ScoredReach()
PARAMS = ENV.default_params()
CONFIG = APRILConfig(es=ESConfig(budget=62))


def bpref_label(s_new, s_best, u_rational, u_mistake, *, beta, eps, skip, equal):
    """B-Pref's labeller on two scores, in plain Python: 'y', 'n', 'e' or 's'."""
    if skip is not None and max(s_new, s_best) <= skip:
        return "s"
    is_equal = abs(s_new - s_best) < equal
    if beta is None:
        yes = s_new > s_best
    else:
        yes = u_rational < 1.0 / (1.0 + math.exp(-(s_new - s_best) / beta))
    if u_mistake < eps:
        yes = not yes
    if is_equal:
        return "e"
    return "y" if yes else "n"


def _outcomes(n, seed):
    d = np.random.default_rng(seed).uniform(0.0, 1.0, size=(n, 2)).astype(np.float32)
    return ReachOutcome(jnp.asarray(d[:, 0])), ReachOutcome(jnp.asarray(d[:, 1])), d


@pytest.mark.parametrize("settings", [
    dict(beta=None, eps=0.0, skip=None, equal=0.0),
    dict(beta=0.1, eps=0.0, skip=None, equal=0.0),
    dict(beta=None, eps=0.25, skip=None, equal=0.0),
    dict(beta=None, eps=0.0, skip=None, equal=0.15),
    dict(beta=None, eps=0.0, skip=-0.6, equal=0.0),
    dict(beta=0.2, eps=0.1, skip=-0.7, equal=0.05),
])
def test_sim_teacher_matches_a_plain_python_bpref_labeller(settings):
    new, best, d = _outcomes(3000, seed=1)
    keys = jax.random.split(jax.random.key(7), 3000)
    teacher = teachers.SimTeacher(ENV, **settings)
    codes = np.asarray(jax.jit(jax.vmap(teacher))(keys, new, best))
    u = np.asarray(jax.vmap(lambda k: jax.random.uniform(k, (2,)))(keys), np.float64)
    names = {YES: "y", NO: "n", EQUAL: "e", SKIP: "s"}
    checked = 0
    for i in range(len(codes)):
        s_new, s_best = -float(d[i, 0]), -float(d[i, 1])
        near = [abs(abs(s_new - s_best) - settings["equal"]), abs(s_new - s_best)]
        if settings["skip"] is not None:
            near.append(abs(max(s_new, s_best) - settings["skip"]))
        if settings["beta"] is not None:
            p = 1.0 / (1.0 + math.exp(-(s_new - s_best) / settings["beta"]))
            near.append(abs(u[i, 0] - p))
        if min(near) < 1e-5:  # float32 against float64 at a threshold: not a test
            continue
        assert names[int(codes[i])] == bpref_label(s_new, s_best, u[i, 0], u[i, 1], **settings), i
        checked += 1
    assert checked > 2900
    # every branch the settings allow is taken
    seen = set(np.unique(codes).tolist())
    assert {YES, NO} <= seen
    assert (EQUAL in seen) == (settings["equal"] > 0)
    assert (SKIP in seen) == (settings["skip"] is not None)


def test_sim_teacher_with_every_option_off_is_the_emulated_expert_and_jit_equals_no_jit():
    new, best, _ = _outcomes(500, seed=2)
    keys = jax.random.split(jax.random.key(0), 500)
    teacher = teachers.SimTeacher(ENV)
    codes = jax.vmap(teacher)(keys, new, best)
    emulated = jax.vmap(EmulatedExpert(ENV))(keys, new, best)
    np.testing.assert_array_equal(np.asarray(codes), np.asarray(emulated).astype(np.int32))
    mixed = teachers.SimTeacher(ENV, beta=0.2, eps=0.1, skip=-0.7, equal=0.05)
    with jax.disable_jit():
        slow = np.array([int(mixed(k, ReachOutcome(n), ReachOutcome(b)))
                         for k, n, b in zip(keys[:50], new.distance[:50], best.distance[:50])])
    fast = np.asarray(jax.jit(jax.vmap(mixed))(keys[:50], ReachOutcome(new.distance[:50]),
                                               ReachOutcome(best.distance[:50])))
    np.testing.assert_array_equal(slow, fast)


def test_mistake_rate_and_the_named_teachers():
    new, best, d = _outcomes(20000, seed=3)
    keys = jax.random.split(jax.random.key(5), 20000)
    right = d[:, 0] < d[:, 1]
    flipped = np.asarray(jax.vmap(teachers.SimTeacher(ENV, eps=0.3))(keys, new, best)) == YES
    rate = np.mean(flipped != right)
    assert abs(rate - 0.3) < 4 * math.sqrt(0.3 * 0.7 / 20000), rate
    assert teachers.Mistake(ENV, 0.2) == NoisyExpert(ENV, 0.2)
    assert teachers.Rational(ENV, 0.5) == BoltzmannExpert(ENV, 0.5)
    assert teachers.Equal(ENV, 0.1) == teachers.SimTeacher(ENV, equal=0.1)
    assert teachers.Skip(ENV, -0.5) == teachers.SimTeacher(ENV, skip=-0.5)
    assert teachers.Myopic(ENV, 1.0) == teachers.SimTeacher(ENV)
    from april_jax import SimTeacher  # importable from the package
    assert SimTeacher is teachers.SimTeacher


@pytest.mark.parametrize("kwargs, match", [
    (dict(beta=0.0), "beta"), (dict(beta=float("inf")), "beta"), (dict(eps=1.5), "eps"),
    (dict(eps=-0.1), "eps"), (dict(equal=-1.0), "equal"), (dict(skip=float("nan")), "skip"),
    (dict(gamma=0.0), "gamma"), (dict(gamma=1.5), "gamma"), (dict(gamma=0.9), "per-step score"),
])
def test_bad_settings_are_refused_with_the_parameter_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        teachers.SimTeacher(ENV, **kwargs)


def test_teachers_that_read_a_score_need_one():
    with pytest.raises(ValueError, match="trajectory score"):
        teachers.Equal(Reach(), 0.1)
    teachers.SimTeacher(Reach(), eps=0.1)  # a mistake alone needs no score


def test_parse_reads_the_cli_spec():
    assert teachers.parse("emulated", ENV) == EmulatedExpert(ENV)
    assert teachers.parse("flip=0.2", ENV) == NoisyExpert(ENV, 0.2)
    assert teachers.parse("boltzmann=3", ENV) == BoltzmannExpert(ENV, 3.0)
    assert teachers.parse("eps=0.1, equal=0.05,skip=-2", ENV) == teachers.SimTeacher(
        ENV, eps=0.1, equal=0.05, skip=-2.0)
    for bad, match in [("flip=2", "flip must be"), ("beta=-1", "beta must be"),
                       ("x=1", "KEY=VALUE"), ("flip=0.1,eps=0.2", "twice"),
                       ("equal=abc", "not a number"), ("", "empty"), ("gamma=0.5", "per-step")]:
        with pytest.raises(ValueError, match=match):
            teachers.parse(bad, ENV)


def _run(expert, queries=6, runs=2, config=CONFIG):
    return april_jax.run(ENV, config, key=0, runs=runs, iterations=queries, progress=False,
                         expert=expert)


def test_a_teacher_that_always_skips_leaves_the_archive_alone():
    res = _run(teachers.Skip(ENV, threshold=10.0))  # every score (≤ 0) is below 10
    rk = res.state.archive.ranking
    np.testing.assert_array_equal(rk.count, 1)
    np.testing.assert_array_equal(rk.n_constraints, 0)
    np.testing.assert_array_equal(res.state.queries, 6)
    np.testing.assert_array_equal(res.value, np.repeat(res.value[:, :1], 6, axis=1))


def test_equal_answers_are_ignored_or_tied_as_configured():
    always_equal = teachers.Equal(ENV, threshold=10.0)
    ignored = _run(always_equal)
    np.testing.assert_array_equal(ignored.state.archive.ranking.count, 1)
    tie_cfg = dataclasses.replace(CONFIG, equal="tie")
    tied = _run(always_equal, config=tie_cfg)
    rk = tied.state.archive.ranking
    dups = np.asarray(rk.n_duplicates)
    np.testing.assert_array_equal(rk.count, 7)
    np.testing.assert_array_equal(rk.n_constraints, 2 * (6 - dups))
    np.testing.assert_array_equal(rk.best, 0)
    # Only ties: C·(max(0, 1 − x) + max(0, 1 + x)) ≥ 2C with equality at w = 0.
    w = np.einsum("rt,rtd->rd", np.asarray(rk.alpha), np.asarray(rk.rows()))
    np.testing.assert_allclose(w, 0.0, atol=1e-4)
    np.testing.assert_allclose(rk.objective, 2 * CONFIG.C * (6 - dups), rtol=1e-5)
    with pytest.raises(ValueError, match="equal must be one of"):
        APRILConfig(equal="half")


def test_codes_from_an_all_off_teacher_give_the_emulated_loop():
    plain = _run(None)
    coded = _run(teachers.SimTeacher(ENV))
    # Another expert is another compiled program: floats to float32 reordering,
    # counts and indices exactly (a different answer would move the floats by far more).
    assert_close_f32(coded.value, plain.value)
    assert_close_f32(coded.state.archive, plain.state.archive)


# ----- the myopic teacher and the discounted per-step score ------------------

def test_discounted_mountain_car_has_the_closed_form_and_changes_nothing_else():
    import envs
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout

    mc, params = envs.make("mountain_car")
    gamma = 0.95
    wrapped = envs.Discounted(mc, gamma)
    policy = MLPPolicy.for_env(mc)
    thetas = policy.init(jax.random.key(2), (64,)) * 3.0
    plain = rollout(mc, policy, thetas, jax.random.key(0), params, 1)
    disc = rollout(wrapped, policy, thetas, jax.random.key(0), params, 1)
    # The wrapped env's rollout is another program: to float32 reordering (the
    # flags and step counts exactly).
    assert_close_f32(disc.outcome.inner, plain.outcome)
    assert_close_f32(disc.sensorimotor, plain.sensorimotor)
    reached = np.asarray(plain.outcome.reached)
    n = np.where(reached, np.asarray(plain.outcome.steps), mc.horizon(params))
    expected = -(1.0 - gamma ** n) / (1.0 - gamma)  # −Σ_{t<n} γ^(n−1−t)
    np.testing.assert_allclose(np.asarray(disc.outcome.discounted), expected, rtol=1e-4)
    assert 0 < reached.sum() < reached.size  # both kinds of trajectory were checked


def test_discounted_cancer_against_a_plain_python_loop():
    import envs

    cancer, params = envs.make("cancer")
    gamma = 0.7
    wrapped = envs.Discounted(cancer, gamma)
    doses = [0.2, 0.9, 0.5, 0.0, 1.0, 0.3, 0.6, 0.6, 0.1, 0.8, 0.4, 0.7]
    key = jax.random.key(3)
    state, sums = cancer.reset(key, params).state, []
    w_state = wrapped.reset(key, params).state
    for t, dose in enumerate(doses):
        k = jax.random.fold_in(key, t)
        sums.append(float(state.tumor + state.toxicity))
        state = cancer.step(k, state, jnp.float32(dose), params).state
        w_state = wrapped.step(k, w_state, jnp.float32(dose), params).state
    sums.append(float(state.tumor + state.toxicity))
    r = [sums[t] - sums[t + 1] for t in range(len(doses))]
    expected = sum(gamma ** (len(r) - 1 - t) * r[t] for t in range(len(r)))
    out = wrapped.outcome(w_state, params)
    assert abs(float(out.discounted) - expected) < 1e-5
    assert float(out.inner.final_sum) == float(state.tumor + state.toxicity)
    with pytest.raises(ValueError, match="gamma must be"):
        envs.Discounted(cancer, 1.5)
    with pytest.raises(ValueError, match="no per-step score"):
        envs.Discounted(ENV, 0.9)
    with pytest.raises(ValueError, match="final_sum"):
        envs.Discounted(envs.make("cancer", preference="survival")[0], 0.9)


def test_myopic_teacher_reads_the_discounted_sums_and_equal_the_undiscounted():
    import envs
    from envs.cancer import CancerOutcome
    from envs.myopic import DiscountedOutcome

    cancer, params = envs.make("cancer")
    wrapped = envs.Discounted(cancer, 0.8)
    rng = np.random.default_rng(4)
    n = 3000
    final = rng.uniform(0.0, 3.0, size=(2, n)).astype(np.float32)
    disc = rng.uniform(-2.0, 2.0, size=(2, n)).astype(np.float32)

    def outcome(i):
        return DiscountedOutcome(CancerOutcome(jnp.ones(n, bool), jnp.full(n, 12, jnp.int32),
                                               jnp.asarray(final[i])), jnp.asarray(disc[i]))

    keys = jax.random.split(jax.random.key(9), n)
    u = np.asarray(jax.vmap(lambda k: jax.random.uniform(k, (2,)))(keys), np.float64)
    names = {YES: "y", NO: "n", EQUAL: "e", SKIP: "s"}
    for settings in (dict(beta=None, eps=0.0, equal=0.0), dict(beta=0.5, eps=0.1, equal=0.1)):
        teacher = teachers.SimTeacher(wrapped, gamma=0.8, **settings)
        codes = np.asarray(jax.jit(jax.vmap(teacher))(keys, outcome(0), outcome(1)))
        checked = 0
        for i in range(n):
            s_new, s_best = -float(final[0, i]), -float(final[1, i])
            m_new, m_best = float(disc[0, i]), float(disc[1, i])
            if abs(abs(s_new - s_best) - settings["equal"]) < 1e-5 or abs(m_new - m_best) < 1e-5:
                continue
            if settings["beta"] is not None and abs(
                    u[i, 0] - 1 / (1 + math.exp(-(m_new - m_best) / settings["beta"]))) < 1e-5:
                continue
            # B-Pref: the rational/perfect label on the myopic sums, "equal" on the plain ones.
            label = bpref_label(m_new, m_best, u[i, 0], u[i, 1], beta=settings["beta"],
                                eps=settings["eps"], skip=None, equal=0.0)
            if abs(s_new - s_best) < settings["equal"]:
                label = "e"
            assert names[int(codes[i])] == label, i
            checked += 1
        assert checked > 2900
    with pytest.raises(ValueError, match="wrap the env"):
        teachers.Myopic(cancer, 0.8)
    with pytest.raises(ValueError, match="same"):
        teachers.Myopic(wrapped, 0.9)
    assert teachers.env_for("gamma=0.8,eps=0.1", cancer) == wrapped
    assert teachers.env_for("eps=0.1", cancer) is cancer


def test_april_learns_with_a_myopic_teacher_on_discounted_cancer():
    import envs
    from april_jax.core.evaluate import evaluate
    from april_jax.core.policy import MLPPolicy

    cancer, params = envs.make("cancer")
    params = dataclasses.replace(params, noise_std=0.0)
    wrapped = envs.Discounted(cancer, 0.9)
    cfg = APRILConfig(es=ESConfig(budget=62))
    res = april_jax.run(wrapped, cfg, key=0, runs=3, iterations=8, params=params,
                        progress=False, expert=teachers.Myopic(wrapped, 0.9))
    policy = MLPPolicy.for_env(cancer)
    thetas = policy.init(jax.random.key(1), (500,))
    random = float(np.mean(evaluate(cancer, policy, thetas, jax.random.key(0), params, 1).value))
    assert res.value.shape == (3, 8)
    assert res.value[:, -1].mean() < random, (res.value[:, -1], random)

"""B-Pref's simulated teachers (april_jax.teachers) and the loop's four answers.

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

import april_jax
from april_jax import teachers
from april_jax.es import ESConfig
from april_jax.loop import (EQUAL, NO, SKIP, YES, APRILConfig, BoltzmannExpert, EmulatedExpert,
                            NoisyExpert)
from tiny_env import Reach, ReachOutcome


@dataclasses.dataclass(frozen=True)
class ScoredReach(Reach):
    """Reach with a trajectory score: minus the distance to the target."""

    def score(self, outcome, params):
        return -outcome.distance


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


def test_codes_from_an_all_off_teacher_give_the_emulated_loop_bit_for_bit():
    plain = _run(None)
    coded = _run(teachers.SimTeacher(ENV))
    np.testing.assert_array_equal(plain.value, coded.value)
    for a, b in zip(jax.tree.leaves(plain.state.archive), jax.tree.leaves(coded.state.archive)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))

"""The public boundary, tried as a new user would: every bad input raises a
TypeError or ValueError that names the parameter, before anything compiles.

"Before anything compiles" is enforced by replacing the loop's and the
driver's jitted entry points with a function that fails the test: a check
that came too late would reach it instead of raising the expected error.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny_env import Reach

import april_jax
from april_jax import driver
from april_jax.core.es import ESConfig
from april_jax.core.policy import MLPPolicy
from april_jax.methods import experts, loop
from april_jax.methods.experts import EQUAL, NO, SKIP, YES, BoltzmannExpert, EmulatedExpert, NoisyExpert, SimTeacher
from april_jax.methods.loop import APRILConfig, APRILMethod
from april_jax.ranking import archive, bayes, criteria

ENV = Reach()
PARAMS = ENV.default_params()
POLICY = MLPPolicy.for_env(ENV)
SMALL = APRILConfig(es=ESConfig(budget=22))  # 2 chains x (1 + 1 generation x 10)
BAD = (TypeError, ValueError)


@dataclasses.dataclass(frozen=True)
class ScoredReach(Reach):
    """Reach with a trajectory score (what Boltzmann and SimTeacher read)."""

    def score(self, outcome, params):
        return -outcome.distance


SCORED = ScoredReach()


@pytest.fixture
def no_compile(monkeypatch):
    """Fail the test if APRIL's init or step is about to be compiled."""
    def compiled(*args, **kwargs):
        raise AssertionError("reached a jitted entry point: the check came too late")
    monkeypatch.setattr(loop, "_init_jit", compiled)
    monkeypatch.setattr(driver, "_step_jit", compiled)


def _run(**kw):
    kw = {"runs": 1, "iterations": 2, "progress": False, **kw}
    env = kw.pop("env", ENV)
    config = kw.pop("config", SMALL)
    return april_jax.run(env, config, **kw)


# ----- run / drive ----------------------------------------------------------

def test_an_env_given_by_name_suggests_envs_make(no_compile):
    with pytest.raises(TypeError, match=r"run: env must be an environment.*envs\.make\('mountain_car'\)"):
        april_jax.run("mountain_car")
    with pytest.raises(TypeError, match="run: env must be an environment.*is missing: reset"):
        april_jax.run(object())


@pytest.mark.parametrize("config, hint", [({}, r"APRILConfig\(\*\*config\)"), (ESConfig(), "ESConfig"),
                                          ("aeus", "aeus"), (0, "0")])
def test_config_must_be_an_april_config_or_none(no_compile, config, hint):
    with pytest.raises(TypeError, match=f"run: config must be an APRILConfig or None.*{hint}"):
        _run(config=config)


@pytest.mark.parametrize("key", [2.5, "0", True, np.bool_(False), None, [0, 1],
                                 jax.random.split(jax.random.key(0), 2)])
def test_key_must_be_an_int_seed_or_one_prng_key(no_compile, key):
    with pytest.raises(TypeError, match=r"run: key must be an int seed >= 0 or one PRNG key"):
        _run(key=key)


def test_a_negative_seed_is_refused(no_compile):
    with pytest.raises(ValueError, match="run: key must be an integer >= 0"):
        _run(key=-1)


@pytest.mark.parametrize("kw, name", [
    (dict(runs=0), "runs"), (dict(runs=2.0), "runs"), (dict(runs=True), "runs"),
    (dict(runs="2"), "runs"), (dict(iterations=-1), "iterations"),
    (dict(iterations=0), "iterations"), (dict(iterations=2.5), "iterations"),
    (dict(devices=0), "devices"), (dict(devices=1.5), "devices"),
    (dict(resume=True), "resume"),
])
def test_counts_must_be_integers_in_range(no_compile, kw, name):
    with pytest.raises(ValueError, match=f"run: {name}"):
        _run(**kw)


@pytest.mark.parametrize("kw, name", [
    (dict(checkpoint=5), "checkpoint must be a path"), (dict(resume="yes"), "resume must be True or False"),
    (dict(resume=1), "resume must be True or False"), (dict(progress="no"), "progress"),
    (dict(on_step=3), "on_step must be callable"), (dict(checkpoints="x.npz"), "checkpoints"),
    (dict(policy="mlp"), "policy must be an MLPPolicy"),
])
def test_options_of_the_wrong_type_are_named(no_compile, kw, name):
    with pytest.raises(TypeError, match=f"run: .*{name}"):
        _run(**kw)


def test_drive_checks_its_method_key_and_options(no_compile):
    method = APRILMethod(ENV, POLICY, 2, SMALL)
    key = jax.random.key(0)
    with pytest.raises(TypeError, match="drive: method must be hashable, with init"):
        driver.drive(object(), key, PARAMS, 1, 2)
    with pytest.raises(TypeError, match="drive: method"):
        driver.drive(SMALL, key, PARAMS, 1, 2)
    with pytest.raises(TypeError, match="drive: key"):
        driver.drive(method, 1.5, PARAMS, 1, 2)
    with pytest.raises(TypeError, match="drive: checkpoint"):
        driver.drive(method, key, PARAMS, 1, 2, checkpoint=["x"])
    with pytest.raises(TypeError, match="drive: resume"):
        driver.drive(method, key, PARAMS, 1, 2, resume=None)
    with pytest.raises(ValueError, match="drive: points"):
        driver.drive(method, key, PARAMS, 1, 0)


def test_april_method_checks_env_policy_and_config():
    with pytest.raises(TypeError, match="APRILMethod: env must be an environment"):
        APRILMethod("mountain_car", POLICY, 3)
    with pytest.raises(TypeError, match="APRILMethod: policy must be an MLPPolicy"):
        APRILMethod(ENV, None, 3)
    with pytest.raises(TypeError, match="APRILMethod: config must be an APRILConfig"):
        APRILMethod(ENV, POLICY, 3, {})
    with pytest.raises(ValueError, match="APRILMethod: queries"):
        APRILMethod(ENV, POLICY, 0)


# ----- the expert -----------------------------------------------------------

def test_an_expert_specification_string_suggests_parse(no_compile):
    with pytest.raises(TypeError, match=r"run: expert .*experts\.parse\('flip=0\.1', env\)"):
        _run(expert="flip=0.1")
    with pytest.raises(TypeError, match=r"APRILMethod: expert .*experts\.parse\('emulated', env\)"):
        APRILMethod(ENV, POLICY, 3, expert="emulated")


class Unhashable:
    __hash__ = None

    def __call__(self, key, new, best):
        return True


@pytest.mark.parametrize("expert, match", [
    (3, "must be callable"), (ENV, "must be callable"),
    (EmulatedExpert, r"must be an expert instance, e\.g\. EmulatedExpert\(env\)"),
    (lambda key, new: True, "must take three arguments"),
    (Unhashable(), "must be hashable"),
])
def test_what_is_not_an_expert_is_refused(no_compile, expert, match):
    with pytest.raises(TypeError, match=f"run: expert {match}"):
        _run(expert=expert)


@pytest.mark.parametrize("answer", [
    lambda k, n, b: jnp.float32(0.7),                      # a probability, not an answer
    lambda k, n, b: n.distance,                            # a score
    lambda k, n, b: jnp.asarray(n.distance < b.distance, jnp.float32),
])
def test_an_expert_answering_floats_is_refused_before_compiling(no_compile, answer):
    with pytest.raises(TypeError, match=r"APRILMethod: the answer of expert function must be a "
                                        r"bool or an int32 code.*float32"):
        _run(expert=answer)


def test_an_expert_answering_the_wrong_shape_is_refused(no_compile):
    with pytest.raises(ValueError, match=r"the answer of expert function must have shape \(\), got \(2,\)"):
        _run(expert=lambda k, n, b: jnp.array([True, False]))
    with pytest.raises(TypeError, match="the answer of expert function must be a bool"):
        _run(expert=lambda k, n, b: (True, False))


def test_answer_codes_are_checked_where_concrete():
    assert int(experts.answer_code(True)) == YES and int(experts.answer_code(False)) == NO
    assert experts.answer_code(np.int64(EQUAL)).dtype == jnp.int32
    np.testing.assert_array_equal(experts.answer_code(np.array([0, 1, 2, 3])), [NO, YES, EQUAL, SKIP])
    for bad in (4, -1, np.array([1, 7]), jnp.int32(9)):
        with pytest.raises(ValueError, match="answer_code: answer must be .*NO=0, YES=1, EQUAL=2, SKIP=3"):
            experts.answer_code(bad)
    for bad in (0.7, np.float32(1.0), jnp.array([0.0]), "y", None):
        with pytest.raises(TypeError, match="answer_code: answer must be a bool or an int32 code"):
            experts.answer_code(bad)
    # Abstract values: the dtype is checked, the value cannot be.
    experts.check_answers(jax.ShapeDtypeStruct((), jnp.int32), "t")
    with pytest.raises(TypeError, match="t: answer must be"):
        experts.check_answers(jax.ShapeDtypeStruct((), jnp.float16), "t")


@pytest.fixture(scope="module")
def proposed():
    method = APRILMethod(ENV, POLICY, 3, SMALL)
    state = method.init(jax.random.key(0), PARAMS, 1)
    return method, state, jax.jit(method.propose)(state, PARAMS)


def test_update_refuses_concrete_bad_answers_and_skips_traced_ones(proposed):
    method, state, proposal = proposed
    with pytest.raises(ValueError, match=r"APRILMethod.update: answer must be .*got the code 7"):
        method.update(state, proposal, jnp.array([7], jnp.int32), PARAMS)
    with pytest.raises(TypeError, match="APRILMethod.update: answer must be a bool"):
        method.update(state, proposal, jnp.array([0.7]), PARAMS)
    with pytest.raises(ValueError, match=r"APRILMethod.update: answer must have shape \(1,\)"):
        method.update(state, proposal, jnp.array([1, 1], jnp.int32), PARAMS)
    # Traced, a code outside 0..3 cannot be read: it is a skip (query spent, archive unchanged).
    update = jax.jit(method.update)
    skipped, _ = update(state, proposal, jnp.array([SKIP], jnp.int32), PARAMS)
    for code in (7, -2):
        new, _ = update(state, proposal, jnp.array([code], jnp.int32), PARAMS)
        for a, b in zip(jax.tree.leaves(new.archive), jax.tree.leaves(state.archive)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert int(new.queries[0]) == 1
        for a, b in zip(jax.tree.leaves(jax.random.key_data(new.key)),
                        jax.tree.leaves(jax.random.key_data(skipped.key))):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # A yes does change it (the test above is not vacuous).
    yes, _ = update(state, proposal, jnp.array([YES], jnp.int32), PARAMS)
    assert not all(np.array_equal(np.asarray(a), np.asarray(b))
                   for a, b in zip(jax.tree.leaves(yes.archive), jax.tree.leaves(state.archive)))


# ----- experts and teachers -------------------------------------------------

@pytest.mark.parametrize("make, match", [
    (lambda: SimTeacher("mountain_car", beta=1), r"SimTeacher: env must be an environment.*envs\.make"),
    (lambda: EmulatedExpert("mountain_car"), "EmulatedExpert: env must be an environment"),
    (lambda: NoisyExpert("cancer", 0.1), "NoisyExpert: env must be an environment"),
    (lambda: BoltzmannExpert(None, 1.0), "BoltzmannExpert: env must be an environment"),
    (lambda: SimTeacher(SCORED, beta="1"), "SimTeacher: beta must be a real number"),
    (lambda: SimTeacher(SCORED, beta=True), "SimTeacher: beta must be a real number"),
    (lambda: SimTeacher(SCORED, eps="0.1"), "SimTeacher: eps"),
    (lambda: SimTeacher(SCORED, skip="low"), "SimTeacher: skip"),
    (lambda: SimTeacher(SCORED, gamma=None), "SimTeacher: gamma"),
    (lambda: SimTeacher(SCORED, params={"target": 0.5}), "SimTeacher: params must be hashable"),
    (lambda: NoisyExpert(ENV, "0.1"), "NoisyExpert: flip"),
    (lambda: NoisyExpert(ENV, True), "NoisyExpert: flip"),
    (lambda: BoltzmannExpert(SCORED, "1"), "BoltzmannExpert: beta"),
    (lambda: experts.Skip(SCORED, "low"), "Skip: threshold"),
    (lambda: experts.parse(0.1, ENV), "--expert: the specification must be a string"),
])
def test_experts_refuse_the_wrong_types(make, match):
    with pytest.raises(TypeError, match=match):
        make()


@pytest.mark.parametrize("make, match", [
    (lambda: SimTeacher(SCORED, beta=-1.0), "beta"), (lambda: SimTeacher(SCORED, beta=0), "beta"),
    (lambda: SimTeacher(SCORED, beta=math.nan), "beta"), (lambda: SimTeacher(SCORED, beta=math.inf), "beta"),
    (lambda: SimTeacher(SCORED, eps=1.5), r"eps must be a real number in \[0.0, 1.0\]"),
    (lambda: SimTeacher(SCORED, eps=-0.1), "eps"), (lambda: SimTeacher(SCORED, eps=math.nan), "eps"),
    (lambda: SimTeacher(SCORED, gamma=0.0), "gamma"), (lambda: SimTeacher(SCORED, gamma=1.01), "gamma"),
    (lambda: SimTeacher(SCORED, equal=-0.5), "equal"), (lambda: SimTeacher(SCORED, equal=math.inf), "equal"),
    (lambda: SimTeacher(SCORED, skip=math.nan), "skip"), (lambda: SimTeacher(SCORED, skip=-math.inf), "skip"),
    (lambda: NoisyExpert(ENV, -0.1), "flip"), (lambda: NoisyExpert(ENV, 1.5), "flip"),
    (lambda: NoisyExpert(ENV, math.nan), "flip"),
    (lambda: BoltzmannExpert(SCORED, 0.0), "beta"), (lambda: BoltzmannExpert(SCORED, -2.0), "beta"),
    (lambda: BoltzmannExpert(ENV, 1.0), "no trajectory score"),
    (lambda: experts.Mistake(ENV, 2.0), "Mistake: eps"),
    (lambda: experts.Equal(SCORED, 0.0), "Equal: threshold"),
    (lambda: experts.Rational(SCORED, -1.0), "BoltzmannExpert: beta"),
])
def test_experts_refuse_values_out_of_range(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_valid_numpy_settings_are_accepted():
    assert SimTeacher(SCORED, beta=np.float32(2.0), eps=np.float64(0.1)).eps == np.float64(0.1)
    assert NoisyExpert(ENV, np.float32(0.25)).flip == np.float32(0.25)
    assert NoisyExpert(ENV, 1).flip == 1  # an int probability is a number


# ----- APRILConfig and ESConfig ----------------------------------------------

APRIL_BAD = [
    ("es", None), ("es", {}), ("solver", None), ("solver", "fista"),
    ("criterion", "eeus"), ("criterion", None), ("criterion", "AEUS"),
    ("C", 0.0), ("C", -1.0), ("C", math.nan), ("C", math.inf), ("C", "100"), ("C", True),
    ("eps", 0.0), ("eps", -0.5), ("eps", math.nan), ("eps", None), ("eps", False),
    ("num_trajectories", 0), ("num_trajectories", 1.5), ("num_trajectories", True),
    ("cluster_capacity", 0), ("cluster_capacity", None), ("cluster_capacity", 128.0),
    ("private_capacity", 0), ("private_capacity", "64"),
    ("eval_rollouts", -1), ("eval_rollouts", 2.0),
    ("aeus_chunk", 0), ("aeus_chunk", None), ("aeus_method", "fast"),
    ("aeus_dedup", 1), ("aeus_dedup", "yes"), ("aeus_warm", "cold"), ("aeus_runs", "pmap"),
    ("terminal_cluster", "no"), ("terminal_cluster", None), ("common_random_numbers", 0),
    ("optimizer", "adam"), ("optimizer", None), ("best", "argmax"), ("equal", "half"),
    ("equal", 0.5),
]


@pytest.mark.parametrize("name, value", APRIL_BAD)
def test_april_config_names_each_bad_field(name, value):
    with pytest.raises(BAD, match=f"APRILConfig: {name} must be"):
        APRILConfig(**{name: value})


def test_april_config_types_and_ranges_raise_the_right_kind():
    with pytest.raises(TypeError, match="solver must be a ranksvm.SolverConfig"):
        APRILConfig(solver=None)
    with pytest.raises(TypeError, match="C must be a real number"):
        APRILConfig(C="100")
    with pytest.raises(ValueError, match=r"C must be a real number in \(0.0, inf\)"):
        APRILConfig(C=-1.0)
    with pytest.raises(TypeError, match="aeus_dedup must be True or False"):
        APRILConfig(aeus_dedup=1)


ES_BAD = [
    ("popsize", 0), ("popsize", 2.0), ("popsize", True), ("budget", 0), ("budget", None),
    ("restarts", -1), ("restarts", 0.5), ("sigma0", 0.0), ("sigma0", -1.0), ("sigma0", "1"),
    ("sigma0", True), ("sigma0", math.inf), ("init_std", 0.0), ("init_std", math.nan),
    ("factor", 1.0), ("factor", 0.0), ("factor", "0.85"), ("sigma_min", -1.0),
    ("sigma_min", math.inf), ("accept_ties", 1), ("reevaluate", "no"),
]


@pytest.mark.parametrize("name, value", ES_BAD)
def test_es_config_names_each_bad_field(name, value):
    with pytest.raises(BAD, match=f"ESConfig: {name} must be"):
        ESConfig(**{name: value})


# ----- ranking: bayes and criteria ------------------------------------------

def _ranking(dim=4):
    r = archive.init_ranking(6, dim)
    for i, u in enumerate(np.eye(dim, dtype=np.float32)[:3]):
        r = archive.add(r, jnp.asarray(u), bool(i % 2 == 0))
    return r


CANDIDATES = jnp.ones((2, 3, 5), jnp.float32)  # 2 candidates, K = 3, D' = 5 >= 4


@pytest.mark.parametrize("kw, kind, name", [
    (dict(prior_scale="2"), TypeError, "prior_scale"), (dict(prior_scale=True), TypeError, "prior_scale"),
    (dict(prior_scale=None), TypeError, "prior_scale"), (dict(prior_scale=-1.0), ValueError, "prior_scale"),
    (dict(prior_scale=jnp.array([1.0, -1.0])), ValueError, "prior_scale"),
    (dict(temperature="0.1"), TypeError, "temperature"), (dict(temperature=0), ValueError, "temperature"),
    (dict(newton_steps=0), ValueError, "newton_steps"), (dict(newton_steps="20"), ValueError, "newton_steps"),
])
def test_bayes_settings_are_named(kw, kind, name):
    r = _ranking()
    with pytest.raises(kind, match=f"laplace: {name}"):
        bayes.laplace(r, **kw)
    with pytest.raises(kind, match=f"eubo: {name}"):
        bayes.eubo(r, CANDIDATES, **kw)
    with pytest.raises(kind, match=f"thompson: {name}"):
        bayes.thompson(r, CANDIDATES, jax.random.key(0), **kw)


def test_bayes_inputs_are_named():
    r = _ranking()
    with pytest.raises(TypeError, match="laplace: tol"):
        bayes.laplace(r, tol="1e-3")
    with pytest.raises(ValueError, match="laplace: tol"):
        bayes.laplace(r, tol=0.0)
    with pytest.raises(TypeError, match="laplace: ranking must be"):
        bayes.laplace(np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"eubo: candidates must have shape \(\.\.\., K, D'\)"):
        bayes.eubo(r, jnp.ones(5))
    with pytest.raises(ValueError, match="eubo: candidates .* dimension 4"):
        bayes.eubo(r, jnp.ones((2, 3, 3)))
    with pytest.raises(TypeError, match="eubo: posterior must be a Laplace"):
        bayes.eubo(r, CANDIDATES, posterior="laplace")
    for key in (0, "0", jax.random.split(jax.random.key(0), 2)):
        with pytest.raises(TypeError, match="thompson: key must be one PRNG key"):
            bayes.thompson(r, CANDIDATES, key)


@pytest.mark.parametrize("kw, name", [
    (dict(chunk=0), "chunk"), (dict(chunk=1.5), "chunk"), (dict(chunk=True), "chunk"),
    (dict(method="fast"), "method"), (dict(warm="cold"), "warm"), (dict(dedup="yes"), "dedup"),
    (dict(C="100"), "C"), (dict(C=0.0), "C"), (dict(C=math.nan), "C"),
])
def test_aeus_settings_are_named(kw, name):
    with pytest.raises(BAD, match=f"aeus: {name} must be"):
        criteria.aeus(_ranking(), CANDIDATES, **kw)

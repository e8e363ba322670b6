"""One key scheme: the loop, the session and the replay draw every key from
:mod:`april_jax.core.keys`.

Each test reads the keys back from what the loop did — the runs' states, the
key the self-training search was handed, a demonstration re-rolled on a noisy
env, the answers of a coin-flipping expert — and compares them with the keys
the functions give; the last one puts a session under the same coin-flipping
expert beside the batched run, then replays its log.
"""

import dataclasses

import jax
import numpy as np
import pytest
from close import assert_close_f32
from tiny_env import NoisyReach, Reach

import april_jax
from april_jax import person
from april_jax.core import keys
from april_jax.core.es import ESConfig
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout_jit
from april_jax.methods import loop
from april_jax.methods.experts import NoisyExpert, answer_code
from april_jax.methods.loop import APRILConfig, APRILMethod

CONFIG = APRILConfig(es=ESConfig(budget=22), num_trajectories=2, eval_rollouts=2)


def _data(k):
    return np.asarray(jax.random.key_data(k))


def _same(a, b):
    np.testing.assert_array_equal(_data(a), _data(b))


def _leaves(tree):
    return [_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else np.asarray(x)
            for x in jax.tree.leaves(tree)]


def _distinct(named):
    """Assert that no two of ``named`` (name -> key) are the same key."""
    seen = {}
    for name, k in named.items():
        b = _data(k).tobytes()
        assert b not in seen, f"{name} is the same key as {seen[b]}"
        seen[b] = name


def test_streams_are_seven_independent_keys():
    k = jax.random.key(11)
    s = keys.streams(k)
    assert s._fields == ("next", "es", "demo", "expert", "draw", "score", "reask")
    # The split written out: stream i is the i-th of split(key, 7) ...
    for i, x in enumerate(s):
        _same(x, jax.random.split(k, 7)[i])
    # ... and the first five are split(key, 5)'s, the scheme before score and reask.
    for i, x in enumerate(s[:5]):
        _same(x, jax.random.split(k, 5)[i])
    _distinct(dict(zip(s._fields, s, strict=True)))
    st = keys.start(k)
    assert st._fields == ("theta", "demo", "eval", "run")
    _distinct(dict(zip(st._fields, st, strict=True)))
    # Run r's key does not depend on how many runs share the batch.
    _same(keys.runs(k, 5)[:3], keys.runs(k, 3))


@pytest.mark.parametrize("search", ["one_plus_lambda", "cmaes"])
def test_no_stream_is_a_key_another_consumer_derives(search):
    """Pairwise over every key the consumers of one run derive, three queries deep.

    Besides the streams themselves, the keys their consumers take one level
    down: the self-training search's (the (1+λ)-ES's ``split(es, 3)`` and
    its per-generation ``split(·, generations)``, or CMA-ES's
    ``split(es, (generations, 2))``: one search or the other runs) and the
    rollouts' ``split(demo, K)``. The scheme this replaced fails here: the
    expert's key was ``fold_in(key, 1) == split(key, 3)[1]``, the search's;
    Thompson's draw, ``fold_in(es, 21)``, was CMA-ES's generation-10 key."""
    run = jax.random.key(3)
    st = keys.start(run)
    named = {f"start.{n}": x for n, x in zip(st._fields, st, strict=True)}
    named["run"] = run
    key = st.run
    for q in range(3):
        s = keys.streams(key)
        for n, x in zip(s._fields, s, strict=True):
            if n != "next":
                named[f"q{q}.{n}"] = x
        if search == "one_plus_lambda":
            k_init, k_eval, k_loop = jax.random.split(s.es, 3)
            named.update({f"q{q}.es.init": k_init, f"q{q}.es.eval": k_eval, f"q{q}.es.loop": k_loop})
            for g, x in enumerate(jax.random.split(k_loop, 24)):
                named[f"q{q}.es.gen{g}"] = x
        else:
            for g, x in enumerate(jax.random.split(s.es, (24, 2)).reshape(-1)):
                named[f"q{q}.cmaes/{g}"] = x
        for i, x in enumerate(jax.random.split(s.demo, 11)):
            named[f"q{q}.demo/{i}"] = x
        for i, x in enumerate(jax.random.split(s.score, 11)):
            named[f"q{q}.score/{i}"] = x
        for i, x in enumerate(jax.random.split(s.reask, 4)):
            named[f"q{q}.reask/{i}"] = x
        key = s.next
    _distinct(named)


def test_the_loop_starts_each_run_with_its_start_keys():
    env = NoisyReach()
    params = env.default_params()
    method = APRILMethod(env, MLPPolicy.for_env(env), 2, CONFIG)
    key = jax.random.key(5)
    state = method.init(key, params, 3)
    for r in range(3):
        st = keys.start(keys.runs(key, 3)[r])
        _same(state.key[r], st.run)
        _same(state.eval_key[r], st.eval)
        theta = method.policy.init(st.theta)
        # The init program (3 runs) vs one eager draw and one rollout: two programs,
        # to float32 reordering; another key would give other values altogether.
        assert_close_f32(state.archive.theta[r, 0], theta)
        # The first demonstration was rolled out with the start's demo key.
        traj = rollout_jit(env, method.policy, theta[None], st.demo, params)
        assert_close_f32(state.outcomes.distance[r, 0], traj.outcome.distance[0, 0])
        other = rollout_jit(env, method.policy, theta[None], st.eval, params)
        assert other.outcome.distance[0, 0] != traj.outcome.distance[0, 0]


def test_the_loops_proposal_draws_the_query_streams(monkeypatch):
    """The keys the proposal hands its search, Thompson's draw and the
    demonstration, read back from the traced program."""
    env = NoisyReach()
    params = env.default_params()
    config = dataclasses.replace(CONFIG, criterion="thompson")
    method = APRILMethod(env, MLPPolicy.for_env(env), 2, config)
    state = method.init(jax.random.key(7), params, 2)
    seen = {}

    def record(name, k):
        jax.debug.callback(lambda d: seen.__setitem__(name, np.asarray(d)), jax.random.key_data(k))

    search = loop.one_plus_lambda_batch

    def recording_search(fitness, best, k_es, *args, **kw):
        record("es", k_es)
        return search(fitness, best, k_es, *args, **kw)

    fitness = APRILMethod.fitness

    def recording_fitness(self, arch, params, draw_keys=None):
        record("draw", draw_keys)
        return fitness(self, arch, params, draw_keys)

    monkeypatch.setattr(loop, "one_plus_lambda_batch", recording_search)
    monkeypatch.setattr(APRILMethod, "fitness", recording_fitness)
    proposal = jax.block_until_ready(jax.jit(lambda s: method.propose(s, params))(state))
    streams = jax.vmap(keys.streams)(state.key)
    np.testing.assert_array_equal(seen["es"], _data(streams.es))
    np.testing.assert_array_equal(seen["draw"], _data(streams.draw))
    _same(proposal.key, streams.next)
    for r in range(2):  # the demonstration, re-rolled with the demo key
        traj = rollout_jit(env, method.policy, proposal.theta[r][None], streams.demo[r], params)
        # a rollout alone vs inside the proposal's program: to float32 reordering
        assert_close_f32(traj.sensorimotor[0, 0], proposal.trajectory_sm[r])
        other = rollout_jit(env, method.policy, proposal.theta[r][None], streams.es[r], params)
        assert not np.array_equal(other.sensorimotor[0, 0], proposal.trajectory_sm[r])


def test_the_loops_expert_answers_with_the_expert_stream():
    env = Reach()
    params = env.default_params()
    expert = NoisyExpert(env, 0.5)  # a coin: its answers are its key
    method = APRILMethod(env, MLPPolicy.for_env(env), 2, CONFIG, expert)
    state = method.init(jax.random.key(9), params, 8)
    stepped, _ = jax.jit(lambda s: method.step(s, params))(state)
    proposal = jax.jit(lambda s: method.propose(s, params))(state)
    streams = jax.vmap(keys.streams)(state.key)
    answers = jax.vmap(expert)(streams.expert, proposal.outcome, state.best_outcome)
    wrong = jax.vmap(expert)(streams.demo, proposal.outcome, state.best_outcome)
    assert not np.array_equal(answers, wrong)  # the key decides the coin's answers
    updated, _ = jax.jit(lambda s, p, a: method.update(s, p, a, params))(
        state, proposal, answer_code(answers))
    # One jitted step vs propose and update jitted apart: two programs, floats to
    # float32 reordering, answers, counts and keys exactly.
    assert_close_f32(updated, stepped)


def test_a_session_under_a_coin_is_the_batched_run_and_its_log_replays(tmp_path):
    env = Reach()
    params = env.default_params()
    expert = NoisyExpert(env, 0.5)
    log = str(tmp_path / "log.jsonl")
    s = person.Session(env, params, log, seed=4, iterations=5, config=CONFIG,
                       notify=lambda m: None)
    assert s.run(person.EmulatedAnswers(expert, name="flip=0.5")) == "done"
    res = april_jax.run(env, CONFIG, key=4, runs=1, iterations=5, expert=expert, progress=False)
    # The session's three jitted pieces vs the batched run's one step: two programs,
    # to float32 reordering (another answer would move them by far more).
    assert_close_f32(s.state.archive.theta, res.state.archive.theta)
    assert_close_f32(s.state.archive.ranking.alpha, res.state.archive.ranking.alpha)
    assert_close_f32(np.asarray([r["value"] for r in s.answers]), res.value[0])
    answers = [r["answer"] for r in person.read_log(log).answers]
    assert "y" in answers and "n" in answers
    rep = person.replay(log, env=env, params=params, config=CONFIG)
    for a, b in zip(_leaves(rep.session.state), _leaves(s.state), strict=True):
        np.testing.assert_array_equal(a, b)
    assert rep.session.mismatches == []


@pytest.mark.parametrize("bad", [0, 1.5, "key"])
def test_runs_is_given_a_count(bad):
    with pytest.raises((TypeError, ValueError)):
        keys.runs(jax.random.key(0), bad)

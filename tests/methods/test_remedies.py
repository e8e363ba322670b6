"""Issue 28's remedies inside the loop: ``best="expected"`` and ``promotion="evidence"``."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32
from tiny_env import NoisyReach, Reach

from april_jax.core import keys as keys_lib
from april_jax.core.behaviour import behaviour
from april_jax.core.es import ESConfig
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout_jit
from april_jax.methods import champion
from april_jax.methods.experts import NO, SKIP, YES, NoisyExpert
from april_jax.methods.loop import APRILConfig, APRILMethod

CONFIG = APRILConfig(es=ESConfig(budget=22), num_trajectories=2, eval_rollouts=2)
REACH = Reach()
# The evidence rule's tests share one method (and so its compiled programs): α = 0.1,
# max_asks = 3, with an expert that flips 30 % of its answers.
EVIDENCE = APRILMethod(REACH, MLPPolicy.for_env(REACH), 3,
                       dataclasses.replace(CONFIG, promotion="evidence"),
                       expert=NoisyExpert(REACH, 0.3))


def _np_w(rk):
    """w = Σ_c α_c (u_winner − u_loser), plain NumPy (one run)."""
    u = np.asarray(rk.u, np.float64)
    w = np.zeros(u.shape[1])
    for c in range(int(rk.n_constraints)):
        w += float(rk.alpha[c]) * (u[int(rk.winner[c])] - u[int(rk.loser[c])])
    return w


@pytest.mark.parametrize("best", ["expected", "posterior"])
def test_best_expected_is_the_policy_of_highest_mean_utility_over_shared_rollouts(best):
    """After each query the best is the archived policy whose K fresh rollouts, the same
    K keys for every policy, have the highest mean ⟨w, u⟩ — recomputed here one policy
    and one trajectory at a time; w the RankSVM's (NumPy), or with ``best="posterior"``
    the champion's posterior mean (tests/ranking/test_bayes_evidence.py checks the fit
    against SciPy, tests/methods/test_champion.py the posterior's rule)."""
    env = NoisyReach()
    params = env.default_params()
    cfg = dataclasses.replace(CONFIG, best=best, best_rollouts=3)
    method = APRILMethod(env, MLPPolicy.for_env(env), 4, cfg, expert=NoisyExpert(env, 0.3))
    state = method.init(jax.random.key(2), params, 2)
    step = jax.jit(method.step)
    changed = 0
    for _ in range(4):
        before = state
        state, _ = step(state, params)
        for r in range(2):
            arch = jax.tree.map(lambda x: x[r], state.archive)
            rk = arch.ranking
            key = keys_lib.streams(before.key[r]).score
            w = _np_w(rk) if best == "expected" else np.asarray(champion.posterior(rk).mean)
            scores = []
            for i in range(int(rk.count)):
                traj = rollout_jit(env, method.policy, arch.theta[i][None], key, params, 3, True,
                                   None)
                us = [np.asarray(behaviour(arch.clusters, traj.sensorimotor[0, k],
                                           traj.valid[0, k], cfg.eps,
                                           private_capacity=method.private_capacity(params)).u)
                      for k in range(3)]
                scores.append(np.mean([u[:rk.dim] @ w for u in us]))
            b = int(rk.best)
            # a batched program against one-at-a-time ones: float32 reordering
            assert scores[b] >= max(scores) - 1e-4 * max(1.0, abs(max(scores)))
            changed += int(b != int(before.archive.ranking.best[r]))
    assert changed > 0  # the rule moved the best at least once (not a vacuous pass)


def test_evidence_rule_in_the_loop_archives_what_it_decided_and_counts_every_answer():
    params = REACH.default_params()
    method = EVIDENCE
    state = method.init(jax.random.key(0), params, 3)
    proposal = jax.jit(method.propose)(state, params)
    # Run 0 says no; run 1 yes three times (15/16 ≥ 0.9 under the uniform prior);
    # run 2 yes, no, yes (undecided: nothing archived).
    codes = jnp.asarray([[NO, YES, YES], [YES, YES, YES], [YES, NO, YES]], jnp.int32)
    new, perf = jax.jit(method.update)(state, proposal, codes, params)
    rk = new.archive.ranking
    np.testing.assert_array_equal(new.answers, [1, 3, 3])
    np.testing.assert_array_equal(perf.extras["answers"][:, 0], [1, 3, 3])
    np.testing.assert_array_equal(rk.count, [2, 2, 1])
    np.testing.assert_array_equal(rk.n_constraints, [1, 1, 0])
    np.testing.assert_array_equal(rk.best, [0, 1, 0])
    np.testing.assert_array_equal(rk.winner[:2, 0], [0, 1])
    # Runs 1 and 2 learnt about ε (a yes–no pair is evidence of ε > 0); run 0 did not.
    loglik = np.asarray(new.flip_loglik)
    # log((1 − ε) + ε) in float32: 0 to a few ulps
    np.testing.assert_allclose(loglik[0], 0.0, atol=1e-6)
    assert np.argmax(loglik[1]) == 0 and np.argmax(loglik[2]) == loglik.shape[1] - 1
    # One answer per pair (a person's session) archives an undecided yes as nothing.
    one, _ = jax.jit(method.update)(state, proposal, jnp.asarray([NO, YES, SKIP]), params)
    np.testing.assert_array_equal(one.archive.ranking.count, [2, 1, 1])
    np.testing.assert_array_equal(one.answers, [1, 1, 1])


def test_step_is_propose_ask_update():
    params = REACH.default_params()
    method = EVIDENCE
    state = method.init(jax.random.key(4), params, 3)
    a, b = state, state
    for _ in range(3):
        a, pa = jax.jit(method.step)(a, params)
        proposal = jax.jit(method.propose)(b, params)
        b, pb = jax.jit(method.update)(b, proposal, jax.jit(method.ask)(b, proposal), params)
        # one step program against three programs
        np.testing.assert_array_equal(a.answers, b.answers)
        np.testing.assert_array_equal(a.archive.ranking.best, b.archive.ranking.best)
        assert_close_f32(pa.value, pb.value)
    assert int(np.sum(np.asarray(a.answers))) > 9  # some pair was asked again


def test_remedy_settings_are_validated_and_a_session_refuses_the_evidence_rule(tmp_path):
    with pytest.raises(ValueError, match="max_asks must be an integer >= 2"):
        APRILConfig(max_asks=1)
    with pytest.raises(ValueError, match=r"promotion_alpha must be a real number in \(0.0, 0.5\)"):
        APRILConfig(promotion_alpha=0.5)
    with pytest.raises(ValueError, match="promotion must be one of 'answer', 'evidence', 'surprise'"):
        APRILConfig(promotion="vote")
    with pytest.raises(ValueError, match="best_rollouts must be an integer >= 1"):
        APRILConfig(best="expected", best_rollouts=0)
    with pytest.raises(ValueError, match=r"bayes_factor must be a real number in \[1.0, inf\)"):
        APRILConfig(best="posterior", bayes_factor=0.5)
    with pytest.raises(TypeError, match="bayes_factor"):
        APRILConfig(bayes_factor=True)
    assert APRILConfig().promotion == "answer" and APRILConfig().best == "last_winner"
    from april_jax.person import Session

    env = Reach()
    with pytest.raises(ValueError, match="config.promotion must be 'answer'"):
        Session(env, env.default_params(), str(tmp_path / "log.jsonl"),
                config=APRILConfig(promotion="evidence"))
    with pytest.raises(ValueError, match="champion must be one of 'stored', 'fresh'"):
        APRILConfig(champion="new")
    with pytest.raises(ValueError, match="config.champion must be 'stored'"):
        Session(env, env.default_params(), str(tmp_path / "log.jsonl"),
                config=APRILConfig(champion="fresh"))
    assert not (tmp_path / "log.jsonl").exists()  # refused before anything was written


def test_a_fresh_champion_is_rolled_out_with_the_demonstrations_key_and_ranked_against_it():
    """champion="fresh": each query stores the best policy's new rollout (the demo key:
    common random numbers) as the best's row, and the one constraint is between the two
    trajectories the expert compared — recomputed here with plain rollouts."""
    env = NoisyReach()
    params = env.default_params()
    method = APRILMethod(env, MLPPolicy.for_env(env), 3,
                         dataclasses.replace(CONFIG, champion="fresh"))
    assert method.capacity == 7
    state = method.init(jax.random.key(6), params, 2)
    step = jax.jit(method.step)
    for q in range(3):
        before = state
        state, _ = step(state, params)
        for r in range(2):
            rk = jax.tree.map(lambda x: x[r], state.archive.ranking)
            old_best = int(before.archive.ranking.best[r])
            c, n = 1 + 2 * q, 2 + 2 * q  # the champion's fresh row, then the new one
            assert int(rk.count) == n + 1 and int(rk.n_constraints) == q + 1
            theta = state.archive.theta[r]
            np.testing.assert_array_equal(theta[c], before.archive.theta[r, old_best])
            demo_key = keys_lib.streams(before.key[r]).demo
            champ = rollout_jit(env, method.policy, theta[c][None], demo_key, params)
            new = rollout_jit(env, method.policy, theta[n][None], demo_key, params)
            d_c = float(champ.outcome.distance[0, 0])
            d_n = float(new.outcome.distance[0, 0])
            # the stored outcomes are those two rollouts (a batched program against one alone)
            assert_close_f32(state.outcomes.distance[r, c], d_c)
            assert_close_f32(state.outcomes.distance[r, n], d_n)
            new_wins = d_n < d_c  # the emulated expert, written out
            pair = (int(rk.winner[q]), int(rk.loser[q]))
            assert pair == ((n, c) if new_wins else (c, n))
            assert int(rk.best) == (n if new_wins else c)
    # The same key gave both the same noise: a different key gives the champion another path.
    other = rollout_jit(env, method.policy, theta[c][None], keys_lib.streams(before.key[1]).es,
                        params)
    assert not np.array_equal(np.asarray(other.sensorimotor), np.asarray(champ.sensorimotor))

"""The gymnax and brax adapters (issue 19) against gymnax's and brax's own steps.

References are independent of the adapter: gymnax's ``step_env`` / brax's
``step`` called step by step from plain Python, returns summed in Python, and
Python loops over policies or params.
"""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32

import envs

gymnax = pytest.importorskip("gymnax")

CLASSIC = ["CartPole-v1", "Acrobot-v1", "Pendulum-v1", "MountainCarContinuous-v0"]


def _random_action(env, key):
    """A random action in the adapter's form and gymnax's form."""
    if env.discrete:
        a = int(jax.random.randint(key, (), 0, env.discrete))
        return jnp.asarray([a], jnp.float32), jnp.int32(a)
    low, high = np.asarray(env.action_low), np.asarray(env.action_high)
    a = np.asarray(jax.random.uniform(key, low.shape, minval=low, maxval=high), np.float32)
    return jnp.asarray(a), jnp.asarray(a.reshape(env.action_shape))


@pytest.mark.parametrize("name", CLASSIC)
def test_dynamics_equal_gymnax_step_env(name):
    """Step for step on random actions: observation, return and end flag equal
    gymnax's own ``step_env`` from the same keys; after the end nothing moves."""
    max_steps = 40
    env, params = envs.from_gymnax(name, max_steps=max_steps)
    genv, gparams = gymnax.make(name)
    gparams = gparams.replace(max_steps_in_episode=max_steps)
    g_step = jax.jit(genv.step_env)
    a_step = jax.jit(env.step)
    key = jax.random.key(3)
    res = env.reset(key, params)
    g_obs, g_state = genv.reset_env(key, gparams)
    np.testing.assert_array_equal(res.obs, np.reshape(g_obs, -1))
    ret, ended_at = 0.0, None
    for t in range(max_steps + 5):
        k_step, k_act = jax.random.split(jax.random.fold_in(key, t))
        ours, theirs = _random_action(env, k_act)
        before = res
        res = a_step(k_step, res.state, ours, params)
        if ended_at is not None:  # absorbing: the state does not move
            chex.assert_trees_all_equal(res.state, before.state)
            assert bool(res.done)
            continue
        g_obs, g_state, reward, terminated, _ = g_step(k_step, g_state, theirs, gparams)
        ret += float(reward)
        np.testing.assert_allclose(res.obs, np.reshape(g_obs, -1), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(float(res.state.ret), ret, rtol=1e-5, atol=1e-4)
        assert bool(res.done) == (bool(terminated) or t + 1 >= max_steps)
        if bool(res.done):
            ended_at = t + 1
    assert ended_at is not None and int(res.state.t) == ended_at
    out = env.outcome(res.state, params)
    assert int(out.length) == ended_at
    np.testing.assert_allclose(float(out.ret), ret, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(float(env.metric(out)), -ret, rtol=1e-5, atol=1e-4)


def test_expert_orders_trajectories_by_return():
    """``prefers`` is "higher return", on real CartPole trajectories whose
    return is their length (reward 1 per step) and whose success is 475+."""
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout

    env, params = envs.make("gymnax:CartPole-v1")
    policy = MLPPolicy.for_env(env)
    thetas = policy.init(jax.random.key(0), (48,))
    out = jax.tree.map(lambda x: x[:, 0], rollout(env, policy, thetas, jax.random.key(1),
                                                     params).outcome)
    ret = np.asarray(out.ret)
    np.testing.assert_array_equal(ret, np.asarray(out.length, np.float32))
    assert len(np.unique(ret)) > 5  # the order is tested on distinct returns
    pref = np.asarray(jax.vmap(lambda a: jax.vmap(lambda b: env.prefers(a, b))(out))(out))
    np.testing.assert_array_equal(pref, ret[:, None] > ret[None, :])
    np.testing.assert_array_equal(np.asarray(env.success(out)), ret >= 475.0)
    assert env.solved == 475.0 and env.success_threshold() == ("<=", -475.0)


def test_policy_io_scaling_and_actions():
    cart, p = envs.from_gymnax("CartPole-v1")
    # x in [-4.8, 4.8] by its bounds; the velocities by the shipped scales.
    scales = envs.gymnax_adapter.load_scales()["CartPole-v1"]["scale"]
    obs = jnp.asarray([2.4, scales[1] / 2, -0.2, 10.0 * scales[3]])
    np.testing.assert_allclose(cart.policy_input(obs, p),
                               [0.5, 0.5, -0.2 / (24 * np.pi / 180), 1.0], rtol=1e-5)
    assert cart.action_dim == 1 and cart.sensorimotor_dim == 5
    np.testing.assert_array_equal(cart.action_from_output(jnp.asarray([[-0.1], [0.1]])),
                                  [[0.0], [1.0]])
    acro, _ = envs.from_gymnax("Acrobot-v1")
    np.testing.assert_array_equal(acro.action_from_output(jnp.asarray([[-1.0], [0.0], [1.0]])),
                                  [[0.0], [1.0], [2.0]])
    pend, pp = envs.from_gymnax("Pendulum-v1")  # Box [-2, 2]
    np.testing.assert_allclose(pend.action_from_output(jnp.asarray([[-50.0], [0.0], [50.0]])),
                               [[-2.0], [0.0], [2.0]], atol=1e-6)
    np.testing.assert_allclose(pend.sensorimotor(jnp.zeros(3), jnp.asarray([1.0]), pp)[-1], 0.5)
    four, _ = envs.from_gymnax("Asterix-MinAtar")  # Discrete(5): argmax of 5 outputs
    assert four.action_dim == 5
    np.testing.assert_array_equal(four.action_from_output(jnp.eye(5)[3:4]), [[3.0]])


def test_bad_names_options_and_spaces_raise_clear_errors():
    with pytest.raises(ValueError, match=r"unknown gymnax env 'CartPole-v9'.*'CartPole-v1'"):
        envs.from_gymnax("CartPole-v9")
    with pytest.raises(ValueError, match=r"unknown gymnax environment 'Nope'.*'gymnax:CartPole-v1'"):
        envs.make("gymnax:Nope")
    with pytest.raises(ValueError, match=r"unknown environment 'cartpole'.*'gymnax:NAME'"):
        envs.make("cartpole")
    with pytest.raises(ValueError, match="max_steps must be an integer >= 1"):
        envs.from_gymnax("CartPole-v1", max_steps=0)
    with pytest.raises(ValueError, match=r"gymnax.make rejected the options \['colour'\]"):
        envs.from_gymnax("CartPole-v1", colour=1)
    with pytest.raises(ValueError, match=r"observation space Discrete is not supported; "
                                         r"supported: a Box observation space"):
        envs.from_gymnax("FrozenLake-misc")
    with pytest.raises(ValueError, match=r"obs_scale must have 4 entries"):
        envs.from_gymnax("CartPole-v1", obs_scale=[1.0])
    with pytest.raises(ValueError, match=r"obs_scale\[1\] must be a number"):
        envs.from_gymnax("CartPole-v1", obs_scale=[None, None, None, 1.0])
    env, params = envs.from_gymnax("CartPole-v1")
    with pytest.raises(ValueError, match=r"max_steps_in_episode is 200 but the adapter's horizon "
                                         r"is 500; .*max_steps=200"):
        env.check_params(params.replace(max_steps_in_episode=200))
    with pytest.raises(ValueError, match=r"action must be a scalar or have shape \(1,\)"):
        env.step(jax.random.key(0), env.reset(jax.random.key(0), params).state,
                 jnp.zeros(3), params)


def test_make_routes_to_the_adapter_with_equal_envs():
    a, pa = envs.make("gymnax:Pendulum-v1", max_steps=50)
    b, pb = envs.from_gymnax("Pendulum-v1", max_steps=50)
    assert a == b and hash(a) == hash(b) and a.horizon(pa) == 50
    assert pa.max_steps_in_episode == 50
    assert envs.options(a) == {"max_steps": 50}
    assert envs.options(envs.from_gymnax("Pendulum-v1")[0], changed_only=True) == {}


def test_jit_vmap_clean_and_no_retrace():
    """A jitted batched step traces once over ten calls; vmap over a physical
    constant equals a Python loop over it."""
    env, params = envs.from_gymnax("CartPole-v1")

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step_all(keys, state, action, params):
        return jax.vmap(lambda k, s, a: env.step(k, s, a, params))(keys, state, action)

    keys = jax.random.split(jax.random.key(0), 8)
    state = jax.vmap(lambda k: env.reset(k, params).state)(keys)
    for t in range(10):
        state = step_all(jax.vmap(jax.random.fold_in, (0, None))(keys, t), state,
                         jnp.full((8, 1), t % 2, jnp.float32), params).state
    assert np.all(np.asarray(state.t) <= 10)

    gravities = jnp.asarray([1.0, 9.8, 30.0])
    def final_obs(g):
        p = params.replace(gravity=g)
        s = env.reset(jax.random.key(1), p).state
        for t in range(5):
            s = env.step(jax.random.key(t), s, jnp.ones(1), p).state
        return s.obs
    batched = jax.jit(jax.vmap(final_obs))(gravities)
    looped = np.stack([np.asarray(final_obs(g)) for g in np.asarray(gravities)])
    np.testing.assert_allclose(batched, looped, rtol=1e-6, atol=1e-7)
    assert not np.allclose(looped[0], looped[2])  # gravity matters


def test_april_improves_cartpole_within_10_queries():
    """A few runs of APRIL (small budget) raise CartPole's return within 10
    queries, and the driver traces its step once."""
    import april_jax
    from april_jax.core.es import ESConfig
    from april_jax.driver import trace_count
    from april_jax.methods.loop import APRILMethod

    env, params = envs.make("gymnax:CartPole-v1")
    config = april_jax.APRILConfig(es=ESConfig(budget=62))
    res = april_jax.run(env, config, key=0, runs=3, iterations=10, progress=False)
    ret = res.extras["return"]  # mean over 100 evaluation rollouts of the best policy
    print("return after 1 and 10 queries:", ret[:, 0], ret[:, -1])
    assert np.all(ret[:, -1] > ret[:, 0] + 50)  # improves in every run
    method = APRILMethod(env=env, policy=april_jax.MLPPolicy.for_env(env), queries=10,
                         config=config)
    assert trace_count(method) == 1


def test_cli_runs_cmaes_on_gymnax_and_rejects_bad_env_names(tmp_path, capsys, monkeypatch):
    import csv

    from april_jax import cli

    monkeypatch.setenv("APRIL_JAX_CACHE", "off")
    with pytest.raises(SystemExit):
        cli.main(["run", "--env", "gymnax:CartPole", "--method", "april", "--out",
                  str(tmp_path)])
    err = capsys.readouterr().err
    assert "unknown gymnax environment 'CartPole'" in err and "'gymnax:CartPole-v1'" in err
    with pytest.raises(SystemExit):
        cli.main(["run", "--env", "brax:antt", "--method", "april", "--out", str(tmp_path)])
    assert "unknown brax environment 'antt'" in capsys.readouterr().err
    out = tmp_path / "cp"
    assert cli.main(["run", "--env", "gymnax:CartPole-v1", "--method", "cmaes", "--runs", "2",
                     "--iterations", "4", "--out", str(out), "--no-progress"]) == 0
    assert "CMA-ES on gymnax:CartPole-v1" in capsys.readouterr().out
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["method", "setting", "run", "iteration", "value", "length", "return"]
    assert len(rows) == 2 * 4 and {r["setting"] for r in rows} == {"gymnax:CartPole-v1"}
    for r in rows:  # value is minus the return; CartPole's return is its length
        assert float(r["value"]) == -float(r["return"])
        assert abs(float(r["return"]) - float(r["length"])) < 1e-3


# ----------------------------------------------------------------- brax


def test_brax_dynamics_equal_brax_step_and_errors():
    """inverted_pendulum step for step against brax's own step (same actions,
    a plain Python loop), the episode cut at ``episode_length``; bad options
    raise naming the parameter and the allowed values."""
    from envs import brax_adapter as ba

    length = 12
    env, params = envs.from_brax("inverted_pendulum", episode_length=length)
    assert (env.backend, env.obs_dim, env.action_dim, env.sensorimotor_dim) == ("spring", 4, 1, 5)
    assert env.solved == 0.95 * length and env.horizon(params) == length
    benv = ba.make_brax_env("inverted_pendulum", "spring", ())
    b_step = jax.jit(benv.step)
    a_step = jax.jit(env.step)
    key = jax.random.key(0)
    res = env.reset(key, params)
    with jax.numpy_rank_promotion("allow"):
        theirs = jax.jit(benv.reset)(key)
    assert_close_f32(res.obs, theirs.obs)  # our eager reset vs brax's jitted one
    ret = 0.0
    for t in range(length + 3):
        a = jnp.asarray([0.3 * np.sin(t)], jnp.float32)  # gentle: the pole stays up
        before = res
        res = a_step(jax.random.key(t), res.state, a, params)
        if t >= length:
            chex.assert_trees_all_equal(res.state, before.state)
            continue
        with jax.numpy_rank_promotion("allow"):
            theirs = b_step(theirs, a)
        ret += float(theirs.reward)
        np.testing.assert_allclose(res.obs, theirs.obs, rtol=1e-5, atol=1e-6)
        assert float(theirs.done) == 0.0 and bool(res.done) == (t + 1 >= length)
    out = env.outcome(res.state, params)
    assert int(out.length) == length and float(out.ret) == ret == float(length)
    sm = env.sensorimotor(res.obs, jnp.asarray([0.5]), params)
    np.testing.assert_allclose(sm, np.r_[np.clip(np.asarray(res.obs) / np.asarray(env.obs_half),
                                                 -1, 1), 0.5], rtol=1e-6)
    with pytest.raises(ValueError, match=r"backend must be one of \('generalized', "
                                         r"'positional', 'spring', 'mjx'\), got 'fast'"):
        envs.from_brax("inverted_pendulum", backend="fast")
    with pytest.raises(ValueError, match="episode_length must be an integer >= 1"):
        envs.from_brax("inverted_pendulum", episode_length=0)
    with pytest.raises(ValueError, match=r"unknown brax env 'pendulum'.*'inverted_pendulum'"):
        envs.from_brax("pendulum")
    with pytest.raises(ValueError, match=r"summary must be observation coordinates in \[0, 4\)"):
        envs.from_brax("inverted_pendulum", summary=(0, 7))


def test_a_session_and_the_pages_generic_view_on_a_gymnax_env(tmp_path):
    """``april interactive`` / ``april web`` on gymnax:CartPole-v1: the terminal
    view plots every sensorimotor coordinate, the page's generic view carries
    them step for step (against a rollout made here), and an emulated answer
    is logged."""
    from april_jax import person as ia
    from april_jax.core.es import ESConfig
    from april_jax.core.rollout import rollout
    from april_jax.methods.loop import APRILConfig
    from april_jax.person import views as web_views

    env, params = envs.make("gymnax:CartPole-v1")
    log = str(tmp_path / "cp.jsonl")
    s = ia.Session(env, params, log, seed=0, iterations=2,
                   config=APRILConfig(es=ESConfig(budget=22)))
    q = s.query()
    text = ia.render(q)
    assert text.count("sensorimotor[") == env.sensorimotor_dim and "final_obs" in text
    head, new_row = text.splitlines()[1:3]  # the columns line up with their names
    assert head.index("final_obs") + len("final_obs") == new_row.index("]") + 1
    v = web_views.view(env, params, s.method.policy, q.new)
    assert v["kind"] == "series"
    assert [x["name"] for x in v["series"]] == [f"sensorimotor[{i}]"
                                                 for i in range(env.sensorimotor_dim)]
    traj = rollout(env, s.method.policy, jnp.asarray(q.new.theta)[None], q.new.key, params)
    n = int(traj.length[0, 0])
    assert v["frames"] == n
    np.testing.assert_allclose(np.array(v["series"][0]["values"], float),
                               np.asarray(traj.sensorimotor[0, 0, :n, 0]), atol=1e-5)
    from april_jax.methods import experts as teachers

    assert s.run(ia.EmulatedAnswers(teachers.parse("emulated", env, params)), 2) == "done"
    assert len(ia.read_log(log).answers) == 2


def test_the_adapters_optional_methods():
    """Score = the return; success threshold = the solved return on the metric;
    no physical view (the page plots the sensorimotor coordinates); every
    coordinate labelled."""
    env, params = envs.make("gymnax:CartPole-v1")
    out = envs.GymnaxOutcome(ret=jnp.asarray([10.0, 480.0]), length=jnp.asarray([10, 480]),
                             terminated=jnp.asarray([True, False]),
                             final_obs=jnp.zeros((2, env.obs_dim)))
    np.testing.assert_array_equal(env.score(out, params), [10.0, 480.0])
    op, value = env.success_threshold()
    assert op == "<=" and list(np.asarray(env.metric(out)) <= value) == [False, True]
    np.testing.assert_array_equal(env.success(out), [False, True])
    assert envs.offers(env, "score") and envs.offers(env, "success_threshold")
    assert not envs.offers(env, "physical_view") and not envs.offers(env, "step_score")
    assert env.sensorimotor_labels() == tuple((f"sensorimotor[{i}]", i)
                                              for i in range(env.sensorimotor_dim))

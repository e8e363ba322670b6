"""The brax swarm: physics invariants, the shared-policy rollout, and learning.

The rollout of a multi-agent env is checked against a plain Python loop that
steps the env and applies the policy robot by robot; the physics against
closed forms (viscous drag's terminal speed) and invariants (colliding discs
do not pass through each other); APRIL against a random policy.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32

import envs
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout
from envs.swarm import Swarm, SwarmParams

# ----------------------------------------------------------------- contract


def test_make_swarm_defaults_and_options():
    env, params = envs.make("swarm")
    assert env.num_robots == 8 and env.num_agents == 8 and env.target == "aggregation"
    assert params.horizon == 100 and not env.stochastic
    env, _ = envs.make("swarm", num_robots=5, target="dispersion", random_start=True)
    assert env.num_agents == 5 and env.target == "dispersion" and env.stochastic
    assert hash(env) == hash(Swarm(num_robots=5, target="dispersion", random_start=True))


@pytest.mark.parametrize("options, match", [
    (dict(num_robots=1), r"num_robots must be an integer >= 2, got 1"),
    (dict(num_robots=2.0), r"num_robots must be an integer >= 2"),
    (dict(target="ring"), r"target must be one of \('aggregation', 'dispersion'\), got 'ring'"),
    (dict(neighbours=0), r"neighbours must be an integer >= 1, got 0"),
    (dict(radius=-0.1), r"radius must be finite and > 0"),
    (dict(contact_erp=1.5), r"contact_erp must be in \(0, 1\], got 1.5"),
    (dict(start_spread=0.2), r"start_spread must exceed radius x 3"),
    (dict(robots=8), r"unknown option\(s\) robots; valid options are num_robots, target"),
    (dict(obs_dim=3), r"unknown option\(s\) obs_dim"),
])
def test_bad_options_name_the_parameter(options, match):
    with pytest.raises(ValueError, match=match):
        envs.make("swarm", **options)


def test_bad_params_and_actions():
    with pytest.raises(ValueError, match="sensor_range must be finite and > 0"):
        SwarmParams(sensor_range=0.0)
    with pytest.raises(ValueError, match="horizon must be an integer >= 1"):
        SwarmParams(horizon=0)
    env, params = envs.make("swarm")
    state = env.reset(jax.random.key(0), params).state
    with pytest.raises(ValueError, match=r"action must have shape \(8, 2\) \(robots, actuators\)"):
        env.step(jax.random.key(0), state, jnp.zeros(2), params)


# ------------------------------------------------------------------ physics


def _positions(state, n):
    return np.asarray(state.physics.q).reshape(n, 2)


def test_start_layout_no_overlap_and_fixed_unless_random():
    env, params = envs.make("swarm")
    a = _positions(env.reset(jax.random.key(1), params).state, 8)
    b = _positions(env.reset(jax.random.key(2), params).state, 8)
    np.testing.assert_array_equal(a, b)  # fixed layout: the key is not used
    rnd = Swarm(random_start=True)
    layouts = [_positions(rnd.reset(jax.random.key(k), params).state, 8) for k in range(20)]
    assert not np.allclose(layouts[0], layouts[1])
    for pos in [a] + layouts:
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(8) * 9
        assert d.min() > 2 * env.radius and np.abs(pos).max() <= env.start_spread


def test_constant_command_reaches_the_drag_terminal_speed():
    # One free robot pushed along +x: v_{t+1} = (v_t + gear dt / m) exp(-c dt),
    # whose fixed point is Swarm.top_speed.
    env = Swarm(num_robots=2, start_spread=5.0)
    params = SwarmParams(horizon=60)
    state = env.reset(jax.random.key(0), params).state
    step = jax.jit(lambda s, a: env.step(jax.random.key(0), s, a, params).state)
    act = jnp.asarray([[1.0, 0.0], [0.0, 0.0]], jnp.float32)
    v, speeds = 0.0, []
    for _ in range(60):
        state = step(state, act)
        v = (v + env.gear * env.timestep) * math.exp(-env.damping * env.timestep)
        speeds.append((float(state.physics.qd[0]), v))
    got, want = np.array(speeds).T
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
    assert abs(got[-1] - env.top_speed) < 1e-3 * env.top_speed
    assert abs(float(state.physics.qd[2])) < 1e-6  # the other robot stays put


def test_colliding_robots_do_not_pass_through_each_other():
    env = Swarm(num_robots=2, start_spread=1.0)
    params = SwarmParams(horizon=80)
    state = env.reset(jax.random.key(0), params).state
    pos = _positions(state, 2)
    # Each robot drives straight at the other, full power.
    step = jax.jit(lambda s, a: env.step(jax.random.key(0), s, a, params).state)
    closest = np.inf
    for _ in range(80):
        p = _positions(state, 2)
        u = (p[::-1] - p) / np.linalg.norm(p[::-1] - p, axis=-1, keepdims=True)
        state = step(state, jnp.asarray(u, jnp.float32))
        closest = min(closest, float(np.linalg.norm(np.diff(_positions(state, 2), axis=0))))
    final = _positions(state, 2)
    # Still on the same sides of each other. Contacts are resolved once they
    # have happened, so two discs may overlap by at most one step's approach
    # (both at top speed) before the impulse separates them.
    assert np.dot(final[1] - final[0], pos[1] - pos[0]) > 0
    assert closest > 2 * env.radius - 2 * env.top_speed * env.timestep - 1e-3
    # ... and, still pushing, they stay in contact within one step's approach.
    step_gap = 2 * env.top_speed * env.timestep
    assert float(np.linalg.norm(final[1] - final[0])) < 2 * env.radius + step_gap


def test_outcome_and_expert_closed_form():
    env, params = envs.make("swarm", num_robots=4)
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], np.float32)
    state = env.reset(jax.random.key(0), params).state
    state = dataclasses.replace(state, physics=state.physics.replace(q=jnp.asarray(pos.ravel())))
    out = env.outcome(state, params)
    np.testing.assert_allclose(float(out.spread), math.sqrt(0.5), rtol=1e-6)
    np.testing.assert_allclose(float(out.nn_distance), 1.0, rtol=1e-5)
    np.testing.assert_allclose(float(out.min_distance), 1.0, rtol=1e-5)
    tight = out._replace(spread=jnp.float32(0.2), nn_distance=jnp.float32(0.2))
    assert bool(env.prefers(tight, out)) and not bool(env.prefers(out, tight))
    disp = Swarm(num_robots=4, target="dispersion")
    assert bool(disp.prefers(out, tight)) and float(disp.metric(out)) == pytest.approx(-1.0)
    assert float(env.score(out, params)) == pytest.approx(-math.sqrt(0.5), rel=1e-6)


# ------------------------------------------------------------------ rollout


def _loop_rollout(env, policy, theta, params):
    """Step the env in Python, the policy applied robot by robot (the physics
    step itself jitted: eager brax takes seconds per step)."""
    step = jax.jit(lambda s, a: env.step(jax.random.key(0), s, a, params).state)
    state = env.reset(jax.random.key(0), params).state
    sms = []
    for _ in range(params.horizon):
        obs = np.asarray(env.observation(state, params))
        acts = []
        for r in range(env.num_robots):
            x = env.policy_input(jnp.asarray(obs[r]), params)
            acts.append(np.asarray(env.action_from_output(policy.apply(theta, x))))
        action = jnp.asarray(np.stack(acts))
        sms.append(np.asarray(env.sensorimotor(jnp.asarray(obs), action, params)))
        state = step(state, action)
    return np.concatenate(sms, axis=0), env.outcome(state, params)


def test_shared_policy_rollout_equals_robot_by_robot_loop():
    env = Swarm(num_robots=3)
    params = SwarmParams(horizon=7)
    policy = MLPPolicy.for_env(env)
    thetas = policy.init(jax.random.key(3), (2,))
    traj = rollout(env, policy, thetas, jax.random.key(0), params)
    assert traj.sensorimotor.shape == (2, 1, 7 * 3, env.sensorimotor_dim)
    assert traj.valid.shape == (2, 1, 21) and bool(traj.valid.all())
    np.testing.assert_array_equal(np.asarray(traj.length), 7)
    for p in range(2):
        sm, out = _loop_rollout(env, policy, thetas[p], params)
        np.testing.assert_allclose(np.asarray(traj.sensorimotor[p, 0]), sm, atol=2e-5)
        np.testing.assert_allclose(float(traj.outcome.spread[p, 0]), float(out.spread), atol=2e-5)
    assert np.abs(np.asarray(traj.sensorimotor)).max() <= 1.0


def test_swarm_rollout_chunked_equals_plain_scan():
    env = Swarm(num_robots=3)
    params = SwarmParams(horizon=12)
    policy = MLPPolicy.for_env(env)
    thetas = policy.init(jax.random.key(4), (3,))
    a = rollout(env, policy, thetas, jax.random.key(0), params, early_exit_chunk=5)
    b = rollout(env, policy, thetas, jax.random.key(0), params, early_exit_chunk=0)
    # the chunked loop vs the plain scan: two programs, to float32 reordering
    assert_close_f32(a.sensorimotor, b.sensorimotor)
    assert_close_f32(a.outcome.spread, b.outcome.spread)


def test_paths_match_the_rollout_outcome():
    env, params = envs.make("swarm", num_robots=4)
    params = SwarmParams(horizon=10)
    policy = MLPPolicy.for_env(env)
    theta = policy.init(jax.random.key(5))
    paths = env.paths(policy, theta, params)
    assert paths.shape == (11, 4, 2)
    traj = rollout(env, policy, theta[None], jax.random.key(0), params)
    final = paths[-1]
    spread = np.mean(np.linalg.norm(final - final.mean(0), axis=-1))
    np.testing.assert_allclose(spread, float(traj.outcome.spread[0, 0]), atol=1e-5)


# ------------------------------------------------------------ the study


def test_swarm_study_learns_dispersion_and_writes_its_files(tmp_path):
    """APRIL, from preferences alone, beats random policies on the swarm; the
    study writes its CSV, curves, paths picture and GIF."""
    pytest.importorskip("matplotlib")
    from april_jax.studies import paper as studies
    from april_jax.studies import report

    out = tmp_path / "swarm"
    info = studies.swarm(("dispersion",), runs=2, iterations=6, methods=("april",),
                         num_robots=4, budget=22, out=str(out), progress=False, devices=1)
    curves = {c.method: c for c in report.read_csv(str(out / "results.csv"))}
    assert set(curves) == {"random policies, best shown", "APRIL"}
    april = curves["APRIL"]
    assert april.value.shape == (2, 6) and set(april.extras) == {"spread", "nn_distance"}
    np.testing.assert_allclose(april.value, -april.extras["nn_distance"], rtol=1e-5)
    # The expert's running best never gets worse, and beats the random median
    # policy by a wide margin in every run.
    assert np.all(np.diff(april.value, axis=1) <= 1e-6)
    random_median = float(np.median(info["random"]["dispersion"]))
    assert np.all(april.value[:, -1] < 2.0 * random_median), (april.value, random_median)
    for name in ("swarm.png", "swarm_paths.png", "swarm_dispersion.gif"):
        assert (out / name).stat().st_size > 1000
    # The throughput counts what the self-training rollout steps: 2 runs x 2
    # chains x lambda = 10 candidates, each a full trajectory of every robot
    # (counted here as the pooled agent-steps of one rollout, 4 robots).
    t = info["throughput"]
    env, params = envs.make("swarm", num_robots=4, target="dispersion")
    policy = MLPPolicy.for_env(env)
    one = rollout(env, policy, policy.init(jax.random.key(5), (1,)), jax.random.key(6), params)
    robot_steps = int(np.sum(one.valid))  # agent-steps of one candidate
    assert robot_steps == 4 * t["steps"] and t["candidates"] == 2 * 2 * 10 and t["robots"] == 4
    assert t["run_s"] > 0
    assert t["robot_steps_per_s"] * t["run_s"] == pytest.approx(40 * robot_steps, rel=1e-9)
    assert t["env_steps_per_s"] * t["run_s"] == pytest.approx(40 * robot_steps / 4, rel=1e-9)


def test_shipped_references_match_the_current_swarm():
    """IRL's expert policies ship for both targets; a change of the swarm's
    defaults that is not matched by a new search must show up here."""
    from april_jax.methods.reference import load_reference, reference_path

    for target, name in (("aggregation", "swarm.npz"), ("dispersion", "swarm_targetdispersion.npz")):
        env, params = envs.make("swarm", target=target)
        assert reference_path(env, params).endswith(name)
        ref = load_reference(env, params)
        assert ref is not None, f"the shipped {name} does not match the current swarm settings"
        assert ref.meta["env_options"]["target"] == target and ref.meta["measured"]["success"] == 1.0
    env, params = envs.make("swarm", num_robots=5)
    assert reference_path(env, params).endswith("swarm_num_robots5.npz")
    assert load_reference(env, params, cache_dir="/nonexistent") is None


# ----------------------------------------------------------- physics stack


@pytest.mark.parametrize("versions, match", [
    ({"brax": "0.14.2", "mujoco": "4.1.0", "mujoco-mjx": "4.1.0"},
     r"brax 0\.14\.2 cannot load models with mujoco 4\.1\.0.*supported: brax >=0\.14\.2,<0\.15"),
    ({"brax": "0.14.2", "mujoco": "3.17.0", "mujoco-mjx": "4.1.0"},
     r"mujoco 3\.17\.0 and mujoco-mjx 4\.1\.0 are different releases"),
    ({"brax": "0.12.1", "mujoco": "3.17.0", "mujoco-mjx": "3.17.0"},
     r"brax 0\.12\.1 is older than the tested 0\.14\.2"),
    ({"brax": None, "mujoco": "3.17.0", "mujoco-mjx": "3.17.0"},
     r"needs brax and mujoco: found brax None"),
])
def test_incompatible_physics_stack_names_both_versions(versions, match):
    from envs.swarm import check_physics_stack
    with pytest.raises(ImportError, match=match):
        check_physics_stack(versions)


def test_supported_physics_stack_passes_and_is_installed():
    from envs.swarm import check_physics_stack, physics_versions
    check_physics_stack({"brax": "0.14.2", "mujoco": "3.17.0", "mujoco-mjx": "3.17.0"})
    check_physics_stack({"brax": "0.15.0", "mujoco": "4.1.0", "mujoco-mjx": "4.1.0"})
    check_physics_stack(physics_versions())  # what this environment runs the suite on


# ------------------------------------------------------- the optional methods


def test_success_threshold_is_success_on_the_metric_and_the_view_reads_positions():
    ops = {"<": np.less, "<=": np.less_equal}
    for target in envs.SWARM_TARGETS:
        env = Swarm(num_robots=4, target=target)
        op, value = env.success_threshold()
        for spread, nn in ((0.1, 0.2), (0.29, 3.5), (0.31, 2.9), (2.0, 3.01)):
            o = envs.SwarmOutcome(jnp.float32(spread), jnp.float32(nn), jnp.float32(nn))
            assert bool(ops[op](float(env.metric(o)), value)) == bool(env.success(o))
    # The view: the robots where the state puts them, the spread about their centroid.
    env, params = Swarm(num_robots=4), SwarmParams(horizon=2)
    state = env.reset(jax.random.key(0), params).state
    square = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], np.float32)
    frames = [state, dataclasses.replace(
        state, physics=state.physics.replace(q=jnp.asarray(square.ravel())))]
    states = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *frames)
    v = env.physical_view(states, np.zeros((1, 4, 2), np.float32), params)
    assert v.kind == "plane" and v.time.unit == "s"
    np.testing.assert_allclose(v.scene["robots"][0], env.start_positions(jax.random.key(0)))
    np.testing.assert_allclose(v.scene["robots"][1], square)
    assert v.series[0].values[1] == pytest.approx(math.sqrt(0.5), rel=1e-6)
    np.testing.assert_allclose(v.time.values, [0.0, env.timestep])

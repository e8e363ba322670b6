"""Environments against the docs/design.md §5 equations, written out as plain Python."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32

import envs
from envs.cancer import death_probability


def _run_actions(env, params, actions, key=None):
    """Step ``env`` through ``actions`` one at a time (no jit, no scan)."""
    key = jax.random.key(0) if key is None else key
    res = env.reset(key, params)
    out = [res]
    for t, a in enumerate(actions):
        res = env.step(jax.random.fold_in(key, t), res.state, jnp.float32(a), params)
        out.append(res)
    return out


# ----------------------------------------------------------------- registry


def test_make_returns_env_and_defaults():
    env, params = envs.make("mountain_car")
    assert isinstance(env, envs.MountainCar) and params == envs.MountainCarParams()
    env, params = envs.make("cancer")
    assert isinstance(env, envs.Cancer) and params.horizon == 12 and params.noise_std == 0.0
    assert envs.registered() == ("cancer", "mountain_car", "swarm")


def test_make_unknown_name_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown environment 'cartpole'.*'cancer', 'mountain_car'"):
        envs.make("cartpole")


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: envs.CancerParams(noise_std=-0.1), "noise_std must be finite and >= 0"),
        (lambda: envs.CancerParams(horizon=0), "horizon must be an integer >= 1"),
        (lambda: envs.CancerParams(horizon=2.5), "horizon must be an integer >= 1"),
        (lambda: dataclasses.replace(envs.CancerParams(), noise_std=float("nan")), "noise_std"),
        (lambda: envs.MountainCarParams(max_steps=-3), "max_steps must be an integer >= 1"),
        (lambda: envs.MountainCarParams(force=0.0), "force must be finite and > 0"),
    ],
)
def test_bad_params_raise_naming_the_parameter(build, match):
    with pytest.raises(ValueError, match=match):
        build()


@pytest.mark.parametrize("name", ["mountain_car", "cancer"])
def test_wrong_action_shape_raises_before_compiling(name):
    env, params = envs.make(name)
    res = env.reset(jax.random.key(0), params)
    with pytest.raises(ValueError, match=r"action must be a scalar or have shape \(1,\)"):
        jax.jit(env.step, static_argnums=())(jax.random.key(0), res.state, jnp.zeros(3), params)


def test_params_are_pytrees_with_static_horizon():
    p = envs.CancerParams(noise_std=0.1)
    leaves, treedef = jax.tree.flatten(p)
    assert 12 not in leaves and len(leaves) == 8
    assert jax.tree.unflatten(treedef, leaves) == p
    # Changing a leaf keeps the treedef; changing the horizon does not.
    assert jax.tree.structure(dataclasses.replace(p, noise_std=0.2)) == treedef
    assert jax.tree.structure(dataclasses.replace(p, horizon=6)) != treedef


# ------------------------------------------------------------- mountain car


def _mc_reference(actions, p=envs.MountainCarParams()):
    """docs/design.md §5 mountain car as a plain float32 Python loop."""
    f32 = np.float32
    x, v, done, reached, t = f32(p.start_position), f32(0.0), False, False, 0
    out = [(x, v, done)]
    for a in actions:
        if not done:
            v = f32(v + f32(p.force) * f32(a) - f32(p.gravity) * f32(math.cos(3.0 * x)))
            v = f32(min(max(v, -p.max_speed), p.max_speed))
            x = f32(x + v)
            if x <= p.min_position:
                x, v = f32(p.min_position), f32(0.0)
            t += 1
            reached = bool(x >= p.goal_position)
            done = reached or t >= p.max_steps
        out.append((x, v, done))
    return out


def test_mountain_car_matches_equations_with_wall_and_goal():
    env, params = envs.make("mountain_car")
    # Push left into the wall, then pump energy: accelerate with the velocity.
    actions, v = [], 0.0
    for t in range(400):
        a = -1.0 if t < 40 else (1.0 if v >= 0 else -1.0)
        actions.append(a)
        ref_state = _mc_reference(actions)[-1]
        v = float(ref_state[1])
        if ref_state[2]:
            break
    ref = _mc_reference(actions + [1.0, -1.0, 0.0])
    got = _run_actions(env, params, actions + [1.0, -1.0, 0.0])
    xs = np.array([float(g.state.position) for g in got])
    vs = np.array([float(g.state.velocity) for g in got])
    np.testing.assert_allclose(xs, [r[0] for r in ref], atol=2e-5)
    np.testing.assert_allclose(vs, [r[1] for r in ref], atol=2e-6)
    assert [bool(g.done) for g in got] == [r[2] for r in ref]
    # The left wall was hit: position exactly -1.2 with zero velocity.
    wall = [i for i, g in enumerate(got) if float(g.state.position) == np.float32(-1.2)]
    assert wall and all(float(got[i].state.velocity) == 0.0 for i in wall)
    # The goal was reached and the state is absorbing afterwards.
    assert bool(env.reached(got[-4].state, params)) and bool(got[-4].done)
    assert float(got[-4].state.position) >= 0.5
    for g in got[-3:]:
        assert bool(g.done)
        assert float(g.state.position) == float(got[-4].state.position)
        assert int(g.state.time) == int(got[-4].state.time)


def test_mountain_car_horizon_ends_trajectory():
    env = envs.MountainCar()
    params = envs.MountainCarParams(max_steps=5)
    got = _run_actions(env, params, [0.0] * 7)
    assert [bool(g.done) for g in got] == [False] * 5 + [True] * 3
    assert not bool(env.reached(got[-1].state, params))


def test_mountain_car_action_map_and_scaling():
    env, params = envs.make("mountain_car")
    o = jnp.array([-2.0, -0.35, -0.3, 0.0, 0.3, 0.35, 2.0])
    # tanh(-0.35) = -0.336 < -1/3 ; tanh(0.3) = 0.291 in the dead band
    np.testing.assert_array_equal(env.action_from_output(o), [-1, -1, 0, 0, 0, 1, 1])
    obs = jnp.array([[-1.2, -0.07], [0.5, 0.07], [-0.35, 0.0]])
    np.testing.assert_allclose(
        jax.vmap(lambda x: env.policy_input(x, params))(obs),
        [[-1, -1], [1, 1], [0, 0]], atol=1e-6)


def test_mountain_car_expert():
    env = envs.MountainCar()
    o = envs.MountainCarOutcome
    fast = o(jnp.bool_(True), jnp.int32(100), jnp.float32(0.5))
    slow = o(jnp.bool_(True), jnp.int32(200), jnp.float32(0.5))
    high = o(jnp.bool_(False), jnp.int32(1000), jnp.float32(0.3))
    low = o(jnp.bool_(False), jnp.int32(1000), jnp.float32(-0.2))
    assert env.prefers(fast, slow) and not env.prefers(slow, fast)
    assert env.prefers(slow, high) and not env.prefers(high, slow)
    assert env.prefers(high, low) and not env.prefers(low, high)
    assert not env.prefers(fast, fast)  # ties are not "better"
    assert float(env.metric(low)) == 1000.0 and float(env.metric(fast)) == 100.0


# ------------------------------------------------------------------- cancer


def _cancer_reference(doses, noise, p=envs.CancerParams()):
    """docs/design.md §5 cancer dynamics (no death draw) as a plain Python loop.

    ``noise`` is a list of (eps_M, eps_W) per month.
    """
    m, w = p.tumor0, p.toxicity0
    out = [(m, w)]
    for d, (em, ew) in zip(doses, noise):
        dm = 0.15 * max(w, p.toxicity0) - 1.2 * (d - 0.5) + em
        m_new = max(0.0, m + (dm if m > 0 else 0.0))
        w_new = max(0.0, w + 0.1 * max(m, p.tumor0) + 1.2 * (d - 0.5) + ew)
        m, w = m_new, w_new
        out.append((m, w))
    return out


def test_cancer_matches_equations_with_noise():
    env = envs.Cancer()
    params = envs.CancerParams(noise_std=0.2)
    key = jax.random.key(3)
    doses = [0.9, 0.2, 1.0, 0.0, 0.6, 0.5, 0.1, 0.8, 0.3, 0.7, 0.4, 1.0]
    noise = []
    for t in range(12):
        k_m, k_w, _ = jax.random.split(jax.random.fold_in(key, t), 3)
        noise.append((0.2 * float(jax.random.normal(k_m, ())),
                      0.2 * float(jax.random.normal(k_w, ()))))
    ref = _cancer_reference(doses, noise)
    got = _run_actions(env, params, doses, key)
    np.testing.assert_allclose([float(g.state.tumor) for g in got], [r[0] for r in ref], atol=1e-5)
    np.testing.assert_allclose([float(g.state.toxicity) for g in got], [r[1] for r in ref], atol=1e-5)
    # Dynamics run past death; the horizon ends every trajectory.
    assert bool(got[-1].done) and int(got[-1].state.month) == 12


def test_cancer_tumour_stays_cured_and_states_clip_at_zero():
    env = envs.Cancer()
    params = envs.CancerParams(noise_std=0.2)
    key = jax.random.key(7)
    # Full dose cures; after that, no dose and noise never bring the tumour back.
    got = _run_actions(env, params, [1.0] * 3 + [0.0] * 9, key)
    tumours = [float(g.state.tumor) for g in got]
    cured = tumours.index(0.0)
    assert cured <= 4 and all(m == 0.0 for m in tumours[cured:])
    # Toxicity is clipped at 0 (no dose lowers it by 0.6 - 0.13 per month).
    assert all(float(g.state.toxicity) >= 0.0 for g in got)
    assert any(float(g.state.toxicity) == 0.0 for g in got[4:])


def test_cancer_death_probability_formula_and_frequency():
    m0, w0, m1, w1 = 1.0, 0.8, 1.4, 1.1
    lam0, lam1 = math.exp(-4 + m0 + w0), math.exp(-4 + m1 + w1)
    p = 1 - math.exp(-(lam0 + lam1) / 2)
    np.testing.assert_allclose(float(death_probability(m0, w0, m1, w1)), p, rtol=1e-6)
    # The step draws death with that probability: start from (m0, w0) and pick
    # the dose that lands on m1 (the toxicity then follows from the dynamics).
    env = envs.Cancer()
    params = envs.CancerParams(tumor0=m0, toxicity0=w0)
    dose = 0.5 + (0.15 * w0 - (m1 - m0)) / 1.2
    w1 = w0 + 0.1 * m0 + 1.2 * (dose - 0.5)
    p = float(death_probability(m0, w0, m1, w1))
    state = env.reset(jax.random.key(0), params).state
    keys = jax.random.split(jax.random.key(1), 20000)
    res = jax.vmap(lambda k: env.step(k, state, jnp.float32(dose), params))(keys)
    np.testing.assert_allclose(float(res.state.tumor[0]), m1, atol=1e-5)
    died = 1.0 - float(jnp.mean(res.state.alive))
    assert abs(died - p) < 4 * math.sqrt(p * (1 - p) / 20000)
    # Whole treatment (default): a death does not end the trajectory before the
    # horizon; the first edition's reading ends it at death.
    assert not bool(jnp.any(res.done))
    cut = envs.Cancer(trajectory="until_death")
    res = jax.vmap(lambda k: cut.step(k, state, jnp.float32(dose), params))(keys)
    assert bool(jnp.all(res.done == ~res.state.alive))


def _full_dose_then_none(env, params, key):
    """Scan the design's near-optimal policy: full dose while M > 0, then none."""
    def body(res, t):
        dose = jnp.where(res.state.tumor > 0, 1.0, 0.0)
        nxt = env.step(jax.random.fold_in(key, t), res.state, dose, params)
        return nxt, nxt.state
    first = env.reset(key, params)
    final, states = jax.lax.scan(body, first, jnp.arange(params.horizon))
    return final, states


def test_cancer_full_dose_policy_cures_at_month_3_clear_at_month_8():
    env, params = envs.make("cancer")
    _, states = _full_dose_then_none(env, params, jax.random.key(0))
    tumour, tox = np.asarray(states.tumor), np.asarray(states.toxicity)
    # states[t] is the state after month t+1
    assert tumour[1] > 0 and tumour[2] == 0.0  # cured at month 3
    assert tumour[2:].max() == 0.0
    assert tox[6] > 0 and tox[7] == 0.0 and tumour[7] == 0.0  # (0, 0) at month 8


def test_cancer_full_dose_policy_survival_is_about_half():
    env, params = envs.make("cancer")
    _, states = _full_dose_then_none(env, params, jax.random.key(0))
    # Exact survival of this deterministic (sigma = 0) path.
    m = np.concatenate([[params.tumor0], np.asarray(states.tumor, float)])
    w = np.concatenate([[params.toxicity0], np.asarray(states.toxicity, float)])
    lam = np.exp(-4 + m + w)
    exact = float(np.exp(-np.sum((lam[:-1] + lam[1:]) / 2)))
    assert 0.49 < exact < 0.53
    keys = jax.random.split(jax.random.key(11), 4000)
    finals, _ = jax.vmap(lambda k: _full_dose_then_none(env, params, k))(keys)
    rate = float(jnp.mean(finals.state.alive))
    assert abs(rate - exact) < 4 * math.sqrt(exact * (1 - exact) / 4000)
    # The dead patients' months lived are < 12, survivors' exactly 12.
    lived = np.asarray(finals.state.months_lived)
    alive = np.asarray(finals.state.alive)
    assert np.all(lived[alive] == 12) and np.all(lived[~alive] < 12)


def test_cancer_expert_paper_final_sum_ignores_death():
    env, params = envs.make("cancer")
    assert env.preference == "final_sum" and env.trajectory == "treatment"
    o = envs.CancerOutcome
    good = o(jnp.bool_(True), jnp.int32(12), jnp.float32(0.1))
    ok = o(jnp.bool_(True), jnp.int32(12), jnp.float32(1.0))
    dead_clear = o(jnp.bool_(False), jnp.int32(2), jnp.float32(0.0))
    assert env.prefers(good, ok) and not env.prefers(ok, good)
    assert env.prefers(dead_clear, good) and not env.prefers(good, dead_clear)
    assert not env.prefers(ok, ok)
    for a in (good, ok, dead_clear):  # the score orders as the expert does
        for b in (good, ok, dead_clear):
            assert bool(env.prefers(a, b)) == bool(env.score(a, params) > env.score(b, params))


def test_cancer_expert_survival_option():
    env, params = envs.make("cancer", preference="survival")
    o = envs.CancerOutcome
    good = o(jnp.bool_(True), jnp.int32(12), jnp.float32(0.1))
    ok = o(jnp.bool_(True), jnp.int32(12), jnp.float32(1.0))
    dead_late = o(jnp.bool_(False), jnp.int32(9), jnp.float32(0.0))
    dead_early = o(jnp.bool_(False), jnp.int32(2), jnp.float32(0.0))
    for a in (good, ok, dead_late, dead_early):
        for b in (good, ok, dead_late, dead_early):
            assert bool(env.prefers(a, b)) == bool(env.score(a, params) > env.score(b, params))
    assert env.prefers(good, ok) and not env.prefers(ok, good)
    assert env.prefers(ok, dead_late) and not env.prefers(dead_late, ok)
    assert env.prefers(dead_late, dead_early) and not env.prefers(dead_early, dead_late)
    assert bool(env.success(o(jnp.bool_(True), jnp.int32(12), jnp.float32(0.05))))
    assert not bool(env.success(ok))


def test_cancer_scaling_and_dose_map():
    env, params = envs.make("cancer")
    np.testing.assert_allclose(
        env.policy_input(jnp.array([0.0, 7.0]), params), [-1.0, 1.0])
    np.testing.assert_allclose(
        env.sensorimotor(jnp.array([2.5, 1.25]), jnp.array([0.75]), params), [0.0, -0.5, 0.5])
    np.testing.assert_allclose(env.action_from_output(jnp.array([0.0])), [0.5])


@pytest.mark.parametrize("name", ["mountain_car", "cancer"])
def test_step_jit_equals_no_jit(name):
    env, params = envs.make(name)
    params = dataclasses.replace(params, noise_std=0.1) if name == "cancer" else params
    key = jax.random.key(5)
    res = env.reset(key, params)
    step = jax.jit(env.step)
    for t in range(10):
        a = jnp.float32(0.3 if name == "cancer" else 1.0)
        ref = env.step(jax.random.fold_in(key, t), res.state, a, params)
        got = step(jax.random.fold_in(key, t), res.state, a, params)
        jax.tree.map(lambda x, y: np.testing.assert_allclose(x, y, atol=1e-6), ref, got)
        res = ref


@pytest.mark.parametrize("options, match", [
    (dict(preference="alive"), r"preference must be one of \('final_sum', 'survival'\), got 'alive'"),
    (dict(trajectory="short"), r"trajectory must be one of \('treatment', 'until_death'\)"),
])
def test_cancer_bad_options_name_the_parameter(options, match):
    with pytest.raises(ValueError, match=match):
        envs.make("cancer", **options)


def test_cancer_whole_treatment_trajectory_runs_past_death():
    """Every trajectory has 12 valid steps (docs/design.md §5), and its steps
    after a death are the dynamics' own; cut at death, a dead patient's
    trajectory has ``months_lived`` (+ the month of death) steps."""
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout

    params = envs.CancerParams(hazard_intercept=-5.5)  # some die, some survive
    env = envs.Cancer()
    policy = MLPPolicy.for_env(env)
    thetas = jax.vmap(policy.init)(jax.random.split(jax.random.key(3), 8))
    thetas = thetas * jnp.array([1.0, 0.02] * 4)[:, None]  # saturated doses and ~0.5
    traj = rollout(env, policy, thetas, jax.random.key(4), params, 16)
    alive = np.asarray(traj.outcome.alive)
    assert (~alive).any() and alive.any()
    assert np.all(np.asarray(traj.length) == 12)
    cut = rollout(envs.Cancer(trajectory="until_death"), policy, thetas, jax.random.key(4),
                  params, 16)
    # Same keys, same deaths, same final sums: only what the learner sees differs.
    # The two trajectory options are two programs: the sums to float32 reordering.
    np.testing.assert_array_equal(np.asarray(cut.outcome.alive), alive)
    assert_close_f32(cut.outcome.final_sum, traj.outcome.final_sum)
    lived = np.asarray(cut.outcome.months_lived)
    length = np.asarray(cut.length)
    assert np.all(length[alive] == 12)
    assert np.all(length[~alive] == np.minimum(lived[~alive] + 1, 12))


# ------------------------------------------------- the optional methods


def test_envs_import_nothing_from_april_jax():
    import subprocess
    import sys

    code = ("import sys, envs; envs.make('cancer'); envs.Discounted(envs.make('mountain_car')[0]); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'april_jax'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_offers_tells_the_optional_methods_an_env_has():
    from tiny_env import Reach

    mc, cancer = envs.make("mountain_car")[0], envs.make("cancer")[0]
    for method in envs.OPTIONAL:
        assert envs.offers(mc, method) and envs.offers(cancer, method)
        assert not envs.offers(Reach(), method)
        assert envs.offers(envs.Discounted(cancer), method)

    class Duck:  # a user's env need not subclass Environment
        def score(self, outcome, params):
            return outcome

    assert envs.offers(Duck(), "score") and not envs.offers(Duck(), "physical_view")
    with pytest.raises(NotImplementedError, match="'reach' has no score"):
        Reach().score(None, None)


def _mountain_car_outcomes():
    """Every kind of mountain-car outcome: reached sooner / later, failed high / low."""
    o = envs.MountainCarOutcome
    reached = [o(jnp.bool_(True), jnp.int32(s), jnp.float32(0.5)) for s in (57, 100, 999, 1000)]
    failed = [o(jnp.bool_(False), jnp.int32(1000), jnp.float32(x)) for x in (0.49, 0.0, -1.2)]
    return reached + failed


@pytest.mark.parametrize("name", ["mountain_car", "cancer", "cancer-survival"])
def test_score_ranks_outcomes_as_the_expert_does(name):
    """``prefers(a, b)`` implies ``score(a) > score(b)`` on every pair."""
    if name == "mountain_car":
        env, params = envs.make(name)
        outcomes = _mountain_car_outcomes()
    else:
        env, params = envs.make("cancer", preference="survival" if "survival" in name else "final_sum")
        c = envs.CancerOutcome
        outcomes = [c(jnp.bool_(alive), jnp.int32(lived), jnp.float32(fs))
                    for alive, lived, fs in [(True, 12, 0.0), (True, 12, 2.5), (True, 12, 9.0),
                                             (False, 11, 0.01), (False, 3, 0.5), (False, 0, 4.0)]]
    pairs = 0
    for a in outcomes:
        for b in outcomes:
            if bool(env.prefers(a, b)):
                pairs += 1
                assert float(env.score(a, params)) > float(env.score(b, params)), (a, b)
    assert pairs >= len(outcomes)
    if "survival" not in name:  # Discounted follows preference="final_sum" only
        wrapped = envs.Discounted(env).score(envs.DiscountedOutcome(outcomes[0], 0.0), params)
        assert float(wrapped) == float(env.score(outcomes[0], params))


def test_success_threshold_is_success_on_the_metric():
    ops = {"<": np.less, "<=": np.less_equal}
    env = envs.make("mountain_car")[0]
    for o in _mountain_car_outcomes()[:3] + _mountain_car_outcomes()[4:]:  # not: at the last step
        op, value = env.success_threshold()
        assert bool(ops[op](float(env.metric(o)), value)) == bool(env.success(o))
    env = envs.make("cancer")[0]
    for fs in (0.0, 0.0999, 0.1, 3.0):
        o = envs.CancerOutcome(jnp.bool_(True), jnp.int32(12), jnp.float32(fs))
        op, value = env.success_threshold()
        assert bool(ops[op](float(env.metric(o)), value)) == bool(env.success(o))


def test_sensorimotor_labels_name_existing_coordinates():
    from tiny_env import Reach

    assert Reach().sensorimotor_labels() == (("sensorimotor[0]", 0), ("sensorimotor[1]", 1))
    for env in (envs.make("mountain_car")[0], envs.make("cancer")[0],
                envs.Discounted(envs.make("cancer")[0])):
        labels = env.sensorimotor_labels()
        assert sorted(i for _, i in labels) == list(range(env.sensorimotor_dim))
    assert envs.make("mountain_car")[0].sensorimotor_labels()[0] == ("position", 0)


def test_params_type_supplies_defaults_horizon_and_checks():
    for name, cls, horizon in (("mountain_car", envs.MountainCarParams, 1000),
                               ("cancer", envs.CancerParams, 12)):
        env, params = envs.make(name)
        assert type(params) is cls and params == cls() and env.horizon(params) == horizon
        with pytest.raises(TypeError, match=f"{name}: params must be {cls.__name__}, got dict"):
            env.check_params({})
    env, params = envs.make("cancer")
    object.__setattr__(params, "noise_std", -1.0)  # past the constructor's check
    with pytest.raises(ValueError, match="noise_std must be finite and >= 0"):
        env.check_params(params)


def test_physical_views_are_in_physical_units():
    """The views read the states they are given: mountain car's positions and
    cancer's M, W and death, frame by frame."""
    mc, params = envs.make("mountain_car")
    states = envs.MountainCarState(position=np.array([-0.5, -0.49, -0.47], np.float32),
                                   velocity=np.array([0.0, 0.01, 0.02], np.float32),
                                   time=np.arange(3), max_position=np.zeros(3, np.float32))
    v = mc.physical_view(states, np.array([[1.0], [-1.0]], np.float32), params)
    assert v.kind == "hill" and [s.name for s in v.series] == [
        "position", "velocity", "acceleration"]
    np.testing.assert_array_equal(v.series[0].values, states.position)
    np.testing.assert_array_equal(v.series[2].values, [1.0, -1.0, np.nan])
    assert v.scene["hill"]["goal"] == params.goal_position and list(v.time.values) == [0, 1, 2]
    cancer, params = envs.make("cancer")
    states = envs.CancerState(tumor=np.array([1.3, 1.0, 0.5], np.float32),
                              toxicity=np.array([0.0, 0.3, 0.6], np.float32),
                              alive=np.array([True, True, False]), month=np.arange(3),
                              months_lived=np.array([0, 1, 1]))
    v = cancer.physical_view(states, np.array([[0.9], [0.2]], np.float32), params)
    assert v.kind == "patient" and v.scene == {"death": 2} and v.time.name == "month"
    np.testing.assert_array_equal(v.series[1].values, states.toxicity)
    np.testing.assert_allclose(v.series[2].values, [0.9, 0.2, np.nan])

"""Rollout throughput: april-jax against gymnax and NumPy on the same work.

Work: mountain car, P policies x T steps (default 1000 x 1000) with the paper's
37-parameter tanh network, recording what APRIL needs per step (the
sensorimotor vector and the valid mask). All contenders run in this process on
the same policies; compile time is measured apart from run time (AOT
``lower().compile()``), run time is the best of ``--repeats`` calls after a
warm-up, ``block_until_ready`` included.

Contenders:
  april-jax          ``april_jax.core.rollout.rollout`` (one flat batch, scan over time)
  gymnax idiom       vmap over policies of a scan over ``env.step`` of gymnax's
                     MountainCar-v0, as gymnax's README shows (auto-reset inside)
  gymnax step_env    the same harness over gymnax's raw ``step_env`` (no
                     auto-reset; steps after the goal masked by the harness)
  NumPy, vectorised  a per-step Python loop over time, NumPy arrays over policies
  NumPy, scalar      a per-step Python loop over one trajectory at a time
                     (timed on ``--numpy-policies`` policies, throughput per step)

Before any speed is reported, every contender's step counts (exactly) and final
positions (to 1e-4) must equal april-jax's for the same policies; the script
prints the check and stops if one differs. (The README idiom auto-resets: its
trajectory is the first episode, its final position ``info["final_observation"]``.)

Then the same april-jax rollout sharded over two host devices (a child process
with ``XLA_FLAGS=--xla_force_host_platform_device_count=2``), and the cancer
figure (397-parameter net, 11 trajectories per policy, 12 months).

    python benchmarks/speed/throughput_rollout.py            # full table
    python benchmarks/speed/throughput_rollout.py --policies 200 --steps 200   # quick
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np


def _timeit(fn, args, repeats, keep=False):
    """(compile s, best run s), and with ``keep`` the warm-up call's outputs."""
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))  # warm-up
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t0)
    return (compile_s, best, out) if keep else (compile_s, best)


def _shard(thetas, devices):
    """Split the policy axis over ``devices`` host devices (no-op for 1)."""
    import jax

    if devices <= 1:
        return thetas
    mesh = jax.make_mesh((devices,), ("batch",), axis_types=(jax.sharding.AxisType.Auto,))
    return jax.device_put(
        thetas, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch")))


def _ours(P, T, repeats, devices=1):
    import dataclasses

    import jax

    import envs
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout_jit

    env, params = envs.make("mountain_car")
    params = dataclasses.replace(params, max_steps=T)
    pol = MLPPolicy.for_env(env)
    thetas = pol.init(jax.random.key(0), (P,))
    thetas = _shard(thetas, devices)

    def run(th):
        traj = rollout_jit(env, pol, th, jax.random.key(1), params)
        return traj.sensorimotor, traj.valid, traj.outcome, traj.length[:, 0], traj.final_state.position[:, 0]

    c, r, out = _timeit(run, (thetas,), repeats, keep=True)
    return (c, r), thetas, (np.asarray(out[3]), np.asarray(out[4]))


def _cancer(P, K, repeats, devices=1):
    import jax

    import envs
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout_jit

    env, params = envs.make("cancer")
    pol = MLPPolicy.for_env(env)
    thetas = pol.init(jax.random.key(0), (P,))
    thetas = _shard(thetas, devices)

    def run(th):
        traj = rollout_jit(env, pol, th, jax.random.key(1), params, K)
        return traj.sensorimotor, traj.valid, traj.outcome

    return _timeit(run, (thetas,), repeats)


def _gymnax(thetas, T, repeats, raw):
    import gymnax
    import jax
    import jax.numpy as jnp

    import envs
    from april_jax.core.policy import MLPPolicy

    genv, gparams = gymnax.make("MountainCar-v0")
    gparams = gparams.replace(max_steps_in_episode=T)
    ours = envs.MountainCar()
    oparams = ours.default_params()
    pol = MLPPolicy.for_env(ours)

    def policy_action(theta, obs):
        o = pol.apply(theta, ours.policy_input(obs, oparams))
        return (ours.action_from_output(o)[0] + 1).astype(jnp.int32)  # {0, 1, 2}

    def one_policy(theta, key):
        k_reset, k_steps = jax.random.split(key)
        obs, state = genv.reset(k_reset, gparams)
        # gymnax starts uniformly in [-0.6, -0.4]; use the paper's start.
        state = state.replace(position=jnp.float32(-0.5))
        obs = genv.get_obs(state)

        def body(carry, k):
            obs, state, done = carry
            a = policy_action(theta, obs)
            sm = jnp.concatenate([ours.policy_input(obs, oparams), (a - 1.0)[None]])
            if raw:
                nobs, nstate, _, ndone, _ = genv.step_env(k, state, a, gparams)
                nobs = jnp.where(done, obs, nobs)
                nstate = jax.tree.map(lambda o, n: jnp.where(done, o, n), state, nstate)
                ndone = done | ndone
                return (nobs, nstate, ndone), (sm, ~done)
            # gymnax >= 1.0 returns (obs, state, reward, terminated, truncated, info); the
            # finished episode's last observation is info["final_observation"] (for the check)
            nobs, nstate, _, term, trunc, info = genv.step(k, state, a, gparams)
            ndone = term | trunc
            return (nobs, nstate, ndone), (sm, ndone, info["final_observation"][0])

        (_, last, _), out = jax.lax.scan(body, (obs, state, jnp.bool_(False)), jax.random.split(k_steps, T))
        return out if not raw else (*out, last.position)

    keys = jax.random.split(jax.random.key(2), thetas.shape[0])
    c, r, out = _timeit(jax.vmap(one_policy), (thetas, keys), repeats, keep=True)
    if raw:  # (sm, valid, final position)
        valid = np.asarray(out[1])
        return (c, r), (valid.sum(1), np.asarray(out[2]))
    # The idiom auto-resets: its trajectory is the first episode, up to the first done.
    done = np.asarray(out[1])
    first = np.where(done.any(1), done.argmax(1), T - 1)
    return (c, r), (first + 1, np.asarray(out[2])[np.arange(len(first)), first])


def _mlp_numpy(thetas, H=9):
    th = np.asarray(thetas, np.float32)
    w1 = th[:, : 2 * H].reshape(-1, 2, H)
    b1 = th[:, 2 * H: 3 * H]
    w2 = th[:, 3 * H: 4 * H]
    b2 = th[:, 4 * H]
    return w1, b1, w2, b2


def _numpy_vectorised(thetas, T, repeats):
    w1, b1, w2, b2 = _mlp_numpy(thetas)
    P = w1.shape[0]

    def run():
        x = np.full(P, -0.5, np.float32)
        v = np.zeros(P, np.float32)
        done = np.zeros(P, bool)
        sm = np.empty((T, P, 3), np.float32)
        valid = np.empty((T, P), bool)
        for t in range(T):
            xi = 2 * (x + 1.2) / 1.7 - 1
            vi = v / 0.07
            h = np.tanh(b1 + xi[:, None] * w1[:, 0] + vi[:, None] * w1[:, 1])
            o = np.tanh((h * w2).sum(-1) + b2)
            a = np.where(o < -1 / 3, -1.0, np.where(o > 1 / 3, 1.0, 0.0)).astype(np.float32)
            sm[t, :, 0], sm[t, :, 1], sm[t, :, 2] = xi, vi, a
            valid[t] = ~done
            nv = np.clip(v + 0.001 * a - 0.0025 * np.cos(3 * x), -0.07, 0.07)
            nx = x + nv
            wall = nx <= -1.2
            nx[wall], nv[wall] = -1.2, 0.0
            x = np.where(done, x, nx)
            v = np.where(done, v, nv)
            done = done | (x >= 0.5)
        return sm, valid, x

    _, valid, x = run()
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return best, (valid.sum(0), x)


def _numpy_scalar(thetas, T):
    """Steps/s of a scalar loop, and each policy's (steps, final position) for the check."""
    w1, b1, w2, b2 = _mlp_numpy(thetas)
    steps = 0
    per_steps, per_x = [], []
    t0 = time.perf_counter()
    for p in range(w1.shape[0]):
        start = steps
        x, v = -0.5, 0.0
        sm = []
        for _ in range(T):
            xi, vi = 2 * (x + 1.2) / 1.7 - 1, v / 0.07
            h = np.tanh(b1[p] + xi * w1[p, 0] + vi * w1[p, 1])
            o = math.tanh(float(h @ w2[p]) + float(b2[p]))
            a = -1.0 if o < -1 / 3 else (1.0 if o > 1 / 3 else 0.0)
            sm.append((xi, vi, a))
            v = min(max(v + 0.001 * a - 0.0025 * math.cos(3 * x), -0.07), 0.07)
            x = x + v
            if x <= -1.2:
                x, v = -1.2, 0.0
            steps += 1
            if x >= 0.5:
                break
        per_steps.append(steps - start)
        per_x.append(x)
    return steps / (time.perf_counter() - t0), (np.asarray(per_steps), np.asarray(per_x))


#: final positions must agree to this: every contender runs float32 dynamics, but NumPy's
#: cos and XLA's differ in the last bit, and that drifts over 1000 steps (1.9e-5 seen)
POSITION_ATOL = 1e-4


def check_same(results, P, T):
    """Every contender's step counts and final positions equal april-jax's, policy by policy.

    Fails loudly (SystemExit) before any speed is reported if one differs.
    """
    ref_steps, ref_x = results["april-jax"]
    reached = int(np.sum(ref_steps < T))
    print(f"check: april-jax: {P} policies, {reached} reach the goal within {T} steps "
          f"(steps {int(ref_steps.min())}-{int(ref_steps.max())}, mean {ref_steps.mean():.0f})")
    bad = []
    for name, (steps, x) in results.items():
        if name == "april-jax":
            continue
        n = len(steps)
        same_steps = steps == ref_steps[:n]
        dx = np.abs(np.asarray(x, np.float64) - ref_x[:n])
        print(f"check: {name} on {n} policies: step counts equal for {int(same_steps.sum())}, final positions "
              f"within {POSITION_ATOL:g} for {int(np.sum(dx <= POSITION_ATOL))} (max difference {dx.max():.1e})")
        if not same_steps.all() or not np.all(dx <= POSITION_ATOL):
            bad.append(name)
    if bad:
        raise SystemExit(f"throughput_rollout: {', '.join(bad)} did not compute what april-jax computed "
                         f"(see the check lines): no speed is reported")


def _child(args):
    """Run in a process with 2 host devices; print a JSON line."""
    import jax

    n = len(jax.devices())
    (c1, r1), _, _ = _ours(args.policies, args.steps, args.repeats, devices=n)
    c2, r2 = _cancer(args.policies, 11, args.repeats, devices=n)
    print(json.dumps(dict(devices=n, mc=[c1, r1], cancer=[c2, r2])))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policies", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--numpy-policies", type=int, default=10,
                    help="policies the scalar NumPy loop is timed on (its steps/s is per step)")
    ap.add_argument("--no-sharded", action="store_true", help="skip the two-device child run")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    for name in ("policies", "steps", "repeats", "numpy_policies"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.child:
        return _child(args)

    import jax

    P, T = args.policies, args.steps
    work = P * T
    print(f"jax {jax.__version__}, devices {jax.devices()}, {os.cpu_count()} CPUs")
    print(f"mountain car: {P} policies x {T} steps = {work:,} steps (37-parameter net)")
    rows, results = [], {}
    (c, r), thetas, results["april-jax"] = _ours(P, T, args.repeats)
    rows.append(("april-jax rollout", c, work / r))
    for raw, label in ((False, "gymnax MountainCar-v0, README idiom (env.step)"),
                       (True, "gymnax step_env, no auto-reset, same harness")):
        (c, r), results[label] = _gymnax(thetas, T, args.repeats, raw)
        rows.append((label, c, work / r))
    r, results["NumPy vectorised"] = _numpy_vectorised(thetas, T, max(1, args.repeats // 2))
    rows.append(("NumPy per-step loop, vectorised over policies", 0.0, work / r))
    sps, results["NumPy scalar"] = _numpy_scalar(thetas[: args.numpy_policies], T)
    rows.append((f"NumPy per-step loop, one trajectory at a time ({args.numpy_policies} policies)", 0.0, sps))
    check_same(results, P, T)

    cc, cr = _cancer(P, 11, args.repeats)
    cancer_work = P * 11 * 12

    child = None
    if not args.no_sharded:
        env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
        cmd = [sys.executable, __file__, "--child", "--policies", str(P), "--steps", str(T),
               "--repeats", str(args.repeats)]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
        child = json.loads(out.stdout.strip().splitlines()[-1])

    ours = rows[0][2]
    print()
    print("| mountain car rollout | compile (s) | steps/s | april-jax speed-up |")
    print("|---|---:|---:|---:|")
    for label, c, sps in rows:
        comp = f"{c:.2f}" if c else "—"
        print(f"| {label} | {comp} | {sps / 1e6:.3g} M | {ours / sps:.3g}× |")
    if child:
        mc = work / child["mc"][1]
        print(f"| april-jax rollout, batch sharded over {child['devices']} host devices "
              f"| {child['mc'][0]:.2f} | {mc / 1e6:.3g} M | {ours / mc:.3g}× "
              f"(= {mc / ours:.2f}× faster than 1 device) |")
    print()
    print(f"| cancer rollout ({P} policies x 11 trajectories x 12 months, 397-parameter net) "
          "| compile (s) | steps/s | trajectories/s |")
    print("|---|---:|---:|---:|")
    print(f"| april-jax, 1 device | {cc:.2f} | {cancer_work / cr / 1e6:.3g} M | {P * 11 / cr / 1e3:.3g} k |")
    if child:
        r2 = child["cancer"][1]
        print(f"| april-jax, {child['devices']} host devices | {child['cancer'][0]:.2f} | "
              f"{cancer_work / r2 / 1e6:.3g} M | {P * 11 / r2 / 1e3:.3g} k |")


if __name__ == "__main__":
    main()

"""The fixed scales of gymnax's infinite observation bounds (envs/gymnax_scales.json),
and of brax's observations (envs/brax_scales.json).

    python benchmarks/studies/gymnax_scales.py [CartPole-v1 ...] [--policies 1000] [--seed 0]
        [--quantile 0.99] [--out envs/gymnax_scales.json]
    python benchmarks/studies/gymnax_scales.py --brax inverted_pendulum [--backend spring]
        [--episode-length 100] [--out envs/brax_scales.json]

Where an observation bound is infinite, ``envs.from_gymnax`` divides that
coordinate by a fixed scale instead of the bounds. This script chooses it once:
it rolls out ``--policies`` random policies θ ~ N(0, I) of the env's default
network (the policies APRIL starts from; the infinite coordinates provisionally
divided by 1) for one episode each, and takes the ``--quantile`` of |obs| over
every valid step of every policy, rounded up to two significant digits. With no
ids it does gymnax's classic-control ids that have an infinite bound. The file is written
atomically; the entries of other ids are kept.

``--brax NAME ...`` does the same for brax envs, whose every observation
coordinate is unbounded (every coordinate gets a scale).
"""

import argparse
import math
import os

import jax
import numpy as np

import envs
from envs import gymnax_adapter as ga

CLASSIC = ("CartPole-v1", "Acrobot-v1", "Pendulum-v1", "MountainCar-v0",
           "MountainCarContinuous-v0")
"""The ids done by default (gymnax's classic control; other ids by name)."""


def _round_up(x: float) -> float:
    if x <= 0:
        return 1.0
    e = math.floor(math.log10(x)) - 1
    return float(f"{math.ceil(x / 10.0 ** e) * 10.0 ** e:.6g}")


def infinite_coordinates(env_id: str) -> list[int]:
    """Observation coordinates of ``env_id`` whose bounds are infinite ([] if none,
    or if the observation space is not a Box)."""
    genv, params = ga.gymnax_module().make(env_id)
    space = genv.observation_space(params)
    if type(space).__name__ != "Box":
        return []
    low, high = ga.space_bounds(space, env_id)
    bad = ~np.isfinite(low) | ~np.isfinite(high) | (np.abs(low) >= ga.INFINITE) | (
        np.abs(high) >= ga.INFINITE)
    return np.flatnonzero(bad).tolist()


def scales(env_id: str, policies: int, seed: int, quantile: float) -> dict:
    from april_jax.core.policy import MLPPolicy

    coords = infinite_coordinates(env_id)
    genv, gparams = ga.gymnax_module().make(env_id)
    dim = int(np.prod(genv.observation_space(gparams).shape))
    provisional = [1.0 if i in coords else None for i in range(dim)]
    env, params = envs.from_gymnax(env_id, obs_scale=provisional)
    policy = MLPPolicy.for_env(env)
    k_theta, k_roll = jax.random.split(jax.random.key(seed))
    thetas = policy.init(k_theta, (policies,))
    # The observations the policies saw: the sensorimotor vector's first
    # obs_dim coordinates are the scaled inputs, and the scale of an infinite
    # coordinate is 1 here, so |input| is |obs| (clipped at 1): roll out with
    # the raw observation recorded instead.
    obs = _observations(env, policy, thetas, k_roll, params)
    out = []
    for i in range(dim):
        if i in coords:
            out.append(_round_up(float(np.quantile(np.abs(obs[:, i]), quantile))))
        else:
            out.append(None)
    return {"scale": out, "coordinates": coords, "policies": policies, "seed": seed,
            "quantile": quantile, "steps": int(obs.shape[0]),
            "max_abs": [float(np.max(np.abs(obs[:, i]))) if i in coords else None
                        for i in range(dim)],
            "script": "benchmarks/studies/gymnax_scales.py"}


def brax_scales(name: str, backend: str, episode_length: int, policies: int, seed: int,
                quantile: float) -> dict:
    from april_jax.core.policy import MLPPolicy
    from envs import brax_adapter as ba

    benv = ba.make_brax_env(name, backend, ())
    dim = int(benv.observation_size)
    env, params = envs.from_brax(name, backend=backend, episode_length=episode_length,
                                 obs_scale=[1.0] * dim)
    policy = MLPPolicy.for_env(env)
    k_theta, k_roll = jax.random.split(jax.random.key(seed))
    obs = _observations(env, policy, policy.init(k_theta, (policies,)), k_roll, params)
    return {"scale": [_round_up(float(np.quantile(np.abs(obs[:, i]), quantile)))
                      for i in range(dim)],
            "policies": policies, "seed": seed, "quantile": quantile,
            "steps": int(obs.shape[0]), "backend": backend, "episode_length": episode_length,
            "max_abs": [float(np.max(np.abs(obs[:, i]))) for i in range(dim)],
            "script": "benchmarks/studies/gymnax_scales.py --brax"}


def _observations(env, policy, thetas, key, params) -> np.ndarray:
    """(steps, obs_dim) every observation a policy acted on, over all policies."""
    import jax.numpy as jnp

    weights = policy.batch_major(thetas)
    keys = jax.random.split(key, thetas.shape[0])

    @jax.jit
    def run(keys):
        first = jax.vmap(lambda k: env.reset(k, params))(keys)

        def body(state, t):
            obs = jax.vmap(lambda s: env.observation(s, params))(state)
            live = ~jax.vmap(lambda s: env.is_done(s, params))(state)
            inputs = env.policy_input(obs, params)
            act = env.action_from_output(policy.apply_batch(
                weights, tuple(inputs[:, i] for i in range(env.obs_dim))))
            nxt = jax.vmap(lambda k, s, a: env.step(jax.random.fold_in(k, t), s, a, params))(
                keys, state, act)
            return nxt.state, (obs, live)

        _, (obs, live) = jax.lax.scan(body, first.state, jnp.arange(env.horizon(params)))
        return obs, live

    obs, live = run(keys)
    obs, live = np.asarray(obs), np.asarray(live)
    return obs[live]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ids", nargs="*", help="gymnax ids (default: classic control)")
    ap.add_argument("--policies", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quantile", type=float, default=0.99)
    ap.add_argument("--out", default=None, help="default envs/gymnax_scales.json, or "
                                                 "envs/brax_scales.json with --brax")
    ap.add_argument("--brax", nargs="+", default=None, metavar="NAME",
                    help="brax env names instead of gymnax ids")
    ap.add_argument("--backend", default="spring")
    ap.add_argument("--episode-length", type=int, default=100)
    args = ap.parse_args(argv)
    if args.policies < 1:
        ap.error(f"--policies must be an integer >= 1, got {args.policies}")
    if not 0 < args.quantile <= 1:
        ap.error(f"--quantile must be in (0, 1], got {args.quantile}")
    import json

    from april_jax.studies.report import write_text_atomic

    if args.brax:
        from envs import brax_adapter as ba

        out = args.out or ba.SCALES_PATH
        table = {}
        if os.path.exists(out):
            with open(out, encoding="utf-8") as f:
                table = json.load(f)
        for name in args.brax:
            entry = brax_scales(name, args.backend, args.episode_length, args.policies,
                                args.seed, args.quantile)
            table[name] = entry
            print(f"brax {name}: scale {entry['scale']} (|obs| quantile {args.quantile} over "
                  f"{entry['steps']} steps of {args.policies} random policies; max "
                  f"{[round(x, 3) for x in entry['max_abs']]})")
        write_text_atomic(out, json.dumps(table, indent=1, sort_keys=True) + "\n")
        print(f"wrote {out}")
        return
    args.out = args.out or ga.SCALES_PATH
    names = ga.gymnax_names()
    bad = [i for i in args.ids if i not in names]
    if bad:
        ap.error(f"unknown gymnax ids {bad}; valid: {', '.join(names)}")
    ids = args.ids or list(CLASSIC)

    table = {}
    if os.path.exists(args.out):
        with open(args.out, encoding="utf-8") as f:
            table = json.load(f)
    for env_id in ids:
        if not infinite_coordinates(env_id):
            print(f"{env_id}: no infinite observation bound, nothing to do")
            continue
        entry = scales(env_id, args.policies, args.seed, args.quantile)
        table[env_id] = entry
        print(f"{env_id}: scale {entry['scale']} (|obs| quantile {args.quantile} over "
              f"{entry['steps']} steps of {args.policies} random policies; max {entry['max_abs']})")
    write_text_atomic(args.out, json.dumps(table, indent=1, sort_keys=True) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

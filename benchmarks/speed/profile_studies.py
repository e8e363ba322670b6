"""Where the time of ``april reproduce --all`` goes: compiling, running, and inside an iteration.

    python benchmarks/speed/profile_studies.py [--runs 101] [--queries 20] [--repeats 3]
        [--results results] [--settings cancer cancer:0.1 mountain_car swarm]

1. **Compile time and run time apart, per study.** For every program a study
   of ``april reproduce --all`` compiles (one step of APRIL, IRL and CMA-ES
   per env and setting, at the study's shapes), the time of
   ``jax.jit(step).lower(...).compile()`` with the persistent cache off;
   beside it the study's wall time from its ``stamp.json`` in ``--results``
   (written by ``april reproduce --all``), and the run time as the
   difference. Fig. 1's parts come from its ``timing.json``.
2. **Inside an APRIL iteration.** After ``--queries`` queries on ``--runs``
   runs (a mid-study archive), the time of one whole step and of its parts,
   each jitted alone at the step's shapes and timed ``--repeats`` times
   after its compile: the self-training's rollouts (every generation's
   candidates × K trajectories), their clustering (the behaviour vectors),
   the criterion (AEUS: the RankSVM pair problems), the archive update (the
   RankSVM solve of the demonstration's constraint), and the evaluation of
   the best policy. The parts are timed apart, so their sum need not be the
   step's time (fusion, the ES's bookkeeping); the script prints both.
3. **Fig. 1, per method:** each (method, dimension)'s share of the study,
   from ``results/fig1/timing.json``.

Prints markdown tables (docs/benchmarks.md quotes them).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import envs
from april_jax.core.behaviour import behaviour_batch_unchecked
from april_jax.core.evaluate import evaluate
from april_jax.core.rollout import rollout_jit
from april_jax.driver import drive
from april_jax.methods import selftraining
from april_jax.ranking import archive as archive_lib
from april_jax.studies import paper, stamp

SETTINGS = {"cancer": ("cancer", {}, 0.0), "cancer:0.1": ("cancer", {}, 0.1),
            "mountain_car": ("mountain_car", {}, None),
            "swarm": ("swarm", {"target": "aggregation"}, None)}


def _make(setting):
    name, options, noise = SETTINGS[setting]
    env, params = envs.make(name, **options)
    if noise is not None:
        params = dataclasses.replace(params, noise_std=noise)
    return env, params


def _timed(fn, *args, repeats=3):
    """(compile seconds, median run seconds) of ``jax.jit(fn)`` on ``args``."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return compile_s, float(np.median(times))


def compile_times(settings, runs, iterations):
    """Part 1: (setting, method) -> compile seconds of one step at the study's shapes."""
    out = {}
    for setting in settings:
        env, params = _make(setting)
        for m in ("april", "irl-goal", "cmaes"):
            kw = {"capacity": paper.SWARM_CAPACITY} if setting == "swarm" and m != "cmaes" else {}
            method = paper.make_method(m, env, iterations, **kw)
            state = method.init(jax.random.key(0), params, runs)
            t0 = time.perf_counter()
            jax.jit(method.step).lower(state, params).compile()
            out[(setting, m)] = time.perf_counter() - t0
            print(f"  compile {setting} {m}: {out[(setting, m)]:.1f} s", flush=True)
    return out


def iteration_parts(setting, runs, queries, repeats):
    """Part 2: the parts of one APRIL step after ``queries`` queries."""
    env, params = _make(setting)
    kw = {"capacity": paper.SWARM_CAPACITY} if setting == "swarm" else {}
    method = paper.make_method("april", env, 40, **kw)
    res = drive(method, jax.random.key(0), params, runs, queries, progress=False, devices=1)
    state = res.state
    cfg, es = method.config, method.config.es
    k = method.num_trajectories
    m = es.chains * es.popsize
    gens = (es.evaluations - es.chains) // m
    arch = state.archive
    best = jax.vmap(lambda a: a.best_theta)(arch)
    thetas = best[:, None, :] + 0.3 * jax.random.normal(jax.random.key(1), (runs, m, best.shape[-1]))
    keys = jax.random.split(jax.random.key(2), runs)
    parts = {}

    def step(s):
        return method.step(s, params)

    parts["whole step"] = _timed(step, state, repeats=repeats)

    def rollouts(th, ks):
        return jax.vmap(lambda t, kk: rollout_jit(env, method.policy, t, kk, params, k,
                                                  cfg.common_random_numbers, None))(th, ks)

    parts["rollouts"] = _timed(rollouts, thetas, keys, repeats=repeats)
    traj = rollouts(thetas, keys)
    cap = method.private_capacity(params)

    def clustering(clusters, sm, valid):
        return jax.vmap(lambda c, s, v: behaviour_batch_unchecked(
            c.centres, c.count, s, v, jnp.float32(cfg.eps), private_capacity=cap, method="fast"))(
            clusters, sm, valid)

    parts["clustering"] = _timed(clustering, arch.clusters, traj.sensorimotor, traj.valid,
                                 repeats=repeats)
    beh = clustering(arch.clusters, traj.sensorimotor, traj.valid)
    u = beh.u
    if cfg.terminal_cluster:
        u = archive_lib.with_terminal(u, beh.n_valid, env.horizon(params), cfg.cluster_capacity)
    crit = selftraining.CRITERIA[cfg.criterion]

    def criterion(ranking, uu):
        return crit.value(cfg, ranking, uu, None, None)

    parts["criterion (AEUS)"] = _timed(criterion, arch.ranking, u, repeats=repeats)
    proposal = jax.jit(lambda s: method.propose(s, params))(state)

    def update(s, p):
        return method.update(s, p, jnp.ones((runs,), jnp.int32), params)

    parts["archive update (RankSVM) + evaluation"] = _timed(update, state, proposal, repeats=repeats)

    def evaluation(th, ek):
        return jax.vmap(lambda t, kk: evaluate(env, method.policy, t[None], kk, params,
                                               method.eval_rollouts))(th, ek)

    parts["evaluation"] = _timed(evaluation, best, state.eval_key, repeats=repeats)
    counts = {"whole step": 1, "rollouts": gens, "clustering": gens, "criterion (AEUS)": gens,
              "archive update (RankSVM) + evaluation": 1, "evaluation": 1}
    return parts, counts, dict(generations=gens, candidates=m, trajectories=k)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=101)
    ap.add_argument("--queries", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--results", default="results")
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    ap.add_argument("--skip-compile", action="store_true", help="part 2 and 3 only")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)
    print(f"profile_studies: {args.runs} runs, {jax.device_count()} device(s), "
          f"{os.cpu_count()} CPUs")

    print("\n## 1. Studies: wall time (stamp.json) and compile time of their step programs\n")
    print("| study | wall (s) | runs | devices | commit |")
    print("|---|---:|---:|---:|---|")
    for study in ("fig2", "fig3", "robustness", "swarm", "fig1"):
        st = stamp.read(os.path.join(args.results, study))
        if st is None:
            print(f"| {study} | – (no stamp.json) | | | |")
            continue
        print(f"| {study} | {st['seconds']:.0f} | {st['settings'].get('runs')} | {st['devices']} | "
              f"{(st.get('commit') or '?')[:10]} |")
    if not args.skip_compile:
        ct = compile_times(args.settings, args.runs, 40)
        print("\n| setting | APRIL step | IRL (strong) step | CMA-ES step |")
        print("|---|---:|---:|---:|")
        for s in args.settings:
            print(f"| {s} | {ct[(s, 'april')]:.1f} s | {ct[(s, 'irl-goal')]:.1f} s | "
                  f"{ct[(s, 'cmaes')]:.1f} s |")

    print(f"\n## 2. Inside an APRIL iteration ({args.runs} runs, after {args.queries} queries, "
          f"1 device)\n")
    for s in args.settings:
        parts, counts, shape = iteration_parts(s, args.runs, args.queries, args.repeats)
        whole = parts["whole step"][1]
        print(f"\n{s}: {shape['generations']} generations x {shape['candidates']} candidates x "
              f"{shape['trajectories']} trajectories per iteration; one step {whole:.3f} s "
              f"(compile {parts['whole step'][0]:.1f} s)\n")
        print("| part | calls per step | seconds per call | per step | share of the step |")
        print("|---|---:|---:|---:|---:|")
        for name, (_, sec) in parts.items():
            if name == "whole step":
                continue
            per = sec * counts[name]
            print(f"| {name} | {counts[name]} | {sec:.4f} | {per:.3f} | {per / whole:.0%} |")

    timing = os.path.join(args.results, "fig1", "timing.json")
    print("\n## 3. Fig. 1, per method\n")
    if not os.path.isfile(timing):
        print(f"(no {timing})")
        return
    with open(timing, encoding="utf-8") as f:
        t = json.load(f)
    per = {}
    for m, _, sec in t["parts"]:
        per[m] = per.get(m, 0.0) + sec
    total = sum(per.values())
    print("| method | seconds (all dimensions) | share |")
    print("|---|---:|---:|")
    for m, sec in sorted(per.items(), key=lambda x: -x[1]):
        print(f"| {m} | {sec:.0f} | {sec / total:.0%} |")
    print(f"\nwall {t['wall_s']:.0f} s on {t['devices']} device(s)")


if __name__ == "__main__":
    main()

"""Speed of the APRIL loop, and what its AEUS settings buy.

    python benchmarks/speed/throughput_loop.py [--env cancer] [--runs 11] [--queries 30]

1. Runs APRIL (the defaults, docs/design.md) for ``--queries`` iterations on ``--runs`` runs
   and prints the wall time of the first step (compile included) and of the
   later steps (mean, and of the last five: they grow with the archive).
2. On the final archives, times one self-training generation's criterion
   (2 chains x 10 candidates x K trajectories per run, the same candidates
   and keys for every setting) under the loop's default AEUS settings (each
   run's problems in turn, each distinct vector once, work queue, solver
   patience 500) and with one of them undone at a time, and prints each
   one's time relative to the default, the largest relative difference of
   the AEUS values and how often the best candidate agrees; then with the
   pair problems warm-started by the active-set path; last, the same
   generation with the plain utility J_t, i.e. without any RankSVM solve.
"""

import argparse
import time

import jax
import numpy as np

import envs
from april_jax.core.policy import MLPPolicy
from april_jax.driver import drive
from april_jax.methods.loop import APRILConfig, APRILMethod
from april_jax.ranking import ranksvm


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="cancer", choices=["cancer", "mountain_car"])
    ap.add_argument("--runs", type=int, default=11)
    ap.add_argument("--queries", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    env, params = envs.make(args.env)
    policy = MLPPolicy.for_env(env)
    method = APRILMethod(env, policy, args.queries)
    print(f"throughput_loop: {args.env}, {args.runs} runs x {args.queries} queries, "
          f"budget {method.config.es.evaluations} AEUS evaluations/iteration, "
          f"K = {method.num_trajectories}, {jax.local_device_count()} device(s)")
    res = drive(method, jax.random.key(args.seed), params, args.runs, args.queries,
                progress=False, devices=1)
    s = np.asarray(res.seconds)
    print(f"  step 1 (compile + run) {s[0]:.1f} s; later steps mean {s[1:].mean():.2f} s, "
          f"last five {s[-5:].mean():.2f} s; total {s.sum():.1f} s")
    print(f"  final mean metric {res.value[:, -1].mean():.4g}; unconverged AEUS solves "
          f"(whole run) {np.asarray(res.state.unconverged).sum()}")

    arch = res.state.archive
    best = jax.vmap(lambda a: a.best_theta)(arch)
    n_cand = 2 * method.config.es.popsize
    keys = jax.random.split(jax.random.key(args.seed + 1), args.runs)
    thetas = jax.vmap(lambda th, k: th[None] + 0.3 * jax.random.normal(k, (n_cand, th.shape[0])))(
        best, keys)
    settings = [
        ("loop default (runs in turn, distinct vectors, queue, patience 500)", APRILConfig()),
        ("the active-set path warm start (aeus_warm='path')", APRILConfig(aeus_warm="path")),
        ("runs vmapped", APRILConfig(aeus_runs="vmap")),
        ("every trajectory solved (no dedup)", APRILConfig(aeus_dedup=False)),
        ("patience 4000", APRILConfig(solver=ranksvm.SolverConfig())),
        ("first version (vmapped runs, chunks of 44, patience 4000, no dedup)",
         APRILConfig(aeus_runs="vmap", aeus_method="chunked", aeus_dedup=False,
                     solver=ranksvm.SolverConfig())),
        ("no RankSVM at all (plain J_t: rollouts and clusters only)",
         APRILConfig(criterion="utility")),
    ]
    times, values = [], []
    for label, cfg in settings:
        m = APRILMethod(env, policy, args.queries, cfg)
        eval_keys = jax.random.split(jax.random.key(7), args.runs)
        fn = jax.jit(lambda a, th: m._fitness(a, params)(th, eval_keys))
        t0 = time.perf_counter()
        v, unconv = jax.block_until_ready(fn(arch, thetas))
        compile_s = time.perf_counter() - t0
        runs = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(arch, thetas))
            runs.append(time.perf_counter() - t0)
        t = min(runs)
        times.append(t)
        values.append(np.asarray(v))
        print(f"  {label}: {t * 1e3:.0f} ms per generation "
              f"({args.runs * n_cand} candidates x {m.num_trajectories} trajectories; "
              f"compile {compile_s:.1f} s), unconverged {int(np.asarray(unconv).sum())}")
        if len(values) > 1 and cfg.criterion == "aeus":
            diff = float(np.max(np.abs(values[-1] - values[0]) / np.maximum(np.abs(values[0]), 1e-12)))
            agree = float(np.mean(np.argmax(values[-1], 1) == np.argmax(values[0], 1)))
            print(f"    {t / times[0]:.1f}x the default's time; max relative AEUS difference "
                  f"{diff:.1e}; same best candidate in {agree:.0%} of runs")


if __name__ == "__main__":
    main()

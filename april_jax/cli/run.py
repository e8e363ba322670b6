"""``april demo``, ``april run`` and ``april reproduce``: the commands that compute.

``demo`` rolls out a batch of random policies and summarises them; ``run``
drives one method for R independent runs (checkpointed, resumable) and writes
``DIR/results.csv``; ``reproduce`` runs the paper's Fig. 2 and Fig. 3 studies
(:mod:`april_jax.studies.paper`). The usage is in :mod:`april_jax.cli.main`.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from april_jax.cli.args import env_name, expert_spec, int_at_least, nonneg_float, positive_int

__all__ = ["add_parsers"]


def add_parsers(sub) -> None:
    """Add ``demo``, ``run`` and ``reproduce`` to the subparsers ``sub``; each
    parser's ``handler`` default is its command (``handler(args) -> exit code``)."""
    demo_p = sub.add_parser("demo", help="roll out random policies and summarise them")
    demo_p.add_argument("--env", default="mountain_car", choices=["mountain_car", "cancer"])
    demo_p.add_argument("--policies", type=positive_int("--policies"), default=1000)
    demo_p.add_argument("--seed", type=int, default=0)
    demo_p.add_argument("--out", default="results")

    import envs
    from april_jax.methods.loop import BEST_RULES, CRITERIA, EQUAL_RULES
    from april_jax.studies import paper as studies_mod
    from april_jax.studies.paper import METHODS

    run_p = sub.add_parser("run", help="R independent runs of one method; results.csv and a table")
    run_p.add_argument("--env", required=True, type=env_name,
                       help="mountain_car, cancer, swarm, gymnax:NAME (e.g. gymnax:CartPole-v1) "
                            "or brax:NAME (e.g. brax:inverted_pendulum)")
    run_p.add_argument("--method", required=True, choices=list(METHODS))
    run_p.add_argument("--runs", type=positive_int("--runs"), default=11)
    run_p.add_argument("--iterations", type=positive_int("--iterations"), default=40,
                       help="queries (trajectories shown to the expert)")
    run_p.add_argument("--noise", type=nonneg_float("--noise"), default=None,
                       help="cancer: std of the dynamics noise (default 0)")
    run_p.add_argument("--target", default=None, choices=list(envs.SWARM_TARGETS),
                       help="swarm: the expert's collective criterion (default aggregation)")
    run_p.add_argument("--robots", type=int_at_least("--robots", 2), default=None,
                       help="swarm: number of robots (default 8)")
    run_p.add_argument("--preference", default=None, choices=list(envs.CANCER_PREFERENCES),
                       help="cancer: the emulated expert, final_sum (default, the paper's: "
                            "smaller final M + W wins) or survival (a survivor first)")
    run_p.add_argument("--seed", type=int, default=0)
    run_p.add_argument("--budget", type=positive_int("--budget"), default=200,
                       help="self-training / policy-search evaluations per iteration")
    run_p.add_argument("--expert", type=expert_spec, default=None,
                       help="APRIL: a simulated teacher instead of the emulated expert: "
                            "KEY=VALUE[,KEY=VALUE...] with KEY flip (eps), boltzmann (beta), "
                            "equal, skip or gamma, e.g. flip=0.1,equal=5 (docs/robustness.md)")
    run_p.add_argument("--best", default=None, choices=list(BEST_RULES),
                       help="APRIL: the best demonstration, last_winner (default, the paper's), "
                            "utility, expected, posterior or confident (docs/design.md section 1)")
    run_p.add_argument("--equal", default=None, choices=list(EQUAL_RULES),
                       help="APRIL: what an 'equal' answer does, skip (default) or tie")
    run_p.add_argument("--criterion", default=None, choices=list(CRITERIA),
                       help="APRIL: the self-training criterion, aeus (default, the paper's), "
                            "eubo, thompson or utility")
    run_p.add_argument("--capacity", type=positive_int("--capacity"), default=None,
                       help="APRIL and IRL: the cluster buffer K_max (default 128, docs/design.md §2; "
                            f"swarm {studies_mod.SWARM_CAPACITY}, as benchmarks/paper/swarm.py)")
    run_p.add_argument("--out", required=True)
    run_p.add_argument("--resume", action="store_true")
    run_p.add_argument("--no-progress", action="store_true")
    run_p.add_argument("--devices", type=positive_int("--devices"), default=None,
                       help="host (CPU) devices to split the runs over (default: a count given in "
                            "XLA_FLAGS, else one per CPU core)")
    studies_mod.add_distributed_arguments(run_p)

    rep_p = sub.add_parser("reproduce", help="the paper's studies: Fig. 2 and Fig. 3, or --all")
    size = rep_p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true",
                      help="11 runs of Fig. 2 (noise 0 and 0.1) and Fig. 3, into results/quick")
    size.add_argument("--all", action="store_true",
                      help="every study behind a README table: Fig. 2 (noise 0, 0.05, 0.1, 0.2), "
                           "Fig. 3, the fallible expert, the swarm's two targets, Fig. 1")
    rep_p.add_argument("--runs", type=positive_int("--runs"), default=None,
                       help="runs of every study (default 101; the swarm 21; --quick 11)")
    rep_p.add_argument("--iterations", type=positive_int("--iterations"), default=40)
    rep_p.add_argument("--seed", type=int, default=0)
    rep_p.add_argument("--preference", default="final_sum", choices=list(envs.CANCER_PREFERENCES),
                       help="Fig. 2's emulated expert (default final_sum, the paper's)")
    rep_p.add_argument("--out", default=None,
                       help="results folder (default results; --quick: results/quick)")
    rep_p.add_argument("--resume", action="store_true")
    rep_p.add_argument("--no-progress", action="store_true")
    rep_p.add_argument("--devices", type=positive_int("--devices"), default=None,
                       help="host (CPU) devices to split the runs over (default: a count given in "
                            "XLA_FLAGS, else one per CPU core)")
    rep_p.add_argument("--jobs", type=positive_int("--jobs"), default=None,
                       help="Fig. 2's and Fig. 3's (setting, method) pairs run at once, in threads "
                            "(default 1; must be 1 with several processes); the numbers do not "
                            "depend on it (docs/benchmarks.md: 2 did not shorten the quick run "
                            "on a 2-core CPU)")
    studies_mod.add_distributed_arguments(rep_p)
    demo_p.set_defaults(handler=_demo)
    run_p.set_defaults(handler=_distributed(run_p, _run))
    rep_p.set_defaults(handler=_distributed(rep_p, _reproduce))


def _distributed(parser: argparse.ArgumentParser, command):
    """``command`` on every CPU core (host devices, :func:`april_jax.use_host_devices`:
    ``--devices N``, else a count already in ``XLA_FLAGS``, else one per core),
    after joining a multi-process study if the arguments ask for one."""
    def handler(args) -> int:
        from april_jax import driver
        from april_jax.studies import paper as studies

        if args.devices is not None:  # an explicit --devices wins over XLA_FLAGS
            flags = re.sub(r"--xla_force_host_platform_device_count=\S+", "",
                           os.environ.get("XLA_FLAGS", "")).strip()
            os.environ["XLA_FLAGS"] = flags
        try:
            driver.use_host_devices(args.devices)
        except RuntimeError:  # called in a process whose JAX already runs: keep its devices
            pass
        studies.start_distributed(parser, args)
        return command(args)
    return handler


def _demo(args) -> int:
    import jax

    import envs
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout

    env, params = envs.make(args.env)
    policy = MLPPolicy.for_env(env)
    k = 11 if env.stochastic else 1
    key = jax.random.key(args.seed)
    k_theta, k_roll = jax.random.split(key)
    thetas = policy.init(k_theta, (args.policies,))

    t0 = time.perf_counter()
    traj = jax.block_until_ready(rollout(env, policy, thetas, k_roll, params, k))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    traj = jax.block_until_ready(rollout(env, policy, thetas, k_roll, params, k))
    run = time.perf_counter() - t0

    metric = np.asarray(env.metric(traj.outcome))  # (P, K)
    success = np.asarray(env.success(traj.outcome))
    per_policy = metric.mean(axis=1)
    best = int(np.argmin(per_policy))
    T = env.horizon(params)
    steps = args.policies * k * T
    print(f"april demo: {args.env}, {args.policies} random policies "
          f"({policy.num_params} parameters) x {k} trajectories x {T} steps")
    print(f"  compile + first run {first:.2f} s, run {run * 1e3:.1f} ms "
          f"= {steps / run / 1e6:.1f} M env steps/s on {jax.devices()[0].platform}")
    print(f"  metric (lower is better): mean {metric.mean():.3f}, median "
          f"{np.median(per_policy):.3f}, best policy #{best}: {per_policy[best]:.3f}")
    print(f"  success rate: {success.mean():.3f} of trajectories")
    for name, values in env.report(traj.outcome).items():  # the env's own (cancer: survival)
        values = np.asarray(values)
        print(f"  {name}: {values.mean():.3f}; best policy's {name} {values[best].mean():.3f}")
    lengths = np.asarray(traj.length)
    print(f"  valid steps per trajectory: mean {lengths.mean():.1f}, min {lengths.min()}, max {lengths.max()}")

    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("  (install the [plot] extra to get a figure)")
        return 0
    os.makedirs(args.out, exist_ok=True)
    order = np.argsort(per_policy)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    sm = np.asarray(traj.sensorimotor)
    valid = np.asarray(traj.valid)
    (x_label, x), (y_label, y) = env.sensorimotor_labels()[:2]
    for rank, p in enumerate(list(order[:5]) + list(order[-3:])):
        v = valid[p, 0]
        style = "-" if rank < 5 else ":"
        axes[0].plot(sm[p, 0, v, x], sm[p, 0, v, y], style, lw=1,
                     label=f"#{p}: {per_policy[p]:.2f}")
    axes[0].set(xlabel=f"{x_label} (scaled)", ylabel=f"{y_label} (scaled)",
                title="sensorimotor paths: 5 best (solid), 3 worst (dotted)")
    axes[0].legend(fontsize=7)
    axes[1].hist(per_policy, bins=40)
    axes[1].set(xlabel="metric of a random policy (lower is better)", ylabel="policies",
                title=f"{args.policies} random policies")
    fig.tight_layout()
    path = os.path.join(args.out, f"demo_{args.env}.png")
    from april_jax.studies.report import save_figure

    save_figure(fig, path)
    print(f"  wrote {path}")
    return 0


def _run(args) -> int:
    import dataclasses

    import envs
    from april_jax import driver
    from april_jax.studies import paper as studies
    from april_jax.studies import report

    swarm_options = {k: v for k, v in (("target", args.target), ("num_robots", args.robots))
                     if v is not None}
    if swarm_options and args.env != "swarm":
        print(f"april run: --target and --robots apply to swarm only (got --env {args.env})",
              file=sys.stderr)
        return 2
    if args.preference is not None:
        if args.env != "cancer":
            print(f"april run: --preference applies to cancer only (got --env {args.env})",
                  file=sys.stderr)
            return 2
        swarm_options["preference"] = args.preference
    env, params = envs.make(args.env, **swarm_options)
    if args.noise is not None:
        if args.env != "cancer":
            print(f"april run: --noise applies to cancer only (got --env {args.env})",
                  file=sys.stderr)
            return 2
        params = dataclasses.replace(params, noise_std=args.noise)
    setting = (f"{params.noise_std:g}" if args.env == "cancer"
               else env.target if args.env == "swarm" else args.env)
    april_options = {k: v for k, v in (("best", args.best), ("equal", args.equal),
                                       ("criterion", args.criterion)) if v is not None}
    if args.expert is not None or april_options:
        if args.method not in ("april", "april-utility"):
            given = ["--expert"] * (args.expert is not None) + [f"--{k}" for k in april_options]
            print(f"april run: {', '.join(given)} apply to APRIL only (got --method "
                  f"{args.method})", file=sys.stderr)
            return 2
        if args.expert is not None:
            from april_jax.methods import experts as teachers
            try:
                env = teachers.env_for(args.expert, env)
                april_options["expert"] = teachers.parse(args.expert, env, params)
            except ValueError as err:
                print(f"april run: {err}", file=sys.stderr)
                return 2
            setting = f"{setting} {args.expert}"
        if args.criterion is not None:
            setting = f"{setting} {args.criterion}"
    clusters = args.method in ("april", "april-utility", "irl", "irl-goal")
    if args.capacity is not None and not clusters:
        print(f"april run: --capacity applies to APRIL and IRL only (got --method "
              f"{args.method})", file=sys.stderr)
        return 2
    capacity = args.capacity
    if capacity is None and clusters and args.env == "swarm":
        capacity = studies.SWARM_CAPACITY
    if capacity is not None:
        april_options["capacity"] = capacity
    driver.use_compile_cache()
    curve, seconds = studies.run_method(
        args.method, env, params, setting, runs=args.runs, points=args.iterations,
        seed=args.seed, out=args.out, resume=args.resume,
        progress=False if args.no_progress else None, budget=args.budget, **april_options)
    print(f"april run: {curve.method} on {args.env} (setting {setting}), {args.runs} runs x "
          f"{args.iterations} queries in {seconds:.1f} s")
    extra = {"cancer": "survival", "swarm": "spread" if setting == "dispersion"
             else "nn_distance"}.get(args.env)
    print(report.summary_table([curve], studies.success_threshold(env),
                               wanted=sorted({*report.CHECKPOINTS, args.iterations}), extra=extra))
    report.print_health([curve])
    if not studies.is_writer():
        return 0
    path = os.path.join(args.out, "results.csv")
    report.write_csv(path, [curve])
    print(f"wrote {path}")
    return 0


def _reproduce(args) -> int:
    from april_jax import driver
    from april_jax.studies import paper as studies
    from april_jax.studies import stamp

    driver.use_compile_cache()
    out = args.out or (os.path.join("results", "quick") if args.quick else "results")
    runs = args.runs or (11 if args.quick else 101)
    noise = (0.0, 0.1) if args.quick else studies.NOISE_LEVELS
    progress = False if args.no_progress else None
    common = {"runs": runs, "iterations": args.iterations, "seed": args.seed}
    t_all = time.perf_counter()
    parts = ["Fig. 2 (cancer, noise " + ", ".join(f"{s:g}" for s in noise) + ")", "Fig. 3 (mountain car)"]
    if args.all:
        parts += ["the fallible expert", f"the swarm ({args.runs or 21} runs)",
                  "Fig. 1 (100 comparisons)"]
    import jax

    print(f"april reproduce: {', '.join(parts)}; {runs} runs x {args.iterations} queries on "
          f"{jax.device_count()} {jax.devices()[0].platform} device(s), into {out}/", flush=True)
    done = []

    def finish(name, settings, t0):
        if studies.is_writer():
            stamp.write(os.path.join(out, name), name, settings, time.perf_counter() - t0)
        done.append(f"{name} {time.perf_counter() - t0:.0f} s")
        print(f"april reproduce: {name} done in {time.perf_counter() - t0:.0f} s", flush=True)

    jobs = args.jobs or 1
    if jobs > 1 and jax.process_count() > 1:
        raise SystemExit(f"april reproduce: --jobs must be 1 with several processes "
                         f"(--num-processes {jax.process_count()}), got {jobs}")
    pool = ThreadPoolExecutor(jobs, thread_name_prefix="study") if jobs > 1 else None
    if pool is not None and progress is None:
        progress = False  # two progress lines at once would overwrite each other; each pair says when it ends

    def fig2():
        t0 = time.perf_counter()
        studies.fig2(noise, runs=runs, iterations=args.iterations, seed=args.seed,
                     out=os.path.join(out, "fig2"), resume=args.resume,
                     preference=args.preference, progress=progress, executor=pool)
        finish("fig2", {**common, "noise": list(noise), "preference": args.preference,
                        "jobs": jobs}, t0)

    def fig3():
        t0 = time.perf_counter()
        studies.fig3(runs=runs, iterations=args.iterations, seed=args.seed,
                     out=os.path.join(out, "fig3"), resume=args.resume, progress=progress,
                     executor=pool)
        finish("fig3", {**common, "jobs": jobs}, t0)

    if pool is None:
        fig2()
        fig3()
    else:
        with pool, ThreadPoolExecutor(2, thread_name_prefix="figure") as figures:
            both = [figures.submit(fig2), figures.submit(fig3)]
            try:
                for f in both:
                    f.result()
            except KeyboardInterrupt:
                # The running pairs cannot be stopped from here; their checkpoints are written
                # atomically after each query, so leave now and let --resume go on.
                print("\napril reproduce: interrupted; rerun with --resume to go on", flush=True)
                os._exit(130)
    if args.all:
        from april_jax.studies import artificial, robustness

        flags = ["--runs", str(runs), "--iterations", str(args.iterations), "--seed", str(args.seed)]
        flags += ["--resume"] * args.resume + ["--no-progress"] * args.no_progress
        t0 = time.perf_counter()
        robustness.main(flags + ["--out", os.path.join(out, "robustness")])
        finish("robustness", {**common, "flips": [0.0, 0.1, 0.2], "betas_cancer": [0.1],
                              "betas_mc": [20.0]}, t0)
        t0 = time.perf_counter()
        swarm_runs = args.runs or 21
        studies.swarm(runs=swarm_runs, iterations=args.iterations, seed=args.seed,
                      out=os.path.join(out, "swarm"), resume=args.resume, progress=progress)
        finish("swarm", {**common, "runs": swarm_runs, "targets": ["aggregation", "dispersion"]}, t0)
        t0 = time.perf_counter()
        fig1_runs = ["--runs", str(runs), "--seed", str(args.seed)] + ["--resume"] * args.resume
        artificial.main(fig1_runs + ["--out", os.path.join(out, "fig1")])
        finish("fig1", {"runs": runs, "iterations": 100, "seed": args.seed,
                        "dims": [10, 20, 50, 100]}, t0)
    print(f"april reproduce: done in {time.perf_counter() - t_all:.0f} s ({'; '.join(done)})")
    return 0

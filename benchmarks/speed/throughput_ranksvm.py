"""Throughput of the batched RankSVM solver (april_jax.ranking.ranksvm, docs/design.md §3, issue 3).

The headline (last line, ``HEADLINE: ...``) is the AEUS pair problems of
archives recorded from real runs, every contender on the same problems:

* the cases: ``benchmarks/speed/data/pair_cases.npz``, written by
  ``benchmarks/speed/pair_cases.py`` (``--record`` re-records them in this process):
  archives of APRIL runs on mountain car and cancer snapshotted after several
  queries, each with one self-training generation's distinct candidate
  behaviour vectors, and rankings of the Fig. 1 study (d = 20 and 100) with
  pool points not yet queried; each candidate gives two problems (archive +
  (u ≻ u_best), archive + (u_best ≻ u));
* ours: ``ranksvm.solve_pairs`` from the archive's own solution, with the
  active-set path (``warm="path"``, the headline) and with FISTA from it
  (``warm="archive"``), one jitted call per archive; and the path under one
  ``lax.map`` over the archives. Compile time apart; run time the median of
  the timed passes over all cases;
* cvxpy, one problem at a time, (P) with the rows a ``cp.Parameter`` (one
  problem per shape, canonicalised before the timing) and ``warm_start=True``
  (OSQP starts from the last solution; Clarabel reuses its workspace): Clarabel
  (the accuracy reference), OSQP at cvxpy's defaults and at eps 1e-6, and OSQP
  cold; the settings take turns archive by archive. The baseline is the fastest
  whose objectives are within 1e-4 of Clarabel's (or as close as ours);
* for scale, OSQP called directly on the dual box QP, warm-started.

Every objective is checked against Clarabel's before any speed is printed; the
script stops if ours differ by more than 1e-3.

Before that, on synthetic behaviour-like problems: each cold problem has its own
pool of 41 sparse vectors on the simplex (5–20 non-zero coordinates of D,
Dirichlet(1) weights) and t rows ``u_a − u_b`` for random pairs a ≠ b. Compared,
on the same problems:

* ours, ``jax.vmap(ranksvm.solve)`` in chunks (``jax.lax.map(..., batch_size)``),
  on one XLA host device and sharded over two (``shard_map``; the script re-runs
  itself with ``XLA_FLAGS=--xla_force_host_platform_device_count=2``);
* cvxpy, one problem at a time, primal (P) with the rows as a ``cp.Parameter``
  (canonicalised once), with Clarabel (default tolerances; also the accuracy
  reference), OSQP at cvxpy's defaults, and OSQP at eps 1e-6; the baseline is the
  fastest of them whose error is ≤ 1e-4 (matched accuracy). cvxpy is timed on
  ``--cvxpy-problems`` problems and its throughput extrapolated per problem (the
  script says so);
* jaxopt's ``BoxCDQP`` (coordinate descent), vmapped in the same chunks on the
  same Gram matrices, at the loosest of its tolerances 1e-3 … 1e-6 that reaches
  1e-4 on the reference problems;
* the AEUS pairs of one synthetic archive at scale: t rows with their own
  solution and ``--pairs`` candidate behaviours u, by ``ranksvm.solve_pairs``
  (path and work queue), by ``vmap(ranksvm.solve_pair)`` in chunks, and by cold
  ``vmap(ranksvm.solve)`` on the augmented rows: our variants against each
  other (no cvxpy ratio: the headline above is the like-for-like one).

It also prints the step size's bound ``lipschitz_bound / λ_max`` on the cold
problems (one vector, Gershgorin; three vectors).

Compile time is separated from run time (a warm-up call, ``block_until_ready``);
synthetic run times are the best of ``--repeats``. Batches are rounded up to
whole chunks on every device by repeating problems (5,000 → 5,056 with two
devices), and throughput counts every problem solved. The other processes on the
machine are not controlled: the load average is printed. Markdown tables follow
each part.

    python benchmarks/speed/throughput_ranksvm.py                    # everything (about 5 minutes on 2 busy cores)
    python benchmarks/speed/throughput_ranksvm.py --problems 10000 --pairs 10000   # the earlier sizes
    python benchmarks/speed/throughput_ranksvm.py --only-recorded    # the headline only
    python benchmarks/speed/throughput_ranksvm.py --quick            # smaller batches, half the recorded archives
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
from ranksvm_recorded import DEFAULT_CASES, padded, recorded_pairs, rel_errors  # beside this script

TWO_DEVICE_FLAG = "--xla_force_host_platform_device_count=2"


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--problems", type=int, default=5_000, help="problems solved by the batched solvers")
    p.add_argument("--t", type=int, default=40, help="constraints per problem")
    p.add_argument("--dim", type=int, default=200, help="behaviour dimension D")
    p.add_argument("--pool", type=int, default=41, help="behaviour vectors per problem's pool")
    p.add_argument("--C", type=float, default=100.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tol", type=float, default=None, help="relative gap tolerance (default: ranksvm.DEFAULT_TOL)")
    p.add_argument("--batch-size", type=int, default=32, help="problems per vmapped chunk")
    p.add_argument("--repeats", type=int, default=3, help="timed runs (best is reported)")
    p.add_argument("--cvxpy-problems", type=int, default=300,
                   help="problems cvxpy is timed on (its throughput per problem is extrapolated)")
    p.add_argument("--pairs", type=int, default=5_000, help="AEUS candidates (each: two augmented problems)")
    p.add_argument("--cvxpy-pairs", type=int, default=50, help="pairs checked against cvxpy")
    p.add_argument("--jaxopt-problems", type=int, default=1000,
                   help="problems jaxopt BoxCDQP is timed on (it is ~20x slower)")
    p.add_argument("--skip-jaxopt", action="store_true")
    p.add_argument("--devices", type=int, default=2, help="host devices for the sharded run (0 to skip)")
    p.add_argument("--cases", default=DEFAULT_CASES,
                   help="recorded AEUS pair cases (benchmarks/speed/pair_cases.py; recorded here if missing)")
    p.add_argument("--record", action="store_true", help="record the pair cases in this process")
    p.add_argument("--save-cases", default=None, help="with --record: save the cases here")
    p.add_argument("--all-variants", action="store_true",
                   help="on the recorded archives, also solve_pairs(warm=\"archive\") (another compile)")
    p.add_argument("--only-recorded", action="store_true",
                   help="only the headline: AEUS pairs on the recorded archives")
    p.add_argument("--quick", action="store_true",
                   help="smaller batches, no two-device run, half the recorded archives")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.quick:
        for name, value in QUICK.items():
            if getattr(args, name) == p.get_default(name):
                setattr(args, name, value)
    return args


#: --quick's defaults (flags given explicitly win)
QUICK = {"problems": 2000, "pairs": 2000, "cvxpy_problems": 100, "cvxpy_pairs": 20, "jaxopt_problems": 500,
         "repeats": 2, "devices": 0}


# --------------------------------------------------------------------------- #
# Problems.
# --------------------------------------------------------------------------- #


def behaviours(rng, n, dim, lo=5, hi=20):
    """``n`` sparse vectors on the simplex: 5–20 random coordinates, Dirichlet(1)."""
    k = rng.integers(min(lo, dim), min(hi, dim) + 1, size=n)
    keys = rng.random((n, dim))
    kth = np.take_along_axis(np.sort(keys, axis=1), (k - 1)[:, None], axis=1)
    weights = rng.exponential(size=(n, dim)) * (keys <= kth)  # Dirichlet(1) on the support
    return (weights / weights.sum(1, keepdims=True)).astype(np.float32)


def make_problems(rng, n, t, dim, pool):
    out = np.empty((n, t, dim), np.float32)
    for i in range(n):
        u = behaviours(rng, pool, dim)
        a = rng.integers(0, pool, t)
        b = (a + rng.integers(1, pool, t)) % pool
        out[i] = u[a] - u[b]
    return out


def make_pair_case(rng, t, dim, pool, n_candidates):
    u = behaviours(rng, pool, dim)
    a = rng.integers(0, pool, t)
    b = (a + rng.integers(1, pool, t)) % pool
    archive = u[a] - u[b]
    u_best = u[0]
    candidates = behaviours(rng, n_candidates, dim)
    return archive, u_best, candidates


# --------------------------------------------------------------------------- #
# Timing helpers.
# --------------------------------------------------------------------------- #


def timed(fn, *args, repeats=3):
    """(compile seconds, best run seconds, output) of a jitted function."""
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return max(first - best, 0.0), best, out


# --------------------------------------------------------------------------- #
# Our solver.
# --------------------------------------------------------------------------- #


def chunked_solve(args, tol):
    import jax
    import jax.numpy as jnp

    from april_jax.ranking import ranksvm

    mask = jnp.ones(args.t, bool)

    def solve_all(diffs):
        def one(d):
            s = ranksvm.solve(d, mask, args.C, tol=tol)
            return s.objective, s.iterations, s.converged

        return jax.lax.map(one, diffs, batch_size=args.batch_size)

    return solve_all


def pair_solvers(args, tol, archive, alpha_archive):
    """Three ways to solve the AEUS pairs of many candidate rows ``d = u − u_best``."""
    import jax
    import jax.numpy as jnp

    from april_jax.ranking import ranksvm

    mask = jnp.ones(args.t, bool)
    mask_aug = jnp.ones(args.t + 1, bool)

    def fields(plus, minus):
        return (plus.objective, minus.objective, plus.iterations, minus.iterations,
                plus.converged & minus.converged)

    def queue(new):  # warm start, work queue
        p = ranksvm.solve_pairs(archive, mask, alpha_archive, new, args.C, tol=tol)
        return fields(p.plus, p.minus)

    def path(new):  # the active-set path from the archive's solution, then the queue
        p = ranksvm.solve_pairs(archive, mask, alpha_archive, new, args.C, tol=tol, warm="path")
        return fields(p.plus, p.minus)

    def warm(new):  # warm start, vmapped in chunks
        def one(d):
            p = ranksvm.solve_pair(archive, mask, alpha_archive, d, args.C, tol=tol)
            return fields(p.plus, p.minus)

        return jax.lax.map(one, new, batch_size=args.batch_size)

    def cold(new):  # the augmented rows from scratch: Gram matrix and all
        def one(d):
            plus = ranksvm.solve(jnp.concatenate([archive, d[None]]), mask_aug, args.C, tol=tol)
            minus = ranksvm.solve(jnp.concatenate([archive, -d[None]]), mask_aug, args.C, tol=tol)
            return fields(plus, minus)

        return jax.lax.map(one, new, batch_size=args.batch_size)

    return {"path": path, "queue": queue, "warm": warm, "pair_cold": cold}


def shard(fn, n_devices):
    """Run ``fn`` (leading axis = problems) on each device's share of the batch."""
    import jax
    from jax.sharding import PartitionSpec as P

    mesh = jax.make_mesh((n_devices,), ("batch",))
    # check_vma=False: the solver's loop starts from replicated constants (θ = 1,
    # counters = 0) that become per-device values; nothing crosses devices.
    sharded = jax.shard_map(fn, mesh=mesh, in_specs=P("batch"), out_specs=P("batch"), check_vma=False)
    return jax.jit(sharded), mesh


def iteration_stats(iterations, batch_size):
    """Mean, max, and the mean over chunks of the chunk's max (what a vmapped chunk runs)."""
    it = np.asarray(iterations)
    n = (it.size // batch_size) * batch_size
    chunk_max = it[:n].reshape(-1, batch_size).max(1).mean() if n else float(it.max())
    return {"mean": float(it.mean()), "max": int(it.max()), "chunk_max_mean": float(chunk_max)}


# --------------------------------------------------------------------------- #
# Baselines.
# --------------------------------------------------------------------------- #


def cvxpy_runs(diffs, C, only=None):
    """Per-solver (seconds per problem, objectives) for cvxpy, one problem at a time."""
    import cvxpy as cp

    t, dim = diffs.shape[1:]
    rows = cp.Parameter((t, dim))
    w = cp.Variable(dim)
    problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(w) + C * cp.sum(cp.pos(1 - rows @ w))))
    settings = {
        "Clarabel": dict(solver=cp.CLARABEL),
        "OSQP": dict(solver=cp.OSQP),
        "OSQP (eps 1e-6)": dict(solver=cp.OSQP, eps_abs=1e-6, eps_rel=1e-6, max_iter=200_000),
    }
    out = {}
    for name, kw in settings.items():
        if only is not None and name != only:
            continue
        rows.value = diffs[0].astype(np.float64)
        t0 = time.perf_counter()
        problem.solve(**kw)  # canonicalisation happens here, once
        setup = time.perf_counter() - t0
        values = []
        t0 = time.perf_counter()
        for d in diffs:
            rows.value = d.astype(np.float64)
            values.append(problem.solve(**kw))
        out[name] = {"seconds_per_problem": (time.perf_counter() - t0) / len(diffs),
                     "first_call_s": setup, "objective": np.asarray(values)}
    return out


def jaxopt_solver(args, tol):
    import jax
    import jax.numpy as jnp
    import jaxopt

    solver = jaxopt.BoxCDQP(tol=tol, maxiter=2000)
    lower = jnp.zeros(args.t)
    upper = jnp.full(args.t, args.C)
    linear = -jnp.ones(args.t)

    def solve_all(diffs):
        def one(d):
            q = d @ d.T
            res = solver.run(jnp.zeros(args.t), params_obj=(q, linear), params_ineq=(lower, upper))
            alpha = res.params
            m = q @ alpha
            objective = 0.5 * alpha @ m + args.C * jnp.sum(jnp.maximum(0.0, 1.0 - m))
            return objective, res.state.iter_num

        return jax.lax.map(one, diffs, batch_size=args.batch_size)

    return solve_all


# --------------------------------------------------------------------------- #
# Runs.
# --------------------------------------------------------------------------- #


def data(args):
    rng = np.random.default_rng(args.seed)
    diffs = make_problems(rng, args.problems, args.t, args.dim, args.pool)
    archive, u_best, candidates = make_pair_case(rng, args.t, args.dim, args.pool, args.pairs)
    return diffs, archive, u_best, candidates


def our_runs(args, diffs, archive, u_best, candidates, n_devices):
    """Cold batch and AEUS pairs on ``n_devices`` host devices (1: no sharding)."""
    import jax
    import jax.numpy as jnp

    from april_jax.ranking import ranksvm

    tol = ranksvm.DEFAULT_TOL if args.tol is None else args.tol
    res = {"tol": tol, "devices": n_devices}
    solve_all = chunked_solve(args, tol)
    arch = jnp.asarray(archive)
    arch_sol = ranksvm.solve(arch, jnp.ones(args.t, bool), args.C, tol=1e-5)
    pairs = pair_solvers(args, tol, arch, arch_sol.alpha)
    res["archive"] = {"objective": float(arch_sol.objective), "iterations": int(arch_sol.iterations),
                      "converged": bool(arch_sol.converged)}
    new = candidates - u_best[None]
    if n_devices == 1:
        fns = {name: jax.jit(fn) for name, fn in {"cold": solve_all, **pairs}.items()}
        put = jnp.asarray
    else:
        from jax.sharding import NamedSharding
        from jax.sharding import PartitionSpec as P

        fns = {}
        for name, fn in {"cold": solve_all, **pairs}.items():
            fns[name], mesh = shard(fn, n_devices)
        sharding = NamedSharding(mesh, P("batch"))
        put = lambda x: jax.device_put(x, sharding)  # noqa: E731
    # Round the batches up to whole chunks on every device, repeating problems:
    # with a remainder, lax.map(batch_size=...) copies its whole input to split it
    # off (a 30 % slowdown at 10,000 problems).
    n, m = padded(args.problems, args.batch_size * n_devices), padded(args.pairs, args.batch_size * n_devices)
    x = put(np.take(diffs, np.arange(n) % len(diffs), axis=0))
    compile_s, run_s, (obj, iters, conv) = timed(fns["cold"], x, repeats=args.repeats)
    res["cold"] = {"n": n, "compile_s": compile_s, "run_s": run_s, "objective": np.asarray(obj).tolist(),
                   "converged": float(np.mean(conv)), "iterations": iteration_stats(iters, args.batch_size)}
    y = put(np.take(new, np.arange(m) % len(new), axis=0))
    for name in pairs:
        compile_s, run_s, (fp, fm, ip, im, conv) = timed(fns[name], y, repeats=args.repeats)
        ip, im = np.asarray(ip), np.asarray(im)
        # plus and minus run as two loops (or two halves of the queue)
        sp, sm = iteration_stats(ip, args.batch_size), iteration_stats(im, args.batch_size)
        stats = {"mean": (sp["mean"] + sm["mean"]) / 2, "max": max(sp["max"], sm["max"]),
                 "chunk_max_mean": (sp["chunk_max_mean"] + sm["chunk_max_mean"]) / 2}
        if name in ("queue", "path"):
            stats["chunk_max_mean"] = None  # no chunks: each problem runs its own steps
        res[name] = {"n": m, "compile_s": compile_s, "run_s": run_s,
                     "plus": np.asarray(fp).tolist(), "minus": np.asarray(fm).tolist(),
                     "converged": float(np.mean(conv)), "iterations": stats}
    return res


def worker(args):
    import jax

    diffs, archive, u_best, candidates = data(args)
    res = our_runs(args, diffs, archive, u_best, candidates, len(jax.devices()))
    print("RESULT " + json.dumps(res))


def two_device_run(args):
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + TWO_DEVICE_FLAG).strip()
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", *sys.argv[1:]]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    print(proc.stdout[-2000:], proc.stderr[-4000:], file=sys.stderr)
    raise RuntimeError("two-device worker failed")


def lipschitz_ratios(diffs):
    """Mean of ``lipschitz_bound(Q, steps) / λ_max(Q)`` for steps 1 (Gershgorin) and 3."""
    import jax
    import jax.numpy as jnp

    from april_jax.ranking import ranksvm

    q = jnp.einsum("nik,njk->nij", diffs, diffs)
    lam = np.linalg.eigvalsh(np.asarray(q, np.float64))[:, -1]
    return {s: float(np.mean(np.asarray(jax.vmap(lambda x: ranksvm.lipschitz_bound(x, s))(q)) / lam))
            for s in (1, 3)}


def main():
    args = parse_args()
    if args.worker:
        return worker(args)
    import jax

    print(f"# jax {jax.__version__}, devices {jax.devices()}, {os.cpu_count()} CPU cores, "
          f"load average {os.getloadavg()[0]:.2f}")
    if args.only_recorded:
        from april_jax.ranking import ranksvm

        print(recorded_pairs(args, ranksvm.DEFAULT_TOL if args.tol is None else args.tol))
        return
    print(f"## Cold problems: {args.problems} problems, t = {args.t}, D = {args.dim}, C = {args.C}, "
          f"seed {args.seed}")
    t0 = time.perf_counter()
    diffs, archive, u_best, candidates = data(args)
    print(f"# data generated in {time.perf_counter() - t0:.1f} s")

    # cvxpy on the first problems: timing and the accuracy reference.
    n_cvx = min(args.cvxpy_problems, args.problems)
    lip = lipschitz_ratios(diffs[:n_cvx])
    print(f"step size: lipschitz_bound / lambda_max, mean over {n_cvx} problems: {lip[1]:.2f} with one "
          f"vector (Gershgorin), {lip[3]:.2f} with three")
    cvx = cvxpy_runs(diffs[:n_cvx], args.C)
    ref = cvx["Clarabel"]["objective"]
    for name, r in cvx.items():
        r["err"] = rel_errors(r["objective"], ref) if name != "Clarabel" else (0.0, 0.0)
        print(f"cvxpy {name}: {r['seconds_per_problem'] * 1e3:.2f} ms/problem on {n_cvx} problems "
              f"(first call incl. canonicalisation {r['first_call_s']:.2f} s), "
              f"max rel err vs Clarabel {r['err'][0]:.1e}")
    eligible = {k: v for k, v in cvx.items() if v["err"][0] <= 1e-4}
    base_name = min(eligible, key=lambda k: eligible[k]["seconds_per_problem"])
    base_rate = 1.0 / cvx[base_name]["seconds_per_problem"]
    print(f"baseline: cvxpy {base_name}, {base_rate:.0f} problems/s (an extrapolation: timed on the first "
          f"{n_cvx} of the {args.problems} problems)")

    ours = our_runs(args, diffs, archive, u_best, candidates, 1)
    tol = ours["tol"]
    rows = []

    def report(label, n, run_s, compile_s, err, iters, note=""):
        rate = n / run_s
        rows.append((label, rate, 1e6 / rate, rate / base_rate, err, iters, note))
        print(f"{label}: {rate:,.0f} problems/s, {1e6 / rate:.1f} us/problem (compile {compile_s:.1f} s), "
              f"{rate / base_rate:.0f}x cvxpy, rel err max {err[0]:.1e} median {err[1]:.1e}, iterations {iters}")

    cold = ours["cold"]
    err = rel_errors(np.asarray(cold["objective"])[:n_cvx], ref)
    report(f"ours, 1 device (tol {tol:g})", cold["n"], cold["run_s"], cold["compile_s"], err,
           cold["iterations"], f"converged {cold['converged']:.3f}")

    # Two host devices.
    two = None
    if args.devices >= 2:
        two = two_device_run(args)
        c2 = two["cold"]
        err2 = rel_errors(np.asarray(c2["objective"])[:n_cvx], ref)
        report(f"ours, {two['devices']} host devices", c2["n"], c2["run_s"], c2["compile_s"], err2,
               c2["iterations"], f"converged {c2['converged']:.3f}")

    # jaxopt BoxCDQP at the loosest tolerance that reaches 1e-4 on the reference set.
    if not args.skip_jaxopt:
        try:
            import jaxopt  # noqa: F401
        except ImportError:
            print("jaxopt not installed: skipped")
        else:
            n_j = min(args.jaxopt_problems, args.problems)
            chosen = None
            for jtol in (1e-3, 1e-4, 1e-5, 1e-6):
                fn = jax.jit(jaxopt_solver(args, jtol))
                obj, _ = jax.block_until_ready(fn(jax.numpy.asarray(diffs[:n_cvx])))
                e = rel_errors(obj, ref)
                print(f"jaxopt BoxCDQP tol {jtol:g}: rel err max {e[0]:.1e} on {n_cvx} problems")
                if e[0] <= 1e-4:
                    chosen = (jtol, fn)
                    break
            if chosen is None:
                print("jaxopt BoxCDQP did not reach 1e-4")
            else:
                jtol, fn = chosen
                compile_s, run_s, (obj, sweeps) = timed(fn, jax.numpy.asarray(diffs[:n_j]), repeats=args.repeats)
                e = rel_errors(np.asarray(obj)[:n_cvx], ref)
                report(f"jaxopt BoxCDQP, 1 device (tol {jtol:g})", n_j, run_s, compile_s, e,
                       {"mean_sweeps": float(np.mean(sweeps)), "max_sweeps": int(np.max(sweeps))})

    # AEUS pairs of one synthetic archive, at scale: our variants against each other (no cvxpy
    # ratio here: cvxpy's rate above is on other problems; see the recorded archives below).
    print(f"## AEUS pairs of one synthetic archive, {args.pairs} candidates (our variants only)")
    print(f"archive: t = {args.t}, F = {ours['archive']['objective']:.2f}, "
          f"{ours['archive']['iterations']} iterations, converged {ours['archive']['converged']}")
    pair_ref = None
    n_pc = min(args.cvxpy_pairs, args.pairs)
    if n_pc:
        new = candidates[:n_pc] - u_best[None]
        aug = np.concatenate([
            np.concatenate([np.broadcast_to(archive, (n_pc,) + archive.shape), new[:, None]], 1),
            np.concatenate([np.broadcast_to(archive, (n_pc,) + archive.shape), -new[:, None]], 1),
        ])
        pair_ref = cvxpy_runs(aug, args.C, only="Clarabel")["Clarabel"]["objective"]
    pair_rows = []
    names = {"path": "active-set path, solve_pairs(warm=\"path\")",
             "queue": "warm, solve_pairs (work queue)", "warm": "warm, vmap(solve_pair) in chunks",
             "pair_cold": "cold, vmap(solve) on the augmented rows"}
    for res, label in ((ours, "1 device"), (two, f"{two['devices']} host devices" if two else None)):
        if res is None:
            continue
        both = {k: np.concatenate([res[k]["plus"], res[k]["minus"]]) for k in names}
        for key, name in names.items():
            r = res[key]
            if pair_ref is not None:
                sel = np.concatenate([np.asarray(r["plus"][:n_pc]), np.asarray(r["minus"][:n_pc])])
                e = rel_errors(sel, pair_ref)
            else:
                e = (float("nan"), float("nan"))
            rate = 2 * r["n"] / r["run_s"]
            pair_rows.append((f"AEUS pairs of one synthetic archive, {name}, {label}", rate, 1e6 / rate, None, e,
                               r["iterations"]))
            agree = rel_errors(both[key], both["pair_cold"])
            print(f"AEUS pairs, {name}, {label}: {r['n'] / r['run_s']:,.0f} pairs/s = {rate:,.0f} problems/s, "
                  f"{1e6 / rate:.1f} us/problem (compile {r['compile_s']:.1f} s), "
                  f"{res['pair_cold']['run_s'] / r['run_s']:.2f}x the cold solves; rel err vs cvxpy max {e[0]:.1e} "
                  f"(on {n_pc} pairs), vs cold max {agree[0]:.1e}; iterations {r['iterations']}, "
                  f"converged {r['converged']:.3f}")

    print()
    print(f"Behaviour-like problems, t = {args.t}, D = {args.dim}, C = {args.C:g}; baseline cvxpy + {base_name} "
          f"one problem at a time ({base_rate:.0f} problems/s, timed on {n_cvx} problems); "
          f"errors relative to cvxpy + Clarabel; best of {args.repeats} runs; jax {jax.__version__}, "
          f"{os.cpu_count()} CPU cores.")
    print()
    print("| solver | problems/s | µs/problem | × cvxpy (cold problems only) | rel. error max / median "
          "| FISTA steps: mean / mean chunk max |")
    print("|---|---:|---:|---:|---|---|")
    for name, r in cvx.items():
        rate = 1.0 / r["seconds_per_problem"]
        print(f"| cvxpy + {name}, 1 core | {rate:,.0f} | {1e6 / rate:,.0f} | {rate / base_rate:.2f} | "
              f"{r['err'][0]:.1e} / {r['err'][1]:.1e} | – |")
    for label, rate, us, ratio, e, iters, *_ in rows + pair_rows:
        if isinstance(iters, dict) and "mean" in iters and iters["chunk_max_mean"] is None:
            it = f"{iters['mean']:.0f} / – (max {iters['max']})"
        elif isinstance(iters, dict) and "mean" in iters:
            it = f"{iters['mean']:.0f} / {iters['chunk_max_mean']:.0f}"
        elif isinstance(iters, dict):
            it = f"{iters['mean_sweeps']:.0f} sweeps (max {iters['max_sweeps']})"
        else:
            it = "–"
        ratio = "–" if ratio is None else f"{ratio:.0f}"
        print(f"| {label} | {rate:,.0f} | {us:.1f} | {ratio} | {e[0]:.1e} / {e[1]:.1e} | {it} |")

    headline = recorded_pairs(args, tol)
    print()
    print(headline)


if __name__ == "__main__":
    main()

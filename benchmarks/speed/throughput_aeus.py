"""AEUS throughput: ``april_jax.ranking.criteria.aeus`` against NumPy + cvxpy on the same work.

Work (docs/design.md §3, the paper's Eq. (ct)): score P candidate policies, K trajectories
each, against an archive of N = ``--constraints`` + 1 demonstrations::

    AEUS = mean_k  ⟨w+_k, u_k⟩ / F(w+_k)  +  ⟨w−_k, u_best⟩ / F(w−_k)

where ``w+_k`` solves RankSVM (P) (C = 100, no bias) on the archive's rows plus
``u_k − u_best`` and ``w−_k`` on the archive's rows plus ``u_best − u_k``; F is the
minimal primal value. One candidate is 2K QPs.

Data are behaviour-like: every vector is sparse on the simplex (5–20 non-zero
coordinates of D, Dirichlet(1) weights). The archive is built with
``archive.add`` from 31 demonstrations (30 constraints) answered by a simulated
expert with a hidden linear utility. A candidate draws its K trajectories from
its own pool of 30 coordinates (a stochastic policy visits similar clusters).

Contenders, all on the same archive and candidates:

* ours: ``jax.jit`` of ``criteria.aeus`` on one XLA host device (compile time
  apart, AOT ``lower().compile()``; a warm-up call; ``block_until_ready``; best of
  ``--repeats``);
* ours, chunked: ``criteria.aeus`` over ``lax.map`` chunks of ``CHUNK`` candidates;
* ours, work queue: the same criterion built on ``ranksvm.solve_pairs``;
* ours sharded: ``criteria.aeus`` with the candidate axis sharded over two host
  devices (``NamedSharding`` on a ``jax.make_mesh`` mesh), and the chunked variant
  under ``shard_map``, in a child process run with
  ``XLA_FLAGS=--xla_force_host_platform_device_count=2``;
* NumPy + cvxpy, the baseline: what a careful user writes. Per candidate, per
  trajectory, the two augmented primal QPs are solved with the rows a
  ``cp.Parameter`` (the problem canonicalised once, untimed, like our compile
  time) and ``warm_start=True`` (cvxpy keeps the solver: OSQP starts from the
  last solution), then the bracket is computed. It runs with Clarabel (default
  tolerances: also the accuracy reference) and with OSQP (cvxpy's defaults, and
  eps 1e-6), the settings taking turns candidate by candidate; the baseline is
  the fastest whose AEUS values are within 1e-4 relative of Clarabel's. cvxpy is
  timed on the first ``--cvxpy-candidates`` candidates (48 by default: 2,112 QPs
  per setting; the mean time of each half of them is printed, to show the figure
  is stable) and its rate per candidate is applied to all P -- the script says
  so when it extrapolates. For scale, the baseline's solver also runs with a
  ``cp.Problem`` built afresh for every QP (``--fresh-candidates``), which shows
  how much of that form's time is cvxpy building problems.

Errors are relative to cvxpy + Clarabel on that subset: of the AEUS values and
of the per-trajectory brackets. Other processes on the machine are not
controlled; the load average is printed. The last lines are a markdown table
for the README.

    python benchmarks/speed/throughput_aeus.py                     # about a minute on 2 cores
    python benchmarks/speed/throughput_aeus.py --quick             # 64 candidates, cvxpy on 8, no sharding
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

TWO_DEVICE_FLAG = "--xla_force_host_platform_device_count=2"
C = 100.0
#: the baseline must match Clarabel's AEUS values to this relative accuracy
BASELINE_ACCURACY = 1e-4
#: candidates per ``lax.map`` chunk in the chunked variant (4 x K = 44 trajectories per vmap)
CHUNK = 4


# --------------------------------------------------------------------------- #
# Arguments.
# --------------------------------------------------------------------------- #


def _int_at_least(low):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    return parse


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    pos = _int_at_least(1)
    ap.add_argument("--candidates", type=pos, default=256, help="candidate policies P scored by ours")
    ap.add_argument("--cvxpy-candidates", type=pos, default=48,
                    help="first candidates scored by NumPy + cvxpy (timing and the error check)")
    ap.add_argument("--fresh-candidates", type=pos, default=8,
                    help="candidates scored by cvxpy with a problem built per QP (for scale)")
    ap.add_argument("--trajectories", type=pos, default=11, help="trajectories K per candidate")
    ap.add_argument("--dim", type=pos, default=200, help="behaviour dimension D")
    ap.add_argument("--constraints", type=pos, default=30,
                    help="archive constraints (the archive holds one more demonstration)")
    ap.add_argument("--seed", type=_int_at_least(0), default=0)
    ap.add_argument("--repeats", type=pos, default=5, help="timed runs of ours (best is reported)")
    ap.add_argument("--no-sharded", action="store_true", help="skip the two-device child run")
    ap.add_argument("--quick", action="store_true",
                    help="64 candidates, cvxpy on 8 (2 built afresh), 2 repeats, no sharded run")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.quick:
        for name, value in {"candidates": 64, "cvxpy_candidates": 8, "fresh_candidates": 2, "repeats": 2,
                            "no_sharded": True}.items():
            if getattr(args, name) == ap.get_default(name):
                setattr(args, name, value)
    if args.cvxpy_candidates > args.candidates:
        ap.error(f"--cvxpy-candidates ({args.cvxpy_candidates}) must be <= --candidates ({args.candidates})")
    return args


# --------------------------------------------------------------------------- #
# Data.
# --------------------------------------------------------------------------- #


def _sparse_simplex(rng, dim, pool=None):
    """One behaviour vector: 5–20 non-zero coordinates (from ``pool``), Dirichlet(1) weights."""
    coords = np.arange(dim) if pool is None else pool
    nnz = min(int(rng.integers(5, 21)), coords.size)
    support = rng.choice(coords, size=nnz, replace=False)
    u = np.zeros(dim, np.float32)
    u[support] = rng.dirichlet(np.ones(nnz))
    return u


def make_data(args):
    """(demonstrations (N, D), expert answers (N,), candidates (P, K, D)), float32."""
    rng = np.random.default_rng(args.seed)
    D, N = args.dim, args.constraints + 1
    demos = np.stack([_sparse_simplex(rng, D) for _ in range(N)])
    hidden = rng.normal(size=D)  # the simulated expert's utility
    scores = demos @ hidden
    best, answers = 0, np.zeros(N, bool)
    for i in range(1, N):
        answers[i] = scores[i] > scores[best]
        if answers[i]:
            best = i
    cands = np.empty((args.candidates, args.trajectories, D), np.float32)
    for p in range(args.candidates):
        pool = rng.choice(D, size=min(30, D), replace=False)
        for k in range(args.trajectories):
            cands[p, k] = _sparse_simplex(rng, D, pool)
    return demos, answers, cands


def build_ranking(demos, answers):
    import jax
    import jax.numpy as jnp

    from april_jax.ranking import archive

    ranking = archive.init_ranking(demos.shape[0], demos.shape[1])
    add = jax.jit(archive.add)
    for u, wins in zip(demos, answers):
        ranking = add(ranking, jnp.asarray(u), jnp.asarray(wins))
    return jax.block_until_ready(ranking)


# --------------------------------------------------------------------------- #
# Ours.
# --------------------------------------------------------------------------- #


def _timeit(fn, args, repeats):
    """(compile s, best run s, outputs) of ``jax.jit(fn)`` compiled ahead of time."""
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
    return compile_s, best, out


def ours_aeus(ranking, candidates):
    from april_jax.ranking import criteria

    return criteria.aeus(ranking, candidates, C)


def ours_aeus_chunked(ranking, candidates):
    """``criteria.aeus`` over chunks of ``CHUNK`` candidates (``lax.map``): a chunk's matrices
    stay in cache and it waits only for its own slowest problem (``ranksvm`` docstring)."""
    import jax

    from april_jax.ranking import criteria

    return jax.lax.map(lambda c: criteria.aeus(ranking, c, C), candidates, batch_size=CHUNK)


def ours_aeus_queue(ranking, candidates):
    """The same criterion on ``ranksvm.solve_pairs`` (work queue over all P·K rows)."""
    import jax.numpy as jnp

    from april_jax.ranking import criteria, ranksvm

    P, K, dim = candidates.shape
    u_best = ranking.best_vector(dim)
    flat = candidates.reshape(P * K, dim)
    pair = ranksvm.solve_pairs(ranking.rows(dim), ranking.mask, ranking.alpha, flat - u_best[None, :], C)
    plus = jnp.sum(pair.plus.w * flat, axis=-1) / pair.plus.objective
    minus = (pair.minus.w @ u_best) / pair.minus.objective
    per = (plus + minus).reshape(P, K)
    ok = (pair.plus.converged & pair.minus.converged).reshape(P, K)
    return criteria.AEUSValue(value=jnp.mean(per, axis=-1), per_trajectory=per, converged=jnp.all(ok, axis=-1))


def ours_aeus_path(ranking, candidates):
    """``criteria.aeus`` through the work queue with the active-set path warm start."""
    from april_jax.ranking import criteria

    return criteria.aeus(ranking, candidates, C, method="queue", warm="path")


def iteration_stats(ranking, candidates):
    """FISTA steps of the 2·P·K problems (mean, max): a vmapped batch runs until its slowest stops."""
    import jax
    import jax.numpy as jnp

    from april_jax.ranking import ranksvm

    dim = candidates.shape[-1]
    u_best = ranking.best_vector(dim)
    d = jnp.asarray(candidates).reshape(-1, dim) - u_best[None, :]
    pair = jax.jit(jax.vmap(
        lambda x: ranksvm.solve_pair(ranking.rows(dim), ranking.mask, ranking.alpha, x, C)))(d)
    steps = np.concatenate([np.asarray(pair.plus.iterations), np.asarray(pair.minus.iterations)])
    return float(steps.mean()), int(steps.max())


def run_ours(args, demos, answers, cands, devices=1):
    """Timings and values of the jitted criterion (candidate axis sharded when ``devices > 1``)."""
    import jax
    import jax.numpy as jnp

    ranking = build_ranking(demos, answers)
    x = jnp.asarray(cands)
    pad = 0
    if devices > 1:
        pad = (-x.shape[0]) % devices  # repeat candidates so every device gets as many
        if pad:
            x = jnp.concatenate([x, x[:pad]])
        mesh = jax.make_mesh((devices,), ("batch",), axis_types=(jax.sharding.AxisType.Auto,))
        x = jax.device_put(x, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch")))
    out = {}
    if devices == 1:
        variants = [("aeus", ours_aeus), ("chunked", ours_aeus_chunked), ("queue", ours_aeus_queue),
                    ("path", ours_aeus_path)]
    else:
        # Auto sharding of the flat vmap (the headline), and shard_map of the chunked variant:
        # each device runs its own chunks with no cross-device traffic inside the loops.
        spec = jax.sharding.PartitionSpec
        variants = [("aeus", ours_aeus),
                    ("chunked", jax.shard_map(ours_aeus_chunked, mesh=mesh, in_specs=(spec(), spec("batch")),
                                              out_specs=spec("batch"), check_vma=False)),
                    ("path", jax.shard_map(ours_aeus_path, mesh=mesh, in_specs=(spec(), spec("batch")),
                                           out_specs=spec("batch"), check_vma=False))]
    for name, fn in variants:
        c, r, res = _timeit(fn, (ranking, x), args.repeats)
        n = cands.shape[0]
        out[name] = dict(compile_s=c, run_s=r, value=np.asarray(res.value)[:n].tolist(),
                         per=np.asarray(res.per_trajectory)[:n].tolist(),
                         not_converged=int(np.sum(~np.asarray(res.converged)[:n])))
    out["devices"] = len(jax.devices())
    out["pad"] = pad
    return out, ranking


# --------------------------------------------------------------------------- #
# NumPy + cvxpy.
# --------------------------------------------------------------------------- #

CVXPY_SETTINGS = {
    "Clarabel": dict(solver="CLARABEL"),
    "OSQP": dict(solver="OSQP"),
    "OSQP (eps 1e-6)": dict(solver="OSQP", eps_abs=1e-6, eps_rel=1e-6, max_iter=200_000),
}


def _ranksvm_cvxpy(rows, solve_kw):
    """Solve (P) on ``rows`` (t, D) as a freshly built cvxpy problem: (w, F, solver seconds)."""
    import cvxpy as cp

    w = cp.Variable(rows.shape[1])
    problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(w) + C * cp.sum(cp.pos(1 - rows @ w))))
    problem.solve(**solve_kw)
    if problem.status not in ("optimal", "optimal_inaccurate"):
        raise RuntimeError(f"cvxpy {solve_kw['solver']}: status {problem.status}")
    return w.value, problem.value, problem.solver_stats.solve_time or 0.0


def aeus_cvxpy(archive_rows, u_best, candidates, solve_kw):
    """Straightforward AEUS: per candidate, per trajectory, the two augmented QPs.

    Returns (values (P,), brackets (P, K), wall seconds, seconds inside the solver).
    """
    archive_rows = np.asarray(archive_rows, np.float64)
    u_best = np.asarray(u_best, np.float64)
    values, brackets, in_solver = [], [], 0.0
    t0 = time.perf_counter()
    for U in np.asarray(candidates, np.float64):
        per = []
        for u in U:
            w_plus, f_plus, s1 = _ranksvm_cvxpy(np.vstack([archive_rows, u - u_best]), solve_kw)
            w_minus, f_minus, s2 = _ranksvm_cvxpy(np.vstack([archive_rows, u_best - u]), solve_kw)
            per.append(w_plus @ u / f_plus + w_minus @ u_best / f_minus)
            in_solver += s1 + s2
        brackets.append(per)
        values.append(np.mean(per))
    return np.asarray(values), np.asarray(brackets), time.perf_counter() - t0, in_solver


def aeus_cvxpy_parametrised(archive_rows, u_best, candidates, settings):
    """AEUS as a careful NumPy + cvxpy user writes it: the augmented rows a ``cp.Parameter``.

    Per setting, one problem is canonicalised once (untimed, like our compile time) and
    re-filled with the archive's rows plus each new row; ``warm_start=True`` lets cvxpy
    keep the solver between solves (OSQP starts from the last solution and refactors only
    what changed; Clarabel reuses its workspace). The settings take turns candidate by
    candidate, so a change in the machine's load falls on all of them alike.

    Returns ``name -> dict(value (P,), per (P, K), seconds (P,) per candidate, in_solver s)``.
    """
    import cvxpy as cp

    archive_rows = np.asarray(archive_rows, np.float64)
    u_best = np.asarray(u_best, np.float64)
    candidates = np.asarray(candidates, np.float64)
    built = {}
    for name, kw in settings.items():
        rows = cp.Parameter((archive_rows.shape[0] + 1, archive_rows.shape[1]))
        w = cp.Variable(archive_rows.shape[1])
        problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(w) + C * cp.sum(cp.pos(1 - rows @ w))))
        built[name] = (rows, w, problem, dict(kw, warm_start=True))
        rows.value = np.vstack([archive_rows, candidates[0, 0] - u_best])
        problem.solve(**built[name][3])  # canonicalisation, not timed

    def solve(name, new_row):
        rows, w, problem, kw = built[name]
        rows.value = np.vstack([archive_rows, new_row])
        problem.solve(**kw)
        if problem.status not in ("optimal", "optimal_inaccurate"):
            raise RuntimeError(f"cvxpy {kw['solver']}: status {problem.status}")
        return w.value, problem.value, problem.solver_stats.solve_time or 0.0

    out = {name: dict(value=[], per=[], seconds=[], in_solver=0.0) for name in settings}
    for U in candidates:
        for name in settings:
            r = out[name]
            per = []
            t0 = time.perf_counter()
            for u in U:
                w_plus, f_plus, s1 = solve(name, u - u_best)
                w_minus, f_minus, s2 = solve(name, u_best - u)
                per.append(w_plus @ u / f_plus + w_minus @ u_best / f_minus)
                r["in_solver"] += s1 + s2
            r["seconds"].append(time.perf_counter() - t0)
            r["per"].append(per)
            r["value"].append(np.mean(per))
    return {name: {k: np.asarray(v) for k, v in r.items()} for name, r in out.items()}


def rel_err(x, ref):
    x, ref = np.asarray(x, np.float64), np.asarray(ref, np.float64)
    return float(np.max(np.abs(x - ref) / np.abs(ref)))


# --------------------------------------------------------------------------- #
# Main.
# --------------------------------------------------------------------------- #


def _child(args):
    """Run in a process with two host devices; print one JSON line."""
    import jax

    demos, answers, cands = make_data(args)
    out, _ = run_ours(args, demos, answers, cands, devices=len(jax.devices()))
    print(json.dumps(out))


def main(argv=None):
    args = parse_args(argv)
    if args.child:
        return _child(args)

    import jax

    P, K, n_cvx = args.candidates, args.trajectories, args.cvxpy_candidates
    print(f"jax {jax.__version__}, device {jax.devices()[0].device_kind} {jax.devices()}, "
          f"{os.cpu_count()} CPUs, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    demos, answers, cands = make_data(args)
    print(f"archive: {demos.shape[0]} demonstrations, {args.constraints} constraints, D = {args.dim}; "
          f"{P} candidates x K = {K} trajectories ({2 * K} QPs per candidate), C = {C:g}, seed {args.seed}")

    child = None
    if not args.no_sharded:
        # First, before this process computes anything: the child has the cores to itself.
        cmd = [sys.executable, os.path.abspath(__file__), "--child"] + (argv if argv is not None else sys.argv[1:])
        env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + TWO_DEVICE_FLAG).strip())
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode:
            sys.exit(f"sharded child run failed:\n{proc.stderr}")
        child = json.loads(proc.stdout.strip().splitlines()[-1])
        print(f"sharded child run ({child['devices']} host devices): {time.perf_counter() - t0:.1f} s in all")

    ours, ranking = run_ours(args, demos, answers, cands)
    n_c = int(ranking.n_constraints)
    print(f"archive RankSVM: {n_c} constraints, best = demonstration {int(ranking.best)}, "
          f"F = {float(ranking.objective):.4g}, {int(np.sum(np.asarray(ranking.alpha) > 0))} support vectors")
    mean_steps, max_steps = iteration_stats(ranking, cands)
    print(f"FISTA steps per pair problem: mean {mean_steps:.0f}, max {max_steps} "
          f"(the vmapped batch of {2 * P * K} runs until the slowest stops)")

    # NumPy + cvxpy on the first candidates: the parametrised form (the baseline) in every setting,
    # then, for scale, problems built afresh for every QP with the baseline's solver.
    archive_rows = np.asarray(ranking.rows())[:n_c]
    u_best = np.asarray(ranking.best_vector())
    sub = cands[:n_cvx]
    cvx = aeus_cvxpy_parametrised(archive_rows, u_best, sub, CVXPY_SETTINGS)
    ref = cvx["Clarabel"]
    half = n_cvx // 2
    for name, r in cvx.items():
        wall = float(r["seconds"].sum())
        r["s_per_cand"] = wall / n_cvx
        r["err"] = (rel_err(r["value"], ref["value"]), rel_err(r["per"], ref["per"]))
        halves = (f"; first/second half of the candidates {r['seconds'][:half].mean() * 1e3:.0f} / "
                  f"{r['seconds'][half:].mean() * 1e3:.0f} ms") if half else ""
        print(f"NumPy + cvxpy {name}, rows as a cp.Parameter, warm_start=True: {r['s_per_cand'] * 1e3:.0f} "
              f"ms/candidate on {n_cvx} candidates ({r['s_per_cand'] / (2 * K) * 1e3:.1f} ms per QP, "
              f"{100 * r['in_solver'] / wall:.0f}% inside the solver{halves}); rel err vs Clarabel: AEUS "
              f"{r['err'][0]:.1e}, brackets {r['err'][1]:.1e}")
    ok = [n for n, r in cvx.items() if r["err"][0] <= BASELINE_ACCURACY]
    base_name = min(ok, key=lambda n: cvx[n]["s_per_cand"])
    base_rate = 1.0 / cvx[base_name]["s_per_cand"]
    extrapolated = n_cvx < P
    print(f"baseline: NumPy + cvxpy {base_name}, rows as a cp.Parameter (fastest of {', '.join(ok)} within "
          f"{BASELINE_ACCURACY:g} of Clarabel), {base_rate:.2f} candidates/s"
          + (f" -- an extrapolation: timed on {n_cvx} of the {P} candidates, its rate per candidate applied "
             f"to all" if extrapolated else f", timed on all {P} candidates"))
    n_fresh = min(n_cvx, args.fresh_candidates)
    _ranksvm_cvxpy(np.vstack([archive_rows, sub[0, 0] - u_best]).astype(np.float64), CVXPY_SETTINGS[base_name])
    v, b, wall, solver_s = aeus_cvxpy(archive_rows, u_best, sub[:n_fresh], CVXPY_SETTINGS[base_name])
    fresh = dict(value=v, per=b, s_per_cand=wall / n_fresh, solver_frac=solver_s / wall,
                 err=(rel_err(v, ref["value"][:n_fresh]), rel_err(b, ref["per"][:n_fresh])))
    print(f"NumPy + cvxpy {base_name}, a cp.Problem built for every QP (for scale, not the baseline): "
          f"{fresh['s_per_cand'] * 1e3:.0f} ms/candidate on {n_fresh} candidates "
          f"({100 * fresh['solver_frac']:.0f}% inside the solver); rel err vs Clarabel: AEUS "
          f"{fresh['err'][0]:.1e}, brackets {fresh['err'][1]:.1e}")

    rows = []
    labels = {"aeus": "april-jax `criteria.aeus`, jit, 1 device",
              "chunked": f"april-jax `criteria.aeus` in `lax.map` chunks of {CHUNK} candidates, jit, 1 device",
              "queue": "april-jax, AEUS on `ranksvm.solve_pairs` (work queue), jit, 1 device",
              "path": "april-jax `criteria.aeus(method=\"queue\", warm=\"path\")` (active-set path), jit, 1 device"}
    for key in ("aeus", "chunked", "queue", "path"):
        rows.append((labels[key], ours[key]))
    if child:
        n = child["devices"]
        rows.append((f"april-jax `criteria.aeus`, jit, batch sharded over {n} host devices (NamedSharding)",
                     child["aeus"]))
        rows.append((f"april-jax `criteria.aeus` in chunks of {CHUNK}, `shard_map` over {n} host devices",
                     child["chunked"]))
        rows.append((f"april-jax `criteria.aeus(method=\"queue\", warm=\"path\")`, `shard_map` over {n} host devices",
                     child["path"]))
    print()
    for label, r in rows:
        r["rate"] = P / r["run_s"]
        r["err"] = (rel_err(np.asarray(r["value"])[:n_cvx], ref["value"]),
                    rel_err(np.asarray(r["per"])[:n_cvx], ref["per"]))
        print(f"{label}: compile {r['compile_s']:.2f} s, best run {r['run_s'] * 1e3:.1f} ms for {P} "
              f"candidates -> {r['rate']:,.0f} candidates/s = {r['rate'] / base_rate:,.0f}x NumPy + cvxpy; "
              f"rel err vs Clarabel on {n_cvx}: AEUS {r['err'][0]:.1e}, brackets {r['err'][1]:.1e}; "
              f"not converged: {r['not_converged']} of {P}")
    if child:
        same = max(rel_err(child[k]["value"], ours["aeus"]["value"]) for k in ("aeus", "chunked", "path"))
        print(f"sharded vs 1 device, all {P} AEUS values: max rel diff {same:.1e}"
              + (f" ({child['pad']} candidates repeated to fill the devices, not counted)" if child["pad"] else ""))
    note = (f"cvxpy's rate extrapolated from {n_cvx} of the {P} candidates" if extrapolated
            else f"both on all {P} candidates")
    print(f"\nratio ours/cvxpy (`criteria.aeus` defaults on 1 device vs NumPy + cvxpy + {base_name}, rows as "
          f"a cp.Parameter, warm_start=True; {note}): {ours['aeus']['rate'] / base_rate:,.0f}x; with the "
          f"active-set path (warm=\"path\"): {ours['path']['rate'] / base_rate:,.0f}x")

    print()
    print(f"AEUS of {P} candidates x {K} trajectories, archive of {n_c} constraints, D = {args.dim}, "
          f"C = {C:g}; NumPy + cvxpy timed on {n_cvx} candidates"
          f"{' (its rates per candidate extrapolated)' if extrapolated else ''}; errors relative to cvxpy + Clarabel "
          f"on those; best of {args.repeats} runs; jax {jax.__version__}, CPU ({os.cpu_count()} cores), "
          f"load average {os.getloadavg()[0]:.2f}.")
    print()
    print("| implementation | candidates/s | ms per candidate | × NumPy+cvxpy | max rel. error (AEUS / brackets) |")
    print("|---|---:|---:|---:|---|")
    for name, r in cvx.items():
        rate = 1.0 / r["s_per_cand"]
        err = "reference" if name == "Clarabel" else f"{r['err'][0]:.1e} / {r['err'][1]:.1e}"
        tag = " (baseline)" if name == base_name else ""
        print(f"| NumPy + cvxpy + {name}{tag}, rows as a `cp.Parameter`, `warm_start=True`, 1 core | "
              f"{rate:.2f} | {1e3 / rate:,.0f} | {rate / base_rate:.2f} | {err} |")
    rate = 1.0 / fresh["s_per_cand"]
    print(f"| NumPy + cvxpy + {base_name}, a `cp.Problem` built per QP ({n_fresh} candidates), 1 core | "
          f"{rate:.2f} | {1e3 / rate:,.0f} | {rate / base_rate:.2f} | "
          f"{fresh['err'][0]:.1e} / {fresh['err'][1]:.1e} |")
    for label, r in rows:
        print(f"| {label} | {r['rate']:,.0f} | {1e3 / r['rate']:.3f} | {r['rate'] / base_rate:,.0f} | "
              f"{r['err'][0]:.1e} / {r['err'][1]:.1e} |")


if __name__ == "__main__":
    main()

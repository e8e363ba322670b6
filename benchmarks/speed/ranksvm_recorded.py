"""The headline of ``throughput_ranksvm.py``: AEUS pairs of recorded archives, every contender on the same problems.

The archives and candidates are ``data/pair_cases.npz`` (``pair_cases.py``;
recorded in the process if missing). april-jax's ``solve_pairs`` (the
active-set path, under one ``lax.map`` too, and the work queue) is timed
against cvxpy (Clarabel, the accuracy reference, and OSQP at two settings) and
OSQP called directly on the dual box QP; every objective is checked against
Clarabel's before any speed is printed. Imported by ``throughput_ranksvm.py``
(this folder); not a script of its own.
"""

from __future__ import annotations

import os
import time

import numpy as np


def rel_errors(values, reference):
    """(max, median) relative error of ``values`` against ``reference``, in float64."""
    values = np.asarray(values, np.float64)
    reference = np.asarray(reference, np.float64)
    err = np.abs(values - reference) / np.abs(reference)
    return float(err.max()), float(np.median(err))


def padded(n, multiple):
    """``n`` rounded up to a multiple of ``multiple``."""
    return -(-n // multiple) * multiple


# --------------------------------------------------------------------------- #
# AEUS pairs on recorded archives: every contender on the same problems.
# --------------------------------------------------------------------------- #

DEFAULT_CASES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "pair_cases.npz")
#: a cvxpy setting is a baseline only if its objectives are within this of Clarabel's
#: (or as close as ours, if ours are further off)
PAIR_ACCURACY = 1e-4
#: ours must agree with Clarabel to this before any speed is reported
PAIR_CHECK = 1e-3


def load_cases(args):
    """The recorded pair cases (``benchmarks/speed/pair_cases.py``) and where they came from."""
    import pair_cases  # beside this script (run as a script, its folder is importable)

    if args.record or not os.path.exists(args.cases):
        why = "--record" if args.record else f"{args.cases} not found"
        print(f"# recording pair cases ({why}{', --quick' if args.quick else ''}):")
        t0 = time.perf_counter()
        cases = pair_cases.record(quick=args.quick, seed=args.seed, log=print)
        print(f"# recorded in {time.perf_counter() - t0:.0f} s")
        if args.save_cases:
            pair_cases.save(args.save_cases, cases)
            print(f"# saved to {args.save_cases}")
        origin = "recorded in this process"
    else:
        cases = pair_cases.load(args.cases)
        origin = f"loaded from {os.path.relpath(args.cases)}"
        if args.quick:  # every group, half of its archives
            keep = []
            for g in dict.fromkeys(c.group for c in cases):
                cs = [c for c in cases if c.group == g]
                keep += cs[1::2] if len(cs) > 1 else cs
            cases = keep
            origin += " (--quick: half of each group's archives)"
    for line in pair_cases.summary(cases):
        print(f"#   {line}")
    return cases, origin


def _family(case):
    """Cases of one family are padded to one shape (one compile): the APRIL envs, and Fig. 1."""
    return "fig1" if case.group.startswith("fig1") else "april"


def _padded_case(case, t, dim, n):
    """A case's arrays zero-padded to ``t`` rows (masked), ``dim`` columns and ``n`` candidates.

    Zero columns and masked rows change no problem; padded candidates lie past ``count``
    and are not solved.
    """
    t0, d0 = case.rows.shape
    new = np.zeros((n, dim), np.float32)
    new[: len(case.candidates), :d0] = case.candidates - case.u_best[None]
    return (np.pad(case.rows, ((0, t - t0), (0, dim - d0))), np.pad(case.mask, (0, t - t0)),
            np.pad(case.alpha, (0, t - t0)), new, np.int32(len(case.candidates)))


def ours_on_cases(cases, C, tol, repeats, variants=("path", "path, lax.map", "queue")):
    """april-jax on every case: objectives (every case's plus problems, then every minus) and timings.

    ``path`` / ``queue``: ``solve_pairs(warm="path")`` / ``(warm="archive")``, one jitted
    call per archive (as a user scoring one archive's candidates calls it); ``path, lax.map``:
    one jitted call per family of archives, ``lax.map`` over them (as the loop maps over its
    runs). Run time is the median of ``repeats`` passes over all cases after a first pass
    (compile time: the first pass minus the median).
    """
    import jax
    import jax.numpy as jnp

    from april_jax.ranking import ranksvm

    def one(warm):
        def f(rows, mask, alpha, new, count):
            p = ranksvm.solve_pairs(rows, mask, alpha, new, C, tol=tol, warm=warm, count=count)
            return (p.plus.objective, p.minus.objective, p.plus.converged & p.minus.converged,
                    p.plus.iterations, p.minus.iterations)
        return f

    fns = {"path": (one("path"), False), "queue": (one("archive"), False),
           "path, lax.map": (lambda *xs: jax.lax.map(lambda x: one("path")(*x), xs), True)}
    families = list(dict.fromkeys(_family(c) for c in cases))
    order = [c for f in families for c in cases if _family(c) == f]
    per_case, stacked = [], {}
    for f in families:
        cs = [c for c in order if _family(c) == f]
        t = max(c.rows.shape[0] for c in cs)
        dim = max(c.rows.shape[1] for c in cs)
        n = padded(max(len(c.candidates) for c in cs), 8)
        arrays = [_padded_case(c, t, dim, n) for c in cs]
        per_case += [tuple(jnp.asarray(x) for x in xs) for xs in arrays]  # on the device before timing
        stacked[f] = tuple(jnp.asarray(np.stack(x)) for x in zip(*arrays))
    out = {}
    for name in variants:
        fn, mapped = jax.jit(fns[name][0]), fns[name][1]

        def run_all():
            if mapped:
                return jax.block_until_ready([fn(*stacked[f]) for f in families])
            return jax.block_until_ready([fn(*xs) for xs in per_case])

        t0 = time.perf_counter()
        res = run_all()
        first = time.perf_counter() - t0
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = run_all()
            times.append(time.perf_counter() - t0)
        run_s = float(np.median(times))
        if mapped:  # back to one tuple per case
            res = [tuple(np.asarray(x)[i] for x in r) for r in res for i in range(np.shape(r[0])[0])]
        fields = [[np.asarray(x)[: len(c.candidates)] for x in r] for c, r in zip(order, res)]
        plus, minus, conv, ip, im = (list(x) for x in zip(*fields))
        out[name] = {"compile_s": max(first - run_s, 0.0), "run_s": run_s, "best_s": min(times),
                     "objective": np.concatenate(plus + minus),
                     "converged": float(np.mean(np.concatenate(conv))),
                     "iterations": np.concatenate(ip + im)}
    return out, order


PAIR_CVXPY_SETTINGS = {
    "Clarabel": dict(solver="CLARABEL", warm_start=True),
    "OSQP, warm-started": dict(solver="OSQP", warm_start=True),
    "OSQP (eps 1e-6), warm-started": dict(solver="OSQP", warm_start=True, eps_abs=1e-6, eps_rel=1e-6,
                                          max_iter=200_000),
    "OSQP, cold": dict(solver="OSQP", warm_start=False),
}


def cvxpy_on_cases(cases, C, settings=PAIR_CVXPY_SETTINGS):
    """cvxpy on every case, one problem at a time: (P) with the rows a ``cp.Parameter``.

    Each setting has one problem per (real constraints t, D), canonicalised once before
    the timing (cvxpy's compile time, reported apart), then re-filled with a case's rows
    plus the new row. With ``warm_start=True`` cvxpy keeps the solver: OSQP starts from
    the previous solution (a case's plus problems run in a row, then its minus problems)
    and refactors only what changed; Clarabel reuses its workspace. The settings take
    turns case by case, so a change in the machine's load falls on all of them.
    Objectives in the order of :func:`ours_on_cases`: every case's plus problems, then
    every case's minus problems.
    """
    import cvxpy as cp

    problems = {name: {} for name in settings}

    def problem(name, t, dim):
        if (t, dim) not in problems[name]:
            rows = cp.Parameter((t + 1, dim))
            w = cp.Variable(dim)
            problems[name][t, dim] = (rows, cp.Problem(cp.Minimize(
                0.5 * cp.sum_squares(w) + C * cp.sum(cp.pos(1 - rows @ w)))))
        return problems[name][t, dim]

    out = {name: {"run_s": 0.0, "setup_s": 0.0, "plus": [], "minus": []} for name in settings}
    for name, kw in settings.items():  # canonicalise every shape first
        seen = set()
        for c in cases:
            a = c.rows[c.mask].astype(np.float64)
            if a.shape in seen:
                continue
            seen.add(a.shape)
            rows, prob = problem(name, *a.shape)
            rows.value = np.vstack([a, c.candidates[0] - c.u_best])
            t0 = time.perf_counter()
            prob.solve(**kw)
            out[name]["setup_s"] += time.perf_counter() - t0
    for c in cases:
        a = c.rows[c.mask].astype(np.float64)
        new = c.candidates.astype(np.float64) - c.u_best.astype(np.float64)
        for name, kw in settings.items():
            rows, prob = problem(name, *a.shape)
            t0 = time.perf_counter()
            for sign in ("plus", "minus"):
                vals = []
                for d in new if sign == "plus" else -new:
                    rows.value = np.vstack([a, d])
                    vals.append(prob.solve(**kw))
                    if prob.status not in ("optimal", "optimal_inaccurate"):
                        raise RuntimeError(f"cvxpy {name} on {c.source}: status {prob.status}")
                out[name][sign].append(np.asarray(vals))
            out[name]["run_s"] += time.perf_counter() - t0
    for r in out.values():
        r["objective"] = np.concatenate(r.pop("plus") + r.pop("minus"))
    return out


def osqp_dual_on_cases(cases, C, eps=(1e-5, 1e-7)):
    """OSQP called directly (no cvxpy) on the dual box QP, warm-started, one problem at a time.

    ``min ½ αᵀQα − Σα, 0 ≤ α ≤ C`` with ``Q = R Rᵀ`` for the rows ``R`` of a case plus
    the new row: one OSQP workspace per (t, setting), set up once (untimed); each problem
    updates ``Q``'s upper triangle (a dense pattern) and starts from the previous
    ``α``. The objective is the primal value at ``w = Rᵀα`` (as ``ranksvm`` reports it).
    What a careful user who skips the modelling layer writes. Same order as
    :func:`ours_on_cases`.
    """
    import osqp
    import scipy.sparse as sp

    out = {}
    for e in eps:
        name = f"OSQP direct, dual, eps {e:g}, warm-started"
        solvers, setup, run_s, plus, minus = {}, 0.0, 0.0, [], []

        def workspace(t1):
            if t1 not in solvers:
                iu = np.triu_indices(t1)
                pattern = sp.csc_matrix(np.triu(np.ones((t1, t1))))
                # csc data of the upper triangle, column by column: (row, col) with row <= col
                rows_, cols_ = pattern.nonzero()
                order = np.lexsort((rows_, cols_))
                m = osqp.OSQP()
                m.setup(P=pattern, q=-np.ones(t1), A=sp.identity(t1, format="csc"), l=np.zeros(t1),
                        u=np.full(t1, C), eps_abs=e, eps_rel=e, max_iter=200_000, polishing=False,
                        verbose=False)
                solvers[t1] = (m, (rows_[order], cols_[order]), iu)
            return solvers[t1]

        for c in cases:  # set up every shape first (untimed)
            t0 = time.perf_counter()
            workspace(int(c.mask.sum()) + 1)
            setup += time.perf_counter() - t0
        for c in cases:
            a = c.rows[c.mask].astype(np.float64)
            new = c.candidates.astype(np.float64) - c.u_best.astype(np.float64)
            m, (ri, ci), _ = workspace(a.shape[0] + 1)
            t0 = time.perf_counter()
            qa = a @ a.T
            for sign, sink in ((1.0, plus), (-1.0, minus)):
                vals = []
                for d in sign * new:
                    r = np.vstack([a, d])
                    q = np.empty((a.shape[0] + 1,) * 2)
                    q[:-1, :-1] = qa
                    q[-1, :] = q[:, -1] = r @ d
                    m.update(Px=q[ri, ci])
                    res = m.solve()
                    if res.info.status_val not in (1, 2):  # solved, solved inaccurate
                        raise RuntimeError(f"{name} on {c.source}: {res.info.status}")
                    w = r.T @ res.x
                    vals.append(0.5 * w @ w + C * np.sum(np.maximum(0.0, 1.0 - r @ w)))
                    m.warm_start(x=res.x, y=res.y)
                sink.append(np.asarray(vals))
            run_s += time.perf_counter() - t0
        out[name] = {"run_s": run_s, "setup_s": setup, "objective": np.concatenate(plus + minus)}
    return out


def recorded_pairs(args, tol):
    """The headline: AEUS pairs of recorded archives, april-jax against cvxpy on the same problems."""
    print()
    print("## AEUS pairs on recorded archives (the headline: the same problems for every contender)")
    cases, origin = load_cases(args)
    variants = ("path", "path, lax.map") + (("queue",) if args.all_variants else ())
    ours, cases = ours_on_cases(cases, args.C, tol, max(args.repeats, 3), variants)
    n = len(ours["path"]["objective"])
    print(f"# {len(cases)} archives, {n} pair problems ({n // 2} candidates x 2), {origin}")
    cvx = cvxpy_on_cases(cases, args.C)
    direct = osqp_dual_on_cases(cases, args.C)
    ref = cvx["Clarabel"]["objective"]
    for r in ours.values():
        r["err"] = rel_errors(r["objective"], ref)
    for name, r in list(cvx.items()) + list(direct.items()):
        r["err"] = rel_errors(r["objective"], ref) if name != "Clarabel" else (0.0, 0.0)
    # The answers first: every contender against cvxpy + Clarabel, on every problem.
    for name, r in ours.items():
        print(f"check: april-jax {name}: objectives vs cvxpy + Clarabel on all {n} problems: "
              f"rel err max {r['err'][0]:.1e}, median {r['err'][1]:.1e}; converged {r['converged']:.3f}")
    for name, r in list(cvx.items()) + list(direct.items()):
        if name != "Clarabel":
            who = name if name in direct else f"cvxpy + {name}"
            print(f"check: {who}: rel err vs Clarabel max {r['err'][0]:.1e}, median {r['err'][1]:.1e}")
    worst = max(r["err"][0] for r in ours.values())
    if worst > PAIR_CHECK:
        raise SystemExit(f"april-jax's pair objectives differ from cvxpy + Clarabel's by up to {worst:.1e} "
                         f"(> {PAIR_CHECK:g}): no speed is reported")
    bar = max(PAIR_ACCURACY, ours["path"]["err"][0])
    eligible = {k: v for k, v in cvx.items() if v["err"][0] <= bar}
    base = min(eligible, key=lambda k: eligible[k]["run_s"])
    base_rate = n / cvx[base]["run_s"]
    print(f"baseline: the fastest cvxpy setting within {bar:.1e} of Clarabel (max rel err): {base}")
    direct_ok = {k: v for k, v in direct.items() if v["err"][0] <= bar}
    direct_base = min(direct_ok, key=lambda k: direct_ok[k]["run_s"]) if direct_ok else None
    rows = []
    for name, r in cvx.items():
        rate = n / r["run_s"]
        rows.append((f"cvxpy + {name}, rows as a `cp.Parameter`, 1 core", rate, r["err"],
                     f"canonicalisation {r['setup_s']:.1f} s", "–"))
        print(f"cvxpy + {name}: {rate:,.0f} problems/s ({1e6 / rate:,.0f} us/problem; one pass over all {n}, "
              f"the settings taking turns by archive; "
              f"canonicalisation and first solves {r['setup_s']:.1f} s apart)")
    for name, r in direct.items():
        rate = n / r["run_s"]
        rows.append((f"{name}, 1 core", rate, r["err"], f"set-up {r['setup_s']:.1f} s", "–"))
        print(f"{name}: {rate:,.0f} problems/s ({1e6 / rate:,.0f} us/problem; one pass over all {n}; "
              f"within {bar:.1e} of Clarabel: {'yes' if name in direct_ok else 'no'})")
    labels = {"path": "april-jax `solve_pairs(warm=\"path\")`, one call per archive",
              "queue": "april-jax `solve_pairs(warm=\"archive\")`, one call per archive",
              "path, lax.map": "april-jax `solve_pairs(warm=\"path\")`, `lax.map` over the archives "
                               "(one call per shape)"}
    for name, r in ours.items():
        rate = n / r["run_s"]
        it = r["iterations"]
        rows.append((labels[name], rate, r["err"], f"compile {r['compile_s']:.1f} s",
                     f"{it.mean():.1f} / {it.max()}"))
        print(f"{labels[name]}: {rate:,.0f} problems/s ({1e6 / rate:,.1f} us/problem; median of "
              f"{max(args.repeats, 3)} passes, best {n / r['best_s']:,.0f}; "
              f"compile {r['compile_s']:.1f} s apart) = {rate / base_rate:,.0f}x cvxpy + {base}")
    print()
    print(f"AEUS pair problems of {len(cases)} recorded archives ({n} problems: "
          + "; ".join(f"{g} {sum(2 * len(c.candidates) for c in cases if c.group == g)}"
                      for g in dict.fromkeys(c.group for c in cases))
          + f"), C = {args.C:g}, {origin}; errors relative to cvxpy + Clarabel; one process, "
          f"{os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.2f}.")
    print()
    print("| solver | problems/s | µs/problem | × baseline | rel. error max / median | set-up "
          "| FISTA steps mean / max |")
    print("|---|---:|---:|---:|---|---|---|")
    for label, rate, e, setup, it in rows:
        tag = " (baseline)" if label.startswith(f"cvxpy + {base},") else ""
        print(f"| {label}{tag} | {rate:,.0f} | {1e6 / rate:,.1f} | {rate / base_rate:,.1f} | "
              f"{e[0]:.1e} / {e[1]:.1e} | {setup} | {it} |")
    headline = n / ours["path"]["run_s"] / base_rate
    if direct_base:
        print(f"for scale, without cvxpy: april-jax path (one call per archive) = "
              f"{direct[direct_base]['run_s'] / ours['path']['run_s']:,.0f}x {direct_base}, "
              f"the same problems")
    return (f"HEADLINE: AEUS pairs, april-jax active-set path (solve_pairs(warm=\"path\"), one call per "
            f"archive) vs cvxpy + {base}, the same {n} pair problems from {len(cases)} recorded archives "
            f"(mountain car, cancer, Fig. 1), answers within {ours['path']['err'][0]:.1e} of Clarabel: "
            f"{headline:,.0f}x (under one lax.map over the archives: "
            f"{n / ours['path, lax.map']['run_s'] / base_rate:,.0f}x)")

"""Fig. 1 of the paper: the artificial active-ranking study (docs/design.md §6).

For each dimension d and each run: a target ``w*`` uniform on the L2 unit
sphere, a fixed pool S of 1000 points uniform on the L1 unit sphere (normalised
Laplace draws; ``--pool simplex``: Dirichlet(1), the ablation), a first point
``u_0`` of S drawn at random. Each iteration a criterion picks a point of S not
queried yet, the noiseless expert compares it with ``u_best`` using ``w*``, the
constraint joins the archive, and the performance is ``⟨u_best, w*⟩``.

Criteria: AEUS (Eq. (ct), ``april_jax.ranking.criteria.aeus`` over the pool), eEUS (10,000
hit-and-run samples of the version space, ``april_jax.ranking.version_space``), Random,
Max-Coord (largest L∞ norm, without replacement). Runs are batched with vmap;
the iteration is jitted once per (method, dimension).

EUBO and Thompson (issue 21, ``april_jax.ranking.bayes``; not in the default
``--methods``, run them with ``--methods EUBO Thompson --resume`` onto the same
``--out``): each iteration fits the Laplace posterior N(μ, Σ) of the run's
ranking once (logistic comparisons, Gaussian prior, bayes' default σ_p = 1
and s = 0.1: a tiny d = 10 pilot of σ_p / s = 3.3, 10, 33, 100 found the
default ratio 10 no worse than the others for these unit vectors, so there
is no flag for them). EUBO picks the unqueried point of largest E[max(⟨w, u⟩, ⟨w, u_best⟩)]
in closed form, ranked by its ``log_improvement`` (no float32 ties far below
the best). Thompson draws one w̃ from the posterior, its key the run's key
of that iteration (the same chain of splits as Random's), and picks the
unqueried point of largest ⟨w̃, u⟩. Same w*, pool and first point per run as
the others. With ``--resume`` the results.csv, timing.json, figure and tables
also keep the other methods' finished parts already in ``OUT/partial/`` (same
settings), so the new methods join a finished study.

    python benchmarks/paper/fig1_artificial.py                       # the full study
    python benchmarks/paper/fig1_artificial.py --dims 10 --runs 11 --iterations 30
    python benchmarks/paper/fig1_artificial.py --methods EUBO Thompson --resume   # issue 21's two

Writes ``OUT/results.csv`` (tidy: ``method,dim,run,iteration,value,rescaled``,
iteration = comparisons made so far, from 1; rescaled = the value rescaled by
the run's pool range), ``OUT/timing.json`` (each part's seconds) and ``OUT/fig1.png`` (one panel per
dimension, mean with a band from the 25th to the 75th percentile), prints a
summary table and the wall time.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
import time

import jax
import numpy as np

from april_jax import use_compile_cache, use_host_devices
from april_jax.studies import report, tables
from april_jax.studies.fig1 import ALL_METHODS, BAYES_METHODS, METHODS, POOL_SIZE, run_method


def _partial_path(out, method, dim):
    return os.path.join(out, "partial", f"{method}_d{dim}.npz")


def save_partial(out, method, dim, values, span, seconds, settings):
    """One finished (method, dimension), atomically (``--resume`` reads it back)."""
    report.save_npz_atomic(_partial_path(out, method, dim), values=values, lo=span[0], hi=span[1],
                           seconds=np.float64(seconds),
                           settings=np.array(json.dumps(settings, sort_keys=True)))


def load_partial(out, method, dim, settings):
    """A finished (method, dimension) of the same settings, or None."""
    path = _partial_path(out, method, dim)
    if not os.path.exists(path):
        return None
    with np.load(path, allow_pickle=False) as z:
        if json.loads(str(z["settings"])) != settings:
            raise SystemExit(f"--resume: {path} was written with other settings "
                             f"({str(z['settings'])}); use another --out or drop --resume")
        return (z["values"], (z["lo"], z["hi"])), float(z["seconds"])


def _progress(total):
    try:
        from tqdm import tqdm
    except ImportError:
        done = [0]

        def tick(n):
            done[0] += n
            if done[0] % max(1, total // 20) == 0 or done[0] == total:
                print(f"  {done[0]}/{total} iterations", file=sys.stderr, flush=True)
        return tick, lambda: None
    bar = tqdm(total=total, unit="it", desc="fig1", file=sys.stderr)
    return bar.update, bar.close


def write_csv(path, rows):
    """The tidy rows (header :data:`tables.FIG1_COLUMNS`), atomically (fsynced)."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(tables.FIG1_COLUMNS)
    w.writerows(rows)
    report.write_text_atomic(path, buf.getvalue())


def plot(path, results, dims, methods):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(dims)
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 4 * rows), squeeze=False)
    for ax, dim in zip(axes.flat, dims):
        for method in methods:
            v = results[(method, dim)][0]
            x = np.arange(1, v.shape[1] + 1)
            mean = v.mean(0)
            lo, hi = np.percentile(v, [25, 75], axis=0)
            line, = ax.plot(x, mean, label=method)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15)
        ax.set(title=f"d = {dim}", xlabel="pairwise comparisons", ylabel="⟨u_best, w*⟩")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(f"Artificial active ranking (mean, 25–75 % band, {results[(methods[0], dims[0])][0].shape[0]} runs)")
    fig.tight_layout()
    report.save_figure(fig, path, dpi=110)


def _rescaled(results, method, dim):
    v, (lo, hi) = results[(method, dim)]
    return (v - lo[:, None]) / (hi - lo)[:, None]


def main(argv=None, *, host_devices: bool = False):
    """The study; ``host_devices``: first ask for ``--devices`` host devices
    (the command line does; JAX must not have started yet)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dims", type=int, nargs="+", default=[10, 20, 50, 100])
    ap.add_argument("--runs", type=int, default=101)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/fig1")
    ap.add_argument("--pool", choices=["l1", "simplex"], default="l1")
    ap.add_argument("--methods", nargs="+", choices=ALL_METHODS, default=list(METHODS),
                    help=f"default: the paper's {' '.join(METHODS)}; also {' '.join(BAYES_METHODS)} (issue 21)")
    ap.add_argument("--warm", choices=["path", "archive"], default="path",
                    help="AEUS pair solves: the active-set path (default) or FISTA from the archive's solution")
    ap.add_argument("--devices", type=int, default=os.cpu_count() or 1,
                    help="host devices to split the runs over (default: one per CPU core; set before JAX starts)")
    ap.add_argument("--resume", action="store_true",
                    help="keep the (method, dimension) results already in OUT/partial/ and run the rest")
    args = ap.parse_args(argv)
    if args.devices < 1:
        ap.error(f"--devices must be >= 1, got {args.devices}")
    for name in ("runs", "iterations"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.iterations >= POOL_SIZE:
        ap.error(f"--iterations must be < the pool size {POOL_SIZE}, got {args.iterations}")
    for d in args.dims:
        if d < 2:
            ap.error(f"--dims must be >= 2, got {d}")
    if host_devices:
        use_host_devices(args.devices)
    os.makedirs(args.out, exist_ok=True)
    use_compile_cache()

    settings = {"runs": args.runs, "iterations": args.iterations, "seed": args.seed, "pool": args.pool,
                "warm": args.warm}
    t_start = time.perf_counter()
    results, timing, todo = {}, {}, []
    for dim in args.dims:
        for method in args.methods:
            done = load_partial(args.out, method, dim, settings) if args.resume else None
            if done is None:
                todo.append((method, dim))
            else:
                results[(method, dim)], timing[(method, dim)] = done
    extra = []  # other methods' finished parts, kept in the outputs with --resume
    if args.resume:
        print(f"--resume: {len(results)} of {len(results) + len(todo)} (method, dimension) parts "
              f"already in {os.path.join(args.out, 'partial')}", file=sys.stderr)
        for method in ALL_METHODS:
            if method in args.methods:
                continue
            parts = {d: load_partial(args.out, method, d, settings) for d in args.dims}
            if all(p is not None for p in parts.values()):
                extra.append(method)
                for d, (res, sec) in parts.items():
                    results[(method, d)], timing[(method, d)] = res, sec
        if extra:
            print(f"--resume: also keeping {' '.join(extra)} from {os.path.join(args.out, 'partial')}",
                  file=sys.stderr)
    methods = list(args.methods) + extra
    tick, close = _progress(len(todo) * args.iterations)
    for method, dim in todo:
        keys = jax.random.split(jax.random.fold_in(jax.random.key(args.seed), dim), args.runs)
        t0 = time.perf_counter()
        results[(method, dim)] = run_method(method, dim, keys, iterations=args.iterations, pool=args.pool,
                                            warm=args.warm, progress=tick)
        timing[(method, dim)] = time.perf_counter() - t0
        save_partial(args.out, method, dim, *results[(method, dim)], timing[(method, dim)], settings)
    close()
    wall = time.perf_counter() - t_start
    results = {(m, d): results[(m, d)] for d in args.dims for m in methods}  # table order

    rows = []
    for (method, dim), (v, _) in results.items():
        r = _rescaled(results, method, dim)
        for run in range(v.shape[0]):
            for it in range(v.shape[1]):
                rows.append((method, dim, run, it + 1, f"{v[run, it]:.6g}", f"{r[run, it]:.6g}"))
    write_csv(os.path.join(args.out, "results.csv"), rows)
    report.write_text_atomic(os.path.join(args.out, "timing.json"), json.dumps(
        {"parts": [[m, d, round(timing[(m, d)], 1)] for (m, d) in results], "wall_s": round(wall, 1),
         "devices": len(jax.devices()), "cpus": os.cpu_count()}, indent=1) + "\n")
    try:
        plot(os.path.join(args.out, "fig1.png"), results, args.dims, methods)
        wrote_png = True
    except ImportError:
        wrote_png = False

    # The tables are read back from the files just written (as the docs' generated blocks are).
    written = tables.load_fig1(args.out)
    print(f"\nFig. 1 reproduction: pool {args.pool}, {args.runs} runs, {args.iterations} comparisons, seed {args.seed}")
    print("mean of (⟨u_best, w*⟩ − pool min) / (pool max − pool min), ± standard error, after n comparisons\n")
    print(tables.fig1_summary_table(written))
    if set(METHODS) <= set(methods):
        print("\nThe paper's claims, as paired differences of the rescaled values (mean ± s.e. over runs):")
        print("  AEUS − eEUS near 0 at every d (AEUS approximates EUS), AEUS degrading gracefully with d;")
        print("  AEUS − Random shrinking as d grows (Random catches up);")
        print("  Max-Coord − AEUS near or above 0 early at small d, and falling as d grows.\n")
        print(tables.fig1_claims_table(written))
    print(f"\nwall time {wall:.1f} s on {len(jax.devices())} {jax.devices()[0].platform} device(s) "
          f"({os.cpu_count()} CPUs); the parts' own times (the time column, from the run that computed "
          f"each) add up to {sum(timing.values()):.1f} s")
    png = f" and {os.path.join(args.out, 'fig1.png')}" if wrote_png else ""
    print(f"wrote {os.path.join(args.out, 'results.csv')}" + png)


if __name__ == "__main__":
    main(sys.argv[1:], host_devices=True)

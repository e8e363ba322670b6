"""Fig. 1 of the paper: the artificial active-ranking study (SPEC §6).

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

    python benchmarks/fig1_artificial.py                       # the full study
    python benchmarks/fig1_artificial.py --dims 10 --runs 11 --iterations 30
    python benchmarks/fig1_artificial.py --methods EUBO Thompson --resume   # issue 21's two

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
from typing import NamedTuple

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _devices import set_host_devices  # noqa: E402  (before JAX starts)

if __name__ == "__main__":
    set_host_devices(sys.argv[1:])

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from april_jax.ranking import archive as A  # noqa: E402
from april_jax.ranking import bayes  # noqa: E402
from april_jax.ranking import criteria  # noqa: E402
from april_jax.ranking import version_space as V  # noqa: E402
from april_jax.studies import report  # noqa: E402

import tables  # noqa: E402  (benchmarks/tables.py: the tables, generated from results.csv)

METHODS = ("AEUS", "eEUS", "Random", "Max-Coord")
"""The paper's criteria: the default ``--methods``."""
BAYES_METHODS = ("EUBO", "Thompson")
"""Issue 21's Bayesian criteria (``april_jax.ranking.bayes``), by ``--methods``."""
ALL_METHODS = METHODS + BAYES_METHODS
POOL_SIZE = 1000


class RunState(NamedTuple):
    ranking: A.Ranking
    queried: jax.Array  # (M,) bool
    best: jax.Array  # () int32, pool index of u_best
    samples: jax.Array  # (N, d) version-space samples (eEUS only; else (1, d))
    key: jax.Array


def make_problem(key, dim, pool):
    """w* (d,) uniform on the L2 sphere; S (M, d) on the L1 sphere or simplex."""
    k_w, k_s = jax.random.split(key)
    w = jax.random.normal(k_w, (dim,))
    w = w / jnp.linalg.norm(w)
    if pool == "l1":
        s = jax.random.laplace(k_s, (POOL_SIZE, dim))
        s = s / jnp.sum(jnp.abs(s), axis=1, keepdims=True)
    else:
        s = jax.random.dirichlet(k_s, jnp.ones(dim), (POOL_SIZE,))
    return w, s


def init_state(key, pool, iterations, num_samples, with_samples):
    k0, k_ball, k_run = jax.random.split(key, 3)
    first = jax.random.randint(k0, (), 0, POOL_SIZE)
    dim = pool.shape[1]
    ranking = A.add(A.init_ranking(iterations + 1, dim), pool[first], jnp.bool_(False))
    samples = (V.uniform_ball(k_ball, num_samples, dim) if with_samples
               else jnp.zeros((1, dim), jnp.float32))
    return RunState(ranking, jnp.zeros(POOL_SIZE, bool).at[first].set(True),
                    first.astype(jnp.int32), samples, k_run)


def _pick(scores, queried):
    """The unqueried index of largest score; NaN and ±inf scores rank lowest but above queried ones."""
    low = jnp.finfo(scores.dtype).min
    scores = jnp.where(jnp.isfinite(scores), scores, low)
    return jnp.argmax(jnp.where(queried, -jnp.inf, scores)).astype(jnp.int32)


def make_step(method, sampler, warm="path"):
    """One comparison for one run: choose, ask the expert, update."""

    def step(state: RunState, w_star, pool):
        key, k_sel, k_vs = jax.random.split(state.key, 3)
        u_best = pool[state.best]
        samples = state.samples
        if method == "AEUS":
            scores = criteria.aeus(state.ranking, pool[:, None, :], method="queue", warm=warm).value
            idx = jnp.argmax(jnp.where(state.queried, -jnp.inf, scores)).astype(jnp.int32)
        elif method == "eEUS":
            vs = V.sample_version_space(k_vs, state.ranking.rows(), state.ranking.mask,
                                        samples, sampler)
            samples = vs.samples
            idx = V.select_eeus(samples, pool, u_best, state.queried)
        elif method == "Random":
            idx = V.select_random(k_sel, state.queried)
        elif method == "EUBO":
            post = bayes.laplace(state.ranking)  # once per iteration, shared by the pool
            scores = bayes.eubo(state.ranking, pool[:, None, :], posterior=post).log_improvement
            idx = _pick(scores, state.queried)
        elif method == "Thompson":
            post = bayes.laplace(state.ranking)
            idx = _pick(bayes.thompson(state.ranking, pool[:, None, :], k_sel, posterior=post),
                        state.queried)
        else:
            idx = V.select_max_coord(pool, state.queried)
        u = pool[idx]
        new_wins = u @ w_star > u_best @ w_star
        ranking = A.add(state.ranking, u, new_wins)
        best = jnp.where(new_wins, idx, state.best).astype(jnp.int32)
        new = RunState(ranking, state.queried.at[idx].set(True), best, samples, key)
        return new, pool[best] @ w_star

    return step


def run_method(method, dim, args, keys, progress):
    """All runs of one (method, dimension): ``values`` (runs, iterations) and the pools' span.

    The runs are split over the host devices (``shard_map``; padded with
    copies of the last run to a multiple of the device count, dropped after);
    each device goes through its runs one at a time or in small vmapped groups.
    """
    runs = len(keys)
    devices = jax.devices()
    pad = (-runs) % len(devices)
    keys_padded = jnp.concatenate([keys, jnp.repeat(keys[-1:], pad, axis=0)]) if pad else keys
    problems = jax.vmap(lambda k: make_problem(k, dim, args.pool))(keys_padded)
    w_star, pools = problems
    sampler = V.SamplerConfig()
    with_samples = method == "eEUS"
    init = jax.jit(jax.vmap(lambda k, p: init_state(
        jax.random.fold_in(k, 1), p, args.iterations, sampler.num_samples, with_samples)))
    state = init(keys_padded, pools)
    one = make_step(method, sampler, args.warm)
    if method == "eEUS":
        # Runs in small groups: a (runs x samples x pool) batch falls out of
        # cache; lax.map over groups of 4 was 2x faster than one vmap.
        local = lambda s, w, p: jax.lax.map(lambda x: one(*x), (s, w, p), batch_size=4)  # noqa: E731
    elif method == "AEUS":
        # One run at a time, each through the solver's work queue: 7x faster
        # than vmapped chunks over runs (most pair problems converge at once).
        local = lambda s, w, p: jax.lax.map(lambda x: one(*x), (s, w, p))  # noqa: E731
    elif method in ("EUBO", "Thompson"):
        # One run at a time as well: vmapped, the Laplace fit's batched
        # Cholesky inside shard_map stalled on two host devices (as the batched
        # eigendecomposition of CMA-ES did in the loop).
        local = lambda s, w, p: jax.lax.map(lambda x: one(*x), (s, w, p))  # noqa: E731
    else:
        local = jax.vmap(one)
    if len(devices) > 1:
        mesh = jax.make_mesh((len(devices),), ("runs",), axis_types=(jax.sharding.AxisType.Explicit,))
        spec = jax.sharding.PartitionSpec("runs")
        # check_vma=False: the solvers build loop carries from constants (replicated)
        # that become per-run values; every run is independent, so nothing is lost.
        local = jax.shard_map(local, mesh=mesh, in_specs=(spec, spec, spec), out_specs=(spec, spec),
                              check_vma=False)
        sharding = jax.sharding.NamedSharding(mesh, spec)
        state, w_star, pools = jax.device_put((state, w_star, pools), sharding)
    step = jax.jit(local)
    values = np.zeros((runs + pad, args.iterations), np.float32)
    for it in range(args.iterations):
        state, value = step(state, w_star, pools)
        values[:, it] = np.asarray(value)
        progress(1)
    scores = np.asarray(pools) @ np.asarray(w_star)[:, :, None]  # (runs, M, 1)
    span = (scores.min(axis=(1, 2))[:runs], scores.max(axis=(1, 2))[:runs])
    return values[:runs], span


def _partial_path(out, method, dim):
    return os.path.join(out, "partial", f"{method}_d{dim}.npz")


def save_partial(out, method, dim, values, span, seconds, settings):
    """One finished (method, dimension), atomically (``--resume`` reads it back)."""
    path = _partial_path(out, method, dim)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp.npz"
    np.savez(tmp, values=values, lo=span[0], hi=span[1], seconds=np.float64(seconds),
             settings=np.array(json.dumps(settings, sort_keys=True)))
    os.replace(tmp, path)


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
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def _rescaled(results, method, dim):
    v, (lo, hi) = results[(method, dim)]
    return (v - lo[:, None]) / (hi - lo)[:, None]


def main(argv=None):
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
    os.makedirs(args.out, exist_ok=True)
    from april_jax.cli.main import _compile_cache
    _compile_cache()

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
        results[(method, dim)] = run_method(method, dim, args, keys, tick)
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
    print(f"wrote {os.path.join(args.out, 'results.csv')}" + (f" and {os.path.join(args.out, 'fig1.png')}" if wrote_png else ""))


if __name__ == "__main__":
    main()

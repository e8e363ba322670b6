"""Fig. 1's protocol with BoTorch's EUBO side by side with ours (issue 21, item 3).

The same runs as ``benchmarks/paper/fig1_artificial.py``: for run r of dimension d,
the same target ``w*``, pool S (1000 points on the L1 unit sphere) and first
point ``u_0``, derived from the study's key exactly as its ``main`` and
``run_method`` do (``fold_in(key(seed), d)`` split into the study's run count,
then ``make_problem`` and ``init_state``, from :mod:`april_jax.studies.fig1`). Each
iteration a criterion picks an unqueried pool point u, the noiseless expert
compares it with ``u_best`` using ``w*``, and the performance is
``⟨u_best, w*⟩`` after n comparisons (n = 1, 2, …, as results.csv's
``iteration``).

Ours: method EUBO of the Fig. 1 study (``april_jax.ranking.bayes``: Laplace posterior
of a linear utility, logistic comparisons, closed-form EUBO), read from
``--fig1``'s results.csv, and recomputed here with the module's jitted
``make_step("EUBO")`` to time it (compile apart, one run at a time) and to
check that the values agree with the file.

BoTorch: ``PairwiseGP`` fitted by ``fit_gpytorch_mll`` on
``PairwiseLaplaceMarginalLogLikelihood`` (float64, as BoTorch recommends), on
the queried points and their comparisons (winner index, loser index), refitted
from scratch each iteration; then ``AnalyticExpectedUtilityOfBestOption`` with
``previous_winner = u_best`` scores every unqueried pool point and the argmax
is queried. Kernels: ``linear`` = ``ScaleKernel(LinearKernel())``, the
analogue of our linear utility (PairwiseGP requires a ScaleKernel), with the
LinearKernel's variance fixed at 1 and the outputscale given the prior and
bounds of PairwiseGP's default (SmoothedBox(0.01, 100), in [0.005, 200]);
``rbf`` = PairwiseGP's default covariance, ``ScaleKernel(RBFKernel(ARD))``
with its Gamma(2.4, 2.7) lengthscale prior and that outputscale prior. The
inputs are used as they are (coordinates in [-1, 1], no input transform). A
fit whose every restart fails (``ModelFittingError``) is counted and the
model kept at its initial hyperparameters. The first query has no comparison to fit (PairwiseGP can neither be
built on zero comparisons nor give a prior-only posterior to the EUBO), so it
takes the prior's EUBO against ``u_0``: with a constant prior mean that is
``σ φ(0)``, σ² the prior variance of ``f(u) − f(u_0)`` under the kernel at its
initial hyperparameters; it is the point farthest from ``u_0`` for both
kernels, as it is for ours. Time per query = model build + fit + acquisition
(BoTorch) or one jitted step (ours), over queries 2 to n (the ones that fit);
ours is timed on each run just before BoTorch's run (the load of a shared
machine drifts), and the BoTorch/ours ratio is of those medians. Torch is
seeded per run (fit_gpytorch_mll's restarts draw from the priors).

    python benchmarks/paper/fig1_botorch.py                        # d = 10 20, 21 runs x 30, both kernels
    python benchmarks/paper/fig1_botorch.py --dims 10 --runs 2 --iterations 5
    python benchmarks/paper/fig1_botorch.py --resume               # keep OUT/partial's finished runs
    taskset -c 1 python benchmarks/paper/fig1_botorch.py           # a machine shared with another job

On a 2-core machine shared with another job, our step at d = 20 took either
1.7 ms or 8 ms per call (XLA's CPU runtime waking worker threads on a busy
core); pinned to one core (``taskset``) it was 1.7 ms throughout. Torch is on
one thread anyway, so pinning puts both on the same footing.

Needs the ``botorch`` extra (``pip install -e ".[botorch]"``): torch is heavy,
so the extra is not in ``all``. Torch runs on one thread (``set_num_threads(1)``),
XLA with ``--xla_cpu_multi_thread_eigen=false`` unless ``XLA_FLAGS`` is set.

Writes ``OUT/results.csv`` (tidy: ``method,kernel,dim,run,iteration,value``;
method ``april_jax`` (kernel ``linear``, from ``--fig1``) or ``botorch``),
``OUT/timing.json``, ``OUT/fig1_botorch.png`` if matplotlib is present, and a
checkpoint per (d, kernel) in ``OUT/partial/`` after each run.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
import time
import warnings

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")  # XLA's Eigen ops on one thread

import jax
import numpy as np

from april_jax.ranking import version_space as V
from april_jax.studies import fig1 as F  # make_problem, init_state, make_step: the Fig. 1 protocol
from april_jax.studies import report

KERNELS = ("linear", "rbf")
COUNTS = (5, 10, 15, 20, 25, 30)
"""The comparison counts the tables report (those ≤ ``--iterations``)."""
TARGET_DIMS = (10, 20)
TARGET_RATIO = 30.0
SAME = 5e-6
"""Values this close are the same u_best: the file keeps 6 significant digits of a float32."""
COLUMNS = ("method", "kernel", "dim", "run", "iteration", "value")
INSTALL = 'pip install -e ".[botorch]"   (torch, gpytorch and botorch; not in the "all" extra)'


# ----------------------------------------------------------------------------- the study's file


def read_fig1(path: str) -> tuple[dict, dict]:
    """EUBO's values of the Fig. 1 study: ``{d: (runs, iterations) float64}`` and its settings per d.

    The settings (seed, pool, run count, ranking capacity) come from the
    study's ``partial/EUBO_d{d}.npz`` where present, else the study's defaults
    with the file's run and iteration counts.
    """
    csv_path = os.path.join(path, "results.csv")
    if not os.path.exists(csv_path):
        raise SystemExit(f"--fig1: no {csv_path}; run benchmarks/paper/fig1_artificial.py "
                         f"--methods EUBO --out {path} first")
    cells: dict[int, dict[tuple[int, int], float]] = {}
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            if row["method"] == "EUBO":
                cells.setdefault(int(row["dim"]), {})[(int(row["run"]), int(row["iteration"]))] = float(row["value"])
    values, settings = {}, {}
    for d, c in cells.items():
        runs = 1 + max(r for r, _ in c)
        iterations = max(i for _, i in c)
        v = np.full((runs, iterations), np.nan)
        for (r, i), x in c.items():
            v[r, i - 1] = x
        values[d] = v
        st = {"seed": 0, "pool": "l1", "runs": runs, "iterations": iterations}
        part = os.path.join(path, "partial", f"EUBO_d{d}.npz")
        if os.path.exists(part):
            with np.load(part, allow_pickle=False) as z:
                st.update(json.loads(str(z["settings"])))
        settings[d] = st
    return values, settings


def check_args(ap: argparse.ArgumentParser, args, values: dict) -> None:
    """Bad input → ``ap.error`` naming the flag and its allowed range (before any torch work)."""
    if not values:
        ap.error(f"--fig1: {args.fig1}/results.csv has no EUBO rows; run fig1_artificial.py "
                 f"--methods EUBO --resume --out {args.fig1}")
    avail = sorted(values)
    for d in args.dims:
        if d not in values:
            ap.error(f"--dims: {d} has no EUBO results in {args.fig1}/results.csv; allowed: "
                     f"{' '.join(map(str, avail))}")
    runs = min(values[d].shape[0] for d in args.dims)
    if not 1 <= args.runs <= runs:
        ap.error(f"--runs must be in 1..{runs} (the runs in {args.fig1}/results.csv), got {args.runs}")
    its = min(values[d].shape[1] for d in args.dims)
    if not 1 <= args.iterations <= its:
        ap.error(f"--iterations must be in 1..{its} (the comparisons in {args.fig1}/results.csv), "
                 f"got {args.iterations}")
    for d in args.dims:
        if np.isnan(values[d][:args.runs, :args.iterations]).any():
            ap.error(f"--fig1: {args.fig1}/results.csv lacks some EUBO rows at d = {d}")


# ----------------------------------------------------------------------------- the runs' problems


def problems(dim: int, st: dict, runs: int, capacity: int | None = None):
    """The first ``runs`` runs' (w*, pool, first index, init state) as the study made them.

    Mirrors fig1_artificial: the keys split into the study's run count
    (``st["runs"]``), ``make_problem`` and ``init_state`` vmapped over them,
    the ranking's capacity the study's ``iterations + 1`` unless ``capacity``.
    """
    its = st["iterations"] if capacity is None else capacity - 1
    keys = jax.random.split(jax.random.fold_in(jax.random.key(st["seed"]), dim), st["runs"])
    w_star, pools = jax.vmap(lambda k: F.make_problem(k, dim, st["pool"]))(keys)
    init = jax.jit(jax.vmap(lambda k, p: F.init_state(
        jax.random.fold_in(k, 1), p, its, V.SamplerConfig().num_samples, False)))
    state = init(keys, pools)
    take = lambda tree, r: jax.tree.map(lambda x: x[r], tree)  # noqa: E731
    return [(np.asarray(w_star[r]), np.asarray(pools[r]), int(state.best[r]), take(state, r))
            for r in range(runs)]


def time_ours(probs, iterations: int, step=None):
    """Our EUBO, one jitted step (compiled apart), run by run: values (runs, T), seconds per step, compile s.

    ``step``: a jitted step already compiled (to time it again; compile 0).
    """
    compile_s = 0.0
    if step is None:
        step = jax.jit(F.make_step("EUBO", V.SamplerConfig()))
        _, _, _, s0 = probs[0]
        t0 = time.perf_counter()
        jax.block_until_ready(step(s0, probs[0][0], probs[0][1]))  # compile (and one call)
        compile_s = time.perf_counter() - t0
    values = np.zeros((len(probs), iterations))
    seconds = np.zeros((len(probs), iterations))
    for r, (w, pool, _, state) in enumerate(probs):
        w, pool = jax.device_put(w), jax.device_put(pool)
        for it in range(iterations):
            t0 = time.perf_counter()
            state, v = step(state, w, pool)
            v.block_until_ready()
            seconds[r, it] = time.perf_counter() - t0
            values[r, it] = float(v)
    return values, seconds, compile_s, step


# ----------------------------------------------------------------------------- BoTorch


def _botorch():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit.script's FutureWarning at gpytorch's import
        import botorch
        import gpytorch
        import torch
        from botorch.acquisition.preference import AnalyticExpectedUtilityOfBestOption
        from botorch.exceptions.errors import ModelFittingError
        from botorch.fit import fit_gpytorch_mll
        from botorch.models.pairwise_gp import PairwiseGP, PairwiseLaplaceMarginalLogLikelihood
        from gpytorch.constraints import Interval
        from gpytorch.kernels import LinearKernel, ScaleKernel
        from gpytorch.priors import SmoothedBoxPrior
    torch.set_num_threads(1)
    return dict(torch=torch, botorch=botorch, gpytorch=gpytorch, EUBO=AnalyticExpectedUtilityOfBestOption,
                fit=fit_gpytorch_mll, PairwiseGP=PairwiseGP, MLL=PairwiseLaplaceMarginalLogLikelihood,
                LinearKernel=LinearKernel, ScaleKernel=ScaleKernel, Interval=Interval,
                SmoothedBoxPrior=SmoothedBoxPrior, ModelFittingError=ModelFittingError)


def _covar(bt, kernel):
    """``linear``: ScaleKernel(LinearKernel), see the docstring; ``rbf``: None, i.e. PairwiseGP's default.

    The linear kernel's own variance is fixed at 1 so that the outputscale
    alone scales it (fitted with both, the product is not identifiable and
    L-BFGS's line search failed on every restart: ModelFittingError at d = 10,
    run 0, 29 comparisons); the outputscale takes the prior and the bounds of
    PairwiseGP's default kernel.
    """
    if kernel != "linear":
        return None
    lin = bt["LinearKernel"]()
    lin.variance = 1.0
    lin.raw_variance.requires_grad_(False)
    return bt["ScaleKernel"](lin, outputscale_prior=bt["SmoothedBoxPrior"](a=1e-2, b=1e2),
                             outputscale_constraint=bt["Interval"](0.5e-2, 2e2, initial_value=1.0))


def botorch_run(bt, kernel: str, w_star, pool, first: int, iterations: int) -> dict:
    """One run of the protocol with BoTorch's EUBO: values, picks and seconds per query."""
    torch = bt["torch"]
    X = torch.tensor(np.asarray(pool), dtype=torch.float64)
    utility = pool.astype(np.float64) @ w_star.astype(np.float64)  # the expert's ⟨u, w*⟩
    queried = np.zeros(len(pool), bool)
    queried[first] = True
    order, comps, best = [first], [], first  # datapoints (pool indices), (winner, loser) into order
    out = {k: np.zeros(iterations) for k in ("value", "fit_s", "acq_s")}
    out["pick"] = np.zeros(iterations, np.int64)
    n_warn = n_fail = 0
    kinds: dict[str, int] = {}
    for it in range(iterations):
        cand = np.flatnonzero(~queried)
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if not comps:
                # Prior EUBO against u_0 (no comparison yet): σ φ(0), σ² = Var[f(u) − f(u_0)].
                k = bt["PairwiseGP"](None, None, covar_module=_covar(bt, kernel)).covar_module
                with torch.no_grad():
                    xb = X[best:best + 1]
                    var = (k(X[cand], diag=True).to_dense() + k(xb, diag=True).to_dense()
                           - 2 * k(X[cand], xb).to_dense().squeeze(-1))
                t1 = time.perf_counter()
                scores = torch.sqrt(var.clamp(min=0)) / math.sqrt(2 * math.pi)
            else:
                data = (X[order], torch.tensor(comps, dtype=torch.long))
                model = bt["PairwiseGP"](*data, covar_module=_covar(bt, kernel))
                try:
                    bt["fit"](bt["MLL"](model.likelihood, model))
                except bt["ModelFittingError"]:  # every restart failed: the initial hyperparameters
                    n_fail += 1
                    model = bt["PairwiseGP"](*data, covar_module=_covar(bt, kernel)).eval()
                t1 = time.perf_counter()
                acq = bt["EUBO"](pref_model=model, previous_winner=X[best:best + 1])
                with torch.no_grad():
                    scores = acq(X[cand][:, None, :])
        t2 = time.perf_counter()
        n_warn += len(caught)
        for c in caught:
            kind = f"{c.category.__name__}: {str(c.message)[:110]}"
            kinds[kind] = kinds.get(kind, 0) + 1
        s = scores.detach().numpy()
        s = np.where(np.isfinite(s), s, -np.inf)
        idx = int(cand[np.argmax(s)])
        wins = utility[idx] > utility[best]
        j_new, j_best = len(order), order.index(best)
        order.append(idx)
        comps.append((j_new, j_best) if wins else (j_best, j_new))
        best = idx if wins else best
        queried[idx] = True
        out["value"][it], out["pick"][it] = utility[best], idx
        out["fit_s"][it], out["acq_s"][it] = t1 - t0, t2 - t1
    out["warnings"], out["failures"], out["kinds"] = n_warn, n_fail, kinds
    return out


# ----------------------------------------------------------------------------- checkpoints


def _part_path(out, dim, kernel):
    return os.path.join(out, "partial", f"botorch_{kernel}_d{dim}.npz")


def save_part(out, dim, kernel, part, settings):
    """One (d, kernel) part so far, atomically (``--resume`` reads it back)."""
    report.save_npz_atomic(_part_path(out, dim, kernel),
                           settings=np.array(json.dumps(settings, sort_keys=True)), **part)


def load_part(out, dim, kernel, settings):
    """A part's arrays (``done`` = runs finished), or None; other settings → SystemExit."""
    path = _part_path(out, dim, kernel)
    if not os.path.exists(path):
        return None
    with np.load(path, allow_pickle=False) as z:
        if json.loads(str(z["settings"])) != settings:
            raise SystemExit(f"--resume: {path} was written with other settings ({str(z['settings'])}); "
                             f"use another --out or drop --resume")
        return {k: z[k] for k in z.files if k != "settings"}


# ----------------------------------------------------------------------------- tables


def _mse(x):
    x = np.asarray(x, float)
    return x.mean(), (x.std(ddof=1) / math.sqrt(len(x)) if len(x) > 1 else float("nan"))


def _pm(m, s):
    return f"{m:.4f} ± {s:.4f}"


def summary(ours: dict, parts: dict, dims, kernels, counts) -> tuple[str, dict]:
    """Table (1) and, per (d, kernel), whether ours ≥ BoTorch − 1 s.e. (paired) at every count."""
    lines = [f"{'d':>4} {'kernel':>7} {'n':>3}  {'ours (EUBO, april_jax)':>22}  {'BoTorch EUBO':>17}  "
             f"{'ours − BoTorch (paired)':>23}"]
    ok = {}
    for d in dims:
        for k in kernels:
            b = parts[(d, k)]["value"]
            ok[(d, k)] = True
            for n in counts:
                o, bb = ours[d][:, n - 1], b[:, n - 1]
                diff = np.where(np.abs(o - bb) <= SAME, 0.0, o - bb)  # same u_best: 0
                dm, ds = _mse(diff)
                ok[(d, k)] &= bool(dm + ds >= 0)
                lines.append(f"{d:>4} {k:>7} {n:>3}  {_pm(*_mse(o)):>22}  {_pm(*_mse(bb)):>17}  {_pm(dm, ds):>23}")
    return "\n".join(lines), ok


def write_results(path, ours, parts, dims, kernels, runs, iterations):
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for d in dims:
        for r in range(runs):
            for it in range(iterations):
                w.writerow(("april_jax", "linear", d, r, it + 1, f"{ours[d][r, it]:.6g}"))
        for k in kernels:
            v = parts[(d, k)]["value"]
            for r in range(runs):
                for it in range(iterations):
                    w.writerow(("botorch", k, d, r, it + 1, f"{v[r, it]:.6g}"))
    report.write_text_atomic(path, buf.getvalue())


def plot(path, ours, parts, dims, kernels):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(dims), figsize=(5.5 * len(dims), 4), squeeze=False)
    for ax, d in zip(axes[0], dims):
        x = np.arange(1, parts[(d, kernels[0])]["value"].shape[1] + 1)
        ax.plot(x, ours[d][:, :len(x)].mean(0), label="EUBO (april_jax, Laplace, linear)")
        for k in kernels:
            ax.plot(x, parts[(d, k)]["value"].mean(0), label=f"BoTorch EUBO (PairwiseGP, {k})")
        ax.set(title=f"d = {d}", xlabel="pairwise comparisons", ylabel="mean ⟨u_best, w*⟩")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    report.save_figure(fig, path, dpi=110)


# ----------------------------------------------------------------------------- main


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dims", type=int, nargs="+", default=[10, 20])
    ap.add_argument("--runs", type=int, default=21, help="the first RUNS runs of the Fig. 1 study")
    ap.add_argument("--iterations", type=int, default=30, help="comparisons per run")
    ap.add_argument("--kernels", nargs="+", choices=KERNELS, default=list(KERNELS))
    ap.add_argument("--fig1", default="results/fig1", help="the Fig. 1 study's OUT (its results.csv has EUBO)")
    ap.add_argument("--out", default="results/fig1_botorch")
    ap.add_argument("--resume", action="store_true", help="keep the runs already in OUT/partial/")
    args = ap.parse_args(argv)
    dims, kernels = list(dict.fromkeys(args.dims)), list(dict.fromkeys(args.kernels))
    values, fig1_settings = read_fig1(args.fig1)
    args.dims = dims
    check_args(ap, args, values)
    try:
        bt = _botorch()
    except ImportError as e:
        print(f"fig1_botorch: BoTorch is not importable ({e}); install the extra:\n    {INSTALL}",
              file=sys.stderr)
        raise SystemExit(2) from None
    runs, iterations = args.runs, args.iterations
    counts = [n for n in COUNTS if n <= iterations] or [iterations]
    t_start = time.perf_counter()

    ours, timing, parts = {}, {"ours": {}, "ours_tight": {}, "botorch": {}}, {}
    diffs, firsts = {}, {}
    for d in dims:
        st = fig1_settings[d]
        probs = problems(d, st, runs)
        firsts[d] = [p[2] for p in probs]
        v, sec, compile_s, step = time_ours(probs, iterations)
        ours[d] = values[d][:runs, :iterations]
        # The file keeps 6 significant digits: raw float32 difference, and after the same rounding.
        rounded = np.vectorize(lambda x: float(f"{x:.6g}"))(v)
        diffs[d] = {"raw": float(np.max(np.abs(v - ours[d]))), "rounded": float(np.max(np.abs(rounded - ours[d])))}
        per = sec[:, 1:].ravel() if iterations > 1 else sec.ravel()
        timing["ours"][d] = {"median_s": float(np.median(per)), "mean_s": float(per.mean()),
                             "compile_s": compile_s, "capacity": st["iterations"] + 1}
        # Also with the capacity a study of --iterations comparisons would allocate.
        v2, sec2, compile2, _ = time_ours(problems(d, st, runs, capacity=iterations + 1), iterations)
        per2 = sec2[:, 1:].ravel() if iterations > 1 else sec2.ravel()
        diffs[d]["capacity_n+1"] = float(np.max(np.abs(v2 - v)))
        timing["ours_tight"][d] = {"median_s": float(np.median(per2)), "mean_s": float(per2.mean()),
                                   "compile_s": compile2, "capacity": iterations + 1}
        print(f"d = {d}: ours recomputed ({runs} runs x {iterations}), compile {compile_s:.1f} s, "
              f"{np.median(per) * 1e3:.2f} ms per step; elapsed {time.perf_counter() - t_start:.0f} s",
              file=sys.stderr, flush=True)
        for k in kernels:
            settings = {"dim": d, "kernel": k, "runs": runs, "iterations": iterations, "study": st,
                        "botorch": bt["botorch"].__version__}
            part = load_part(args.out, d, k, settings) if args.resume else None
            if part is None:
                part = {"value": np.zeros((runs, iterations)), "pick": np.zeros((runs, iterations), np.int64),
                        "fit_s": np.zeros((runs, iterations)), "acq_s": np.zeros((runs, iterations)),
                        "ours_s": np.zeros((runs, iterations)),
                        "warnings": np.zeros(runs, np.int64), "failures": np.zeros(runs, np.int64),
                        "kinds": np.array("{}"), "done": np.int64(0)}
            t0 = time.perf_counter()
            for r in range(int(part["done"]), runs):
                w, pool, first, _ = probs[r]
                # Ours on the same run just before, so that both see the same load of a shared machine.
                part["ours_s"][r] = time_ours([probs[r]], iterations, step)[1][0]
                bt["torch"].manual_seed(1000 * d + r)  # fit_gpytorch_mll's restarts draw from the priors
                res = botorch_run(bt, k, w, pool, first, iterations)
                for key in ("value", "pick", "fit_s", "acq_s"):
                    part[key][r] = res[key]
                part["warnings"][r], part["failures"][r] = res["warnings"], res["failures"]
                kinds = json.loads(str(part["kinds"]))
                for kind, n in res["kinds"].items():
                    kinds[kind] = kinds.get(kind, 0) + n
                part["kinds"] = np.array(json.dumps(kinds, sort_keys=True))
                part["done"] = np.int64(r + 1)
                save_part(args.out, d, k, part, settings)
            parts[(d, k)] = part
            print(f"d = {d}, {k}: {runs} runs done ({time.perf_counter() - t0:.0f} s here); "
                  f"elapsed {time.perf_counter() - t_start:.0f} s", file=sys.stderr, flush=True)
            tot = (part["fit_s"] + part["acq_s"])[:, 1:].ravel() if iterations > 1 else \
                (part["fit_s"] + part["acq_s"]).ravel()
            timing["botorch"][f"{k}_d{d}"] = {
                "median_s": float(np.median(tot)), "mean_s": float(tot.mean()),
                "fit_median_s": float(np.median(part["fit_s"][:, 1:])) if iterations > 1 else 0.0,
                "acq_median_s": float(np.median(part["acq_s"][:, 1:])) if iterations > 1 else 0.0,
                "warnings": int(part["warnings"].sum()), "fit_failures": int(part["failures"].sum()),
                "warning_kinds": json.loads(str(part["kinds"])),
                "ours_median_s": float(np.median(part["ours_s"][:, 1:] if iterations > 1 else part["ours_s"])),
                "ours_mean_s": float(np.mean(part["ours_s"][:, 1:] if iterations > 1 else part["ours_s"]))}
    wall = time.perf_counter() - t_start

    for (d, k), part in parts.items():  # each pick an unqueried pool point: new, and not u_0
        for r in range(runs):
            picks = part["pick"][r].tolist()
            if len(set(picks)) != len(picks) or firsts[d][r] in picks:
                raise SystemExit(f"d = {d}, {k}, run {r}: a pick was queried before: {picks}")

    write_results(os.path.join(args.out, "results.csv"), ours, parts, dims, kernels, runs, iterations)
    ratios = {f"{k}_d{d}": timing["botorch"][f"{k}_d{d}"]["median_s"] / timing["botorch"][f"{k}_d{d}"]["ours_median_s"]
              for d in dims for k in kernels}
    table, ok = summary(ours, parts, dims, kernels, counts)
    timing.update({"ratio_median": ratios, "wall_s": wall, "cpus": os.cpu_count(),
                   "threads": {"torch": bt["torch"].get_num_threads(), "xla": os.environ.get("XLA_FLAGS", "")},
                   "versions": {"botorch": bt["botorch"].__version__, "gpytorch": bt["gpytorch"].__version__,
                                "torch": bt["torch"].__version__, "jax": jax.__version__},
                   "max_abs_diff_ours_vs_fig1": diffs})
    for key in ("ours", "ours_tight"):
        timing[key] = {str(d): v for d, v in timing[key].items()}
    report.write_text_atomic(os.path.join(args.out, "timing.json"), json.dumps(timing, indent=1) + "\n")
    try:
        plot(os.path.join(args.out, "fig1_botorch.png"), ours, parts, dims, kernels)
        wrote_png = True
    except ImportError:
        wrote_png = False

    print(f"\nFig. 1 protocol, {runs} runs x {iterations} comparisons, pool {fig1_settings[dims[0]]['pool']}, "
          f"seed {fig1_settings[dims[0]]['seed']}: ours = EUBO of {args.fig1}/results.csv; BoTorch "
          f"{bt['botorch'].__version__} (gpytorch {bt['gpytorch'].__version__}, torch "
          f"{bt['torch'].__version__}) PairwiseGP + AnalyticExpectedUtilityOfBestOption")
    print("\n(1) mean ⟨u_best, w*⟩ ± standard error over runs after n comparisons; paired difference\n")
    print(table)
    print("\nours recomputed here (jitted make_step('EUBO'), the study's capacity) vs the file, max |difference|:")
    for d in dims:
        print(f"  d = {d}: {diffs[d]['raw']:.3g} raw float32, {diffs[d]['rounded']:.3g} rounded as the file "
              f"(6 significant digits); capacity {iterations + 1} instead of "
              f"{timing['ours'][str(d)]['capacity']}: {diffs[d]['capacity_n+1']:.3g} from the raw values")
    print("\n(2) seconds per query over queries 2..n (BoTorch: build + fit_gpytorch_mll + EUBO over the "
          "unqueried pool; ours: one jitted step, compile apart), median / mean; (3) ratio of medians\n")
    print(f"{'d':>4} {'method':>22} {'median s':>10} {'mean s':>10} {'fit med':>9} {'acq med':>9} "
          f"{'BoTorch/ours':>13} {'warnings':>9} {'fit failures':>13}")
    for d in dims:
        o, o2 = timing["ours"][str(d)], timing["ours_tight"][str(d)]
        print(f"{d:>4} {'ours, alone':>22} {o['median_s']:>10.5f} {o['mean_s']:>10.5f}"
              f"   (all runs in one go; compile {o['compile_s']:.1f} s apart, capacity {o['capacity']}, the study's)")
        print(f"{d:>4} {'ours, alone':>22} {o2['median_s']:>10.5f} {o2['mean_s']:>10.5f}"
              f"   (compile {o2['compile_s']:.1f} s, capacity {o2['capacity']}, as a {iterations}-comparison study's)")
        for k in kernels:
            b = timing["botorch"][f"{k}_d{d}"]
            print(f"{d:>4} {'ours, beside ' + k:>22} {b['ours_median_s']:>10.5f} {b['ours_mean_s']:>10.5f}"
                  f"   (capacity {o['capacity']}, each run timed just before BoTorch's: the ratio's denominator)")
            print(f"{d:>4} {'BoTorch ' + k:>22} {b['median_s']:>10.5f} {b['mean_s']:>10.5f} "
                  f"{b['fit_median_s']:>9.5f} {b['acq_median_s']:>9.5f} {ratios[f'{k}_d{d}']:>12.1f}x "
                  f"{b['warnings']:>9} {b['fit_failures']:>13}")
    for d in dims:
        for k in kernels:
            for kind, n in timing["botorch"][f"{k}_d{d}"]["warning_kinds"].items():
                print(f"  BoTorch {k} d = {d}, warning x {n}: {kind}")
    print("\nIssue 21's target: at d = 10 and 20, ours at or above BoTorch's EUBO at every comparison count "
          f"({', '.join(map(str, counts))}) within one s.e. of the paired difference, at ≥ {TARGET_RATIO:.0f}x "
          "less time per query (ratio of medians)")
    for d in dims:
        for k in kernels:
            fast = ratios[f"{k}_d{d}"] >= TARGET_RATIO
            print(f"  d = {d:>3}, {k:>6}: values {'hold' if ok[(d, k)] else 'FAIL'}, "
                  f"time {'holds' if fast else 'FAILS'} ({ratios[f'{k}_d{d}']:.1f}x)"
                  + ("" if d in TARGET_DIMS else "   (d outside the target's 10, 20)"))
    tgt = [(d, k) for d in dims for k in kernels if d in TARGET_DIMS]
    if tgt:
        met = all(ok[p] and ratios[f"{p[1]}_d{p[0]}"] >= TARGET_RATIO for p in tgt)
        missing = [d for d in TARGET_DIMS if d not in dims]
        print(f"  target {'MET' if met else 'NOT met'} for the parts run"
              + (f" (d = {' '.join(map(str, missing))} not run)" if missing else "")
              + (f" with {runs} runs x {iterations} comparisons" if (runs, iterations) != (21, 30) else ""))
    print(f"\nwall time {wall:.0f} s on {os.cpu_count()} CPUs (torch on one thread; "
          f"XLA_FLAGS {os.environ.get('XLA_FLAGS', '')!r})")
    print(f"wrote {os.path.join(args.out, 'results.csv')}, timing.json"
          + (", fig1_botorch.png" if wrote_png else ""))


if __name__ == "__main__":
    main()

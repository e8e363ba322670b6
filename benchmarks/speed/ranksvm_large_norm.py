"""RankSVM on rows of large norm (N(0, 9) entries), against cvxpy, float32 and float64.

    python benchmarks/speed/ranksvm_large_norm.py [--seeds 3]

Issue 17's grid (t = 3–60 rows, D = 30–400 dimensions) plus two problems with
many more rows than dimensions. Each problem is solved by ``ranksvm.solve``
(default ``SolverConfig``: FISTA, then the exact active-set finish, then, on a
problem still unconverged, the D-space fallback) in float32 and, with
``jax_enable_x64``, in float64, and by cvxpy (Clarabel, float64) for F*. Printed per
(t, D): solves that report ``converged`` out of the seeds, the
largest relative objective error |F − F*| / F* among all solves and among the
converged ones, and whether any ``converged`` solve is off by more than the
tolerance (it must never be: the record is honest either way).

Then, for contrast, the cold behaviour-like problems of
``benchmarks/speed/throughput_ranksvm.py`` (t = 40, D = 200, ``--cold`` of them):
how many FISTA alone (``finish_rounds=0, fallback_steps=0``), FISTA with the
finish (``fallback_steps=0``) and the default converge, and whether the three
give identical solutions — when FISTA converges on every problem neither the
finish nor the fallback runs, and the cold speed figure measured before they
existed stands.
"""

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.ranking import ranksvm

C = 100.0
GRID = [(3, 30), (10, 30), (30, 30), (60, 30), (30, 100), (60, 100), (30, 400), (60, 400),
        (100, 30), (200, 50)]


def f_star(rows: np.ndarray) -> float:
    import cvxpy as cp
    w = cp.Variable(rows.shape[1])
    prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(w) + C * cp.sum(cp.pos(1 - rows @ w))))
    prob.solve(solver=cp.CLARABEL)
    return float(prob.value)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--cold", type=int, default=1000, help="behaviour-like cold problems (0 to skip)")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds must be an integer >= 1, got {args.seeds}")
    if args.cold < 0:
        ap.error(f"--cold must be an integer >= 0, got {args.cold}")
    tol = ranksvm.DEFAULT_TOL
    print(f"ranksvm.solve on N(0, 9) rows, C = {C:g}, tol = {tol:g}, {args.seeds} seeds per (t, D)")
    print(f"{'t':>4} {'D':>4} | {'f32 conv':>8} {'f32 max err':>11} {'conv err':>9} | "
          f"{'f64 conv':>8} {'f64 max err':>11} {'conv err':>9}")
    dishonest = 0
    for t, d in GRID:
        cells = []
        for x64 in (False, True):
            n_conv, worst, worst_conv = 0, 0.0, 0.0
            for seed in range(args.seeds):
                rows = np.random.default_rng(1000 * t + d + seed).normal(0.0, 3.0, (t, d))
                ref = f_star(rows)
                with jax.enable_x64(x64):
                    x = jnp.asarray(rows if x64 else rows.astype(np.float32))
                    sol = ranksvm.solve(x, jnp.ones(t, bool), C)
                    err = abs(float(sol.objective) - ref) / ref
                    conv = bool(sol.converged)
                worst = max(worst, err)
                if conv:
                    n_conv += 1
                    worst_conv = max(worst_conv, err)
                    dishonest += err > 2 * tol
            cells.append(f"{n_conv:>4}/{args.seeds:<3} {worst:>11.2e} "
                         f"{(f'{worst_conv:.1e}' if n_conv else '—'):>9}")
        print(f"{t:>4} {d:>4} | {cells[0]} | {cells[1]}")
    print(f"converged solves off by more than 2·tol: {dishonest}")
    if args.cold:
        cold_problems(args.cold)
    return 1 if dishonest else 0


def cold_problems(n: int) -> None:
    import throughput_ranksvm  # beside this script (run as a script, its folder is importable)
    diffs = jnp.asarray(throughput_ranksvm.make_problems(np.random.default_rng(0), n, 40, 200, 41))
    mask = jnp.ones(diffs.shape[:2], bool)
    configs = {
        "FISTA alone (finish_rounds = 0, fallback_steps = 0)": ranksvm.SolverConfig(finish_rounds=0,
                                                                                    fallback_steps=0),
        "FISTA and the finish (fallback_steps = 0)": ranksvm.SolverConfig(fallback_steps=0),
        "default (finish and fallback)": ranksvm.SolverConfig(),
    }
    sols = {}
    for name, cfg in configs.items():
        sols[name] = jax.jit(jax.vmap(lambda d, m, cfg=cfg: ranksvm.solve(d, m, C, config=cfg)))(diffs, mask)
    print(f"\ncold behaviour-like problems (throughput_ranksvm.py's, t = 40, D = 200), {n} of them:")
    for name, sol in sols.items():
        print(f"  {name}: {int(sol.converged.sum())}/{n} converged, "
              f"largest FISTA iterations {int(sol.iterations.max())}")
    first, *others = sols.values()
    same = all(np.array_equal(np.asarray(x), np.asarray(y))
               for other in others for x, y in zip(first, other) if x is not None)
    print(f"  identical solutions in all three: {same}")


if __name__ == "__main__":
    sys.exit(main())

"""Fig. 2 of the paper: cancer treatment, APRIL vs IRL vs CMA-ES at each noise level.

    python benchmarks/paper/fig2_cancer.py [--noise 0 0.05 0.1 0.2] [--runs 101]
        [--iterations 40] [--seed 0] [--out results/fig2] [--methods april irl irl-goal cmaes]
        [--budget 200] [--preference final_sum|survival] [--irl-budget 2000] [--irl-iterations 10] [--resume]

APRIL and CMA-ES run ``--iterations`` queries; the two IRL readings run
``--irl-iterations`` iterations (default 10: the paper's claims concern its
2nd and 7th), ``irl-goal`` with a policy-search budget of ``--irl-budget``
(2000, an RL solver's budget; docs/cancer.md). Writes ``OUT/results.csv``
(``method,setting,run,iteration,value,survival``:
setting = noise σ, iteration = queries from 1, value = mean final M + W of the
best policy over 100 evaluation rollouts, survival its survival rate) and
``OUT/fig2_cancer.png``; prints mean ± standard error (median; success rate
M + W < 0.1; survival) at 5, 10, 15, 20, 25, 30, 40 queries and the wall time.
Every (method, noise) pair checkpoints after each step under
``OUT/checkpoints``; ``--resume`` continues an interrupted study.
"""

import argparse
import time

from april_jax import use_compile_cache
from april_jax.studies import paper as studies


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noise", type=float, nargs="+", default=list(studies.NOISE_LEVELS))
    ap.add_argument("--preference", default="final_sum", choices=["final_sum", "survival"],
                    help="the emulated expert: final_sum (the paper's) or survival")
    ap.add_argument("--irl-budget", type=int, default=studies.IRL_BUDGET,
                    help="irl-goal's policy-search budget per iteration (default "
                         f"{studies.IRL_BUDGET}; irl, docs/design.md §6's reading, keeps --budget)")
    ap.add_argument("--irl-iterations", type=int, default=studies.IRL_ITERATIONS,
                    help=f"IRL iterations (default {studies.IRL_ITERATIONS}, at most --iterations)")
    studies.add_study_arguments(ap, "results/fig2")
    args = ap.parse_args(argv)
    studies.check_study_arguments(ap, args)
    if args.irl_budget is not None and args.irl_budget < 22:
        ap.error(f"--irl-budget must be an integer >= 22 (the ES's parents plus one "
                 f"generation), got {args.irl_budget}")
    if args.irl_iterations < 1:
        ap.error(f"--irl-iterations must be an integer >= 1, got {args.irl_iterations}")
    if any(not s >= 0 for s in args.noise):
        ap.error(f"--noise levels must be >= 0, got {args.noise}")
    use_compile_cache()
    t0 = time.perf_counter()
    studies.fig2(args.noise, runs=args.runs, iterations=args.iterations, seed=args.seed,
                 out=args.out, methods=args.methods, resume=args.resume,
                 progress=False if args.no_progress else None, budget=args.budget,
                 preference=args.preference, irl_budget=args.irl_budget,
                 irl_iterations=args.irl_iterations)
    print(f"fig2_cancer: total wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()

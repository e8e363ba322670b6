"""Fig. 3 of the paper: mountain car, APRIL vs IRL vs CMA-ES.

    python benchmarks/paper/fig3_mountain_car.py [--runs 101] [--iterations 40] [--seed 0]
        [--out results/fig3] [--methods april irl irl-goal cmaes] [--budget 200] [--resume]

Writes ``OUT/results.csv`` (``method,setting,run,iteration,value``: setting
``mountain_car``, iteration = queries from 1, value = steps to the top of the
best policy, 1000 if it never gets there) and ``OUT/fig3_mountain_car.png``;
prints mean ± standard error (median; success rate = reached the top) at 5,
10, 15, 20, 25, 30, 40 queries and the wall time. Checkpoints under
``OUT/checkpoints``; ``--resume`` continues an interrupted study.
"""

import argparse
import time

from april_jax import use_compile_cache
from april_jax.studies import paper as studies


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    studies.add_study_arguments(ap, "results/fig3")
    args = ap.parse_args(argv)
    studies.check_study_arguments(ap, args)
    use_compile_cache()
    t0 = time.perf_counter()
    studies.fig3(runs=args.runs, iterations=args.iterations, seed=args.seed, out=args.out,
                 methods=args.methods, resume=args.resume,
                 progress=False if args.no_progress else None, budget=args.budget)
    print(f"fig3_mountain_car: total wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()

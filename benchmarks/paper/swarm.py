"""The swarm study: APRIL learns a collective behaviour of brax robots from preferences.

    python benchmarks/paper/swarm.py [--runs 21] [--iterations 40] [--target all]
        [--seed 0] [--out results/swarm] [--methods april cmaes irl]
        [--robots 8] [--budget 200] [--sigma0 S] [--capacity 256] [--devices N] [--resume]
        [--no-gif]

For each target (``aggregation``: value = the robots' final mean distance to
their centroid; ``dispersion``: value = minus their final mean distance to the
nearest neighbour; lower is better for both), every method runs ``--runs``
independent runs for ``--iterations`` queries, and a random-policy baseline
(the best of the first i random policies θ ~ N(0, I) the expert was shown) is
added. Writes ``OUT/results.csv`` (``method,setting,run,iteration,value`` plus
the ``spread`` and ``nn_distance`` columns; setting = target),
``OUT/swarm.png`` (the curves), ``OUT/swarm_paths.png`` (the robots' paths
under a random policy and under APRIL's best policy of run 0 after 1, 10, 20
and 40 queries) and ``OUT/swarm_<target>.gif``; prints the batched rollout
throughput (robot-steps/s), the wall time of one APRIL iteration, the
per-method wall times and a table at 5 … 40 queries.

The runs are split over ``--devices`` host devices (default: one per CPU core,
:func:`april_jax.use_host_devices`, before JAX starts); an odd ``--runs`` is padded with
one extra run whose results are dropped.
"""

import argparse
import os
import sys
import time

from april_jax import use_compile_cache, use_host_devices
from april_jax.studies import paper as studies


def main(argv=None, *, host_devices: bool = False):
    """The study; ``host_devices``: first ask for ``--devices`` host devices
    (the command line does; JAX must not have started yet)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--target", default="all", choices=["all", "aggregation", "dispersion"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/swarm")
    ap.add_argument("--methods", nargs="+", default=list(studies.SWARM_METHODS),
                    choices=["april", "cmaes", "irl", "irl-goal", "onebit", "april-utility"])
    ap.add_argument("--robots", type=int, default=8)
    ap.add_argument("--budget", type=int, default=200)
    ap.add_argument("--sigma0", type=float, default=None,
                    help="self-training step size (default: by the policy's dimension, 1.0 "
                         "for 8 robots; docs/swarm.md was measured with 0.5)")
    ap.add_argument("--capacity", type=int, default=studies.SWARM_CAPACITY,
                    help="cluster buffer K_max of APRIL and IRL (default 256)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--no-gif", action="store_true")
    ap.add_argument("--devices", type=int, default=os.cpu_count() or 1,
                    help="host devices the runs are split over (default: one per core)")
    args = ap.parse_args(argv)
    for name, low in (("runs", 1), ("iterations", 1), ("budget", 1), ("robots", 2),
                      ("devices", 1), ("capacity", 1)):
        if getattr(args, name) < low:
            ap.error(f"--{name} must be an integer >= {low}, got {getattr(args, name)}")
    if args.seed < 0:
        ap.error(f"--seed must be an integer >= 0, got {args.seed}")
    if args.sigma0 is not None and not 0 < args.sigma0 < float("inf"):
        ap.error(f"--sigma0 must be a finite number > 0, got {args.sigma0}")
    if host_devices:
        use_host_devices(args.devices)
    use_compile_cache()
    targets = ("aggregation", "dispersion") if args.target == "all" else (args.target,)
    t0 = time.perf_counter()
    studies.swarm(targets, runs=args.runs, iterations=args.iterations, seed=args.seed,
                  out=args.out, methods=args.methods, num_robots=args.robots,
                  budget=args.budget, resume=args.resume, devices=args.devices,
                  capacity=args.capacity, sigma0=args.sigma0,
                  progress=False if args.no_progress else None, gif=not args.no_gif)
    print(f"swarm: total wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main(sys.argv[1:], host_devices=True)

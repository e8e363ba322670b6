"""Ablations of APRIL's defaults (docs/design.md §4, §6) on mountain car and cancer (σ = 0).

    python benchmarks/studies/ablations.py [--runs 21] [--iterations 40] [--seed 0]
        [--envs mountain_car cancer] [--variants default budget1000 ...] [--out results/ablations]

Each variant changes one default of APRIL (or is a one-bit baseline):

    default      docs/design.md §4: (1+λ)-ES, λ = 10, budget 200, σ0 = 0.5, 1 restart chain,
                 ties accepted; AEUS; ε = 0.5
    budget1000   self-training budget 1000
    eps0.25      ε = 0.25 (finer sensorimotor clusters)
    eps1         ε = 1
    utility      plain J_t = ⟨w_t, u⟩ instead of AEUS (the PPL-style greedy choice)
    strict       offspring that tie their parent are rejected
    norestart    no restart chain (one chain from the best demonstration)
    k1           K = 1 trajectory per self-training candidate (same as the default
                 on the deterministic mountain car, so run on cancer only)
    terminal     behaviour normalised over the horizon, the steps after death or
                 the goal in one reserved cluster (docs/design.md §5's death-handling ablation)
    reeval       self-training for a noisy criterion: each generation re-evaluates
                 the parents with the offspring, all on common trajectory keys
    cmaes-selftrain  CMA-ES instead of the (1+λ)-ES as the self-training optimiser
                 (default λ, σ0 = 0.5, budget // λ generations ranked by AEUS)
    sigmaS       self-training σ0 = S (S in 0.25, 0.5, 1, 1.6, 2, 3, 4, 5.4, 8; the σ0 study)
    onebit       the (1+1)-ES that spends one expert bit per trajectory
    cmaes        CMA-ES ranked by the expert (the paper's baseline)

Writes ``OUT/results.csv`` (tidy: method = variant label, setting = task) and
prints a table of mean ± standard error (median; success) at 5 … 40 queries
and each variant's wall time.
"""

import argparse
import os
import time

import jax

import envs
from april_jax.core.es import ESConfig
from april_jax.core.policy import MLPPolicy
from april_jax.driver import drive, use_compile_cache
from april_jax.methods.loop import APRILConfig, APRILMethod
from april_jax.studies import report
from april_jax.studies.paper import success_threshold

VARIANTS = {
    "default": ("APRIL (default)", APRILConfig()),
    "budget1000": ("budget 1000", APRILConfig(es=ESConfig(budget=1000))),
    "eps0.25": ("ε = 0.25", APRILConfig(eps=0.25)),
    "eps1": ("ε = 1", APRILConfig(eps=1.0)),
    "utility": ("plain J_t", APRILConfig(criterion="utility")),
    "strict": ("ties rejected", APRILConfig(es=ESConfig(accept_ties=False))),
    "norestart": ("no restart chain", APRILConfig(es=ESConfig(restarts=0, budget=200))),
    "k1": ("K = 1 trajectory per candidate", APRILConfig(num_trajectories=1)),
    "terminal": ("terminal cluster", APRILConfig(terminal_cluster=True)),
    "reeval": ("parent re-evaluated, common random numbers",
               APRILConfig(es=ESConfig(reevaluate=True), common_random_numbers=True)),
    "cmaes-selftrain": ("CMA-ES self-training", APRILConfig(optimizer="cmaes")),
    **{f"sigma{v:g}": (f"σ0 = {v:g}", APRILConfig(es=ESConfig(sigma0=v)))
       for v in (0.25, 0.5, 1.0, 1.6, 2.0, 3.0, 4.0, 5.4, 8.0)},
    "onebit": ("(1+1)-ES one-bit", None),
    "cmaes": ("CMA-ES", None),
}


def method_for(variant, env, iterations):
    label, cfg = VARIANTS[variant]
    policy = MLPPolicy.for_env(env)
    if variant == "onebit":
        from april_jax.methods.onebit import OneBitMethod
        return label, OneBitMethod.for_env(env, policy)
    if variant == "cmaes":
        from april_jax.methods.cmaes import CMAESMethod
        return label, CMAESMethod.for_env(env, policy)
    return label, APRILMethod(env, policy, iterations, cfg)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--envs", nargs="+", default=["mountain_car", "cancer"],
                    choices=["mountain_car", "cancer"])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--out", default="results/ablations")
    args = ap.parse_args(argv)
    if args.runs < 1 or args.iterations < 1:
        ap.error("--runs and --iterations must be integers >= 1")
    use_compile_cache()
    curves = []
    t_all = time.perf_counter()
    for name in args.envs:
        env, params = envs.make(name)
        setting = name if name == "mountain_car" else "0"
        row = []
        for v in args.variants:
            if v == "k1" and not env.stochastic:
                continue
            label, method = method_for(v, env, args.iterations)
            t0 = time.perf_counter()
            res = drive(method, jax.random.key(args.seed), params, args.runs, args.iterations,
                        progress=False)
            print(f"  {name} {label}: {args.runs} runs x {args.iterations} in "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)
            row.append(report.Curve(label, setting, res.value, res.extras))
        extra = "survival" if name == "cancer" else None
        print(report.summary_table(row, success_threshold(env), extra=extra), flush=True)
        curves += row
        report.write_csv(os.path.join(args.out, "results.csv"), curves)
    print(f"ablations: wrote {os.path.join(args.out, 'results.csv')}; total "
          f"{time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()

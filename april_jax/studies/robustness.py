"""APRIL with a fallible expert: answers flipped with probability p, Boltzmann, B-Pref.

    python benchmarks/studies/robustness.py [--runs 101] [--iterations 40] [--seed 0]
        [--flips 0 0.1 0.2] [--betas-cancer 0.1] [--betas-mc 20]
        [--teachers-cancer TEACHER ...] [--teachers-mc TEACHER ...]
        [--envs cancer mountain_car] [--best last_winner utility] [--equal skip tie]
        [--budget 200] [--out results/robustness] [--resume]

The emulated expert of each env (cancer at noise σ = 0, mountain car) answers
through :class:`april_jax.methods.experts.NoisyExpert` (each answer flipped with
probability p, independently) or :class:`april_jax.methods.experts.BoltzmannExpert`
(the new demonstration preferred with probability sigmoid(Δs / β), Δs the
difference of the env's trajectory scores: steps on mountain car, M + W on
cancer). Same seeds in every setting, so p = 0 is the Fig. 2 / Fig. 3 APRIL
curve. ``--best`` runs every teacher under each of APRIL's best rules
(``APRILConfig.best``: ``last_winner``, the paper, and ``utility``, the archived
demonstration of highest learned utility); a setting under ``utility`` reads
``cancer flip 0.1, best utility``. ``--teachers-cancer`` / ``--teachers-mc``
add simulated teachers by their ``--expert`` text (:func:`april_jax.methods.experts.parse`;
e.g. B-Pref's mix ``beta=0.1,eps=0.1,equal=0.05``), each a setting named by
that text; ``--equal`` runs those that can answer "equal" under each of
APRIL's "equal" rules (``APRILConfig.equal``; ``, equal tie`` in the setting). Writes ``OUT/results.csv`` (setting =
``cancer flip 0.1`` ...) and
``OUT/robustness.png``; prints the summary tables and the wall time of each
setting. Checkpoints under ``OUT/checkpoints``; ``--resume`` continues.
"""

import argparse
import dataclasses
import os
import time

import envs
from april_jax.driver import use_compile_cache
from april_jax.methods import experts as teachers
from april_jax.methods.experts import BoltzmannExpert, NoisyExpert
from april_jax.methods.loop import BEST_RULES, EQUAL_RULES
from april_jax.studies import paper as studies
from april_jax.studies import report


def _experts(env, params, flips, betas, specs):
    for p in flips:
        yield f"flip {p:g}", NoisyExpert(env, p)
    for b in betas:
        yield f"boltzmann {b:g}", BoltzmannExpert(env, b, params)
    for spec in specs:
        yield spec, teachers.parse(spec, teachers.env_for(spec, env), params)


def _spec(text):
    try:
        teachers.parse_fields(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text.replace(" ", "")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=101)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=int, default=200)
    ap.add_argument("--flips", type=float, nargs="*", default=[0.0, 0.1, 0.2])
    ap.add_argument("--betas-cancer", type=float, nargs="*", default=[0.1],
                    help="Boltzmann temperatures on cancer (units of M + W)")
    ap.add_argument("--betas-mc", type=float, nargs="*", default=[20.0],
                    help="Boltzmann temperatures on mountain car (steps)")
    ap.add_argument("--teachers-cancer", type=_spec, nargs="*", default=[],
                    help="simulated teachers on cancer, each an --expert text (score: -(M + W))")
    ap.add_argument("--teachers-mc", type=_spec, nargs="*", default=[],
                    help="simulated teachers on mountain car, each an --expert text (score: "
                         "-steps)")
    ap.add_argument("--equal", nargs="+", choices=list(EQUAL_RULES), default=["skip"],
                    help="APRIL's rules for an 'equal' answer to run each teacher under")
    ap.add_argument("--envs", nargs="+", default=["cancer", "mountain_car"],
                    choices=["cancer", "mountain_car"])
    ap.add_argument("--best", nargs="+", choices=list(BEST_RULES), default=["last_winner"],
                    help="APRIL's best rules to run each teacher under (APRILConfig.best)")
    ap.add_argument("--out", default="results/robustness")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    studies.add_distributed_arguments(ap)
    args = ap.parse_args(argv)
    studies.check_study_arguments(ap, args)
    for p in args.flips:
        if not 0.0 <= p <= 1.0:
            ap.error(f"--flips: each p must be in [0, 1], got {p}")
    for b in args.betas_cancer + args.betas_mc:
        if not b > 0.0:
            ap.error(f"--betas-*: each beta must be > 0, got {b}")
    use_compile_cache()
    t_all = time.perf_counter()
    curves, panels = [], []
    for name in args.envs:
        env, params = envs.make(name)
        if name == "cancer":
            params = dataclasses.replace(params, noise_std=0.0)
        betas = args.betas_cancer if name == "cancer" else args.betas_mc
        specs = args.teachers_cancer if name == "cancer" else args.teachers_mc
        row = []
        grid = [(b, e) for b in args.best for e in args.equal]
        for best, equal in grid:
            for setting, expert in _experts(env, params, args.flips, betas, specs):
                if equal != "skip" and getattr(expert, "equal", 0.0) == 0.0:
                    continue  # never answers "equal": the rule cannot matter
                if best != "last_winner":
                    setting = f"{setting}, best {best}"
                if equal != "skip":
                    setting = f"{setting}, equal {equal}"
                label = f"APRIL, {setting}"
                c, sec = studies.run_method(
                    "april", getattr(expert, "env", env), params, f"{name} {setting}", runs=args.runs,
                    points=args.iterations, seed=args.seed, out=args.out, resume=args.resume,
                    progress=False if args.no_progress else None, label=label,
                    budget=args.budget, expert=expert, best=best, equal=equal)
                print(f"  {name} {label}: {args.runs} runs x {args.iterations} in {sec:.1f} s",
                      flush=True)
                row.append(c)
        extra = "survival" if name == "cancer" else None
        print(report.summary_table(row, studies.success_threshold(env), extra=extra), flush=True)
        curves += row
        title = "cancer, noise σ = 0" if name == "cancer" else "mountain car"
        panels.append((title, row))
    print(report.health_table(curves))
    if not studies.is_writer():
        return
    path = os.path.join(args.out, "results.csv")
    report.write_csv(path, curves)
    wrote = report.plot_curves(os.path.join(args.out, "robustness.png"), panels,
                               "true performance of the best policy (lower is better)")
    print(f"wrote {path}" + (" and robustness.png" if wrote else ""))
    print(f"robustness: total wall time {time.perf_counter() - t_all:.1f} s")


if __name__ == "__main__":
    main()

"""What the posterior of ``best="posterior"`` infers from a perfect expert's answers (issue 28).

    python benchmarks/studies/posterior_temperature.py [--runs 6] [--queries 8] [--seed 0]

Runs the paper's APRIL (perfect expert, paper's rule) on mountain car and on cancer at
σ = 0 for ``--queries`` queries, then fits :func:`april_jax.methods.champion.posterior`
to each run's archive and prints, per env: the behaviour space's dimension and the mean
non-zero coordinates of a constraint row; the temperature the posterior keeps (Bayes
factor 3) and the median, over runs, of each temperature's log evidence below the
highest; how many constraints the posterior mean violates; and in how many runs its top
stored vector is not the last winner (where a perfect expert's answers are softened).
docs/robustness.md "A posterior that keeps every answer" reads it.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

import april_jax
from april_jax.methods import champion
from april_jax.methods.loop import APRILConfig
from april_jax.ranking import bayes
from envs import Cancer, MountainCar


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--queries", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    temps = np.asarray(bayes.TEMPERATURES)
    fit = jax.jit(jax.vmap(lambda r: bayes.fit_temperature(r, bayes_factor=champion.BAYES_FACTOR)))
    for name, env in (("mountain_car", MountainCar()), ("cancer", Cancer())):
        res = april_jax.run(env, APRILConfig(), key=args.seed, runs=args.runs,
                            iterations=args.queries, progress=False)
        rk = res.state.archive.ranking
        post, temp, ev = fit(rk)
        ev = np.asarray(ev, np.float64)
        rows, mask = np.asarray(rk.rows()), np.asarray(rk.mask)
        margins = np.einsum("rtd,rd->rt", rows, np.asarray(post.mean))
        violated = ((margins <= 0) & mask).sum(1)
        u = np.asarray(rk.u)
        count, best = np.asarray(rk.count), np.asarray(rk.best)
        moved = sum(int(np.argmax(u[r, :count[r]] @ np.asarray(post.mean[r])) != best[r])
                    for r in range(args.runs))
        nnz = (np.abs(rows) > 0).sum(-1)[mask].mean()
        print(f"{name}: {args.runs} runs, {args.queries} queries, perfect expert, paper's rule")
        print(f"  behaviour dimension {rows.shape[-1]}, {nnz:.1f} non-zero coordinates per "
              f"constraint row on average")
        print(f"  temperature kept per run: {', '.join(f'{t:.3g}' for t in np.asarray(temp))}")
        below = np.median(ev - ev.max(1, keepdims=True), axis=0)
        print("  median log evidence below the highest, by temperature: "
              + ", ".join(f"{t:.3g}: {b:.2f}" for t, b in zip(temps, below)))
        print(f"  constraints the posterior mean violates: {violated.sum()} of {mask.sum()}; "
              f"runs whose posterior top is not the last winner: {moved} of {args.runs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

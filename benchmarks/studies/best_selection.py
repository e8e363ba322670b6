"""Which archived policy should be called the best? Selection rules compared offline.

    python benchmarks/studies/best_selection.py [--runs 21] [--iterations 40] [--seed 0]
        [--settings "mountain_car flip=0.2" "cancer flip=0.1" ...] [--best posterior]
        [--at 10 20 40] [--out results/best-selection] [--table CSV]

APRIL's runs under ``APRILConfig(best=...)`` (default ``"posterior"``) are driven
query by query as :func:`april_jax.studies.diagnosis.diagnose` drives them, and
after the queries ``--at`` each run's archive is taken as it stands. On those
archives, every selection rule below picks one archived policy; the table gives
the expected metric of the policy each rule picks (the mean over the run's
evaluation rollouts, as the studies publish it), its success share, and the
*oracle*: the best expected metric among the archived policies, the most any
rule can reach from what the search has found.

The rules all score an archived policy by its mean behaviour vector over fresh
rollouts (common random numbers, :func:`april_jax.methods.champion.mean_behaviours`):

- ``held``: the run's own best (the rule it ran under);
- ``ranksvm``: ⟨w, ū⟩ with w the archive's RankSVM solution (``best="expected"``);
- ``s=…``: ⟨μ_s, ū⟩ with μ_s the mean of the Laplace posterior at the fixed
  temperature s (:func:`april_jax.ranking.bayes.laplace`);
- ``fitted``: the temperature :func:`april_jax.ranking.bayes.fit_temperature` keeps
  (``best="posterior"``'s rule applied to the same archive);
- ``P(best)``: the policy most often on top under 256 draws of the fitted posterior.

The runs are selected by the rule they ran under, so an offline rule that does well
here still has to be run as a rule (the search starts from the best): this is a
pilot that says where the loss is, not a measurement of a rule.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import numpy as np

from april_jax.core.evaluate import evaluate
from april_jax.core.keys import streams
from april_jax.methods import champion
from april_jax.ranking import archive as archive_lib
from april_jax.ranking import bayes
from april_jax.studies import diagnosis, paper, report, stamp, tables

FIXED = (0.001, 0.01, 0.1, 1.0)
"""The fixed temperatures scored beside the fitted one."""


def snapshots(method, params, *, runs, queries, seed, at):
    """Drive APRIL (``method.step``) and return ``{t: state}`` after each query count in ``at``."""
    state = method.init(jax.random.key(seed), params, runs)
    step = jax.jit(method.step)
    out = {}
    for t in range(1, queries + 1):
        state, _ = step(state, params)
        if t in at:
            out[t] = state
    return out


def scorer(env, method, params):
    """A jitted ``state -> (picks, metric, tiebreak)`` for one setting (compiled once for
    every snapshot): every rule's chosen row (R,), each archived policy's expected metric
    (R, N), and the posterior rule's scores (R, N) that break the duel's ties."""

    def rules(ranking, ub):
        picks = {"held": ranking.best,
                 "ranksvm": archive_lib.scored_best(ranking, ub @ archive_lib.weights(ranking))}
        for s in FIXED:
            picks[f"s={s:g}"] = archive_lib.scored_best(ranking, ub @ bayes.laplace(ranking, temperature=s).mean)
        post = champion.posterior(ranking, method.config.bayes_factor)
        picks["fitted"] = archive_lib.scored_best(ranking, ub @ post.mean)
        return picks, ub @ post.mean

    @jax.jit
    def score(state):
        arch = state.archive
        metric = jax.vmap(lambda th, k: evaluate(env, method.policy, th, k, params,
                                                 method.eval_rollouts).value)(arch.theta, state.eval_key)
        keys = jax.vmap(streams)(state.key).score
        u = jax.vmap(lambda a, k: champion.mean_behaviours(method, a, params, k))(arch, keys)
        picks, tiebreak = jax.vmap(rules)(arch.ranking, u)
        return picks, metric, tiebreak

    return score


def duel_pick(winner, loser, n_constraints, count, tiebreak):
    """(R,) the archived policy of most net wins (wins − losses in the answers), ties
    broken by ``tiebreak`` (R, N), higher first (NumPy, per run)."""
    out = []
    for r in range(winner.shape[0]):
        net = np.zeros(winner.shape[1] + 1)
        k = int(n_constraints[r])
        np.add.at(net, winner[r, :k], 1.0)
        np.add.at(net, loser[r, :k], -1.0)
        net = np.where(np.arange(net.size) < count[r], net, -np.inf)
        top = np.flatnonzero(net == net.max())
        out.append(top[np.argmax(tiebreak[r, top])])
    return np.asarray(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--settings", nargs="+", default=["mountain_car flip=0.2", "cancer flip=0.1",
                                                       "cancer 0.1", "mountain_car"])
    ap.add_argument("--best", default="posterior")
    ap.add_argument("--at", type=int, nargs="+", default=[10, 20, 40])
    ap.add_argument("--out", default="results/best-selection")
    ap.add_argument("--table", default=None, help="print the table of a selection.csv and stop")
    args = ap.parse_args(argv)
    import csv
    if args.table:
        print(tables.selection_table(args.table))
        return 0
    rows = []
    start = time.perf_counter()
    for text in args.settings:
        t0 = time.perf_counter()
        env, params, expert = diagnosis.parse_setting(text)
        method = paper.make_method("april", env, args.iterations, budget=200, expert=expert,
                                   capacity=diagnosis.capacity_for(env), options={"best": args.best})
        snaps = snapshots(method, params, runs=args.runs, queries=args.iterations, seed=args.seed,
                          at=set(args.at))
        score = scorer(env, method, params)
        op, limit = env.success_threshold()
        sign = 1.0 if op == "<" else -1.0                      # sign * metric: lower is better
        print(f"{text}: {args.runs} runs under best={args.best!r} ({time.perf_counter() - t0:.0f} s)",
              file=sys.stderr)
        for t in sorted(snaps):
            picks, metric, tiebreak = jax.tree.map(np.asarray, score(snaps[t]))
            r = snaps[t].archive.ranking
            valid = np.arange(metric.shape[1])[None] < np.asarray(r.count)[:, None]
            picks["duel"] = duel_pick(np.asarray(r.winner), np.asarray(r.loser),
                                      np.asarray(r.n_constraints), np.asarray(r.count), tiebreak)
            runs = np.arange(metric.shape[0])
            chosen = {"oracle": np.where(valid, sign * metric, np.inf).min(axis=1) * sign}
            chosen.update({k: metric[runs, np.maximum(p, 0)] for k, p in picks.items()})
            for rule, m in chosen.items():
                ok = sign * m < sign * limit
                rows.append({"setting": text, "queries": t, "rule": rule, "runs": m.size,
                             "mean": f"{m.mean():.6g}", "success": f"{ok.mean():.6g}"})
    with report.atomic_path(os.path.join(args.out, "selection.csv")) as tmp, \
            open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    stamp.write(args.out, "best-selection", {"runs": args.runs, "queries": args.iterations,
                                             "seed": args.seed, "best": args.best,
                                             "settings": args.settings, "at": args.at},
                time.perf_counter() - start)
    print(tables.selection_table(os.path.join(args.out, "selection.csv")))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    raise SystemExit(main())

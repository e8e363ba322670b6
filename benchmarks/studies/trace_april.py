"""Trace APRIL's iterations: what self-training proposes and what the expert says.

    python benchmarks/studies/trace_april.py [--env cancer] [--runs 6] [--iterations 25] [--seed 0]

Per query and run: the demonstrated trajectory's outcome (cancer: alive and
months lived; mountain car: reached and steps), the expert's answer, the
distance |θ − θ_best| of the proposal from the best demonstration's policy,
the ES chain it came from (0: from the best, 1: the restart chain) and the
proposed policy's true performance (200 evaluation rollouts on cancer). At the
end: how often the proposal came from the restart chain and won.
"""

import argparse

import jax
import numpy as np

import envs
from april_jax.core.evaluate import evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.methods.loop import APRILMethod


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="cancer", choices=["cancer", "mountain_car"])
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--iterations", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.runs < 1 or args.iterations < 1:
        ap.error("--runs and --iterations must be integers >= 1")
    env, params = envs.make(args.env)
    policy = MLPPolicy.for_env(env)
    m = APRILMethod(env, policy, args.iterations)
    state = m.init(jax.random.key(args.seed), params, args.runs)
    propose, update = jax.jit(m.propose), jax.jit(m.update)
    n_eval = 200 if env.stochastic else 1
    ev = jax.jit(lambda th: evaluate(env, policy, th, jax.random.key(9), params, n_eval))
    chains, wins, dists = [], [], []
    for t in range(args.iterations):
        p = propose(state, params)
        keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(state.key)
        answer = jax.vmap(m.expert)(keys, p.outcome, state.best_outcome)
        best = jax.vmap(lambda a: a.best_theta)(state.archive)
        dist = np.linalg.norm(np.asarray(p.theta - best), axis=1)
        perf = ev(p.theta)
        state, _ = update(state, p, answer, params)
        if env.name == "cancer":
            shown = (f"alive {np.asarray(p.outcome.alive).astype(int)} months "
                     f"{np.asarray(p.outcome.months_lived)}")
            quality = (f"survival {np.asarray(perf.extras['survival']).round(2)} "
                       f"M+W {np.asarray(perf.value).round(1)}")
        else:
            shown = f"steps {np.asarray(p.outcome.steps)}"
            quality = f"steps {np.asarray(perf.value).astype(int)}"
        print(f"{t + 1:3d} shown {shown} won {np.asarray(answer).astype(int)} "
              f"|θ−θ_best| {dist.round(1)} chain {np.asarray(p.chain)}  proposal: {quality}")
        chains.append(np.asarray(p.chain))
        wins.append(np.asarray(answer))
        dists.append(dist)
    chains, wins, dists = np.array(chains), np.array(wins), np.array(dists)
    print(f"trace_april: {args.env}, {args.runs} runs x {args.iterations} queries: "
          f"{(chains > 0).mean():.0%} of proposals from the restart chain; the expert "
          f"preferred {wins.mean():.0%} of all proposals ({wins[chains == 0].mean():.0%} of "
          f"chain 0's, {wins[chains > 0].mean() if (chains > 0).any() else float('nan'):.0%} "
          f"of the restart chain's); median |θ − θ_best| {np.median(dists):.1f}")


if __name__ == "__main__":
    main()

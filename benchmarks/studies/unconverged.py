"""Do the loop's unconverged RankSVM solves change any self-training choice?

    python benchmarks/studies/unconverged.py [--runs 3] [--iterations 40] [--seed 0] [--noise 0.1 0]

Runs APRIL on cancer (one setting per ``--noise`` value, the env's
``noise_std``) twice from the same key:

* ``default``: the loop as shipped (``APRILConfig().solver``: FISTA with
  patience 500, then the exact active-set finish, float32);
* ``exact``: the same, except that every self-training candidate with an
  unconverged AEUS solve gets its AEUS value from float64 solves (cvxpy,
  Clarabel) of all its 2K pair problems. Every converged solve is untouched,
  so the two runs differ only where an unconverged solve was used.

More patience does not do it: ``--patience 100000 --max-iter 100000
--finish-rounds 16`` (``--converging patience``) leaves the same problems
unconverged, at float32's floor.

The loop is stepped by hand (``APRILMethod.propose``, the emulated expert,
``APRILMethod.update``, as benchmarks/studies/trace_april.py does), and per query the
two runs' proposed θ (``Proposal.theta``), ES chain and step sizes, expert
answer and recorded value (the best demonstration's true performance) are
compared exactly (bit for bit). Printed per setting: the unconverged AEUS
solves of each run (float32, as the health table counts them), how far the
unconverged candidates' float32 AEUS values were from the float64 ones, and
the first query and field where anything differs, or "no self-training
choice differs". Exit status 1 when a choice differs.
"""

import argparse
import dataclasses
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import envs
from april_jax.core.policy import MLPPolicy
from april_jax.methods.loop import APRILConfig, APRILMethod
from april_jax.ranking import criteria

FIELDS = ("theta", "chain", "sigma", "answer", "value")
_aeus32 = criteria.aeus
#: (float32 value, float64 value) of every candidate the exact run re-solved.
RESOLVED: list[tuple[float, float]] = []


def _ranksvm64(rows, C):
    """Problem (P) in float64 (cvxpy, Clarabel) → (w, F(w))."""
    import cvxpy as cp
    w = cp.Variable(rows.shape[1])
    f = 0.5 * cp.sum_squares(w) + C * cp.sum(cp.pos(1 - rows @ w))
    prob = cp.Problem(cp.Minimize(f))
    prob.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    if prob.status != "optimal":
        raise RuntimeError(f"cvxpy: {prob.status}")
    w = np.asarray(w.value, np.float64)
    return w, 0.5 * w @ w + C * np.maximum(0.0, 1.0 - rows @ w).sum()


def _brackets64(rows, mask, u_best, cands, bad, value32, C):
    """Eq. (ct)'s brackets in float64 for the candidates ``bad`` (others: NaN)."""
    rows = np.asarray(rows, np.float64)[np.asarray(mask)]
    u_best = np.asarray(u_best, np.float64)
    cands = np.asarray(cands, np.float64)
    out = np.full(cands.shape[:-1], np.nan, np.float32)
    for m in np.flatnonzero(np.asarray(bad)):
        for k in range(cands.shape[1]):
            u = cands[m, k]
            wp, fp = _ranksvm64(np.vstack([rows, u - u_best]), C)
            wm, fm = _ranksvm64(np.vstack([rows, u_best - u]), C)
            out[m, k] = wp @ u / fp + wm @ u_best / fm
        RESOLVED.append((float(value32[m]), float(out[m].astype(np.float64).mean())))
    return out


def aeus_exact(ranking, candidates, C=100.0, config=None, **kw):
    """:func:`criteria.aeus`, with the unconverged candidates' values from float64 solves.

    ``converged`` stays the float32 solver's, so the counts are those of the
    default run."""
    v = _aeus32(ranking, candidates, C, config, **kw)
    if candidates.ndim != 3:
        raise ValueError("aeus_exact: candidates must be (M, K, D)")
    dim = candidates.shape[-1]
    rows, u_best, bad = ranking.rows(dim), ranking.best_vector(dim), ~v.converged

    def resolve():
        shape = jax.ShapeDtypeStruct(candidates.shape[:-1], jnp.float32)
        return jax.pure_callback(lambda *a: _brackets64(*a, float(C)), shape, rows,
                                 ranking.mask, u_best, candidates, bad, v.value)

    per = jax.lax.cond(jnp.any(bad), resolve, lambda: v.per_trajectory)
    value = jnp.where(bad, jnp.mean(per, axis=-1), v.value)
    return v._replace(value=value, per_trajectory=jnp.where(bad[:, None], per, v.per_trajectory))


@dataclasses.dataclass(frozen=True)
class ExactMethod(APRILMethod):
    """APRIL whose self-training uses :func:`aeus_exact` (a distinct static
    argument, so nothing is shared with the default run's compiled code)."""

    def _fitness(self, arch, params):
        inner = super()._fitness(arch, params)

        def fitness(thetas, keys):
            criteria.aeus = aeus_exact  # read by the loop while it is traced
            try:
                return inner(thetas, keys)
            finally:
                criteria.aeus = _aeus32

        return fitness


def trace(env, params, solver, runs, iterations, seed, exact=False):
    """Step APRIL by hand; per query the compared fields, (T, R, ...) arrays."""
    policy = MLPPolicy.for_env(env)
    m = (ExactMethod if exact else APRILMethod)(env, policy, iterations,
                                                 APRILConfig(solver=solver))
    state = m.init(jax.random.key(seed), params, runs)
    propose, update = jax.jit(m.propose), jax.jit(m.update)
    rec = {k: [] for k in FIELDS + ("fitness", "unconverged")}
    for _ in range(iterations):
        p = propose(state, params)
        keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(state.key)
        answer = jax.vmap(m.expert)(keys, p.outcome, state.best_outcome)
        state, perf = update(state, p, answer, params)
        rec["theta"].append(np.asarray(p.theta))
        rec["chain"].append(np.asarray(p.chain))
        rec["sigma"].append(np.asarray(p.sigma))
        rec["answer"].append(np.asarray(answer))
        rec["value"].append(np.asarray(perf.value)[:, 0])
        rec["fitness"].append(np.asarray(p.fitness))
        rec["unconverged"].append(np.asarray(p.unconverged))
    out = {k: np.stack(v) for k, v in rec.items()}
    total = np.asarray(state.unconverged)
    assert np.array_equal(total, out["unconverged"].sum(0)), "state.unconverged is the sum"
    return out


def first_difference(a, b):
    """(query, field, runs) of the first difference between two traces, or None."""
    for t in range(a["theta"].shape[0]):
        for k in FIELDS:
            x, y = a[k][t], b[k][t]
            same = np.all(x == y, axis=tuple(range(1, x.ndim)))
            if not same.all():
                return t + 1, k, np.flatnonzero(~same).tolist()
    return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, nargs="+", default=[0.1, 0.0])
    ap.add_argument("--converging", choices=["exact", "patience"], default="exact",
                    help="the second run: float64 re-solves (default) or more FISTA room")
    ap.add_argument("--patience", type=int, default=100_000)
    ap.add_argument("--max-iter", type=int, default=100_000)
    ap.add_argument("--finish-rounds", type=int, default=16)
    args = ap.parse_args(argv)
    if args.runs < 1 or args.iterations < 1:
        ap.error("--runs and --iterations must be integers >= 1")
    default = APRILConfig().solver
    exact = args.converging == "exact"
    other = default if exact else dataclasses.replace(
        default, patience=args.patience, max_iter=args.max_iter, finish_rounds=args.finish_rounds)
    print(f"default solver: {default}")
    print("converging run: " + ("the default solver, unconverged candidates re-solved in "
                                "float64 (cvxpy, Clarabel)" if exact else f"{other}"))
    env, base = envs.make("cancer")
    differs = False
    for s in args.noise:
        params = dataclasses.replace(base, noise_std=float(s))
        RESOLVED.clear()
        t0 = time.perf_counter()
        a = trace(env, params, default, args.runs, args.iterations, args.seed)
        t1 = time.perf_counter()
        b = trace(env, params, other, args.runs, args.iterations, args.seed, exact=exact)
        t2 = time.perf_counter()
        ua, ub = a["unconverged"].sum(0), b["unconverged"].sum(0)
        print(f"cancer σ = {s:g}, {args.runs} runs x {args.iterations} queries, seed {args.seed}")
        print(f"  unconverged AEUS solves per run (float32): default {ua.tolist()} "
              f"({t1 - t0:.0f} s), {args.converging} run {ub.tolist()} ({t2 - t1:.0f} s)")
        if ua.sum():
            q = np.flatnonzero(a["unconverged"].sum(1)) + 1
            print(f"  queries with an unconverged solve (default): {q.tolist()}")
        if exact:
            if RESOLVED:
                v32, v64 = np.array(RESOLVED).T
                rel = np.abs(v32 - v64) / np.abs(v64)
                print(f"  candidates re-solved in float64: {len(RESOLVED)}; relative error of "
                      f"their float32 AEUS value: max {rel.max():.2e}, median {np.median(rel):.2e}")
            else:
                print("  candidates re-solved in float64: 0")
        fa, fb = a["fitness"], b["fitness"]
        rel = np.abs(fa - fb) / np.maximum(np.abs(fb), np.finfo(np.float32).tiny)
        print(f"  largest relative difference of the proposal's AEUS value: "
              f"{float(np.max(rel)):.3g}")
        diff = first_difference(a, b)
        if diff is None:
            print("  no self-training choice differs (θ, chain, step sizes, answer and "
                  "recorded value identical at every query)")
        else:
            differs = True
            t, k, runs = diff
            print(f"  FIRST DIFFERENCE: query {t}, field {k!r}, runs {runs}")
    return 1 if differs else 0


if __name__ == "__main__":
    sys.exit(main())

"""AEUS pair problems recorded from real runs, for ``benchmarks/speed/throughput_ranksvm.py``.

A *case* is what one AEUS call hands the RankSVM solver: an archive (its
constraint rows, mask and own dual solution ``alpha``, as the loop keeps them),
its best vector ``u_best``, and the distinct candidate behaviour vectors ``u``
of one self-training generation. Each candidate gives two problems (Eq. (ct)):
the archive's rows plus ``u − u_best``, and plus ``u_best − u``.

Sources:

* ``mountain_car`` and ``cancer``: ``april_jax.run`` (the loop's defaults, the
  emulated expert) for a few runs and iterations, the archives snapshotted
  after chosen iterations (``on_step``). A snapshot's candidates are one
  generation of the self-training (1+λ)-ES as it starts: λ offspring of the
  best demonstration's θ and λ of a restart θ ~ N(0, I), at σ0, each rolled
  out K times and mapped to behaviour vectors against the archive's clusters
  (private clusters included), exactly as the loop's fitness does; equal
  vectors are solved once (the loop's ``aeus_dedup``).
* ``fig1``: the artificial study of Fig. 1 (:mod:`april_jax.studies.fig1`,
  AEUS, pool on the L1 sphere), rankings snapshotted after chosen iterations;
  the candidates are a random subset of the pool points not yet queried.

``res.state.archive`` holds every run's archive with a leading run axis; the
run is indexed here with ``jax.tree.map`` (``Archive.best_theta`` and
``Ranking.rows`` read one run).

``benchmarks/speed/data/pair_cases.npz`` holds the default set (``record()``: 3 runs x
30 queries on each env, snapshots after 5, 10, 20 and 30; Fig. 1 at d = 20 and
100 after up to 60 comparisons; seed 0), recorded once so that the benchmark
does not spend minutes re-running APRIL; it is data, not a claim, and re-recording
it (the envs or the loop changed) is one command:

    python benchmarks/speed/pair_cases.py --out benchmarks/speed/data/pair_cases.npz   # about 7 minutes on 2 cores
    python benchmarks/speed/pair_cases.py --quick --out /tmp/pair_cases.npz      # a small set
"""

from __future__ import annotations

import argparse
import time
from typing import NamedTuple

import numpy as np


class PairCase(NamedTuple):
    """One archive and the distinct candidate vectors of one AEUS call (numpy)."""

    source: str  # e.g. "mountain_car run 1 after 6 queries"
    group: str  # cases of one group share their shapes (one compile)
    rows: np.ndarray  # (t, D) archive rows, 0 where masked
    mask: np.ndarray  # (t,) bool
    alpha: np.ndarray  # (t,) the archive's dual solution
    u_best: np.ndarray  # (D,)
    candidates: np.ndarray  # (n, D) distinct candidate behaviour vectors


def _run_index(tree, r):
    import jax

    return jax.tree.map(lambda x: x[r], tree)


def _distinct(u):
    """Distinct rows of ``u`` (n, D), first occurrences in order."""
    _, first = np.unique(u, axis=0, return_index=True)
    return u[np.sort(first)]


def record_april(env_name: str, runs: int, iterations: int, snapshots, seed: int = 0,
                 log=print) -> list[PairCase]:
    """Cases from ``april_jax`` runs on ``env_name`` (see the module docstring)."""
    import jax
    import jax.numpy as jnp

    import envs
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout_jit
    from april_jax.driver import drive
    from april_jax.methods.loop import APRILMethod

    env, params = envs.make(env_name)
    policy = MLPPolicy.for_env(env)
    method = APRILMethod(env, policy, iterations)
    cfg = method.config
    if cfg.terminal_cluster:
        raise NotImplementedError("pair_cases: terminal_cluster is not recorded")
    snapshots = sorted({int(q) for q in snapshots if 1 <= q <= iterations})
    kept = {}

    def on_step(done, perf, state):
        if done in snapshots:
            kept[done] = jax.device_get(state.archive)

    t0 = time.perf_counter()
    drive(method, jax.random.key(seed), params, runs, iterations, progress=False, devices=1,
          on_step=on_step)
    log(f"#   {env_name}: {runs} runs x {iterations} queries in {time.perf_counter() - t0:.1f} s")

    k, lam, es = method.num_trajectories, cfg.es.popsize, cfg.es

    @jax.jit
    def candidates(arch, key):
        k_best, k_restart, k_noise, k_roll = jax.random.split(key, 4)
        n = arch.theta.shape[-1]
        best = arch.theta[jnp.maximum(arch.ranking.best, 0)]
        restart = es.init_std * jax.random.normal(k_restart, (n,))
        parents = jnp.concatenate([jnp.broadcast_to(best, (lam, n)), jnp.broadcast_to(restart, (lam, n))])
        thetas = parents + es.sigma0 * jax.random.normal(k_noise, parents.shape)
        traj = rollout_jit(env, policy, thetas, k_roll, params, k, cfg.common_random_numbers, None)
        return method.behaviour(arch.clusters, traj.sensorimotor, traj.valid, params, batched=True).u

    cases = []
    key = jax.random.key(seed + 10_000)
    for q in snapshots:
        for r in range(runs):
            arch = _run_index(kept[q], r)
            key, sub = jax.random.split(key)
            u = np.asarray(candidates(arch, sub))
            dim = u.shape[-1]
            ranking = arch.ranking
            cases.append(PairCase(
                source=f"{env_name} run {r} after {q} queries", group=env_name,
                rows=np.asarray(ranking.rows(dim), np.float32), mask=np.asarray(ranking.mask),
                alpha=np.asarray(ranking.alpha, np.float32),
                u_best=np.asarray(ranking.best_vector(dim), np.float32),
                candidates=_distinct(u.reshape(-1, dim).astype(np.float32))))
    return cases


def record_fig1(dim: int, runs: int, iterations: int, snapshots, candidates: int, seed: int = 0,
                log=print) -> list[PairCase]:
    """Cases from the Fig. 1 study's AEUS runs at dimension ``dim`` (pool on the L1 sphere)."""
    import jax

    from april_jax.studies import fig1

    snapshots = sorted({int(q) for q in snapshots if 1 <= q <= iterations})
    keys = jax.random.split(jax.random.key(seed), runs)
    w_star, pools = jax.vmap(lambda kk: fig1.make_problem(kk, dim, "l1"))(keys)
    init = jax.jit(jax.vmap(lambda kk, p: fig1.init_state(jax.random.fold_in(kk, 1), p, iterations, 1, False)))
    state = init(keys, pools)
    one = fig1.make_step("AEUS", None, "path")
    step = jax.jit(lambda s, w, p: jax.lax.map(lambda x: one(*x), (s, w, p)))
    rng = np.random.default_rng(seed)
    cases = []
    t0 = time.perf_counter()
    for it in range(1, iterations + 1):
        state, _ = step(state, w_star, pools)
        if it not in snapshots:
            continue
        for r in range(runs):
            s = jax.device_get(_run_index(state, r))
            open_points = np.flatnonzero(~np.asarray(s.queried))
            pick = rng.choice(open_points, size=min(candidates, open_points.size), replace=False)
            pool = np.asarray(pools[r])
            ranking = s.ranking
            cases.append(PairCase(
                source=f"fig1 d = {dim} run {r} after {it} comparisons", group=f"fig1 d = {dim}",
                rows=np.asarray(ranking.rows(), np.float32), mask=np.asarray(ranking.mask),
                alpha=np.asarray(ranking.alpha, np.float32),
                u_best=np.asarray(ranking.best_vector(), np.float32),
                candidates=_distinct(pool[np.sort(pick)].astype(np.float32))))
    log(f"#   fig1 d = {dim}: {runs} runs x {iterations} comparisons in {time.perf_counter() - t0:.1f} s")
    return cases


def record(quick: bool = False, seed: int = 0, log=print) -> list[PairCase]:
    """The default set of cases (``quick``: fewer runs and snapshots)."""
    if quick:
        return (record_april("mountain_car", 2, 6, (3, 6), seed, log)
                + record_april("cancer", 2, 6, (3, 6), seed, log)
                + record_fig1(20, 2, 20, (10, 20), 40, seed, log))
    return (record_april("mountain_car", 3, 30, (5, 10, 20, 30), seed, log)
            + record_april("cancer", 3, 30, (5, 10, 20, 30), seed, log)
            + record_fig1(20, 3, 60, (15, 30, 45, 60), 40, seed, log)
            + record_fig1(100, 2, 60, (20, 40, 60), 40, seed, log))


def save(path: str, cases: list[PairCase]) -> None:
    """Write ``cases`` to ``path`` (a compressed ``.npz``), atomically."""
    arrays = {}
    for i, c in enumerate(cases):
        for field in PairCase._fields:
            arrays[f"{i}/{field}"] = np.asarray(getattr(c, field))
    from april_jax.studies.report import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, n=len(cases), **arrays)


def load(path: str) -> list[PairCase]:
    with np.load(path) as z:
        n = int(z["n"])
        return [PairCase(*(z[f"{i}/{f}"] if f not in ("source", "group") else str(z[f"{i}/{f}"])
                           for f in PairCase._fields)) for i in range(n)]


def summary(cases: list[PairCase]) -> list[str]:
    """One line per group: cases, constraints per archive, D, candidates."""
    lines = []
    for g in dict.fromkeys(c.group for c in cases):
        cs = [c for c in cases if c.group == g]
        t = [int(c.mask.sum()) for c in cs]
        n = [len(c.candidates) for c in cs]
        lines.append(f"{g}: {len(cs)} archives, {min(t)}-{max(t)} constraints (capacity {cs[0].mask.size}), "
                     f"D = {cs[0].rows.shape[1]}, {min(n)}-{max(n)} distinct candidates each, "
                     f"{2 * sum(n)} pair problems")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="where to write the cases (.npz)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cases = record(args.quick, args.seed)
    save(args.out, cases)
    for line in summary(cases):
        print(line)
    print(f"wrote {len(cases)} cases to {args.out}")


if __name__ == "__main__":
    main()

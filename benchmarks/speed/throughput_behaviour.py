"""Throughput of the ε-means leader pass: sequential ``lax.scan`` vs the fast path.

docs/design.md §2 "Speed": on mountain car the sequential 1000-step leader pass was 81 %
of an APRIL iteration. This script times both implementations of
``april_jax.core.behaviour.behaviour_batch`` on the two paper shapes, each against
an archive of at least 25 shared centres built the way the loop builds it
(committing demonstrated trajectories one by one):

* mountain car: P = 64 candidates × K = 1 trajectory × T = 1000 steps, S = 3;
* cancer:       P = 64 candidates × K = 11 trajectories × T = 12 months, S = 3;

and mountain car against an empty archive, the fast path's worst case (every
step is far from the archive, so every centre is a private one).

Trajectories are smooth random walks in [−1, 1]^3 (a velocity that is an AR(1)
process, reflected at the walls), with a realistic number of new clusters per
candidate. Compile time is measured apart (``lower().compile()`` of the public
``behaviour_batch`` under ``jax.jit``); run time is the median of repeated
calls of the compiled function, each ended by ``block_until_ready``, the two
methods' calls interleaved so that both see the same machine load. The two methods are checked to agree exactly before
anything is timed.

Run:  python benchmarks/speed/throughput_behaviour.py [--repeats 20] [--seed 0]
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.core import behaviour as bh


def smooth_walks(rng: np.random.Generator, n: int, horizon: int, dim: int,
                 step: float, rho: float) -> np.ndarray:
    """(n, horizon, dim) float32 walks in [−1, 1]^dim with AR(1) velocities."""
    x = np.empty((n, horizon, dim), np.float32)
    pos = rng.uniform(-1.0, 1.0, (n, dim))
    vel = np.zeros((n, dim))
    for t in range(horizon):
        x[:, t] = pos
        vel = rho * vel + step * rng.normal(size=(n, dim))
        pos = pos + vel
        for _ in range(2):  # reflect at the walls
            hi, lo = pos > 1.0, pos < -1.0
            pos = np.where(hi, 2.0 - pos, np.where(lo, -2.0 - pos, pos))
            vel = np.where(hi | lo, -vel, vel)
    return np.clip(x, -1.0, 1.0)


def build_archive(rng, capacity, horizon, step, rho, target):
    """Commit walks one at a time (as the loop does) until ``count ≥ target``."""
    clusters = bh.init_clusters(capacity, 3)
    valid = np.ones(horizon, bool)
    while int(clusters.count) < target:
        walk = smooth_walks(rng, 1, horizon, 3, step, rho)[0]
        clusters = bh.commit(clusters, bh.behaviour(clusters, walk, valid)).clusters
    return clusters


def compile_method(clusters, sm, valid, method):
    """The compiled batched pass for ``method`` and its compile time (s)."""
    run = jax.jit(functools.partial(bh.behaviour_batch, method=method))
    t0 = time.perf_counter()
    compiled = run.lower(clusters, sm, valid, jnp.float32(bh.DEFAULT_EPS)).compile()
    return compiled, time.perf_counter() - t0


def time_interleaved(compiled: dict, args, repeats):
    """Median run time of each compiled function, calls interleaved so that both
    see the same machine load; one warm-up call each first."""
    outs = {m: jax.block_until_ready(f(*args)) for m, f in compiled.items()}
    times = {m: [] for m in compiled}
    for _ in range(repeats):
        for m, f in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args))
            times[m].append(time.perf_counter() - t0)
    return outs, {m: statistics.median(t) for m, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args_cli = parser.parse_args()
    rng = np.random.default_rng(args_cli.seed)

    # (name, P, K, T, walk step, walk rho, archive size); the empty archive is
    # the fast path's worst case (every step is far, every centre is private).
    shapes = [
        ("mountain car", 64, 1, 1000, 0.01, 0.9, 25),
        ("mountain car, empty archive", 64, 1, 1000, 0.01, 0.9, 0),
        ("cancer", 64, 11, 12, 0.25, 0.0, 25),
    ]
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), "
          f"{platform.processor() or platform.machine()}, jax {jax.__version__}")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
          f"eps = {bh.DEFAULT_EPS}, K_max = {bh.DEFAULT_CAPACITY}, "
          f"median of {args_cli.repeats} interleaved runs\n")
    print("| shape | P×K×T | archive | private/traj (mean, max) | method "
          "| compile (s) | run (ms) | trajectories/s | speed-up |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, p, k, horizon, step, rho, target in shapes:
        clusters = build_archive(rng, bh.DEFAULT_CAPACITY, horizon, step, rho, target)
        sm = jnp.asarray(smooth_walks(rng, p * k, horizon, 3, step, rho).reshape(p, k, horizon, 3))
        valid = jnp.ones((p, k, horizon), bool)
        compiled, compile_s = {}, {}
        for method in ("scan", "fast"):
            compiled[method], compile_s[method] = compile_method(clusters, sm, valid, method)
        args = (clusters, sm, valid, jnp.float32(bh.DEFAULT_EPS))
        outs, run_s = time_interleaved(compiled, args, args_cli.repeats)
        same = all(
            np.array_equal(np.asarray(a), np.asarray(b))
            for a, b in zip(jax.tree.leaves(outs["scan"]), jax.tree.leaves(outs["fast"]))
        )
        if not same:
            raise SystemExit(f"{name}: scan and fast disagree")
        n_priv = np.asarray(outs["fast"].n_private)
        for method in ("scan", "fast"):
            print(f"| {name} | {p}×{k}×{horizon} | {int(clusters.count)} "
                  f"| {n_priv.mean():.1f}, {n_priv.max()} | {method} | {compile_s[method]:.2f} "
                  f"| {run_s[method] * 1e3:.2f} | {p * k / run_s[method]:,.0f} "
                  f"| {run_s['scan'] / run_s[method]:.1f}× |")
    print("\nscan and fast agree exactly (u, assignments, centres, counts) on every row.")


if __name__ == "__main__":
    main()

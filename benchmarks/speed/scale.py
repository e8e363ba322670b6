"""Scale: the cancer study on 2 host devices against 1, and the Fig. 2 study's peak memory.

    XLA_FLAGS=--xla_force_host_platform_device_count=2 python benchmarks/speed/scale.py
        [--runs 101] [--iterations 10] [--part speedup memory]

``speedup``: APRIL on cancer (σ = 0, the loop's defaults), ``--runs`` runs ×
``--iterations`` queries, driven once with the runs on one device and once
split over two (``shard_map`` over the run axis, padded to an even batch), in
this process on the same work. The first step of each includes its compile
and is reported apart; the ratio is of the remaining steps' wall time. The
two results must agree (same decisions; values to float32 rounding).

``memory``: the full Fig. 2 study (``benchmarks/paper/fig2_cancer.py``, every
method at every noise level, ``--runs`` runs × 40 queries) in a child
process on the same devices; prints its peak resident memory (ru_maxrss of
the child) and wall time.
"""

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

import jax
import numpy as np

import envs
from april_jax.driver import drive, use_compile_cache
from april_jax.studies import paper as studies


def speedup(runs: int, iterations: int) -> None:
    if jax.local_device_count() < 2:
        print("speedup: needs 2 devices; run with "
              "XLA_FLAGS=--xla_force_host_platform_device_count=2")
        return
    env, params = envs.make("cancer")
    method = studies.make_method("april", env, iterations)
    key = jax.random.key(0)
    out = {}
    for devices in (1, 2):
        res = drive(method, key, params, runs, iterations, progress=False, devices=devices)
        first, rest = res.seconds[0], float(np.sum(res.seconds[1:]))
        out[devices] = (res, first, rest)
        print(f"  {devices} device(s): first step (compile + run) {first:.1f} s, then "
              f"{iterations - 1} steps in {rest:.1f} s ({rest / (iterations - 1):.2f} s/step), "
              f"mean value at {iterations} queries {res.value[:, -1].mean():.4f}", flush=True)
    (r1, _, t1), (r2, _, t2) = out[1], out[2]
    same = np.mean(np.isclose(r1.value, r2.value, rtol=1e-3, atol=1e-4))
    print(f"speedup (cancer APRIL, {runs} runs x {iterations} queries, steps after the "
          f"first): {t1 / t2:.2f}x on 2 devices against 1; {same:.1%} of the (run, query) "
          f"values agree to 1e-3")


def memory(runs: int) -> None:
    script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fig2_cancer.py")
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, script, "--runs", str(runs), "--out", out,
                            "--no-progress"], capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if r.returncode != 0:
        print(r.stdout[-3000:], r.stderr[-3000:])
        raise SystemExit(f"memory: fig2_cancer.py failed with status {r.returncode}")
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    print(f"memory: the full Fig. 2 study ({runs} runs, {jax.local_device_count()} "
          f"device(s)) peaked at {peak_kb / 2**20:.2f} GiB resident, {wall:.0f} s wall")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=101)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--part", nargs="+", default=["speedup", "memory"],
                    choices=["speedup", "memory"])
    args = ap.parse_args(argv)
    if args.runs < 1 or args.iterations < 2:
        ap.error("--runs must be >= 1 and --iterations >= 2")
    use_compile_cache()
    print(f"scale: {jax.local_device_count()} local device(s), load average "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    if "speedup" in args.part:
        speedup(args.runs, args.iterations)
    if "memory" in args.part:
        memory(args.runs)


if __name__ == "__main__":
    main()

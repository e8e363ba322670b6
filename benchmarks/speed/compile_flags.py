"""What XLA's CPU compile flags cost and save on one APRIL step.

    python benchmarks/speed/compile_flags.py [--env cancer] [--runs 2] [--queries 3]

For each set of ``XLA_FLAGS`` (XLA's defaults; its classic emitters,
``--xla_cpu_use_fusion_emitters=false``; those and the LLVM module compiled in
one part, ``--xla_cpu_parallel_codegen_split_count=1``; those and LLVM's
optimisation level 0, ``--xla_backend_optimization_level=0``, the test suite's
flags, tests/conftest.py), a fresh Python process with no compile cache runs
``april_jax.run`` twice on the same shapes (keys 0 and 1) and prints:

- the process's CPU time (user + system) at the end, nearly all of it the first
  call's compiling: the share that counts when every core is busy, as under
  pytest-xdist;
- the wall time of the first call (compile + run) and of the second (run only);
- whether the values equal XLA's defaults' to the last bit, and if not, the
  largest relative difference.

Run it on a quiet machine: wall times move with what else runs, CPU times less.
"""

import argparse
import json
import os
import subprocess
import sys

FLAG_SETS = (
    ("XLA's defaults", ""),
    ("classic emitters", "--xla_cpu_use_fusion_emitters=false"),
    ("classic emitters, one LLVM part",
     "--xla_cpu_use_fusion_emitters=false --xla_cpu_parallel_codegen_split_count=1"),
    ("those and LLVM at level 0 (the suite's)",
     "--xla_cpu_use_fusion_emitters=false --xla_cpu_parallel_codegen_split_count=1"
     " --xla_backend_optimization_level=0"),
)

_CHILD = """
import json, resource, sys, time
import jax
import april_jax, envs
name, runs, queries = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
env, _ = envs.make(name)
t = time.perf_counter(); a = april_jax.run(env, key=0, runs=runs, iterations=queries, progress=False)
jax.block_until_ready(a.value); first = time.perf_counter() - t
t = time.perf_counter(); b = april_jax.run(env, key=1, runs=runs, iterations=queries, progress=False)
jax.block_until_ready(b.value); second = time.perf_counter() - t
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"cpu": ru.ru_utime + ru.ru_stime, "first": first, "second": second,
                  "values": [a.value.tolist(), b.value.tolist()]}))
"""


def _max_rel(a, b):
    """The largest |a − b| / max(|b|, 1e-30) over two nested lists of floats."""
    import numpy as np
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-30)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="cancer", choices=["cancer", "mountain_car", "swarm"])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--queries", type=int, default=3)
    args = ap.parse_args(argv)
    if args.runs < 1 or args.queries < 1:
        ap.error("--runs and --queries must be integers >= 1")
    base = None
    print(f"{args.env}: april_jax.run(runs={args.runs}, iterations={args.queries}) twice, "
          "a fresh process per flag set, no compile cache")
    for label, flags in FLAG_SETS:
        env = {k: v for k, v in os.environ.items() if k not in ("APRIL_JAX_CACHE",)}
        env["XLA_FLAGS"] = flags
        env["JAX_PLATFORMS"] = "cpu"
        out = subprocess.run([sys.executable, "-c", _CHILD, args.env, str(args.runs), str(args.queries)],
                             env=env, capture_output=True, text=True, check=False)
        if out.returncode != 0:
            print(f"  {label}: failed\n{out.stderr[-2000:]}")
            return 1
        r = json.loads(out.stdout.strip().splitlines()[-1])
        base = r["values"] if base is None else base
        same = "the same values" if r["values"] == base else (
            f"values differ from XLA's defaults' by up to {_max_rel(r['values'], base):.1e} (relative)")
        print(f"  {label:48s} CPU {r['cpu']:6.1f} s; first call {r['first']:6.1f} s, "
              f"second {r['second']:5.2f} s; {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What one-matrix-per-call linear algebra costs the APRIL loop on one device.

    python benchmarks/speed/unbatched_linalg.py [--env cancer] [--runs 21] [--queries 12]

RankSVM's QR and triangular solves run one matrix per LAPACK call under vmap
(``april_jax/ranking/ranksvm/linalg.py``: batched kernels deadlocked on two host devices,
docs/scaling.md). This runs the same APRIL study twice per repeat in one
process, with the batched kernels swapped back in and with the module's, and
prints each one's wall time after the first (compiling) step and the final
mean metric (the values must agree: the kernels are the same per matrix).
"""

import argparse
import sys
import types

import jax
import jax.numpy as jnp
import numpy as np

import envs
from april_jax.core.policy import MLPPolicy
from april_jax.driver import drive
from april_jax.methods.loop import APRILMethod
from april_jax.ranking.ranksvm import linalg

BATCHED = types.SimpleNamespace(
    qr_r=lambda a: jnp.linalg.qr(a, mode="r"),
    solve_triangular=lambda a, b, lower: jax.scipy.linalg.solve_triangular(a, b, lower=lower))
ONE_PER_CALL = types.SimpleNamespace(qr_r=linalg.qr_r, solve_triangular=linalg.solve_triangular)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="cancer", choices=["cancer", "mountain_car"])
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--queries", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    for name in ("runs", "queries", "repeats"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    env, params = envs.make(args.env)
    method = APRILMethod(env, MLPPolicy.for_env(env), args.queries)
    best, finals = {}, {}
    for rep in range(args.repeats):
        for name, kernels in (("batched", BATCHED), ("one per call", ONE_PER_CALL)):
            linalg.qr_r, linalg.solve_triangular = kernels.qr_r, kernels.solve_triangular
            jax.clear_caches()
            res = drive(method, jax.random.key(0), params, args.runs, args.queries,
                        progress=False, devices=1)
            s = np.asarray(res.seconds)
            finals.setdefault(name, set()).add(float(res.value[:, -1].mean()))
            best[name] = min(best.get(name, np.inf), float(s[1:].sum()))
            print(f"  {name}, repeat {rep + 1}: steps 2..{args.queries} {s[1:].sum():.2f} s "
                  f"(first {s[0]:.1f} s), final mean metric {res.value[:, -1].mean():.6g}",
                  flush=True)
    linalg.qr_r, linalg.solve_triangular = ONE_PER_CALL.qr_r, ONE_PER_CALL.solve_triangular
    same = len(set.union(*finals.values())) == 1
    print(f"unbatched_linalg: {args.env}, {args.runs} runs x {args.queries} queries: "
          f"batched {best['batched']:.2f} s, one per call {best['one per call']:.2f} s "
          f"(best of {args.repeats}); same final values: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

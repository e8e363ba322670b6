"""Which brax pipeline and episode length make a brax task feasible on a CPU.

    python benchmarks/studies/brax_backends.py [--env inverted_pendulum] [--backends spring positional generalized]
        [--episode-length 200] [--candidates 22] [--trajectories 11]

Rolls out ``--candidates`` random policies × ``--trajectories`` trajectories (a
tenth of the 220 self-training candidates × K = 11 of one APRIL query of one run) for the
whole episode with each backend, through ``april_jax.core.rollout`` (the path APRIL
uses), and prints the compile time, the run time, the environment steps per
second and the random policies' mean return (the backends' physics differ, so
their returns do too).
"""

import argparse
import os
import time

import jax
import numpy as np

import envs
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="inverted_pendulum")
    ap.add_argument("--backends", nargs="+", default=["spring", "positional", "generalized"])
    ap.add_argument("--episode-length", type=int, default=200)
    ap.add_argument("--candidates", type=int, default=22)
    ap.add_argument("--trajectories", type=int, default=11)
    args = ap.parse_args(argv)
    print(f"brax {args.env}: {args.candidates} random policies x {args.trajectories} "
          f"trajectories x {args.episode_length} steps, on {jax.devices()[0].platform} "
          f"({os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f})")
    for backend in args.backends:
        env, params = envs.from_brax(args.env, backend=backend,
                                     episode_length=args.episode_length)
        policy = MLPPolicy.for_env(env)
        thetas = policy.init(jax.random.key(0), (args.candidates,))
        t0 = time.perf_counter()
        jax.block_until_ready(rollout(env, policy, thetas, jax.random.key(1), params,
                                      args.trajectories, early_exit_chunk=0))
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        traj = jax.block_until_ready(rollout(env, policy, thetas, jax.random.key(2), params,
                                             args.trajectories, early_exit_chunk=0))
        run_s = time.perf_counter() - t0
        steps = args.candidates * args.trajectories * args.episode_length
        ret = np.asarray(traj.outcome.ret)
        print(f"  {backend:12s} compile + first run {compile_s:6.1f} s, run {run_s:6.3f} s = "
              f"{steps / run_s / 1e3:8.1f}k env steps/s; random policies' return mean "
              f"{ret.mean():.1f}, max {ret.max():.1f}")


if __name__ == "__main__":
    main()

"""The ``april`` console script.

    april demo [--env mountain_car] [--policies 1000] [--seed 0] [--out DIR]

``demo`` rolls out a batch of random policies (theta ~ N(0, I), the paper's
networks), prints a summary (what the emulated expert sees: the metric and the
success rate, the best policy, the throughput) and, when matplotlib is
installed (the ``[plot]`` extra), writes ``DIR/demo_<env>.png``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np


def _positive_int(name):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {text!r}")
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {value}")
        return value
    return parse


def _demo(args) -> int:
    import jax

    import envs
    from april_jax.policy import MLPPolicy
    from april_jax.rollout import rollout

    env, params = envs.make(args.env)
    policy = MLPPolicy.for_env(env)
    k = 11 if env.stochastic else 1
    key = jax.random.key(args.seed)
    k_theta, k_roll = jax.random.split(key)
    thetas = policy.init(k_theta, (args.policies,))

    t0 = time.perf_counter()
    traj = jax.block_until_ready(rollout(env, policy, thetas, k_roll, params, k))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    traj = jax.block_until_ready(rollout(env, policy, thetas, k_roll, params, k))
    run = time.perf_counter() - t0

    metric = np.asarray(env.metric(traj.outcome))  # (P, K)
    success = np.asarray(env.success(traj.outcome))
    per_policy = metric.mean(axis=1)
    best = int(np.argmin(per_policy))
    T = env.horizon(params)
    steps = args.policies * k * T
    print(f"april demo: {args.env}, {args.policies} random policies "
          f"({policy.num_params} parameters) x {k} trajectories x {T} steps")
    print(f"  compile + first run {first:.2f} s, run {run * 1e3:.1f} ms "
          f"= {steps / run / 1e6:.1f} M env steps/s on {jax.devices()[0].platform}")
    print(f"  metric (lower is better): mean {metric.mean():.3f}, median "
          f"{np.median(per_policy):.3f}, best policy #{best}: {per_policy[best]:.3f}")
    print(f"  success rate: {success.mean():.3f} of trajectories")
    if args.env == "cancer":
        alive = np.asarray(traj.outcome.alive)
        print(f"  survival: {alive.mean():.3f}; best policy's survival {alive[best].mean():.3f}")
    lengths = np.asarray(traj.length)
    print(f"  valid steps per trajectory: mean {lengths.mean():.1f}, min {lengths.min()}, max {lengths.max()}")

    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("  (install the [plot] extra to get a figure)")
        return 0
    os.makedirs(args.out, exist_ok=True)
    order = np.argsort(per_policy)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    sm = np.asarray(traj.sensorimotor)
    valid = np.asarray(traj.valid)
    labels = ("position (scaled)", "velocity (scaled)") if args.env == "mountain_car" \
        else ("tumour (scaled)", "toxicity (scaled)")
    for rank, p in enumerate(list(order[:5]) + list(order[-3:])):
        v = valid[p, 0]
        style = "-" if rank < 5 else ":"
        axes[0].plot(sm[p, 0, v, 0], sm[p, 0, v, 1], style, lw=1,
                     label=f"#{p}: {per_policy[p]:.2f}")
    axes[0].set(xlabel=labels[0], ylabel=labels[1],
                title="sensorimotor paths: 5 best (solid), 3 worst (dotted)")
    axes[0].legend(fontsize=7)
    axes[1].hist(per_policy, bins=40)
    axes[1].set(xlabel="metric of a random policy (lower is better)", ylabel="policies",
                title=f"{args.policies} random policies")
    fig.tight_layout()
    path = os.path.join(args.out, f"demo_{args.env}.png")
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)
    print(f"  wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="april", description="APRIL in JAX")
    sub = ap.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="roll out random policies and summarise them")
    demo.add_argument("--env", default="mountain_car", choices=["mountain_car", "cancer"])
    demo.add_argument("--policies", type=_positive_int("--policies"), default=1000)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--out", default="results")
    args = ap.parse_args(argv)
    if args.command == "demo":
        return _demo(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())

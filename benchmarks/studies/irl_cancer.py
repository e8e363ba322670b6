"""Why IRL is not optimal at its 2nd iteration on cancer: the policy search, or the method?

    python benchmarks/studies/irl_cancer.py [--runs 21] [--iterations 10] [--seed 0]
        [--variants spec budget2000 ...] [--noise 0] [--json OUT.json]

The projection method (april_jax.methods.irl) asks its policy search for
θ_i = argmax_θ ⟨w_i, μ(θ)⟩ with w_i = μ_E − μ̄_{i−1}. The reference policy,
whose μ_E the method matches, is itself a candidate, so

    gap_i = ⟨w_i, μ_E⟩ − ⟨w_i, μ(θ_i)⟩

tells the two failure modes apart: gap > 0 means the search returned a policy
worse *for its own objective* than the reference (the search fell short:
budget, start, σ0); gap ≤ 0 means the search did its job and the method's
iterate is simply not the expert (the maximiser of a linear reward over
cluster fractions concentrates on a few clusters; only the projection and the
final selection can recover μ_E). Per variant and iteration it prints the
mean / median final M + W of the recorded policy, ‖μ_E − μ(θ_i)‖ and the gap
(mean, and the share of runs with gap > 0.01).

Variants (all on the whole-treatment trajectory, the paper's expert):

    spec          docs/design.md §6: APRIL's self-training ES (budget 200, σ0 by dimension)
    sigma0.5      the same with σ0 = 0.5 (the earlier default)
    budget2000    budget 2000 per iteration
    budget2000x4  budget 2000, 4 chains, σ floor 0.1 (the reference search's shape)
    closest       terminal feature + select="closest" (studies' "IRL+terminal+closest")
    closest2000   the same with budget 2000
"""

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

import envs
from april_jax.core.es import ESConfig
from april_jax.core.policy import MLPPolicy
from april_jax.driver import use_compile_cache
from april_jax.methods.irl import IRLConfig, IRLMethod
from april_jax.studies.report import write_text_atomic

VARIANTS = {
    "spec": IRLConfig(),
    "sigma0.5": IRLConfig(es=ESConfig(sigma0=0.5)),
    "budget2000": IRLConfig(es=ESConfig(budget=2000)),
    "budget2000x4": IRLConfig(es=ESConfig(budget=2000, restarts=3, sigma_min=0.1)),
    "closest": IRLConfig(terminal_feature=True, select="closest"),
    "closest2000": IRLConfig(es=ESConfig(budget=2000), terminal_feature=True, select="closest"),
}


def trace(method: IRLMethod, params, key, runs: int, iterations: int) -> dict:
    """Step the method; per iteration (R,) arrays of value, distance and gap."""
    state = method.init(key, params, runs)
    step = jax.jit(method.step)
    out = {"value": [], "survival": [], "distance": [], "gap": []}
    for _ in range(iterations):
        w = state.mu_expert - state.mu_bar
        target = jnp.sum(w * state.mu_expert, axis=-1)
        state, perf = step(state, params)
        method.check_state(state)
        out["value"].append(np.asarray(perf.value[:, 0]))
        out["survival"].append(np.asarray(perf.extras["survival"][:, 0]))
        out["distance"].append(np.asarray(jnp.linalg.norm(state.mu_expert - state.mu_last, axis=-1)))
        out["gap"].append(np.asarray(target - state.search_value))
    return {k: np.stack(v, axis=1) for k, v in out.items()}          # (R, iterations)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.0)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.runs < 1 or args.iterations < 2:
        ap.error("--runs must be >= 1 and --iterations >= 2")
    if not args.noise >= 0:
        ap.error(f"--noise must be >= 0, got {args.noise}")
    use_compile_cache()
    env, params = envs.make("cancer")
    params = dataclasses.replace(params, noise_std=args.noise)
    policy = MLPPolicy.for_env(env)
    show = [i for i in (1, 2, 4, 6, 10, 20, 40) if i <= args.iterations]
    results = {}
    print(f"irl_cancer: σ = {args.noise:g}, {args.runs} runs x {args.iterations} iterations; "
          f"cells: mean / median final M + W | ‖μ_E − μ(θ_i)‖ | gap (share > 0.01)")
    for name in args.variants:
        cfg = VARIANTS[name]
        method = IRLMethod(env=env, policy=policy, config=cfg)
        t0 = time.perf_counter()
        tr = trace(method, params, jax.random.key(args.seed), args.runs, args.iterations)
        seconds = time.perf_counter() - t0
        cells = []
        for i in show:
            v, d, g = tr["value"][:, i - 1], tr["distance"][:, i - 1], tr["gap"][:, i - 1]
            cells.append(f"it {i}: {v.mean():.2f} / {np.median(v):.2f} | {d.mean():.3f} | "
                         f"{g.mean():+.3f} ({(g > 0.01).mean():.0%})")
        print(f"  {name} (budget {cfg.es.budget}, σ0 {cfg.es.sigma0_for(policy.num_params):.2f}, "
              f"{seconds:.0f} s)\n    " + "\n    ".join(cells), flush=True)
        results[name] = {k: v.tolist() for k, v in tr.items()}
    if args.json:
        write_text_atomic(args.json, json.dumps({"args": vars(args), "variants": results}))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()

"""Why APRIL stalls on cancer: what it proposes after the cure, what it is shown, what w says.

    python benchmarks/studies/cancer_stall.py [--runs 21] [--iterations 40] [--seed 0]
        [--trajectory treatment|until_death] [--preference final_sum|survival]
        [--sigma0 S] [--json OUT.json]

Runs APRIL on cancer (σ = 0) query by query and records, per run and query,
the demonstrated trajectory (tumour M, toxicity W and dose per month, with
the patient's death), the expert's answer and the best so far. A month is
*cured* once M = 0; a trajectory gives *no dose after the cure* when every
dose from the month after the cure on is below 0.1. At the end, the runs whose
best policy still scores final M + W ≥ 0.1 are the *stalled* runs; for them
it prints:

1. what self-training proposed once the best was a cure: the mean dose of the
   proposals in the months after their cure, and how many were cures that
   stop dosing;
2. whether a no-dose-after-cure trajectory was ever shown, and what the
   expert answered (and the best's final M + W at that time);
3. what the learned utility w (the archive's RankSVM solution) says: the
   trajectory of the design's optimum (full dose until cured, then none, the
   dynamics only, no net) is mapped onto the run's clusters, and ⟨w, u⟩ is
   compared for it and for the best demonstration; the clusters that
   separate the two are listed with their weights and centres in physical
   units (M, W, dose).

The same summary for the runs that reach M + W < 0.1 is printed beside it.
``--json`` writes every per-run number.
"""

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np

import envs
from april_jax.core.es import ESConfig
from april_jax.core.evaluate import evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.methods.loop import APRILConfig, APRILMethod
from april_jax.studies.report import write_text_atomic

NO_DOSE = 0.1
"""A dose below this counts as none."""


def physical(sm: np.ndarray, bound: float) -> np.ndarray:
    """(…, 3) scaled sensorimotor (M, W, dose) → physical units (M, W in
    [0, bound], dose in [0, 1]); M and W are the states *before* the dose."""
    out = np.empty_like(sm)
    out[..., :2] = (sm[..., :2] + 1.0) * bound / 2.0
    out[..., 2] = (sm[..., 2] + 1.0) / 2.0
    return out


def after_cure(traj: np.ndarray) -> tuple[int | None, float | None, bool]:
    """(month the tumour is first 0, mean dose from then on, no dose after the
    cure) of one (T, 3) physical trajectory; (None, None, False) if never cured."""
    cured = np.nonzero(traj[:, 0] <= 0.0)[0]
    if cured.size == 0:
        return None, None, False
    m = int(cured[0])
    doses = traj[m:, 2]
    return m, float(doses.mean()), bool(np.all(doses < NO_DOSE))


def optimum_trajectory(env, params) -> np.ndarray:
    """The near-optimal treatment (docs/design.md §5) (full dose while M > 0, then none),
    σ = 0, as the (T, 3) scaled sensorimotor vectors the learner would see."""
    res = env.reset(jax.random.key(0), params)
    rows = []
    for t in range(params.horizon):
        dose = jnp.where(res.state.tumor > 0.0, 1.0, 0.0)
        rows.append(np.asarray(env.sensorimotor(res.obs, dose[None], params)))
        res = env.step(jax.random.key(t), res.state, dose[None], params)
    return np.stack(rows)


def utility_of(sm: np.ndarray, centres: np.ndarray, count: int, eps: float,
               w: np.ndarray) -> tuple[float, np.ndarray, float]:
    """⟨w, u⟩ of a trajectory on the archive's clusters: each step joins its
    nearest existing centre within ε (as a candidate's steps do), the rest
    join private clusters where w is 0. Returns (utility, u, uncovered share)."""
    c = centres[:count]
    d = np.linalg.norm(sm[:, None, :] - c[None, :, :], axis=-1)
    near = d.argmin(axis=1)
    covered = d[np.arange(len(sm)), near] < eps
    u = np.zeros(centres.shape[0])
    np.add.at(u, near[covered], 1.0 / len(sm))
    return float(w[:u.shape[0]] @ u), u, float(1.0 - covered.mean())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trajectory", default="treatment", choices=list(envs.cancer.TRAJECTORIES))
    ap.add_argument("--preference", default="final_sum", choices=list(envs.CANCER_PREFERENCES))
    ap.add_argument("--sigma0", type=float, default=None,
                    help="self-training σ0 (default: the loop's, scaled by the dimension)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.runs < 1 or args.iterations < 1:
        ap.error("--runs and --iterations must be integers >= 1")
    if args.sigma0 is not None and not args.sigma0 > 0:
        ap.error(f"--sigma0 must be > 0, got {args.sigma0}")
    env, params = envs.make("cancer", trajectory=args.trajectory, preference=args.preference)
    policy = MLPPolicy.for_env(env)
    config = APRILConfig(es=ESConfig(sigma0=args.sigma0))
    m = APRILMethod(env, policy, args.iterations, config)
    state = m.init(jax.random.key(args.seed), params, args.runs)
    propose, update = jax.jit(m.propose), jax.jit(m.update)
    ev = jax.jit(lambda th: evaluate(env, policy, th, jax.random.key(9), params, 100))
    bound = float(params.state_bound)

    shown, valid, shown_sum, answers, best_sum = [], [], [], [], []
    for t in range(args.iterations):
        p = propose(state, params)
        keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(state.key)
        answer = jax.vmap(m.expert)(keys, p.outcome, state.best_outcome)
        best_sum.append(np.asarray(state.best_outcome.final_sum))
        state, _ = update(state, p, answer, params)
        shown.append(physical(np.asarray(p.trajectory_sm), bound))
        valid.append(np.asarray(p.trajectory_valid))
        shown_sum.append(np.asarray(p.outcome.final_sum))
        answers.append(np.asarray(answer))
        print(f"  query {t + 1}/{args.iterations}", end="\r", flush=True)
    shown = np.stack(shown, axis=1)          # (R, T_q, months, 3)
    valid = np.stack(valid, axis=1)          # (R, T_q, months)
    shown_sum = np.stack(shown_sum, axis=1)  # (R, T_q)
    answers = np.stack(answers, axis=1)      # (R, T_q)
    best_sum = np.stack(best_sum, axis=1)    # (R, T_q): the best's final sum before query t
    final = ev(state.archive.theta[jnp.arange(args.runs), jnp.maximum(
        state.archive.ranking.best, 0)])
    value = np.asarray(final.value)

    opt_sm = optimum_trajectory(env, params)
    opt_phys = physical(opt_sm, bound)
    rank = jax.tree.map(np.asarray, state.archive.ranking)
    clusters = jax.tree.map(np.asarray, state.archive.clusters)
    per_run = []
    for r in range(args.runs):
        n = int(rank.n_constraints[r])
        rows = rank.u[r][rank.winner[r][:n]] - rank.u[r][rank.loser[r][:n]]
        w = rows.T @ rank.alpha[r][:n]
        best_u = rank.u[r][max(int(rank.best[r]), 0)]
        j_opt, u_opt, uncovered = utility_of(opt_sm, clusters.centres[r],
                                             int(clusters.count[r]), config.eps, w)
        j_best = float(w[:best_u.shape[0]] @ best_u)
        diff = (u_opt - best_u[:u_opt.shape[0]]) * w[:u_opt.shape[0]]
        top = np.argsort(-np.abs(diff))[:4]
        seps = [{"cluster": int(k), "w": float(w[k]), "u_opt": float(u_opt[k]),
                 "u_best": float(best_u[k]),
                 "centre_M_W_dose": [round(float(x), 2) for x in physical(
                     clusters.centres[r][k], bound)]} for k in top if diff[k] != 0]
        post = []          # proposals shown while the best was already a cure
        no_dose_shown = []
        for q in range(args.iterations):
            month, mean_dose, stops = after_cure(shown[r, q][valid[r, q]])
            if stops:
                no_dose_shown.append({"query": q + 1, "won": bool(answers[r, q]),
                                      "final_sum": float(shown_sum[r, q]),
                                      "best_before": float(best_sum[r, q])})
            if month is not None:
                post.append(mean_dose)
        per_run.append({
            "run": r, "final_value": float(value[r]), "stalled": bool(value[r] >= 0.1),
            "post_cure_mean_dose": float(np.mean(post)) if post else None,
            "cured_proposals": len(post),
            "no_dose_after_cure_shown": no_dose_shown,
            "utility_optimum": j_opt, "utility_best": j_best,
            "optimum_uncovered_steps": uncovered, "separating_clusters": seps,
        })

    def summary(rows, name):
        if not rows:
            print(f"{name}: none")
            return
        shown_any = [r for r in rows if r["no_dose_after_cure_shown"]]
        first = [r["no_dose_after_cure_shown"][0] for r in shown_any]
        doses = [r["post_cure_mean_dose"] for r in rows if r["post_cure_mean_dose"] is not None]
        print(f"{name}: {len(rows)} runs, final M + W mean {np.mean([r['final_value'] for r in rows]):.2f}")
        print(f"  1. proposals that cured: {np.mean([r['cured_proposals'] for r in rows]):.1f} of "
              f"{args.iterations} per run; their mean dose after the cure "
              f"{np.mean(doses) if doses else float('nan'):.2f}")
        print(f"  2. a no-dose-after-cure trajectory was shown in {len(shown_any)} of {len(rows)} "
              f"runs; at its first showing the expert said 'better' {sum(f['won'] for f in first)} "
              f"times (its final M + W {np.mean([f['final_sum'] for f in first]) if first else float('nan'):.2f}"
              f", the best's then {np.mean([f['best_before'] for f in first]) if first else float('nan'):.2f})")
        better = sum(r["utility_optimum"] > r["utility_best"] for r in rows)
        print(f"  3. the learned utility ranks the optimum above the best demonstration in "
              f"{better} of {len(rows)} runs (mean ⟨w, u_opt⟩ "
              f"{np.mean([r['utility_optimum'] for r in rows]):.2f} vs ⟨w, u_best⟩ "
              f"{np.mean([r['utility_best'] for r in rows]):.2f}); the optimum's steps outside "
              f"every cluster: {np.mean([r['optimum_uncovered_steps'] for r in rows]):.0%}")
        for r in rows[:3]:
            print(f"     run {r['run']}: " + "; ".join(
                f"cluster {s['cluster']} (M, W, dose) {s['centre_M_W_dose']} w {s['w']:+.1f} "
                f"u_opt {s['u_opt']:.2f} u_best {s['u_best']:.2f}" for s in r["separating_clusters"][:3]))

    print(f"cancer_stall: trajectory={args.trajectory}, preference={args.preference}, σ0 "
          f"{config.es.sigma0_for(policy.num_params):.2f}, {args.runs} runs x {args.iterations} queries")
    print(f"  the optimum (full dose until cured, then none): doses "
          f"{np.round(opt_phys[:, 2], 2).tolist()}, final M + W 0")
    summary([r for r in per_run if r["stalled"]], "stalled runs (final M + W >= 0.1)")
    summary([r for r in per_run if not r["stalled"]], "runs that reach M + W < 0.1")
    if args.json:
        write_text_atomic(args.json, json.dumps({"args": vars(args), "runs": per_run}, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()

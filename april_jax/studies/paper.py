"""The paper's studies: Fig. 2 (cancer), Fig. 3 (mountain car), and the swarm.

Each (method, setting) pair is R independent runs driven by
:func:`april_jax.driver.drive` (one jitted step, checkpointed after each step
when ``out`` is given, resumable). Results go to ``out/results.csv`` in the
tidy format of :mod:`april_jax.studies.report`, figures to ``out/*.png``, and the
summary tables (mean ± standard error, median, success rate) are printed.

``benchmarks/paper/fig2_cancer.py``, ``benchmarks/paper/fig3_mountain_car.py``, ``april run``
and ``april reproduce`` are thin command lines over this module.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from typing import Any

import jax
import numpy as np

from april_jax.core.es import ESConfig
from april_jax.core.policy import MLPPolicy
from april_jax.driver import drive
from april_jax.methods.loop import APRILConfig, APRILMethod
from april_jax.studies import report

__all__ = ["LABELS", "METHODS", "make_method", "run_method", "fig2", "fig3", "swarm",
           "IRL_BUDGET", "IRL_ITERATIONS", "NOISE_LEVELS", "SWARM_METHODS", "success_threshold"]

METHODS = ("april", "irl", "irl-goal", "cmaes", "onebit", "april-utility")
"""Method names of ``april run --method`` and the studies."""

LABELS = {"april": "APRIL", "irl": "IRL", "irl-goal": "IRL+terminal+closest",
          "cmaes": "CMA-ES", "onebit": "(1+1)-ES one-bit", "april-utility": "APRIL, plain J_t"}
"""``irl`` is docs/design.md §6's reading; ``irl-goal`` its strongest honest variant: a
terminal feature (the goal on mountain car, death on cancer) and Abbeel & Ng's
final selection of the policy closest to μ_E (see :mod:`april_jax.methods.irl`)."""

IRL_BUDGET = 2000
"""Fig. 2's policy-search budget per iteration of ``irl-goal`` (the strongest
honest IRL): with APRIL's 200 the search falls short of the reference on its
own objective; 2000 closes that gap (benchmarks/studies/irl_cancer.py, docs/cancer.md)."""

IRL_ITERATIONS = 10
"""Fig. 2's IRL iterations (its claims concern iterations 2 and 7)."""

NOISE_LEVELS = (0.0, 0.05, 0.1, 0.2)
"""Fig. 2's noise levels σ of the cancer dynamics."""

def success_threshold(env: Any) -> tuple[str, float]:
    """``(op, value)`` on the metric that counts as a success for ``env``: the
    env's own ``success_threshold()`` (an optional method of the env contract,
    :mod:`envs.base`; mountain car: steps < 1000, cancer: M + W < 0.1, the swarm
    by its target, the adapters the solved return; docs/design.md §7).

    Raises:
      ValueError: ``env`` has no ``success_threshold()``.
    """
    from envs.base import offers

    if not offers(env, "success_threshold"):
        raise ValueError(f"success_threshold: env {env.name!r} has no success_threshold() "
                         "method ((op, value) on its metric)")
    return env.success_threshold()


def make_method(name: str, env: Any, points: int, *, budget: int = 200,
                sigma0: float | None = None, irl_config: Any = None, expert: Any = None,
                capacity: int | None = None, irl_budget: int | None = None,
                best: str | None = None, equal: str | None = None,
                criterion: str | None = None, eps: float | None = None,
                options: dict | None = None) -> Any:
    """The driver method for ``name`` (one of :data:`METHODS`) on ``env``.

    ``points`` is the x-axis length (queries; APRIL sizes its archive by it),
    ``budget`` the self-training (APRIL) and policy-search (IRL) budget,
    ``expert`` APRIL's jittable expert (default the env's emulated one),
    ``capacity`` the cluster buffer K_max of APRIL and IRL (default 128, docs/design.md §2),
    ``irl_budget`` the policy-search budget per iteration of ``irl-goal``, the
    strongest honest IRL (default ``budget``; ``irl``, docs/design.md §6's reading,
    always uses ``budget``), ``best`` APRIL's best rule
    (:data:`april_jax.methods.loop.BEST_RULES`; default ``APRILConfig``'s), ``equal``
    what APRIL does with an "equal" answer (:data:`april_jax.methods.loop.EQUAL_RULES`),
    ``criterion`` APRIL's self-training criterion (:data:`april_jax.methods.loop.CRITERIA`;
    default ``"aeus"``, ``"utility"`` for ``april-utility``), ``eps`` the ε of
    APRIL's sensorimotor clusters (default ``APRILConfig``'s, docs/design.md §2's 0.5),
    ``options`` any other :class:`~april_jax.methods.loop.APRILConfig` fields by name
    (e.g. ``{"best": "expected", "promotion": "evidence"}``, issue 28's remedies).
    """
    if name not in METHODS:
        raise ValueError(f"make_method: method must be one of {METHODS}, got {name!r}")
    if expert is not None and name not in ("april", "april-utility"):
        raise ValueError(f"make_method: expert applies to APRIL only, not {name!r}")
    for opt, value in (("best", best), ("equal", equal), ("criterion", criterion),
                       ("eps", eps), ("options", options)):
        if value is not None and name not in ("april", "april-utility"):
            raise ValueError(f"make_method: {opt} applies to APRIL only, not {name!r}")
    policy = MLPPolicy.for_env(env)
    es = ESConfig(budget=budget, sigma0=sigma0)
    if name in ("april", "april-utility"):
        crit = criterion or ("aeus" if name == "april" else "utility")
        cap = {} if capacity is None else {"cluster_capacity": capacity}
        if best is not None:
            cap["best"] = best
        if equal is not None:
            cap["equal"] = equal
        if eps is not None:
            cap["eps"] = eps
        unknown = sorted(set(options or {}) - {f.name for f in dataclasses.fields(APRILConfig)})
        if unknown:
            raise ValueError(f"make_method: options {unknown} are not APRILConfig fields")
        cap.update(options or {})
        return APRILMethod(env, policy, points, APRILConfig(es=es, criterion=crit, **cap),
                           expert=expert)
    if name in ("irl", "irl-goal"):
        from april_jax.methods.irl import IRLConfig, IRLMethod
        strong = dict(terminal_feature=True, select="closest") if name == "irl-goal" else {}
        if capacity is not None:
            strong["capacity"] = capacity
        irl_es = es if irl_budget is None or name == "irl" else ESConfig(budget=irl_budget,
                                                                          sigma0=sigma0)
        cfg = irl_config if irl_config is not None else IRLConfig(es=irl_es, **strong)
        return IRLMethod(env=env, policy=policy, config=cfg)
    if name == "cmaes":
        from april_jax.methods.cmaes import CMAESMethod
        return CMAESMethod.for_env(env, policy)
    from april_jax.methods.onebit import OneBitMethod
    return OneBitMethod.for_env(env, policy)


def run_method(name: str, env: Any, params: Any, setting: str, *, runs: int, points: int,
               seed: int = 0, out: str | None = None, resume: bool = False,
               progress: bool | None = None, label: str | None = None,
               **method_kwargs) -> tuple[report.Curve, float]:
    """R runs of one method in one setting → (curve, wall seconds)."""
    method = make_method(name, env, points, **method_kwargs)
    ck = None
    if out is not None:
        clean = lambda t: t.replace(" ", "_").replace("/", "_").replace(",", "")  # noqa: E731
        ck = os.path.join(out, "checkpoints", f"{clean(label or name)}_{env.name}_"
                                              f"{clean(setting)}.npz")
    t0 = time.perf_counter()
    res = drive(method, jax.random.key(seed), params, runs, points, checkpoint=ck,
                resume=resume, progress=progress)
    seconds = time.perf_counter() - t0
    curve = report.Curve(label or LABELS[name], setting, res.value, res.extras, res.health)
    return curve, seconds


_PRINT = threading.Lock()


def _in_turn(jobs: Sequence[Callable[[], Any]], executor: Executor | None) -> list[Any]:
    """Every job's result, in order: one after the other, or submitted to ``executor``.

    A study's runs of different (method, setting) pairs are independent
    programs, so running two at once changes no number; it lets one compile
    (single-threaded in XLA) while the other runs, or two compile side by side,
    where in turn one core would wait (``april reproduce --jobs``). Each job
    prints its own line when it ends.
    """
    if executor is None:
        return [job() for job in jobs]
    futures = [executor.submit(job) for job in jobs]
    return [f.result() for f in futures]


def _job(text: str, fn: Callable[[], tuple[report.Curve, float]],
         announce: bool = False) -> Callable[[], report.Curve]:
    def job():
        if announce:
            with _PRINT:
                print(f"  {text} ...", flush=True)
        c, sec = fn()
        with _PRINT:
            print(f"  {text} in {sec:.1f} s", flush=True)
        return c
    return job


def add_study_arguments(ap, out: str) -> None:
    """The command-line flags the study scripts share (``benchmarks/paper/fig*.py``)."""
    ap.add_argument("--runs", type=int, default=101)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=out)
    ap.add_argument("--methods", nargs="+", default=["april", "irl", "irl-goal", "cmaes"],
                    choices=list(METHODS))
    ap.add_argument("--budget", type=int, default=200)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    add_distributed_arguments(ap)


def add_distributed_arguments(ap) -> None:
    """``--coordinator HOST:PORT --num-processes N --process-id I`` (jax.distributed)."""
    g = ap.add_argument_group("several processes or hosts (jax.distributed)")
    g.add_argument("--coordinator", default=None,
                   help="HOST:PORT of process 0; every process runs the same command")
    g.add_argument("--num-processes", type=int, default=None)
    g.add_argument("--process-id", type=int, default=None)


def start_distributed(ap, args) -> None:
    """Join the multi-process study the flags describe (no-op without ``--coordinator``).

    Call before any JAX computation; argparse errors name a bad flag.
    """
    given = [args.coordinator is not None, args.num_processes is not None,
             args.process_id is not None]
    if not any(given):
        return
    if not all(given):
        ap.error("--coordinator, --num-processes and --process-id go together")
    if args.num_processes < 1:
        ap.error(f"--num-processes must be an integer >= 1, got {args.num_processes}")
    if not 0 <= args.process_id < args.num_processes:
        ap.error(f"--process-id must be in [0, {args.num_processes}), got {args.process_id}")
    if ":" not in args.coordinator:
        ap.error(f"--coordinator must be HOST:PORT, got {args.coordinator!r}")
    from april_jax.driver import init_distributed
    init_distributed(args.coordinator, args.num_processes, args.process_id)


def is_writer() -> bool:
    """True on the process that writes results (process 0; the only one without jax.distributed)."""
    return jax.process_index() == 0


def check_study_arguments(ap, args) -> None:
    """Reject non-positive ``--runs``, ``--iterations``, ``--budget`` (argparse error);
    join a multi-process study if ``--coordinator`` is given."""
    for name in ("runs", "iterations", "budget"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be an integer >= 1, got {getattr(args, name)}")
    if hasattr(args, "coordinator"):
        start_distributed(ap, args)


def _finish(out: str | None, name: str, curves: list[report.Curve], panels,
            ylabel: str) -> None:
    if out is None or not is_writer():
        return
    path = os.path.join(out, "results.csv")
    report.write_csv(path, curves)
    wrote = report.plot_curves(os.path.join(out, f"{name}.png"), panels, ylabel)
    print(f"wrote {path}" + (f" and {os.path.join(out, name + '.png')}" if wrote else
                             " (install the [plot] extra for the figure)"))


def fig2(noise: Sequence[float] = NOISE_LEVELS, *, runs: int = 101, iterations: int = 40,
         seed: int = 0, out: str | None = "results/fig2", methods: Sequence[str] = (
             "april", "irl", "irl-goal", "cmaes"), resume: bool = False, progress: bool | None = None,
         budget: int = 200, preference: str = "final_sum",
         irl_budget: int | None = IRL_BUDGET,
         irl_iterations: int | None = IRL_ITERATIONS,
         executor: Executor | None = None) -> list[report.Curve]:
    """Fig. 2: cancer treatment at each noise level, every method.

    ``preference`` is the emulated expert (``envs.make("cancer",
    preference=...)``): ``"final_sum"``, the paper's, or ``"survival"``;
    ``irl_budget`` the policy-search budget per iteration of ``irl-goal``
    (default :data:`IRL_BUDGET`; ``None``: ``budget``); ``irl_iterations``
    the IRL iterations run (default :data:`IRL_ITERATIONS`, at most
    ``iterations``; ``None``: ``iterations``); ``executor``: run the
    (σ, method) pairs on it, several at once (:func:`_in_turn`; same numbers).
    """
    import envs

    env, base = envs.make("cancer", preference=preference)
    jobs = []
    for s in noise:
        params = dataclasses.replace(base, noise_std=float(s))
        for m in methods:
            points = iterations
            if m.startswith("irl") and irl_iterations is not None:
                points = min(iterations, irl_iterations)
            fn = functools.partial(run_method, m, env, params, f"{s:g}", runs=runs, points=points,
                                   seed=seed, out=out, resume=resume, progress=progress,
                                   budget=budget, irl_budget=irl_budget)
            jobs.append(_job(f"cancer σ={s:g} {LABELS[m]}: {runs} runs x {points}", fn,
                             announce=executor is not None))
    curves = _in_turn(jobs, executor)
    rows = [curves[i * len(methods):(i + 1) * len(methods)] for i in range(len(noise))]
    panels = [(f"cancer, noise σ = {s:g}", row) for s, row in zip(noise, rows)]
    with _PRINT:
        print(report.summary_table(curves, success_threshold(env), extra="survival"))
        report.print_health(curves)
    _finish(out, "fig2_cancer", curves, panels, "final M + W of the best policy")
    return curves


def fig3(*, runs: int = 101, iterations: int = 40, seed: int = 0,
         out: str | None = "results/fig3", methods: Sequence[str] = ("april", "irl", "irl-goal", "cmaes"),
         resume: bool = False, progress: bool | None = None,
         budget: int = 200, executor: Executor | None = None) -> list[report.Curve]:
    """Fig. 3: mountain car, every method (``executor`` as in :func:`fig2`)."""
    import envs

    env, params = envs.make("mountain_car")
    jobs = [_job(f"mountain car {LABELS[m]}: {runs} runs x {iterations}",
                 functools.partial(run_method, m, env, params, "mountain_car", runs=runs,
                                   points=iterations, seed=seed, out=out, resume=resume,
                                   progress=progress, budget=budget), announce=executor is not None)
            for m in methods]
    curves = _in_turn(jobs, executor)
    with _PRINT:
        print(report.summary_table(curves, success_threshold(env)))
        report.print_health(curves)
    _finish(out, "fig3_mountain_car", curves, [("mountain car", curves)],
            "steps to the top of the best policy (1000: never)")
    return curves


SWARM_METHODS = ("april", "cmaes", "irl")
"""The swarm study's default methods (``random`` is always added: the best of
``i`` random policies the expert was shown, at no extra simulation)."""

SWARM_CAPACITY = 256
"""The swarm study's cluster buffer K_max (APRIL and IRL): eight robots' pooled
vectors outgrow docs/design.md §2's 128 (dispersion overflowed it in 2 of 21 APRIL runs
and stopped IRL within 40 queries)."""

SWARM_SNAPSHOTS = (1, 10, 20, 40)
"""Queries after which the paths picture shows APRIL's best policy (run 0)."""


def _random_search(env, params, runs: int, points: int, seed: int, pool: int = 1000):
    """θ ~ N(0, I) policies: the metric of ``pool`` of them, and R random-search
    curves (the best of the first i of ``points`` random policies, by the expert)."""
    from april_jax.core.rollout import rollout_jit

    policy = MLPPolicy.for_env(env)
    key = jax.random.fold_in(jax.random.key(seed), 7919)
    thetas = policy.init(key, (pool,))
    traj = rollout_jit(env, policy, thetas, jax.random.key(seed), params, 1, False, None)
    metric = np.asarray(env.metric(traj.outcome))[:, 0]
    extras = {k: np.asarray(v)[:, 0] for k, v in env.report(traj.outcome).items()}
    pick = np.random.default_rng(seed).integers(0, pool, size=(runs, points))
    # The expert keeps the better of (best so far, new): the running best by the metric.
    shown = metric[pick]
    best = np.minimum.accumulate(shown, axis=1)
    # Which policy is the best so far (the last strict improvement), for the
    # other criteria's curves.
    improved = shown < np.concatenate([np.full((runs, 1), np.inf), best[:, :-1]], axis=1)
    last = np.maximum.accumulate(np.where(improved, np.arange(points), 0), axis=1)
    chosen = np.take_along_axis(pick, last, axis=1)
    curve_extras = {k: v[chosen] for k, v in extras.items()}
    return metric, report.Curve("random policies, best shown", env.target, best, curve_extras)


SWARM_LAYOUTS = 32
"""Random start layouts of the robustness re-evaluation."""


def _final_thetas(name: str, state) -> np.ndarray:
    """(R, n) each run's final policy: the one whose performance is recorded."""
    if name in ("april", "april-utility"):
        return np.asarray(jax.vmap(lambda a: a.best_theta)(state.archive))
    if name in ("irl", "irl-goal"):
        return np.asarray(state.report_theta)
    return np.asarray(state.best_theta)


def _layout_values(env, params, thetas, seed: int, layouts: int = SWARM_LAYOUTS) -> np.ndarray:
    """(P,) each policy's metric averaged over ``layouts`` random start layouts
    (the same layouts for every policy)."""
    from april_jax.core.evaluate import evaluate

    moved = dataclasses.replace(env, random_start=True)
    thetas = jax.numpy.asarray(thetas, jax.numpy.float32)
    return np.asarray(evaluate(moved, MLPPolicy.for_env(moved), thetas,
                               jax.random.key(seed + 104729), params, layouts).value)


def _print_sensitivity(env, params, policy, theta, recorded: float) -> None:
    """Run 0's final policy, rolled out four ways: how chaotic the contacts are."""
    from april_jax.core.evaluate import evaluate
    from april_jax.studies.swarm_views import value_of

    def alone(th):
        th = jax.numpy.asarray(th, jax.numpy.float32)[None]
        return float(evaluate(env, policy, th, jax.random.key(0), params, 1).value[0])

    nudge = 1e-6 * np.asarray(jax.random.normal(jax.random.key(1), theta.shape))
    print(f"  swarm {env.target} APRIL run 0's final policy: {recorded:.3f} in the loop's "
          f"evaluation, {alone(theta):.3f} rolled out alone, {alone(theta + nudge):.3f} with θ "
          f"moved by 1e-6, {value_of(env.paths(policy, theta, params), env.target):.3f} in "
          "the unbatched paths scan")


def swarm(targets: Sequence[str] = ("aggregation", "dispersion"), *, runs: int = 21,
          iterations: int = 40, seed: int = 0, out: str | None = "results/swarm",
          methods: Sequence[str] = SWARM_METHODS, num_robots: int = 8, budget: int = 200,
          resume: bool = False, progress: bool | None = None, gif: bool = True,
          devices: int | None = None, capacity: int = SWARM_CAPACITY,
          sigma0: float | None = None) -> dict:
    """The swarm study (issue 6): APRIL and the baselines on each collective target.

    ``sigma0``: the self-training / IRL policy-search step size (``None``: by
    the policy's dimension, 1.0 for 8 robots; docs/swarm.md was measured
    with 0.5, the default before the rule).

    Returns a dict with the curves, the random-policy metrics per target, the
    rollout throughput and APRIL's per-iteration wall time per target.
    """
    import envs
    from april_jax.core.rollout import rollout_jit

    for t in targets:
        if t not in envs.SWARM_TARGETS:
            raise ValueError(f"swarm: target must be in {envs.SWARM_TARGETS}, got {t!r}")
    curves, panels, rows, info = [], [], [], {"random": {}, "april_step_s": {},
                                               "april_compile_s": {}, "seconds": {}}
    # Throughput of the batched rollout APRIL's self-training runs: R runs x
    # (chains x lambda) candidates per generation, all robots, the full horizon.
    env, params = envs.make("swarm", num_robots=num_robots, target=targets[0])
    policy = MLPPolicy.for_env(env)
    es = ESConfig(budget=budget)
    batch = runs * es.chains * es.per_generation
    thetas = policy.init(jax.random.key(seed), (batch,))
    t0 = time.perf_counter()
    jax.block_until_ready(rollout_jit(env, policy, thetas, jax.random.key(1), params, 1, False, None))
    compile_s = time.perf_counter() - t0
    reps, t0 = 3, time.perf_counter()
    for i in range(reps):
        jax.block_until_ready(rollout_jit(env, policy, thetas, jax.random.key(2 + i), params, 1,
                                          False, None))
    run_s = (time.perf_counter() - t0) / reps
    steps = batch * env.horizon(params)
    info["throughput"] = dict(candidates=batch, robots=num_robots, steps=env.horizon(params),
                              compile_s=compile_s, run_s=run_s, env_steps_per_s=steps / run_s,
                              robot_steps_per_s=steps * num_robots / run_s)
    print(f"  swarm rollout: {batch} candidates x {num_robots} robots x {env.horizon(params)} "
          f"steps in {run_s:.3f} s (compile {compile_s:.1f} s): {steps / run_s / 1e3:.1f}k env "
          f"steps/s = {steps * num_robots / run_s / 1e6:.2f}M robot-steps/s")

    for target in targets:
        env, params = envs.make("swarm", num_robots=num_robots, target=target)
        rand_metric, rand_curve = _random_search(env, params, runs, iterations, seed)
        info["random"][target] = rand_metric
        if any(m.startswith("irl") for m in methods):
            from april_jax.methods.reference import load_reference, reference_policy

            reference_policy(env, params)  # searched once, then read from the cache
            ref = load_reference(env, params)
            print(f"  swarm {target}: IRL's reference policy scores "
                  f"{ref.meta['measured']['value']:.3f}")
        robust = {"random θ ~ N(0, I)": _layout_values(
            env, params, policy.init(jax.random.key(seed + 3), (100,)), seed)}
        print(f"  swarm {target}: random policy θ ~ N(0, I): mean {rand_metric.mean():.3f}, "
              f"median {np.median(rand_metric):.3f}, best of {len(rand_metric)} "
              f"{rand_metric.min():.3f}")
        row, snaps = [rand_curve], {}
        for m in methods:
            method = make_method(m, env, iterations, budget=budget, sigma0=sigma0,
                                 capacity=None if m == "cmaes" else capacity)
            ck = None if out is None else os.path.join(out, "checkpoints",
                                                       f"{m}_swarm_{target}.npz")
            def snapshot(done, perf, state, _snaps=snaps):
                if done in SWARM_SNAPSHOTS:  # run 0's best policy
                    _snaps[done] = _final_thetas("april", state)[0]
            t0 = time.perf_counter()
            res = drive(method, jax.random.key(seed), params, runs, iterations, checkpoint=ck,
                        resume=resume, progress=progress, devices=devices,
                        on_step=snapshot if m == "april" else None)
            sec = time.perf_counter() - t0
            c = report.Curve(LABELS[m], target, res.value, res.extras, res.health)
            row.append(c)
            finals = _final_thetas(m, res.state)
            robust[c.method] = _layout_values(env, params, finals, seed)
            if m == "april":
                _print_sensitivity(env, params, policy, finals[0], float(res.value[0, -1]))
            info["seconds"][(m, target)] = sec
            msg = f"  swarm {target} {c.method}: {runs} runs x {iterations} in {sec:.1f} s"
            if m == "april" and len(res.seconds) > 1:
                step_s = float(np.median(res.seconds[1:]))
                info["april_step_s"][target] = step_s
                info["april_compile_s"][target] = res.seconds[0]
                msg += (f" (one iteration of all {runs} runs: {step_s:.2f} s; the first, "
                        f"with compilation, {res.seconds[0]:.1f} s)")
            print(msg)
        curves += row
        info.setdefault("layouts", {})[target] = robust
        panels.append((f"swarm, {target} ({num_robots} robots)", row))
        if snaps:
            from april_jax.studies.swarm_views import value_of

            p = env.paths(policy, policy.init(jax.random.key(seed + 1)), params)
            pics = [(f"a random θ: {value_of(p, target):.2f}", p)]
            for q in sorted(snaps):
                p = env.paths(policy, snaps[q], params)
                pics.append((f"APRIL, {q} {'query' if q == 1 else 'queries'}: "
                             f"{value_of(p, target):.2f}", p))
            rows.append((target, pics))
            info.setdefault("paths", {})[target] = pics

    print(_swarm_table(curves))
    print(f"the final policies from {SWARM_LAYOUTS} random start layouts (mean over layouts; "
          "mean ± standard error over runs / policies (median)):")
    print("| target | policies | value over random layouts | value on the fixed layout |")
    print("|---|---|---|---|")
    for target, robust in info.get("layouts", {}).items():
        fixed = {c.method: c.value[:, -1] for c in curves if c.setting == target}
        for name, v in robust.items():
            se = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
            f = fixed.get(name)
            print(f"| {target} | {name} | {v.mean():.3f} ± {se:.3f} ({np.median(v):.3f}) | "
                  + (f"{f.mean():.3f} ({np.median(f):.3f})" if f is not None else
                     f"{info['random'][target].mean():.3f} ({np.median(info['random'][target]):.3f})")
                  + " |")
    report.print_health(curves)
    if out is not None and is_writer():
        path = os.path.join(out, "results.csv")
        report.write_csv(path, curves)
        wrote = report.plot_curves(os.path.join(out, "swarm.png"), panels,
                                   "collective criterion of the best policy (lower is better)")
        print(f"wrote {path}" + (f" and {os.path.join(out, 'swarm.png')}" if wrote else
                                 " (install the [plot] extra for the figures)"))
        if rows:
            from april_jax.studies import swarm_views

            radius = envs.make("swarm", num_robots=num_robots)[0].radius
            if swarm_views.plot_paths(os.path.join(out, "swarm_paths.png"), rows, radius):
                print(f"wrote {os.path.join(out, 'swarm_paths.png')}")
            if gif:
                for target, pics in rows:
                    gif_path = os.path.join(out, f"swarm_{target}.gif")
                    if swarm_views.write_gif(gif_path, pics[-1][1], radius,
                                             f"{target}: {pics[-1][0]}"):
                        print(f"wrote {gif_path}")
    info["curves"] = curves
    return info


def _swarm_table(curves) -> str:
    """Mean ± standard error (median) at 5 … 40 queries, and the other criterion."""
    import math

    points = min(c.points for c in curves)
    ts = report.checkpoints(points) or [points]
    lines = ["| target | method | " + " | ".join(f"{t} queries" for t in ts)
             + " | at the end: spread / nn distance |",
             "|---|---|" + "---|" * (len(ts) + 1)]
    for c in curves:
        cells = []
        for t in ts:
            v = c.value[:, t - 1]
            se = v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan")
            cells.append(f"{v.mean():.3f} ± {se:.3f} ({np.median(v):.3f})")
        end = "/".join(f"{c.extras[k][:, -1].mean():.2f}" if k in c.extras else "-"
                       for k in ("spread", "nn_distance"))
        lines.append(f"| {c.setting} | {c.method} | " + " | ".join(cells) + f" | {end} |")
    return "\n".join(lines)

"""The paper's studies: Fig. 2 (cancer) and Fig. 3 (mountain car).

Each (method, setting) pair is R independent runs driven by
:func:`april_jax.driver.drive` (one jitted step, checkpointed after each step
when ``out`` is given, resumable). Results go to ``out/results.csv`` in the
tidy format of :mod:`april_jax.report`, figures to ``out/*.png``, and the
summary tables (mean ± standard error, median, success rate) are printed.

``benchmarks/fig2_cancer.py``, ``benchmarks/fig3_mountain_car.py``, ``april run``
and ``april reproduce`` are thin command lines over this module.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any, Sequence

import jax
import numpy as np

from april_jax import report
from april_jax.driver import drive
from april_jax.es import ESConfig
from april_jax.loop import APRILConfig, APRILMethod
from april_jax.policy import MLPPolicy

__all__ = ["LABELS", "METHODS", "make_method", "run_method", "fig2", "fig3",
           "NOISE_LEVELS", "SUCCESS"]

METHODS = ("april", "irl", "irl-goal", "cmaes", "onebit", "april-utility")
"""Method names of ``april run --method`` and the studies."""

LABELS = {"april": "APRIL", "irl": "IRL", "irl-goal": "IRL+terminal+closest",
          "cmaes": "CMA-ES", "onebit": "(1+1)-ES one-bit", "april-utility": "APRIL, plain J_t"}
"""``irl`` is SPEC §6's reading; ``irl-goal`` its strongest honest variant: a
terminal feature (the goal on mountain car, death on cancer) and Abbeel & Ng's
final selection of the policy closest to μ_E (see :mod:`april_jax.irl`)."""

NOISE_LEVELS = (0.0, 0.05, 0.1, 0.2)
"""Fig. 2's noise levels σ of the cancer dynamics."""

SUCCESS = {"mountain_car": ("<", 1000.0), "cancer": ("<", 0.1)}
"""Success: reached the top (steps < 1000); M + W < 0.1 (SPEC §7)."""


def make_method(name: str, env: Any, points: int, *, budget: int = 200,
                sigma0: float = 0.5, irl_config: Any = None, expert: Any = None) -> Any:
    """The driver method for ``name`` (one of :data:`METHODS`) on ``env``.

    ``points`` is the x-axis length (queries; APRIL sizes its archive by it),
    ``budget`` the self-training (APRIL) and policy-search (IRL) budget,
    ``expert`` APRIL's jittable expert (default the env's emulated one).
    """
    if name not in METHODS:
        raise ValueError(f"make_method: method must be one of {METHODS}, got {name!r}")
    if expert is not None and name not in ("april", "april-utility"):
        raise ValueError(f"make_method: expert applies to APRIL only, not {name!r}")
    policy = MLPPolicy.for_env(env)
    es = ESConfig(budget=budget, sigma0=sigma0)
    if name in ("april", "april-utility"):
        crit = "aeus" if name == "april" else "utility"
        return APRILMethod(env, policy, points, APRILConfig(es=es, criterion=crit),
                           expert=expert)
    if name in ("irl", "irl-goal"):
        from april_jax.irl import IRLConfig, IRLMethod
        strong = dict(terminal_feature=True, select="closest") if name == "irl-goal" else {}
        cfg = irl_config if irl_config is not None else IRLConfig(es=es, **strong)
        return IRLMethod(env=env, policy=policy, config=cfg)
    if name == "cmaes":
        from april_jax.cmaes import CMAESMethod
        return CMAESMethod.for_env(env, policy)
    from april_jax.cmaes import OneBitMethod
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


def add_study_arguments(ap, out: str) -> None:
    """The command-line flags the study scripts share (``benchmarks/fig*.py``)."""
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


def _print_health(curves) -> None:
    table = report.health_table(curves)
    if table:
        print("numerical health (runs affected / runs, total count (largest in one run)):")
        print(table)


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
         budget: int = 200) -> list[report.Curve]:
    """Fig. 2: cancer treatment at each noise level, every method."""
    import envs

    env, base = envs.make("cancer")
    curves, panels = [], []
    for s in noise:
        params = dataclasses.replace(base, noise_std=float(s))
        row = []
        for m in methods:
            c, sec = run_method(m, env, params, f"{s:g}", runs=runs, points=iterations,
                                seed=seed, out=out, resume=resume, progress=progress,
                                budget=budget)
            print(f"  cancer σ={s:g} {c.method}: {runs} runs x {iterations} in {sec:.1f} s")
            row.append(c)
        curves += row
        panels.append((f"cancer, noise σ = {s:g}", row))
    print(report.summary_table(curves, SUCCESS["cancer"], extra="survival"))
    _print_health(curves)
    _finish(out, "fig2_cancer", curves, panels, "final M + W of the best policy")
    return curves


def fig3(*, runs: int = 101, iterations: int = 40, seed: int = 0,
         out: str | None = "results/fig3", methods: Sequence[str] = ("april", "irl", "irl-goal", "cmaes"),
         resume: bool = False, progress: bool | None = None,
         budget: int = 200) -> list[report.Curve]:
    """Fig. 3: mountain car, every method."""
    import envs

    env, params = envs.make("mountain_car")
    curves = []
    for m in methods:
        c, sec = run_method(m, env, params, "mountain_car", runs=runs, points=iterations,
                            seed=seed, out=out, resume=resume, progress=progress,
                            budget=budget)
        print(f"  mountain car {c.method}: {runs} runs x {iterations} in {sec:.1f} s")
        curves.append(c)
    print(report.summary_table(curves, SUCCESS["mountain_car"]))
    _print_health(curves)
    _finish(out, "fig3_mountain_car", curves, [("mountain car", curves)],
            "steps to the top of the best policy (1000: never)")
    return curves

"""Issue 28's remedies against the paper's rule, on paired seeds, counted in answers.

    python benchmarks/studies/remedies.py [--runs 21] [--iterations 40] [--seed 0]
        [--settings "cancer 0.1" "mountain_car flip=0.2" ...]
        [--variants paper expected evidence expected+evidence fresh ...] [--grid]
        [--out results/remedies] [--resume]

Each setting (``ENV [σ] [TARGET] [TEACHER]``, as :mod:`april_jax.studies.diagnosis` reads
it) runs under each variant of :data:`VARIANTS`, an
:class:`~april_jax.methods.loop.APRILConfig` beside the paper's, with the same
seed, so run r of every variant starts from the same key: the differences
are paired. Every run is recorded query by query by
:func:`april_jax.studies.diagnosis.diagnose` (the champion's expected value,
its wrong promotions, the answers asked), into ``OUT/diagnosis.csv`` under
the label ``SETTING / VARIANT``, rewritten atomically after each pair
(``--resume`` skips the pairs it holds).

The evidence rule asks some pairs more than once, so its curves are read
against **answers asked**, not queries: a run's value at A answers is its
champion's after the last query that brought its answers to at most A
(:func:`value_at`). :func:`paired_tables` prints, per setting and answer
count, each variant's mean and its paired difference from the paper's rule
(± the paired standard error), and the worst later-minus-earlier change of
each variant's curve over every pair of answer counts from 10 on, in paired
standard errors (more answers never hurt: no entry beyond +1).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence

import numpy as np

from april_jax.studies import diagnosis

__all__ = ["VARIANTS", "GRID", "value_at", "paired_tables", "plot", "main"]

VARIANTS = {
    "paper": {},
    "expected": {"best": "expected"},
    "evidence": {"promotion": "evidence"},
    "expected+evidence": {"best": "expected", "promotion": "evidence"},
    "fresh": {"champion": "fresh"},
    "fresh+expected": {"champion": "fresh", "best": "expected"},
    "fresh+expected+evidence": {"champion": "fresh", "best": "expected", "promotion": "evidence"},
    "posterior": {"best": "posterior"},
    "posterior+evidence": {"best": "posterior", "promotion": "evidence"},
    "fresh+posterior": {"champion": "fresh", "best": "posterior"},
    "confident": {"best": "confident"},
    "posterior20": {"best": "posterior", "bayes_factor": 20.0},
    "surprise": {"promotion": "surprise"},
    "posterior+surprise": {"best": "posterior", "promotion": "surprise"},
}
"""The variants: ``name -> APRILConfig fields`` (``paper``: the paper's rule, the reference)."""

_CANCER = ["paper", "expected", "evidence", "expected+evidence", "fresh+expected"]
_FLIPS = ["paper", "expected", "evidence", "expected+evidence"]
GRID = {
    "cancer 0.1": _CANCER,
    "mountain_car flip=0.2": _FLIPS,
    "cancer 0": _CANCER,
    "mountain_car": _FLIPS,
    "cancer flip=0.1": _FLIPS,
    "mountain_car flip=0.1": _FLIPS,
    "cancer 0.2": _CANCER,
    "cancer 0.05": _CANCER,
    "cancer flip=0.2": _FLIPS,
    "cancer beta=0.1,eps=0.1,equal=0.05": _FLIPS,
    "mountain_car beta=20,eps=0.1,equal=10": _FLIPS,
    "swarm aggregation": _FLIPS,
    "swarm dispersion": _FLIPS,
}
"""Issue 28's grid (``--grid``): setting → variants, the most telling settings first. The
B-Pref mixes are those of docs/robustness.md's pilots (Boltzmann, 10 % mistakes, "equal"
within a band); a fresh champion only differs from a stored one under noisy dynamics (the
swarm's are deterministic: its two targets measure what each rule costs a perfect expert)."""

_SEP = " / "


def value_at(d: dict[str, np.ndarray], answers: int, column: str = "expected") -> np.ndarray:
    """(R,) each run's ``column`` after the last query with at most ``answers`` answers.

    Args:
      d: one setting's :func:`~april_jax.studies.diagnosis.diagnose` record.
      answers: the answer count A >= 1.
      column: ``expected`` (the champion's expected metric) or ``success``.

    Returns:
      NaN for a run whose first query already took more than A answers.

    Raises:
      ValueError: a run that has not reached A answers at its last query.
    """
    asked = np.asarray(d["answers"])
    if np.any(asked[:, -1] < answers):
        raise ValueError(f"value_at: {int(np.sum(asked[:, -1] < answers))} run(s) stop before "
                         f"{answers} answers (at least {int(asked[:, -1].min())}); run more queries")
    within = asked <= answers
    last = within.shape[1] - 1 - np.argmax(within[:, ::-1], axis=1)
    out = np.asarray(d[column], float)[np.arange(asked.shape[0]), last]
    return np.where(within.any(axis=1), out, np.nan)


def _se(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1) / np.sqrt(x.size)) if x.size > 1 else 0.0


def _worst_drop(d, last: int) -> float:
    """The largest mean(later − earlier) / paired s.e. over every pair of answer counts
    10 ≤ a < b ≤ ``last`` (lower is better); NaN when ``last`` < 11."""
    counts = list(range(10, last + 1))
    if len(counts) < 2:
        return float("nan")
    values = {a: value_at(d, a) for a in counts}
    worst = -np.inf
    for i, a in enumerate(counts):
        for b in counts[i + 1:]:
            diff = values[b] - values[a]
            se = _se(diff)
            worst = max(worst, diff.mean() / se if se > 0 else (0.0 if diff.mean() <= 0 else np.inf))
    return worst


def paired_tables(folder: str, settings: Sequence[str] | None = None,
                  at: Sequence[int] | None = None) -> str:
    """The paired comparison of ``folder``'s variants, one table per setting.

    Args:
      folder: a results folder this study wrote.
      settings: the settings to show (default all, in the file's order).
      at: the answer counts (default 10, 20, 40).

    Returns:
      Markdown: per setting, a row per variant with its mean expected metric
      at each answer count (lower is better), ``Δ`` its paired difference
      from ``paper`` ± the paired s.e., the champion's success rate over its
      evaluation rollouts at the last count, averaged over runs (mountain car,
      deterministic: the share of runs at the top), the answers per query,
      and the worst later − earlier change over every pair of answer counts
      from 10 to the last, in paired s.e. (> 1: more answers hurt).

    Raises:
      ValueError: a setting without a ``paper`` row, or one not in ``folder``.
    """
    results = diagnosis.read(folder)
    by_setting: dict[str, dict[str, dict]] = {}
    for label, d in results.items():
        setting, _, variant = label.rpartition(_SEP)
        by_setting.setdefault(setting, {})[variant] = d
    names = list(settings) if settings else list(by_setting)
    missing = [n for n in names if n not in by_setting]
    if missing:
        raise ValueError(f"remedies: settings {missing} not in {folder} (it has {list(by_setting)})")
    marks = list(at or (10, 20, 40))
    parts = []
    for name in names:
        rows = by_setting[name]
        if "paper" not in rows:
            raise ValueError(f"remedies: setting {name!r} has no paper row to pair with")
        ref = rows["paper"]
        runs = ref["expected"].shape[0]
        head = ["variant"] + [f"{a} answers (Δ vs paper)" for a in marks] + [
            f"success at {marks[-1]} answers", "answers per query", "worst later − earlier (s.e.)"]
        lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
        for variant, d in rows.items():
            cells = [f"**{variant}**" if variant == "paper" else variant]
            for a in marks:
                v = value_at(d, a)
                if variant == "paper":
                    cells.append(f"{v.mean():.4g}")
                else:
                    diff = v - value_at(ref, a)
                    cells.append(f"{v.mean():.4g} ({diff.mean():+.3g} ± {_se(diff):.2g})")
            top = value_at(d, marks[-1], "success") if "success" in d else None
            cells.append("–" if top is None else f"{100 * np.mean(top):.0f} %")
            q = d["answers"].shape[1]
            cells.append(f"{d['answers'][:, -1].mean() / q:.2f}")
            worst = _worst_drop(d, marks[-1])
            cells.append("–" if np.isnan(worst) else f"{worst:+.1f}")
            lines.append("| " + " | ".join(cells) + " |")
        parts.append(f"**{name}** ({runs} runs, paired seeds)\n\n" + "\n".join(lines))
    if any("fresh" in variant for name in names for variant in by_setting[name]):
        parts.append("A *fresh* variant shows the expert two new trajectories per answer (the "
                     "new policy's and the best's, under one key); the others show one new "
                     "trajectory beside the best's stored one.")
    return "\n\n".join(parts)


def plot(folder: str, out: str | None = None) -> str:
    """Each setting's mean curve per variant against answers asked → ``OUT`` (a PNG).

    Needs matplotlib (the ``plot`` extra). Returns the path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from april_jax.studies.report import save_figure

    results = diagnosis.read(folder)
    settings = list(dict.fromkeys(label.rpartition(_SEP)[0] for label in results))
    cols = min(4, len(settings))
    rows = -(-len(settings) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    colours = {v: f"C{i}" for i, v in enumerate(VARIANTS)}
    for ax, setting in zip(axes.flat, settings):
        for label, d in results.items():
            if label.rpartition(_SEP)[0] != setting:
                continue
            variant = label.rpartition(_SEP)[2]
            # up to the queries' count: every variant's curve over the same answers
            top = min(int(d["answers"][:, -1].min()), d["answers"].shape[1])
            xs = np.arange(1, top + 1)
            ys = [np.nanmean(value_at(d, a)) for a in xs]
            ax.plot(xs, ys, label=variant, color=colours.get(variant))
        ax.set_title(setting, fontsize=9)
        ax.set_xlabel("answers asked")
        ax.set_ylabel("champion's expected metric")
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(settings):]:
        ax.axis("off")
    fig.suptitle("lower is better; a fresh variant shows two new trajectories per answer",
                 fontsize=9)
    fig.tight_layout()
    path = out or os.path.join(folder, "remedies.png")
    save_figure(fig, path)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    diagnosis.run_arguments(ap)
    ap.add_argument("--settings", nargs="+", default=["cancer 0.1", "mountain_car flip=0.2"])
    ap.add_argument("--variants", nargs="+", default=["paper", "expected", "evidence",
                                                      "expected+evidence"],
                    choices=list(VARIANTS))
    ap.add_argument("--grid", action="store_true",
                    help="run GRID's settings, each under its variants (overrides --settings "
                         "and --variants)")
    ap.add_argument("--at", type=int, nargs="+", default=[10, 20, 40])
    ap.add_argument("--out", default="results/remedies")
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args(argv)
    diagnosis.check_run_arguments(ap, args)
    if "paper" not in args.variants:
        ap.error("--variants must include paper (the reference of the paired differences)")
    plan = GRID if args.grid else {s: args.variants for s in args.settings}
    parsed = []
    for s in plan:
        try:
            parsed.append((s, *diagnosis.parse_setting(s)))
        except ValueError as err:
            ap.error(f"--settings: {err}")
    from april_jax.driver import use_compile_cache

    use_compile_cache()
    os.makedirs(args.out, exist_ok=True)
    from april_jax.studies.report import results_file

    have = os.path.exists(results_file(args.out, "diagnosis.csv"))  # or its compressed copy
    results = diagnosis.read(args.out) if args.resume and have else {}
    t_all = time.perf_counter()
    for text, env, params, expert in parsed:
        for variant in plan[text]:
            label = f"{text}{_SEP}{variant}"
            if label in results:
                print(f"{label}: in {args.out} already (--resume)", flush=True)
                continue
            t0 = time.perf_counter()
            results[label] = diagnosis.diagnose(
                env, params, expert=expert, runs=args.runs, queries=args.iterations,
                seed=args.seed, budget=args.budget, options=VARIANTS[variant])
            diagnosis.write(os.path.join(args.out, "diagnosis.csv"), results)
            print(f"{label}: {args.runs} runs in {time.perf_counter() - t0:.0f} s", flush=True)
        marks = [a for a in args.at if a <= args.iterations]
        print("\n" + paired_tables(args.out, [text], marks) + "\n", flush=True)
    from april_jax.studies import stamp

    stamp.write(args.out, "remedies", {"runs": args.runs, "iterations": args.iterations,
                                       "seed": args.seed, "budget": args.budget,
                                       "plan": plan,
                                       "variants": {v: VARIANTS[v] for v in
                                                    dict.fromkeys(sum(plan.values(), []))},
                                       "resumed": bool(args.resume and have)},
                time.perf_counter() - t_all)
    try:
        print(f"wrote {plot(args.out)}")
    except ImportError:
        print("matplotlib is not installed (pip install 'april-jax[plot]'): no figure")
    return 0

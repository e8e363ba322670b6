"""APRIL's two best rules side by side: ``last_winner`` against ``utility``, paired.

    python benchmarks/best_rules.py RESULTS [RESULTS ...] [--queries 5 10 20 30 40]
        [--rule best|equal]

Reads the robustness study's ``results.csv`` files (benchmarks/robustness.py,
with and without ``--best utility``; several files are pooled), pairs each
setting ``X`` with ``X, best utility`` (same seeds, so run r of one is run r
of the other) and prints, per pair and query count, the mean ± standard error
of the best policy's true performance under each rule and of the paired
difference utility − last_winner (lower is better for both, so a negative
difference means ``utility`` helped), how many runs differ at all, and on
mountain car the share of runs at the top under each rule. ``--rule equal``
pairs ``X`` with ``X, equal tie`` instead (APRIL's "equal" rules, skip
against tie); ``--rule eubo`` / ``thompson`` pairs ``X aeus`` with ``X eubo``
/ ``X thompson`` (``april run --criterion``'s settings, same seeds).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from april_jax.studies import report  # noqa: E402
from april_jax.studies import paper as studies  # noqa: E402

SUFFIXES = {"best": (", best utility", "last_winner", "utility"),
            "equal": (", equal tie", "skip", "tie"),
            "eubo": (" eubo", "aeus", "eubo", " aeus"),
            "thompson": (" thompson", "aeus", "thompson", " aeus")}
"""rule → (the second setting's suffix, the first's name, the second's name[, the
first setting's suffix]): ``X`` pairs with ``X, best utility``; ``X aeus`` (an
``april run --criterion aeus`` setting) with ``X eubo`` / ``X thompson``."""


def _mean_se(x: np.ndarray) -> str:
    se = x.std(ddof=1) / math.sqrt(len(x)) if len(x) > 1 else float("nan")
    return f"{x.mean():.3g} ± {se:.2g}"


def pairs(curves, suffix: str = SUFFIXES["best"][0],
          first_suffix: str = "") -> list[tuple[report.Curve, report.Curve]]:
    by = {c.setting: c for c in curves}
    out = []
    for s, c in by.items():
        if s.endswith(suffix) and s[: -len(suffix)] + first_suffix in by:
            out.append((by[s[: -len(suffix)] + first_suffix], c))
    return out


def _at_top(setting: str, x: np.ndarray) -> str:
    if not setting.startswith("mountain_car"):
        return ""
    return f" {np.mean(x < studies.SUCCESS['mountain_car'][1]):.0%} |"


def table(curves, queries, rule: str = "best") -> str:
    suffix, first, second, *rest = SUFFIXES[rule]
    first_suffix = rest[0] if rest else ""
    found = pairs(curves, suffix, first_suffix)
    if not found:
        raise SystemExit(f"best_rules: no setting has both rules ('X{first_suffix}' and "
                         f"'X{suffix}')")
    top = any(last.setting.startswith("mountain_car") for last, _ in found)
    extra = f" {first} at the top | {second} at the top |" if top else ""
    lines = [f"| setting | queries | {first} | {second} | {second} − {first} | runs differing |"
             + extra,
             "|---|---:|---|---|---|---:|" + ("---:|---:|" if top else "")]
    for last, util in found:
        if last.value.shape != util.value.shape:
            raise SystemExit(f"best_rules: {last.setting!r}: {last.value.shape} runs x queries "
                             f"against {util.value.shape}")
        for q in queries:
            if not 1 <= q <= last.points:
                raise SystemExit(f"best_rules: --queries {q} outside 1..{last.points}")
            a, b = last.value[:, q - 1], util.value[:, q - 1]
            cells = (_at_top(last.setting, a) + _at_top(last.setting, b)) if top else ""
            if top and not cells:
                cells = " | |"
            shown = last.setting[: len(last.setting) - len(first_suffix)]
            lines.append(f"| {shown} | {q} | {_mean_se(a)} | {_mean_se(b)} | "
                         f"{_mean_se(b - a)} | {int(np.sum(a != b))}/{len(a)} |" + cells)
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="results folders or results.csv files")
    ap.add_argument("--queries", type=int, nargs="+", default=[5, 10, 20, 30, 40])
    ap.add_argument("--rule", choices=list(SUFFIXES), default="best",
                    help="best: last_winner against utility; equal: skip against tie; "
                         "eubo / thompson: APRIL's criterion aeus against it (april run "
                         "--criterion settings)")
    args = ap.parse_args(argv)
    curves = []
    for path in args.results:
        csv_path = os.path.join(path, "results.csv") if os.path.isdir(path) else path
        if not os.path.isfile(csv_path):
            ap.error(f"no results at {csv_path}")
        curves += report.read_csv(csv_path)
    print(table(curves, args.queries, args.rule))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""APRIL's two best rules side by side: ``last_winner`` against ``utility``, paired.

    python benchmarks/studies/best_rules.py RESULTS [RESULTS ...] [--queries 5 10 20 30 40]
        [--rule best|equal|eubo|thompson]

Reads the robustness study's ``results.csv`` files (benchmarks/studies/robustness.py,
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
import os
import sys

from april_jax.studies import report, tables

SUFFIXES = tables.RULE_PAIRS
"""rule → the settings it pairs (:data:`april_jax.studies.tables.RULE_PAIRS`)."""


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
    try:
        print(tables.rules_table(curves, args.queries, args.rule))
    except ValueError as err:
        ap.error(str(err))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What a fallible expert's answers can carry, against the issue-28 targets (docs/robustness.md).

    python benchmarks/studies/answer_information.py [--answers 40]

An answer flipped with probability p is the true answer sent through a binary
symmetric channel. If the true answer is "yes" with probability q, one noisy
answer tells at most I(q, p) = H(q(1 − p) + (1 − q)p) − H(p) bits about it
(H the binary entropy), and 1 − H(p) when q = ½: 40 answers at p = 0.2
carry about 11 bits, where 40 perfect answers carry up to 40. The perfect
answer to the same query carries H(q) bits, so on the same queries 40
fallible answers tell as much as k = 40 · I(q, p) / H(q) perfect ones. For
each flip setting of the issue's targets this prints those figures, with q as
the 101-run study measured it (the share of true "yes"s among its answers,
under the paper's rule), beside what the perfect expert's runs had reached
after k answers (the paper's rule, results/remedies101-perfect-*), what the
evidence rule reached after 40 fallible answers (results/remedies101*) and
the target. The results are read from the repository's ``results/``, wherever
the script runs from. A heuristic,
not a bound on APRIL: the bits say how much a learner could know, not how
well it uses them.
"""

from __future__ import annotations

import argparse
import math
import os

import numpy as np

from april_jax.studies import diagnosis
from april_jax.studies.remedies import value_at

_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# (setting, flip rate, its 101-run results, the perfect expert's results and label, target)
SETTINGS = [
    ("mountain_car flip=0.1", 0.1, "results/remedies101", "results/remedies101-perfect-mc",
     "mountain_car", "≥ 95 % at the top"),
    ("mountain_car flip=0.2", 0.2, "results/remedies101", "results/remedies101-perfect-mc",
     "mountain_car", "≥ 85 % at the top"),
    ("cancer flip=0.1", 0.1, "results/remedies101", "results/remedies101-perfect-cancer",
     "cancer 0", "≤ 1.0"),
    ("cancer flip=0.2", 0.2, "results/remedies101-teachers", "results/remedies101-perfect-cancer",
     "cancer 0", "–"),
]


def entropy(p: float) -> float:
    """The binary entropy H(p) in bits."""
    return 0.0 if p in (0.0, 1.0) else -(p * math.log2(p) + (1 - p) * math.log2(1 - p))


def bits(q: float, p: float) -> float:
    """I(q, p): the bits one answer flipped with probability p carries about a true answer
    that is "yes" with probability q."""
    return entropy(q * (1 - p) + (1 - q) * p) - entropy(p)


def _cell(d, answers: int, mountain_car: bool) -> str:
    value = np.nanmean(value_at(d, answers))
    if mountain_car:
        return f"{value:.4g} steps, {100 * np.nanmean(value_at(d, answers, 'success')):.0f} % at the top"
    return f"{value:.4g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--answers", type=int, default=40)
    args = ap.parse_args(argv)
    n = args.answers
    print(f"| setting | 1 − H(p) | q | I(q, p) | H(q) | bits in {n} answers | "
          f"k perfect answers | perfect expert at k | evidence rule at {n} | target at {n} |")
    print("|---|---:|---:|---:|---:|---:|---:|---|---|---|")
    for setting, p, folder, perfect_folder, perfect_label, target in SETTINGS:
        runs = diagnosis.read(os.path.join(_ROOT, folder))
        paper, evidence = runs[f"{setting} / paper"], runs[f"{setting} / evidence"]
        q = float(np.mean(paper["truth_yes"]))
        info = bits(q, p)
        total = n * info
        k = max(1, round(total / entropy(q)))
        perfect = diagnosis.read(os.path.join(_ROOT, perfect_folder))[f"{perfect_label} / paper"]
        mc = setting.startswith("mountain_car")
        print(f"| {setting} | {1 - entropy(p):.3f} | {q:.3f} | {info:.3f} | {entropy(q):.3f} | "
              f"{total:.1f} | {k} | {_cell(perfect, k, mc)} | {_cell(evidence, n, mc)} | "
              f"{target} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

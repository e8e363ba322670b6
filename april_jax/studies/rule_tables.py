"""Two rules side by side, run for run (``benchmarks/studies/best_rules.py``; a
``--rules RULE`` block of :mod:`april_jax.studies.tables`)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from april_jax.studies import report

__all__ = ["RULE_PAIRS", "rule_pairs", "rules_table"]


def _success_of(task):
    from april_jax.studies.tables import success_of
    return success_of(task)

RULE_PAIRS = {"best": (", best utility", "last_winner", "utility"),
              "equal": (", equal tie", "skip", "tie"),
              "eubo": (" eubo", "aeus", "eubo", " aeus"),
              "thompson": (" thompson", "aeus", "thompson", " aeus")}
"""rule → (the second setting's suffix, the first's name, the second's name[, the
first setting's suffix]): ``X`` pairs with ``X, best utility``; ``X aeus`` (an
``april run --criterion aeus`` setting) with ``X eubo`` / ``X thompson``."""


def _mean_se_text(x: np.ndarray) -> str:
    se = x.std(ddof=1) / math.sqrt(len(x)) if len(x) > 1 else float("nan")
    return f"{x.mean():.3g} ± {se:.2g}"


def rule_pairs(curves: Sequence[report.Curve], suffix: str = RULE_PAIRS["best"][0],
               first_suffix: str = "") -> list[tuple[report.Curve, report.Curve]]:
    """The pairs (setting ``X + first_suffix``, setting ``X + suffix``) of ``curves``,
    in the order of the second settings."""
    by = {c.setting: c for c in curves}
    out = []
    for s, c in by.items():
        if s.endswith(suffix) and s[: -len(suffix)] + first_suffix in by:
            out.append((by[s[: -len(suffix)] + first_suffix], c))
    return out


def _at_top(setting: str, x: np.ndarray) -> str:
    if not setting.startswith("mountain_car"):
        return ""
    return f" {np.mean(x < _success_of('mountain_car')[1]):.0%} |"


def rules_table(curves: Sequence[report.Curve], queries: Sequence[int], rule: str = "best") -> str:
    """Two rules side by side, paired run for run (same seeds: run r of one is
    run r of the other).

    Per pair of :data:`RULE_PAIRS` ``[rule]`` and query count: the mean ±
    standard error of the best policy's true performance under each rule and
    of the paired difference second − first (lower is better, so a negative
    difference means the second rule helped), how many runs differ at all,
    and on mountain car the share of runs at the top under each rule.

    Raises:
      ValueError: an unknown ``rule``, no pair in ``curves``, paired curves of
        different shapes, or a query count out of range.
    """
    if rule not in RULE_PAIRS:
        raise ValueError(f"tables: rule must be one of {', '.join(RULE_PAIRS)}, got {rule!r}")
    suffix, first, second, *rest = RULE_PAIRS[rule]
    first_suffix = rest[0] if rest else ""
    found = rule_pairs(curves, suffix, first_suffix)
    if not found:
        raise ValueError(f"best_rules: no setting has both rules ('X{first_suffix}' and "
                         f"'X{suffix}')")
    top = any(last.setting.startswith("mountain_car") for last, _ in found)
    extra = f" {first} at the top | {second} at the top |" if top else ""
    lines = [f"| setting | queries | {first} | {second} | {second} − {first} | runs differing |"
             + extra,
             "|---|---:|---|---|---|---:|" + ("---:|---:|" if top else "")]
    for last, util in found:
        if last.value.shape != util.value.shape:
            raise ValueError(f"best_rules: {last.setting!r}: {last.value.shape} runs x queries "
                             f"against {util.value.shape}")
        for q in queries:
            if not 1 <= q <= last.points:
                raise ValueError(f"best_rules: --queries {q} outside 1..{last.points}")
            a, b = last.value[:, q - 1], util.value[:, q - 1]
            cells = (_at_top(last.setting, a) + _at_top(last.setting, b)) if top else ""
            if top and not cells:
                cells = " | |"
            shown = last.setting[: len(last.setting) - len(first_suffix)]
            lines.append(f"| {shown} | {q} | {_mean_se_text(a)} | {_mean_se_text(b)} | "
                         f"{_mean_se_text(b - a)} | {int(np.sum(a != b))}/{len(a)} |" + cells)
    return "\n".join(lines)

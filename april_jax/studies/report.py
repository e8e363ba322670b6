"""Tidy results, summary tables and figures of the studies.

One CSV format for every study and for ``april run``::

    method,setting,run,iteration,value[,survival]

``method`` is ``APRIL``, ``IRL``, ``CMA-ES`` (or an ablation's label),
``setting`` the noise level (cancer) or the task (mountain car), ``iteration``
the number of queries (trajectories shown to the expert) from 1, ``value`` the
task's metric of the best policy so far (``docs/design.md`` §5; lower is better
for both tasks); cancer adds its survival rate. Files are written atomically
(:func:`write_text_atomic`, :func:`save_figure`, and :func:`write_bytes_atomic`,
:func:`save_npz_atomic`, :func:`atomic_path`, :func:`append_line` for the
scripts: the project's one implementation, re-exported here).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from april_jax._io import append_line, atomic_path, save_npz_atomic, write_bytes_atomic, write_text_atomic

__all__ = ["Curve", "append_line", "atomic_path", "checkpoints", "health_table", "open_text",
           "plot_curves", "print_health", "read_csv", "results_file", "save_figure", "save_npz_atomic",
           "summary_table", "tidy_rows", "write_bytes_atomic", "write_csv", "write_text_atomic"]

CHECKPOINTS = (5, 10, 15, 20, 25, 30, 40)


class Curve:
    """One (method, setting) of a study: per-run curves of shape (R, T).

    ``extras`` holds further (R, T) curves (cancer: ``survival``); ``health``
    per-run (R,) counts of numerical trouble (:attr:`april_jax.driver.Results.health`).
    """

    def __init__(self, method: str, setting: str, value: np.ndarray,
                 extras: Mapping[str, np.ndarray] | None = None,
                 health: Mapping[str, np.ndarray] | None = None):
        self.method, self.setting = method, str(setting)
        self.value = np.asarray(value, float)
        self.extras = {k: np.asarray(v, float) for k, v in (extras or {}).items()}
        self.health = {k: np.asarray(v, np.int64) for k, v in (health or {}).items()}

    @property
    def runs(self) -> int:
        return self.value.shape[0]

    @property
    def points(self) -> int:
        return self.value.shape[1]


def tidy_rows(curve: Curve) -> list[dict]:
    rows = []
    for r in range(curve.runs):
        for t in range(curve.points):
            row = {"method": curve.method, "setting": curve.setting, "run": r,
                   "iteration": t + 1, "value": float(curve.value[r, t])}
            for k, v in curve.extras.items():
                row[k] = float(v[r, t])
            rows.append(row)
    return rows


def write_csv(path: str, curves: Sequence[Curve]) -> None:
    """Write the curves' tidy rows to ``path`` (atomically: tmp + rename).

    Curves with health counts also get ``<path stem>_health.csv``
    (``method,setting,run,<count>...``, one row per run).
    """
    extra = sorted({k for c in curves for k in c.extras})
    columns = ["method", "setting", "run", "iteration", "value", *extra]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, restval="", lineterminator="\n")
    w.writeheader()
    for c in curves:
        for row in tidy_rows(c):
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    write_text_atomic(path, buf.getvalue())
    counts = sorted({k for c in curves for k in c.health})
    if counts:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=["method", "setting", "run", *counts], restval="",
                           lineterminator="\n")
        w.writeheader()
        for c in curves:
            for r in range(c.runs if c.health else 0):
                w.writerow({"method": c.method, "setting": c.setting, "run": r,
                            **{k: int(v[r]) for k, v in c.health.items()}})
        write_text_atomic(os.path.splitext(path)[0] + "_health.csv", buf.getvalue())


HEALTH_LABELS = {"nonfinite": "non-finite trajectories",
                 "dropped_clusters": "dropped clusters",
                 "unconverged": "unconverged RankSVM solves"}


def health_table(curves: Sequence[Curve]) -> str:
    """A markdown table of the health counts: runs affected, and total (max per run).

    Empty string when no curve has health counts.
    """
    counts = [k for k in HEALTH_LABELS if any(k in c.health for c in curves)]
    if not counts:
        return ""
    lines = ["| method | setting | " + " | ".join(HEALTH_LABELS[k] + ": runs, total (max)"
                                                  for k in counts) + " |",
             "|---|---|" + "---|" * len(counts)]
    for c in curves:
        if not c.health:
            continue
        cells = []
        for k in counts:
            v = c.health.get(k)
            cells.append("" if v is None else
                         f"{int(np.sum(v > 0))}/{v.size}, {int(v.sum())} ({int(v.max())})")
        lines.append(f"| {c.method} | {c.setting} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: Health counts printed as an information line, not a column of the table:
#: AEUS solves left at float32's floor (APRILConfig.solver); re-solving them in
#: float64 changed no self-training choice (benchmarks/studies/unconverged.py).
_INFORMATIONAL_HEALTH = ("unconverged",)


def print_health(curves: Sequence[Curve]) -> None:
    """Print the numerical health of ``curves``: the table of real trouble
    (:func:`health_table`, nothing when there is none), then one information
    line per informational count (unconverged AEUS solves) that is nonzero
    somewhere.

    Args:
      curves: the study's curves; their ``health`` holds per-run counts.
    """
    table = health_table([Curve(
        c.method, c.setting, c.value, c.extras,
        {k: v for k, v in c.health.items() if k not in _INFORMATIONAL_HEALTH})
        for c in curves])
    if table:
        print("numerical health (runs affected / runs, total count (largest in one run)):")
        print(table)
    for k in _INFORMATIONAL_HEALTH:
        cells = [f"{c.method} {c.setting}: {int(np.sum(v > 0))}/{v.size} runs, {int(v.sum())} "
                 f"({int(v.max())})" for c in curves
                 if (v := c.health.get(k)) is not None and v.size and v.max() > 0]
        if cells:
            print(f"info, not a fault: {HEALTH_LABELS[k]} (AEUS, at float32's floor; "
                  f"re-solved in float64 they changed no self-training choice on cancer, "
                  f"benchmarks/studies/unconverged.py): " + "; ".join(cells))


def open_text(path: str):
    """Open a results file for reading as text: ``X.csv``, or ``X.csv.gz`` (gzip)
    when the path ends in ``.gz`` (the repository keeps its large results compressed)."""
    if path.endswith(".gz"):
        import gzip
        return gzip.open(path, "rt", encoding="utf-8", newline="")
    return open(path, encoding="utf-8", newline="")


def results_file(folder: str, name: str = "results.csv") -> str:
    """A results folder's CSV ``name`` (its tidy ``results.csv`` by default), else
    ``name.gz`` if only that is there (the compressed copy the repository holds; a fresh
    run's plain file wins)."""
    plain = os.path.join(folder, name)
    packed = plain + ".gz"
    return packed if not os.path.exists(plain) and os.path.exists(packed) else plain


def read_csv(path: str) -> list[Curve]:
    """Read a tidy CSV (or its ``.gz``) back into curves (runs and iterations must be complete)."""
    with open_text(path) as f:
        rows = list(csv.DictReader(f))
    groups: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault((row["method"], row["setting"]), []).append(row)
    out = []
    for (method, setting), rs in groups.items():
        runs = 1 + max(int(r["run"]) for r in rs)
        its = max(int(r["iteration"]) for r in rs)
        extra = [k for k in rs[0] if k not in ("method", "setting", "run", "iteration", "value")
                 and rs[0][k] != ""]
        value = np.full((runs, its), np.nan)
        ex = {k: np.full((runs, its), np.nan) for k in extra}
        for r in rs:
            i, t = int(r["run"]), int(r["iteration"]) - 1
            value[i, t] = float(r["value"])
            for k in extra:
                ex[k][i, t] = float(r[k])
        out.append(Curve(method, setting, value, ex))
    return out


def _fmt(x: float) -> str:
    if not np.isfinite(x):
        return "nan"
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.3g}" if abs(x) >= 0.01 else f"{x:.2g}"


def checkpoints(points: int, wanted: Iterable[int] = CHECKPOINTS) -> list[int]:
    return [t for t in wanted if t <= points]


def _success(curve: Curve, threshold: tuple[str, float]) -> np.ndarray:
    op, x = threshold
    return curve.value < x if op == "<" else curve.value <= x


def summary_table(curves: Sequence[Curve], success: tuple[str, float],
                  wanted: Iterable[int] = CHECKPOINTS, extra: str | None = None) -> str:
    """A markdown table: mean ± standard error (median; success rate[; extra]).

    Args:
      success: ``("<", 1000)`` for mountain car (reached the top),
        ``("<", 0.1)`` for cancer (M + W < 0.1).
      extra: an extras column to show beside (``"survival"``).

    Curves of different lengths share the columns up to the longest; a
    curve's cells past its own length read "—" (e.g. an IRL variant run for
    fewer iterations than APRIL's queries).
    """
    points = max(c.points for c in curves)
    ts = checkpoints(points, wanted)
    head = "| method | setting | " + " | ".join(f"{t} queries" for t in ts) + " |"
    sep = "|---|---|" + "---|" * len(ts)
    lines = [head, sep]
    for c in curves:
        cells = []
        for t in ts:
            if t > c.points:
                cells.append("—")
                continue
            v = c.value[:, t - 1]
            se = v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan")
            s = _success(c, success)[:, t - 1].mean()
            cell = f"{_fmt(v.mean())} ± {_fmt(se)} (med {_fmt(np.median(v))}; succ {s:.2f}"
            if extra and extra in c.extras:
                cell += f"; {extra} {c.extras[extra][:, t - 1].mean():.2f}"
            cells.append(cell + ")")
        lines.append(f"| {c.method} | {c.setting} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_curves(path: str, panels: Sequence[tuple[str, Sequence[Curve]]], ylabel: str,
                xlabel: str = "queries (trajectories shown to the expert)",
                log: bool = False) -> bool:
    """One panel per (title, curves): mean ± standard error, median dashed.

    Returns False (and writes nothing) when matplotlib is missing.
    """
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    n = len(panels)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 3.8), squeeze=False)
    for ax, (title, curves) in zip(axes[0], panels):
        for c in curves:
            x = np.arange(1, c.points + 1)
            m = c.value.mean(axis=0)
            se = c.value.std(axis=0, ddof=1) / np.sqrt(c.runs) if c.runs > 1 else 0 * m
            line, = ax.plot(x, m, label=f"{c.method} (mean)")
            ax.fill_between(x, m - se, m + se, color=line.get_color(), alpha=0.2, lw=0)
            ax.plot(x, np.median(c.value, axis=0), "--", color=line.get_color(), lw=0.8)
        ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, title="dashed: median", title_fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)
    return True


def save_figure(fig, path: str, dpi: int = 110) -> None:
    """Write a matplotlib figure to ``path`` atomically and close it.

    Args:
      fig: the figure; closed afterwards, written or not.
      path: the destination; the format follows its extension.
      dpi: resolution of a raster format.
    """
    import matplotlib.pyplot as plt

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)

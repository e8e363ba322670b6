"""Markdown tables of the studies, generated from their ``results.csv``.

    python tools/claims.py --markdown results/fig2 [--settings 0] [--queries 5 10 15 40]
    python tools/claims.py --update README.md docs/*.md [--block fig2] [--check]

The command line is ``tools/claims.py``; this module renders. :func:`markdown`
gives the tables of one study (a results folder or its CSV); :func:`update`
rewrites, in place, every block of a page marked

    <!-- begin: NAME | RESULTS [--settings ...] [--methods ...] [--queries ...] -->
    ...
    <!-- end: NAME -->

with the table those arguments give, so a table in the docs cannot drift
from its data (docs/tables.md). The task of a curve is read from its setting:
a noise level or ``cancer …`` is cancer, ``mountain_car …`` mountain car,
``aggregation`` / ``dispersion`` the swarm. A Fig. 1 folder
(benchmarks/paper/fig1_artificial.py; its CSV's header is :data:`FIG1_COLUMNS`)
gives its summary table (``--queries`` are the comparison counts), or with
``--claims`` the table of the paper's three readings; ``--rules RULE`` pairs
two rules' settings run for run (:func:`rules_table`, what
``benchmarks/studies/best_rules.py`` prints), and ``--by SCRIPT`` marks a block
that another script renders (the page's update skips it).
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import re
import shlex
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from april_jax.studies import report
from april_jax.studies import stamp as stamps
from april_jax.studies.rule_tables import RULE_PAIRS, rule_pairs, rules_table  # noqa: F401 (re-exported)

__all__ = ["Block", "FIG1_COLUMNS", "Fig1", "RULE_PAIRS", "UpdateResult", "add_table_arguments",
           "ages_table", "block_commits", "blocks", "fig1_claims_table", "fig1_summary_table", "load",
           "load_fig1", "markdown", "provenance", "rule_pairs", "rules_table", "selection_table", "success_of",
           "swarm_table", "task_of", "update"]

def success_of(task: str) -> tuple[str, float]:
    """``(op, value)`` of a task's success, as its env says (``success_threshold()``):
    the tables name the studies' tasks, the envs own what success is."""
    import envs

    return envs.make(task)[0].success_threshold()

SWARM_TARGETS = ("aggregation", "dispersion")


def task_of(setting: str) -> str:
    """``"cancer"``, ``"mountain_car"`` or ``"swarm"`` for a CSV ``setting``."""
    s = str(setting)
    if s.split(" ", 1)[0] in SWARM_TARGETS:  # alone or with a suffix ("aggregation eubo")
        return "swarm"
    if s == "mountain_car" or s.startswith("mountain_car "):
        return "mountain_car"
    if s.startswith("cancer"):
        return "cancer"
    try:
        float(s.split(" ", 1)[0])  # a noise level, alone or with a suffix ("0.1 eubo")
    except ValueError:
        raise ValueError(f"tables: cannot tell the task of setting {s!r} (a noise level, "
                         f"'cancer …', 'mountain_car …', 'aggregation' or 'dispersion')") from None
    return "cancer"


def load(path: str) -> list[report.Curve]:
    """The curves of a results folder (its ``results.csv``) or of a CSV file.

    Raises:
      FileNotFoundError: there is no such folder or file.
    """
    if os.path.isdir(path):
        path = report.results_file(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"tables: no results at {path} (give a study's results folder "
                                f"or its results.csv)")
    return report.read_csv(path)


def _signed(x: float) -> str:
    return f"{x:.3f}".replace("-", "\u2212")


def swarm_table(curves: Sequence[report.Curve], queries: Sequence[int]) -> str:
    """Mean ± standard error (median) at each query count, three decimals."""
    lines = ["| target | method | " + " | ".join(f"{t} queries" for t in queries) + " |",
             "|---|---|" + "---|" * len(queries)]
    for c in curves:
        cells = []
        for t in queries:
            v = c.value[:, t - 1]
            se = v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan")
            cells.append(f"{_signed(v.mean())} ± {_signed(se)} ({_signed(np.median(v))})")
        lines.append(f"| {c.setting} | {c.method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(curves: Sequence[report.Curve], *, settings: Sequence[str] | None = None,
             methods: Sequence[str] | None = None,
             queries: Sequence[int] | None = None) -> str:
    """The markdown tables of ``curves``: one per task, in the curves' order.

    Cancer and mountain car get :func:`april_jax.studies.report.summary_table` (what
    the study scripts print; cancer with its survival rate), the swarm
    :func:`swarm_table`. ``settings`` / ``methods`` keep only those curves;
    ``queries`` are the columns (default 5, 10, 15, 20, 25, 30, 40, as far as
    the curves go). Raises ``ValueError`` when nothing is left or a query
    count is out of range.
    """
    keep = [c for c in curves
            if (settings is None or c.setting in settings)
            and (methods is None or c.method in methods)]
    if not keep:
        raise ValueError(f"tables: no curve left (settings {settings}, methods {methods}); "
                         f"the file has {sorted({(c.method, c.setting) for c in curves})}")
    groups: dict[str, list[report.Curve]] = {}
    for c in keep:
        groups.setdefault(task_of(c.setting), []).append(c)
    out = []
    for task, group in groups.items():
        points = max(c.points for c in group)  # shorter curves read "—" past their end
        ts = list(queries) if queries else report.checkpoints(points) or [points]
        bad = [t for t in ts if not 1 <= t <= points]
        if bad:
            raise ValueError(f"tables: queries {bad} outside 1..{points}")
        if task == "swarm":
            out.append(swarm_table(group, ts))
        else:
            extra = "survival" if any("survival" in c.extras for c in group) else None
            out.append(report.summary_table(group, success_of(task), wanted=ts, extra=extra))
    return "\n\n".join(out)


# --------------------------------------------------------------------------- #
# Fig. 1 (benchmarks/paper/fig1_artificial.py): its own tidy format.
# --------------------------------------------------------------------------- #

#: The header of Fig. 1's ``results.csv``: ``value`` is ⟨u_best, w*⟩ after
#: ``iteration`` comparisons, ``rescaled`` the same rescaled by the run's pool
#: range, (value − min) / (max − min) over the pool.
FIG1_COLUMNS = ("method", "dim", "run", "iteration", "value", "rescaled")

FIG1_METHODS = ("AEUS", "eEUS", "Random", "Max-Coord", "EUBO", "Thompson")
"""The tables' method order: the paper's four, then issue 21's (which may be absent)."""
_FIG1_CLAIMS = FIG1_METHODS[:4]  # the paper's readings need its four criteria


class Fig1(NamedTuple):
    """Fig. 1's results: ``rescaled[(method, dim)]`` is ``(runs, iterations)``;
    ``seconds[(method, dim)]`` the part's own time (``timing.json``), or None."""
    rescaled: dict
    seconds: dict | None


def load_fig1(path: str) -> Fig1:
    """Fig. 1's results folder (``results.csv`` and, when present, ``timing.json``).

    Raises:
      FileNotFoundError: no results.csv there.
      ValueError: the CSV is not Fig. 1's, or a part is incomplete or repeated.
    """
    import csv
    import json
    folder = path if os.path.isdir(path) else os.path.dirname(path)
    csv_path = report.results_file(folder) if os.path.isdir(path) else path
    if not os.path.isfile(csv_path):
        raise FileNotFoundError(f"tables: no Fig. 1 results at {csv_path}")
    cells: dict = {}
    with report.open_text(csv_path) as f:
        reader = csv.reader(f)
        header = tuple(next(reader))
        if header != FIG1_COLUMNS:
            raise ValueError(f"tables: {csv_path} is not Fig. 1's results (header {header}, "
                             f"expected {FIG1_COLUMNS})")
        for method, dim, run, it, _, rescaled in reader:
            part = cells.setdefault((method, int(dim)), {})
            if (int(run), int(it)) in part:
                raise ValueError(f"tables: {csv_path}: {method} d={dim} run {run} iteration {it} "
                                 f"appears twice")
            part[(int(run), int(it))] = float(rescaled)
    rescaled = {}
    for key, c in cells.items():
        runs = 1 + max(r for r, _ in c)
        its = max(i for _, i in c)
        if len(c) != runs * its:
            raise ValueError(f"tables: {csv_path}: {key} has {len(c)} rows, not runs × iterations "
                             f"= {runs} × {its}")
        v = np.empty((runs, its))
        for (r, i), x in c.items():
            v[r, i - 1] = x
        rescaled[key] = v
    seconds = None
    timing = os.path.join(folder, "timing.json")
    if os.path.isfile(timing):
        with open(timing, encoding="utf-8") as f:
            seconds = {(m, int(d)): float(t) for m, d, t in json.load(f)["parts"]}
    return Fig1(rescaled, seconds)


def _mean_se(x: np.ndarray) -> tuple[float, float]:
    se = x.std(ddof=1) / math.sqrt(len(x)) if len(x) > 1 else 0.0
    return float(x.mean()), float(se)


def _fig1_order(fig1: Fig1):
    dims = sorted({d for _, d in fig1.rescaled})
    methods = [m for m in FIG1_METHODS if any(k[0] == m for k in fig1.rescaled)]
    return dims, methods


def fig1_summary_table(fig1: Fig1, marks: Sequence[int] | None = None,
                       dims: Sequence[str] | None = None,
                       methods: Sequence[str] | None = None) -> str:
    """Mean ± standard error of the rescaled value after n comparisons, per
    dimension and method (all, or ``dims`` and ``methods``: a headline, without
    the time column), and each part's time when ``timing.json`` has it."""
    every_dim, every_method = _fig1_order(fig1)
    headline = dims is not None or methods is not None
    dims = [d for d in every_dim if dims is None or str(d) in dims]
    methods = [m for m in every_method if methods is None or m in methods]
    its = min(v.shape[1] for v in fig1.rescaled.values())
    marks = list(marks) if marks else sorted({m for m in (5, 10, 20, 50, 100) if m <= its} | {its})
    bad = [n for n in marks if not 1 <= n <= its]
    if bad:
        raise ValueError(f"tables: comparisons {bad} outside 1..{its}")
    timed = fig1.seconds is not None and not headline
    lines = ["| d | method | " + " | ".join(f"n={n}" for n in marks) + (" | time (s) |" if timed else " |"),
             "|---|---|" + "---:|" * len(marks) + ("---:|" if timed else "")]
    for d in dims:
        for m in methods:
            if (m, d) not in fig1.rescaled:
                continue
            v = fig1.rescaled[(m, d)]
            cells = ["{:.3f} ± {:.3f}".format(*_mean_se(v[:, n - 1])) for n in marks]
            if timed:
                cells.append(f"{fig1.seconds[(m, d)]:.1f}")
            lines.append(f"| {d} | {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def fig1_claims_table(fig1: Fig1) -> str:
    """The paper's three readings of Fig. 1 as paired differences (every method
    sees the same w*, pool and first point in a run) of the rescaled values,
    mean ± standard error over the runs. Needs the paper's four methods (others may be there too)."""
    dims, methods = _fig1_order(fig1)
    if not set(_FIG1_CLAIMS) <= set(methods):
        raise ValueError(f"tables: the claims table needs {_FIG1_CLAIMS}, the results have {methods}")
    its = min(v.shape[1] for v in fig1.rescaled.values())
    early = min(10, its)
    marks = sorted({early, min(30, its), its})
    coord = (min(5, its), early, its)

    def diff(a, b, d, n):
        x = fig1.rescaled[(a, d)][:, n - 1] - fig1.rescaled[(b, d)][:, n - 1]
        mean, se = _mean_se(x)
        return f"{_signed_plus(mean)} ± {se:.3f}"

    cols = ([f"AEUS n={n}" for n in (early, its)] + [f"AEUS − eEUS n={n}" for n in marks]
            + [f"AEUS − Random n={n}" for n in marks] + [f"Max-Coord − AEUS n={n}" for n in coord])
    lines = ["| d | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for d in dims:
        aeus = fig1.rescaled[("AEUS", d)]
        cells = [f"{aeus[:, n - 1].mean():.3f}" for n in (early, its)]
        cells += [diff("AEUS", "eEUS", d, n) for n in marks]
        cells += [diff("AEUS", "Random", d, n) for n in marks]
        cells += [diff("Max-Coord", "AEUS", d, n) for n in coord]
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _signed_plus(x: float) -> str:
    return f"{x:+.3f}".replace("-", "\u2212")


def _is_fig1(path: str) -> bool:
    csv_path = report.results_file(path) if os.path.isdir(path) else path
    with report.open_text(csv_path) as f:
        return f.readline().strip().split(",")[:3] == ["method", "dim", "run"]


def add_table_arguments(ap: argparse.ArgumentParser) -> None:
    """The options that pick a table: ``--settings``, ``--methods``, ``--queries``."""
    ap.add_argument("--settings", nargs="+", help="keep these settings (e.g. 0 0.1, mountain_car)")
    ap.add_argument("--methods", nargs="+", help="keep these methods (e.g. APRIL CMA-ES)")
    ap.add_argument("--queries", type=int, nargs="+", help="columns (default 5 10 15 20 25 30 40)")


class Block(NamedTuple):
    """A generated block of a page: its name, its arguments, and where its body is."""
    name: str
    args: str
    start: int
    end: int


_BEGIN = re.compile(r"<!-- begin: (?P<name>[\w.-]+) \| (?P<args>[^\n]*?) -->\n")


def blocks(text: str) -> list[Block]:
    """The marked blocks of ``text`` (body between the begin line and the end marker).

    Markers inside fenced code blocks are examples, not blocks. Raises
    ``ValueError`` for a begin marker without its end, or a name used twice.
    """
    fences = [m.start() for m in re.finditer(r"^```", text, re.M)]
    out, seen = [], set()
    for m in _BEGIN.finditer(text):
        if sum(f < m.start() for f in fences) % 2:  # inside a fenced code block: an example
            continue
        name = m.group("name")
        if name in seen:
            raise ValueError(f"tables: block {name!r} appears twice")
        seen.add(name)
        end = text.find(f"<!-- end: {name} -->", m.end())
        if end < 0:
            raise ValueError(f"tables: block {name!r} has no '<!-- end: {name} -->'")
        out.append(Block(name, m.group("args"), m.end(), end))
    return out


class UpdateResult(NamedTuple):
    """What :func:`update` did to one page.

    Attributes:
      path: the page.
      changed: blocks regenerated (with ``check``: the stale ones).
      unchanged: blocks already up to date.
      skipped: ``(name, reason)``: blocks another script renders (``--by``).
      missing: ``(name, path)``: blocks whose results file is not there (a failure).
      archived: ``(name, commit)``: tables kept as printed at ``commit``
        (``--archived COMMIT``): their results are not in the repository.
      commits: block name → the commit its results came from (``stamp.json``;
        None when the results have no stamp), for the generated blocks.
    """
    path: str
    changed: list
    unchanged: list
    skipped: list
    missing: list = []
    archived: list = []
    commits: dict = {}


def _block_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="block", add_help=False, exit_on_error=False)
    ap.add_argument("results", nargs="?")
    add_table_arguments(ap)
    ap.add_argument("--claims", action="store_true")  # Fig. 1: the paired-differences table
    ap.add_argument("--rules", choices=["best", "equal", "eubo", "thompson"],
                    default=None)  # rules_table's pairs (best_rules.py)
    ap.add_argument("--paired", action="store_true")  # remedies.py: variants against the paper
    ap.add_argument("--by", default=None)  # another script renders the block
    ap.add_argument("--archived", default=None)  # kept as printed at this commit
    ap.add_argument("--ages", nargs="+", default=None)  # the table of every block's commit
    return ap


def _block_args(args: str) -> argparse.Namespace:
    try:
        a = _block_parser().parse_args(shlex.split(args))
    except (argparse.ArgumentError, SystemExit) as err:
        raise ValueError(f"tables: bad block arguments {args!r}: {err}") from None
    if a.results is None and a.ages is None:
        raise ValueError(f"tables: block arguments {args!r} name no results folder")
    return a


def provenance(folder: str, shown: str) -> str:
    """The line under a generated table: which results, from which commit (``stamp.json``).

    Args:
      folder: the results folder on this machine.
      shown: the folder as the page names it (relative to the repository root).
    """
    st = stamps.read(folder)
    where = shown if shown.endswith((".csv", ".csv.gz")) else f"{shown}/"  # a file, or a folder
    if st is None or not st.get("commit"):
        return f"<sub>Generated from `{where}` (no stamp.json: commit unknown).</sub>"
    dirty = " with local changes" if st.get("dirty") else ""
    return (f"<sub>Generated from `{where}`: results of commit `{st['commit'][:10]}`{dirty}, "
            f"{st.get('devices', '?')} {st.get('platform', '')} device(s), "
            f"{st.get('date', '?')[:10]}.</sub>")


def selection_table(path: str) -> str:
    """The table of a ``selection.csv`` (benchmarks/studies/best_selection.py): per setting
    and query count, each rule's mean expected metric of the policy it picks (its success
    share), columns in the file's order of rules."""
    import collections
    import csv

    with open(path, encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    groups: dict = collections.defaultdict(dict)
    for row in rows:
        groups[(row["setting"], int(row["queries"]))][row["rule"]] = row
    rules = list(dict.fromkeys(row["rule"] for row in rows))
    lines = ["| setting | queries | " + " | ".join(rules) + " |", "|---|---:|" + "---:|" * len(rules)]
    for (setting, t), cells in groups.items():
        lines.append(f"| {setting} | {t} | " + " | ".join(
            f"{float(cells[r]['mean']):.4g} ({float(cells[r]['success']):.0%})" for r in rules) + " |")
    return "\n".join(lines)


def _block_table(a: argparse.Namespace, root: str) -> str:
    path = os.path.join(root, a.results)
    if os.path.basename(path) == "selection.csv":  # benchmarks/studies/best_selection.py
        table = selection_table(path)
    elif a.rules is not None:
        table = rules_table(load(path), a.queries or [10, 20, 30, 40], a.rules)
    elif os.path.basename(path) in ("diagnosis.csv", "diagnosis.csv.gz") and a.paired:  # april_jax.studies.remedies
        from april_jax.studies import remedies
        table = remedies.paired_tables(os.path.dirname(path), a.settings, a.queries)
    elif os.path.basename(path) in ("diagnosis.csv", "diagnosis.csv.gz"):  # studies.diagnosis
        from april_jax.studies import diagnosis
        table = diagnosis.tables(os.path.dirname(path), a.settings, a.queries)
    elif _is_fig1(path):
        table = fig1_claims_table(load_fig1(path)) if a.claims else fig1_summary_table(
            load_fig1(path), a.queries, a.settings, a.methods)
    else:
        table = markdown(load(path), settings=a.settings, methods=a.methods, queries=a.queries)
    folder = path if os.path.isdir(path) else os.path.dirname(path)
    return f"{table}\n\n{provenance(folder, a.results.rstrip('/'))}"


def _results_file(results: str, root: str) -> str:
    path = os.path.join(root, results)
    if path.endswith((".csv", ".csv.gz")):
        return path
    return report.results_file(path)


def block_commits(pages: Sequence[str], root: str) -> list[tuple[str, str, str, str | None]]:
    """Every block of ``pages``: ``(page, name, results, commit)``.

    ``commit`` is the full commit of the results (their ``stamp.json``), the
    ``--archived`` commit of a table kept as printed, or None (no stamp, or a
    block another script renders).
    """
    rows = []
    for page in pages:
        with open(page, encoding="utf-8") as f:
            text = f.read()
        for b in blocks(text):
            a = _block_args(b.args)
            if a.ages is not None:
                continue
            if a.archived is not None:
                rows.append((page, b.name, a.results, a.archived))
                continue
            path = os.path.join(root, a.results)
            folder = path if os.path.isdir(path) or not os.path.splitext(path)[1] else os.path.dirname(path)
            st = stamps.read(folder) if os.path.isdir(folder) else None
            rows.append((page, b.name, a.results, None if st is None else st.get("commit")))
    return rows


def ages_table(pages: Sequence[str], root: str, reference: str = "README.md") -> str:
    """The blocks of ``pages`` whose results are older than ``reference``'s (or unknown).

    ``reference``'s commit is the one its generated blocks share (the first
    found). A row per block whose commit differs: the page, the block, its
    results, its commit, and whether its table is archived.
    """
    rows = block_commits(pages, root)
    ref_rows = [r for r in rows if os.path.basename(r[0]) == os.path.basename(reference)]
    ref = next((c for _, _, _, c in ref_rows if c), None)
    out = [f"Blocks whose results are not those of the README's commit `{(ref or '?')[:10]}`:", "",
           "| page | block | results | commit |", "|---|---|---|---|"]
    n = 0
    for page, name, results, c in rows:
        if c == ref and c is not None:
            continue
        n += 1
        shown = "unknown" if c is None else f"`{c[:10]}`"
        out.append(f"| {os.path.relpath(page, root)} | {name} | `{results}` | {shown} |")
    if n == 0:
        return f"Every block's results are those of the README's commit `{(ref or '?')[:10]}`."
    return "\n".join(out)


def update(path: str, names: Sequence[str] | None = None, *, check: bool = False,
           root: str | None = None) -> UpdateResult:
    """Regenerate the marked blocks of the page ``path`` (all, or those in ``names``).

    Each generated table is followed by its provenance line (the results
    folder and the commit its ``stamp.json`` names). A block whose results file
    is missing is reported in ``missing`` (a failure for ``tools/claims.py``);
    one marked ``--by SCRIPT`` (another script renders it, e.g.
    ``benchmarks/studies/ecosystem.py --update-docs``) is skipped; one marked
    ``--archived COMMIT`` is kept as printed at that commit (its results are
    not in the repository); one marked ``--ages PAGE ...`` (pages or folders
    of pages) lists the blocks of those pages whose results are older than
    the README's. With ``check``
    nothing is written (``changed`` then lists the stale blocks). The page is
    rewritten atomically, and only when a block changed.

    Args:
      path: the page (markdown).
      names: only these blocks (default: every block).
      check: write nothing; report the stale blocks as ``changed``.
      root: the folder the blocks' results paths are relative to (default the
        current folder; ``tools/claims.py`` passes the repository root).

    Returns:
      :class:`UpdateResult`.

    Raises:
      ValueError: a broken marker (no end, a name twice) or bad block arguments.
    """
    root = os.getcwd() if root is None else root
    with open(path, encoding="utf-8") as f:
        text = f.read()
    changed, unchanged, skipped, missing, archived, commits = [], [], [], [], [], {}
    pieces, pos = [], 0
    for b in blocks(text):
        if names is not None and b.name not in names:
            continue
        a = _block_args(b.args)
        if a.by is not None:
            skipped.append((b.name, f"rendered by {a.by}"))
            continue
        if a.archived is not None:
            archived.append((b.name, a.archived))
            continue
        if a.ages is not None:
            listed = []
            for p in a.ages:  # a page, or a folder of pages
                p = os.path.join(root, p)
                listed += sorted(glob.glob(os.path.join(p, "*.md"))) if os.path.isdir(p) else [p]
            new = ages_table([p for p in listed if os.path.isfile(p)], root) + "\n"
        else:
            csv_path = _results_file(a.results, root)
            if not os.path.exists(csv_path):
                missing.append((b.name, os.path.relpath(csv_path, root)))
                continue
            new = _block_table(a, root) + "\n"
            st = stamps.read(os.path.dirname(csv_path))
            commits[b.name] = None if st is None else st.get("commit")
        (unchanged if new == text[b.start:b.end] else changed).append(b.name)
        pieces += [text[pos:b.start], new]
        pos = b.end
    pieces.append(text[pos:])
    if changed and not check:
        report.write_text_atomic(path, "".join(pieces))
    return UpdateResult(path, changed, unchanged, skipped, missing, archived, commits)

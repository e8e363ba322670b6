"""A person at the terminal: the text view of a query, its figure, the prompt.

The view shows each outcome's key numbers and a small character plot of the
sensorimotor coordinates the env names (``env.sensorimotor_labels()``, every
coordinate by default), all scaled to [-1, 1] (docs/design.md §2).
"""

from __future__ import annotations

import dataclasses
import sys
from typing import TYPE_CHECKING, TextIO

import numpy as np

if TYPE_CHECKING:
    from april_jax.person.session import Query

__all__ = ["TerminalExpert", "brief", "render", "text_plot", "write_view_png"]

_KEYS = {"y": "y", "yes": "y", "n": "n", "no": "n", "e": "e", "equal": "e", "s": "s",
         "skip": "s", "q": "q", "quit": "q"}


def _fmt(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    return f"{v:.4g}"


def brief(outcome: dict) -> str:
    """An outcome (as the log writes it) on one line: ``name=value ...``."""
    return " ".join(f"{k}={_fmt(v)}" for k, v in outcome.items())


def text_plot(series: list[tuple[str, np.ndarray]], width: int = 64, height: int = 7,
              lo: float = -1.0, hi: float = 1.0) -> list[str]:
    """A small character plot of one or more series over time.

    Args:
      series: (mark, values) pairs of equal length T (NaN: no value, e.g.
        after the trajectory ended); each is drawn with its one-character
        mark, ``#`` where marks overlap.
      width: columns; column c shows step ``c·T // width``, so series share
        one time axis.
      height: rows, spanning [lo, hi] top to bottom.
      lo, hi: the value range.

    Returns:
      ``height`` strings of ``width`` characters.
    """
    grid = [[" "] * width for _ in range(height)]
    for mark, values in series:
        values = np.asarray(values, float)
        if values.size == 0:
            continue
        idx = np.minimum((np.arange(width) * values.size) // width, values.size - 1)
        cols = values[idx]
        rows = np.round((hi - cols) / (hi - lo) * (height - 1))
        for c, r in enumerate(rows):
            if not np.isfinite(r):
                continue
            r = int(min(max(r, 0), height - 1))
            cell = grid[r][c]
            grid[r][c] = mark if cell in (" ", mark) else "#"
    return ["".join(row) for row in grid]


def render(query: Query) -> str:
    """The terminal view of a query: key numbers and a text plot per coordinate."""
    new, best = query.new, query.best
    names = list(new.outcome)
    shown_rows = [(f"new   {new.candidate}", new), (f"best  {best.candidate}", best)]
    cells = [[_fmt(shown.outcome[n]) for n in names] for _, shown in shown_rows]
    # wide enough for every name and value (a gymnax outcome holds a vector)
    width = max(12, *(len(n) for n in names), *(len(c) for row in cells for c in row))
    steps = "length" not in names  # an outcome with its own length needs no second one
    head = (f"{'':16}" + "".join(f"{n:>{width + 2}}" for n in names)
            + (f"{'length':>9}" if steps else ""))
    rows = [head]
    for (label, shown), row in zip(shown_rows, cells):
        rows.append(f"{label:16}" + "".join(f"{c:>{width + 2}}" for c in row)
                    + (f"{shown.steps:>9}" if steps else ""))
    origin = "the best's chain" if query.chain == 0 else f"restart chain {query.chain}"
    out = [f"--- query {query.iteration} of {query.total}: new candidate {new.candidate} "
           f"(from {origin}); best so far from iteration {best.iteration} ---", *rows]
    T = max(new.sm.shape[0], 1)
    for label, i in query.env.sensorimotor_labels():
        lines = text_plot([("o", np.where(best.valid, best.sm[:, i], np.nan)),
                           ("*", np.where(new.valid, new.sm[:, i], np.nan))])
        out.append(f"{label} (scaled to [-1, 1]; * new, o best, # both; time ->, "
                   f"{T} steps; blank after the end)")
        for j, line in enumerate(lines):
            tick = "+1" if j == 0 else ("-1" if j == len(lines) - 1 else "  ")
            out.append(f"  {tick} |{line}")
    return "\n".join(out)


def write_view_png(path: str, query: Query) -> bool:
    """Write the query as a figure (new beside the best) to ``path``.

    Returns:
      True, or False without matplotlib (the ``[plot]`` extra).
    """
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    view = query.env.sensorimotor_labels()
    fig, axes = plt.subplots(1, len(view), figsize=(4.2 * len(view), 3.4), squeeze=False)
    for ax, (label, i) in zip(axes[0], view):
        for shown, style, name in ((query.best, "--", f"best (iteration {query.best.iteration})"),
                                   (query.new, "-", "new")):
            y = shown.sm[shown.valid, i]
            ax.plot(np.arange(y.size), y, style, lw=1.4, label=name)
        ax.set(xlabel="time step", ylabel=f"{label} (scaled)", ylim=(-1.05, 1.05))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"query {query.iteration}/{query.total} — new: {brief(query.new.outcome)}"
                 f"\nbest: {brief(query.best.outcome)}", fontsize=9)
    fig.tight_layout()
    from april_jax.studies.report import save_figure

    save_figure(fig, path, dpi=100)
    return True


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


@dataclasses.dataclass
class TerminalExpert:
    """A person at the terminal: shows each query, reads ``y``/``n``/``e``/``s``/``q``.

    Anything else is asked again. End of input raises ``EOFError`` (the
    session has saved every answer by then).

    Attributes:
      stdin, stdout: the streams (default ``sys.stdin``, ``sys.stdout``).
      png: where to write the figure of each query (None: none).
      name: written into every answer record.
    """

    stdin: TextIO = None
    stdout: TextIO = None
    png: str | None = None
    name: str = "person"

    def __post_init__(self):
        self.stdin = self.stdin or sys.stdin
        self.stdout = self.stdout or sys.stdout

    def ask(self, query: Query) -> str:
        """Show ``query`` and read an answer → ``'y' | 'n' | 'e' | 's' | 'q'``."""
        out = self.stdout
        print("", file=out)
        print(render(query), file=out)
        if self.png is not None:
            if write_view_png(self.png, query):
                print(f"figure: {self.png}", file=out)
            else:
                print("(install the [plot] extra for a figure of each query)", file=out)
        while True:
            print("Is the new behaviour better than the best so far? "
                  "[y]es / [n]o / [e]qual / [s]kip (can't tell) / [q]uit: ", end="", file=out,
                  flush=True)
            line = self.stdin.readline()
            if line == "":
                print("", file=out)
                raise EOFError
            if not _isatty(self.stdin):
                print(line.strip(), file=out)  # a scripted answer, echoed for the record
            key = _KEYS.get(line.strip().lower())
            if key is not None:
                return key
            print(f"  {line.strip()!r} is not an answer: type y, n, e, s or q", file=out)

"""Pictures of what a swarm learned: robot paths as a PNG grid, an animated GIF.

Both need the ``[plot]`` extra (matplotlib; the GIF also Pillow, which
matplotlib installs); without it they return False and write nothing. Files
are written atomically (temporary file, fsync, rename).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from april_jax.studies.report import atomic_path, save_figure

__all__ = ["plot_paths", "value_of", "write_gif"]


def value_of(paths: np.ndarray, target: str) -> float:
    """The swarm's metric at the end of ``paths`` (T + 1, N, 2), in NumPy:
    mean distance to the centroid (aggregation), minus the mean
    nearest-neighbour distance (dispersion)."""
    end = np.asarray(paths, np.float64)[-1]
    if target == "aggregation":
        return float(np.mean(np.linalg.norm(end - end.mean(axis=0), axis=-1)))
    d = np.linalg.norm(end[:, None] - end[None], axis=-1) + np.diag(np.full(len(end), np.inf))
    return float(-np.mean(d.min(axis=1)))


def _pyplot():
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def _draw(ax, paths: np.ndarray, radius: float, title: str, lim: float) -> None:
    """Paths (T + 1, N, 2): thin lines from start (hollow) to end (filled discs)."""
    import matplotlib.patches as mpatches

    colours = [f"C{i % 10}" for i in range(paths.shape[1])]
    for i, c in enumerate(colours):
        ax.plot(paths[:, i, 0], paths[:, i, 1], color=c, lw=0.8, alpha=0.8)
        ax.add_patch(mpatches.Circle(paths[0, i], radius, fill=False, ec=c, lw=0.8))
        ax.add_patch(mpatches.Circle(paths[-1, i], radius, color=c))
    end = paths[-1]
    ax.plot(*end.mean(axis=0), "k+", ms=8)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=6)
    ax.grid(alpha=0.2)


def plot_paths(path: str, rows: Sequence[tuple[str, Sequence[tuple[str, np.ndarray]]]],
               radius: float) -> bool:
    """A grid of panels: one row per (row title, [(panel title, paths), ...]).

    Every panel of a row shares its axis limits, so the swarms compare at a glance.
    """
    plt = _pyplot()
    if plt is None:
        return False
    ncol = max(len(panels) for _, panels in rows)
    fig, axes = plt.subplots(len(rows), ncol, figsize=(2.6 * ncol, 2.75 * len(rows)),
                             squeeze=False)
    for r, (row_title, panels) in enumerate(rows):
        lim = max(1.2, max(float(np.abs(p).max()) for _, p in panels) + 2 * radius)
        for c in range(ncol):
            ax = axes[r][c]
            if c >= len(panels):
                ax.axis("off")
                continue
            title, p = panels[c]
            _draw(ax, np.asarray(p), radius, title, lim)
        axes[r][0].set_ylabel(row_title, fontsize=9)
    fig.suptitle("robot paths: hollow disc = start, filled = end, + = final centroid",
                 fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    return True


def write_gif(path: str, paths: np.ndarray, radius: float, title: str = "",
              every: int = 2, fps: int = 20) -> bool:
    """An animation of one episode's paths (T + 1, N, 2), every ``every``-th step."""
    plt = _pyplot()
    if plt is None:
        return False
    try:
        from matplotlib.animation import FuncAnimation, PillowWriter
    except ImportError:
        return False
    import matplotlib.patches as mpatches

    paths = np.asarray(paths)
    lim = max(1.2, float(np.abs(paths).max()) + 2 * radius)
    fig, ax = plt.subplots(figsize=(3.2, 3.2))
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    ax.grid(alpha=0.2)
    discs = [ax.add_patch(mpatches.Circle(paths[0, i], radius, color=f"C{i % 10}"))
             for i in range(paths.shape[1])]
    trails = [ax.plot([], [], color=f"C{i % 10}", lw=0.7, alpha=0.6)[0]
              for i in range(paths.shape[1])]
    label = ax.set_title(title, fontsize=8)
    frames = list(range(0, paths.shape[0], every)) + [paths.shape[0] - 1]

    def show(t):
        for i, (d, tr) in enumerate(zip(discs, trails)):
            d.center = paths[t, i]
            tr.set_data(paths[: t + 1, i, 0], paths[: t + 1, i, 1])
        label.set_text(f"{title}  step {t}")
        return discs + trails + [label]

    anim = FuncAnimation(fig, show, frames=frames, blit=False)
    try:
        with atomic_path(path) as tmp:
            anim.save(tmp, writer=PillowWriter(fps=fps), dpi=70)
    finally:
        plt.close(fig)
    return True

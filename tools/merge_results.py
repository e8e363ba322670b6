"""Merge the results of several study runs into one results folder, and plot it.

    python tools/merge_results.py --out results/full/fig2 \
        results/full/fig2_s0 results/full/fig2_s0_irl results/full/fig2_noise \
        [--figure docs/fig2_cancer.png] [--ylabel "final M + W of the best policy"]

A study split over several commands (e.g. the cheap methods at 101 runs and an
expensive one at fewer iterations, or noise levels run apart) writes one
``results.csv`` per command. This reads them (``april_jax.studies.report.read_csv``, no
pickle), refuses two folders that hold the same (method, setting) pair,
writes ``OUT/results.csv`` atomically and, with ``--figure``, one panel per
setting (mean ± standard error, median dashed), in the order the settings
first appear. Curves of different lengths (e.g. an IRL variant run for 10
iterations) are drawn over their own length.
"""

import argparse
import os

from april_jax.studies import report


def merge(folders):
    """The curves of every folder, in order; a (method, setting) twice is an error."""
    curves, seen = [], {}
    for folder in folders:
        path = folder if folder.endswith(".csv") else os.path.join(folder, "results.csv")
        if not os.path.isfile(path):
            raise SystemExit(f"merge_results: no results at {path}")
        for c in report.read_csv(path):
            key = (c.method, c.setting)
            if key in seen:
                raise SystemExit(f"merge_results: {c.method!r} at setting {c.setting!r} is in "
                                 f"both {seen[key]} and {path}")
            seen[key] = path
            curves.append(c)
    return curves


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", help="results folders (or results.csv files)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--figure", default=None, help="write the curves here (a PNG)")
    ap.add_argument("--ylabel", default="final M + W of the best policy")
    ap.add_argument("--title", default="cancer, noise σ = {setting}",
                    help="panel title; {setting} is replaced")
    ap.add_argument("--one-panel", default=None, metavar="TITLE",
                    help="draw every curve in one panel with this title, each labelled "
                         "'METHOD, SETTING' (e.g. one method under several criteria)")
    args = ap.parse_args(argv)
    curves = merge(args.folders)
    path = os.path.join(args.out, "results.csv")
    report.write_csv(path, curves)
    print(f"merge_results: {len(curves)} curves from {len(args.folders)} folders -> {path}")
    if args.figure:
        settings = list(dict.fromkeys(c.setting for c in curves))
        if args.one_panel is not None:
            panels = [(args.one_panel, [report.Curve(f"{c.method}, {c.setting}", c.setting,
                                                     c.value, c.extras) for c in curves])]
        else:
            panels = [(args.title.format(setting=s), [c for c in curves if c.setting == s])
                      for s in settings]
        if report.plot_curves(args.figure, panels, args.ylabel):
            print(f"merge_results: wrote {args.figure}")
        else:
            print("merge_results: install the [plot] extra for the figure")


if __name__ == "__main__":
    main()

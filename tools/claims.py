"""Check the paper's claims (docs/design.md §7) against the studies' CSVs.

    python tools/claims.py [--fig2 results/fig2/results.csv] [--fig3 results/fig3/results.csv]
    python tools/claims.py --markdown results/fig2 [--settings 0] [--queries 5 10 40]
    python tools/claims.py --update README.md docs/*.md [--block fig2] [--check]

``--update`` exits 1 when a block's results are missing (a failure, not a
skip) or when the README's tables do not all come from one commit (their
``stamp.json``); with ``--check`` also when a table is stale.

Reads the tidy results of ``fig2_cancer.py`` and ``fig3_mountain_car.py`` and
prints, for each claim, the numbers that decide it:

* cancer: IRL optimal at its 2nd iteration; APRIL catches up after ~15
  queries; CMA-ES far off at σ = 0 and worse with noise;
* mountain car: IRL optimal after ~7 iterations; APRIL catches up after ~15
  queries; CMA-ES never catches up;
* a couple of dozen answers (24) suffice for a competent policy.

"A catches up with B" is read as: the first query count t from which A's mean
stays within one standard error of B's mean (or below it) up to the end.
"Optimal" is compared with the cached reference policy (the expert IRL
imitates, found by a long search on the true objective): its value is
printed beside.

``--markdown`` prints a study's tables from its ``results.csv`` instead, and
``--update`` regenerates the marked tables of the README and the docs pages
(``april_jax/studies/tables.py``; docs/tables.md).
"""

import argparse
import os
import sys

import numpy as np

from april_jax.studies import report, tables

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
"""The repository root: the blocks' results paths are relative to it (``--root``)."""

def _stats(c, t):
    v = c.value[:, t - 1]
    return v.mean(), v.std(ddof=1) / np.sqrt(len(v)), np.median(v)


def catches_up(a, b):
    """First t from which mean(a) <= mean(b) + se(b) for every later t (None: never).

    A ``b`` shorter than ``a`` (an IRL variant run for fewer iterations) is
    held at its last point: its level after its last iteration."""
    ma = a.value.mean(0)
    mb = b.value.mean(0)
    sb = b.value.std(0, ddof=1) / np.sqrt(b.runs)
    if len(mb) < len(ma):
        mb = np.concatenate([mb, np.full(len(ma) - len(mb), mb[-1])])
        sb = np.concatenate([sb, np.full(len(ma) - len(sb), sb[-1])])
    ok = ma <= mb[:len(ma)] + sb[:len(ma)]
    for t in range(len(ok)):
        if ok[t:].all():
            return t + 1
    return None


def _find(curves, method, setting):
    for c in curves:
        if c.method == method and c.setting == setting:
            return c
    return None


def _ref(env_name, noise=None):
    try:
        import dataclasses

        import envs
        from april_jax.methods.reference import load_reference
        env, params = envs.make(env_name)
        if noise is not None:
            params = dataclasses.replace(params, noise_std=noise)
        ref = load_reference(env, params)
        if ref is None:
            return "not cached"
        m = ref.meta.get("measured", {})
        out = f"value {m.get('value', float('nan')):.3g}, success {m.get('success', float('nan')):.2f}"
        if "survival" in m:
            out += f", survival {m['survival']:.2f}"
        return out + f" over {m.get('rollouts', '?')} rollouts"
    except Exception as err:  # the claims print without it
        return f"(reference unavailable: {err})"


def _line(label, c, t, success, extra=None):
    m, se, med = _stats(c, t)
    s = (c.value[:, t - 1] < success).mean()
    x = f"; {extra} {c.extras[extra][:, t - 1].mean():.2f}" if extra and extra in c.extras else ""
    return f"    {label} at {t}: {m:.3g} ± {se:.2g} (median {med:.3g}; success {s:.2f}{x})"


def cancer(curves):
    print("Cancer (Fig. 2): value = mean final M + W of the best policy, lower is better")
    settings = sorted({c.setting for c in curves}, key=float)
    for s in settings:
        april, cma = _find(curves, "APRIL", s), _find(curves, "CMA-ES", s)
        irls = [c for c in curves if c.setting == s and c.method.startswith("IRL")]
        print(f"  noise σ = {s}  (reference policy: {_ref('cancer', float(s))})")
        for irl in irls:
            print(_line(f"{irl.method}", irl, 2, 0.1, "survival"))
            if april is not None:
                t = catches_up(april, irl)
                held = (f" (IRL's {irl.points} iterations, then held at its last)"
                        if irl.points < april.points else "")
                print(f"    APRIL catches up with {irl.method}: "
                      f"{'never (within 40)' if t is None else f'from query {t}'}{held}")
        if april is not None:
            for t in (15, 24, 40):
                if t <= april.points:
                    print(_line("APRIL", april, t, 0.1, "survival"))
        if cma is not None and april is not None:
            for t in (15, 40):
                print(_line("CMA-ES", cma, t, 0.1, "survival")
                      + f"  (APRIL − CMA-ES: {_stats(april, t)[0] - _stats(cma, t)[0]:+.3g})")
    cmas = [(float(c.setting), _stats(c, c.points)[0]) for c in curves if c.method == "CMA-ES"]
    if len(cmas) > 1:
        print("  CMA-ES at the last query by noise: "
              + ", ".join(f"σ={s:g}: {m:.3g}" for s, m in sorted(cmas)))


def mountain_car(curves):
    print("Mountain car (Fig. 3): value = steps to the top of the best policy (1000: never)")
    print(f"  reference policy: {_ref('mountain_car')}")
    april, cma = _find(curves, "APRIL", "mountain_car"), _find(curves, "CMA-ES", "mountain_car")
    for irl in [c for c in curves if c.method.startswith("IRL")]:
        for t in (1, 2, 7):
            print(_line(irl.method, irl, t, 1000))
        if april is not None:
            t = catches_up(april, irl)
            print(f"    APRIL catches up with {irl.method}: "
                  f"{'never (within 40)' if t is None else f'from query {t}'}")
    if april is not None:
        for t in (5, 10, 15, 24, 40):
            print(_line("APRIL", april, t, 1000))
    if cma is not None and april is not None:
        t = catches_up(cma, april)
        print(f"    CMA-ES catches up with APRIL: {'never (within 40)' if t is None else f'from {t}'}")
        for t in (15, 40):
            print(_line("CMA-ES", cma, t, 1000))


def _tables(args) -> int:
    """``--markdown`` / ``--update``: print or regenerate tables; the exit status."""
    if args.markdown:
        try:
            print(tables.markdown(tables.load(args.markdown), settings=args.settings,
                                  methods=args.methods, queries=args.queries))
        except (FileNotFoundError, ValueError) as err:
            print(f"claims: {err}", file=sys.stderr)
            return 2
        return 0
    found, stale, missing, commits = set(), [], [], {}
    for page in args.update:
        r = tables.update(page, args.block, check=args.check, root=args.root)
        found.update(r.changed + r.unchanged + [n for n, _ in r.skipped + r.missing + r.archived])
        for n in r.changed:
            print(f"{page}: {n} {'is stale' if args.check else 'regenerated'}")
        for n in r.unchanged:
            print(f"{page}: {n} up to date")
        for n, why in r.skipped:
            print(f"{page}: {n} skipped ({why})")
        for n, sha in r.archived:
            print(f"{page}: {n} archived (as printed at commit {sha[:10]}; results not in the repository)")
        for n, where in r.missing:
            print(f"{page}: {n} FAILS: its results {where} are missing")
        stale += r.changed
        missing += r.missing
        if os.path.basename(page) == "README.md":
            commits.update({n: c for n, c in r.commits.items()})
    bad = 0
    names = sorted(set(args.block or ()) - found)
    if names:
        print(f"claims: no block named {', '.join(names)} in {', '.join(args.update)}")
        return 2
    if len(set(commits.values())) > 1 or None in commits.values():
        print("claims: the README's tables do not all come from one commit: "
              + ", ".join(f"{n} {(c or 'no stamp')[:10]}" for n, c in sorted(commits.items())))
        bad = 1
    elif commits:
        print(f"claims: every README table is from commit {next(iter(commits.values()))[:10]}")
    if missing:
        print(f"claims: {len(missing)} block(s) have no results: "
              + ", ".join(n for n, _ in missing))
        bad = 1
    return 1 if (args.check and stale) or bad else 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fig2", default="results/fig2/results.csv")
    ap.add_argument("--fig3", default="results/fig3/results.csv")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--markdown", metavar="RESULTS",
                      help="print the tables of a results folder (or its results.csv)")
    mode.add_argument("--update", nargs="+", metavar="PAGE",
                      help="regenerate the marked tables of these pages in place")
    tables.add_table_arguments(ap)
    ap.add_argument("--block", nargs="+", help="with --update: only these blocks")
    ap.add_argument("--check", action="store_true",
                    help="with --update: write nothing, exit 1 if a table is stale")
    ap.add_argument("--root", default=ROOT,
                    help="with --update: the folder the blocks' results paths are relative "
                         "to (default: the repository root)")
    args = ap.parse_args(argv)
    if args.markdown or args.update:
        return _tables(args)
    if os.path.exists(args.fig2):
        cancer(report.read_csv(args.fig2))
    else:
        print(f"claims: no {args.fig2} (run benchmarks/paper/fig2_cancer.py)")
    if os.path.exists(args.fig3):
        mountain_car(report.read_csv(args.fig3))
    else:
        print(f"claims: no {args.fig3} (run benchmarks/paper/fig3_mountain_car.py)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

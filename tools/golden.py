"""The golden run: a small deterministic study whose results the repository holds.

    python tools/golden.py            # rerun it and compare with tests/golden/ (exit 1 if moved)
    python tools/golden.py --update   # rerun it and rewrite tests/golden/results.csv and stamp.json
    python tools/golden.py --verify   # compare, and on a match list this platform in platforms.json

Three runs × 10 queries of APRIL on each env — mountain car with one answer
in ten flipped (the expert's random stream), cancer with dynamics noise
σ = 0.1 (the rollouts' streams), the swarm's aggregation — plus CMA-ES and the
strong IRL on mountain car, seed 0. ``tests/tools/test_golden.py`` reruns it and
fails when today's code gives other numbers, so a change that moves results
is noticed, and followed by regenerating the published ones
(``april reproduce --all``, docs/tables.md) and this file.

The comparison (:func:`compare`) allows float32 rounding on another CPU and
nothing more: every value (a mean over at most 100 evaluation rollouts of
at most 1000 float32 steps) must match to ``RTOL`` = 1e-4 of its scale. Why
that is right: XLA may order a program's reductions differently on another
CPU (another vector width), which moves a float32 result by a few ulps
(1.19e-7 each) per operation; over 1000 chained steps such differences grow
at most like 1000 ulps ≈ 1.2e-4 in the worst case and like sqrt(1000) ulps ≈
4e-6 typically, while a change of the algorithm moves a discrete choice (an
ES acceptance, an answer, a promotion) and with it the value by far more:
one step of mountain car in ~120 is 8e-3, cancer's values move by 1e-2 or
more.

Rounding can flip a discrete choice, and then a run diverges. It has been seen:
compiled at XLA's optimisation level 0 on the CPU that made the golden file
(``XLA_FLAGS=--xla_backend_optimization_level=0``: the same program built with
other instructions, as another CPU's vector units would build it), 4 of the
golden curves moved: the swarm's from the first query (0.791 against 0.768 in
run 0), and one mountain car run from its 6th query (163 steps against 1000).
So the golden numbers are exact only on a *platform* that reproduces them: a CPU
model and its vector instruction sets, and the jax and jaxlib versions.
:func:`platform` names one; ``tests/golden/platforms.json`` lists those that
reproduced the golden file (``--update`` writes the one it ran on, ``--verify``
adds the current one when it passes). The test compares on a listed platform,
or anywhere with ``APRIL_GOLDEN_STRICT=1`` (``.ci/run`` sets it, so CI fails
rather than skips); elsewhere it is skipped, with the reason.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GOLDEN = os.path.join(ROOT, "tests", "golden")
RUNS, ITERATIONS, SEED = 3, 10, 0
RTOL = 1e-4

SETTINGS = (
    # (label, env name, env options, method, noise σ or None, expert text or None)
    ("mountain_car flip=0.1", "mountain_car", {}, "april", None, "flip=0.1"),
    ("cancer 0.1", "cancer", {}, "april", 0.1, None),
    ("aggregation", "swarm", {"target": "aggregation"}, "april", None, None),
    ("mountain_car", "mountain_car", {}, "cmaes", None, None),
    ("mountain_car", "mountain_car", {}, "irl-goal", None, None),
)
"""The golden settings: one line each."""


def platform() -> dict:
    """This machine's platform as far as the golden numbers depend on it: the CPU model,
    its vector instruction sets (the flags ``avx*``, ``fma``, ``amx*`` of /proc/cpuinfo;
    none where it is missing), and the jax and jaxlib versions."""
    import platform as pf

    import jax
    import jaxlib

    model, flags = pf.processor() or pf.machine(), []
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError:
        lines = []
    for line in lines:
        key, _, value = line.partition(":")
        if key.strip() == "model name":
            model = value.strip()
        if key.strip() == "flags":
            flags = sorted(x for x in value.split() if x.startswith(("avx", "fma", "amx")))
            break
    return {"cpu": model, "isa": " ".join(flags), "jax": jax.__version__,
            "jaxlib": jaxlib.__version__}


def platforms(folder: str = GOLDEN) -> list[dict]:
    """The platforms that reproduced the golden file (``platforms.json``; empty if missing)."""
    import json

    try:
        with open(os.path.join(folder, "platforms.json"), encoding="utf-8") as f:
            return json.load(f)["platforms"]
    except FileNotFoundError:
        return []


def add_platform(folder: str = GOLDEN, reset: bool = False) -> None:
    """List this machine's :func:`platform` in ``platforms.json`` (alone with ``reset``)."""
    import json

    from april_jax.studies import report

    known = [] if reset else platforms(folder)
    if platform() not in known:
        known.append(platform())
    report.write_text_atomic(os.path.join(folder, "platforms.json"),
                             json.dumps({"platforms": known}, indent=1, sort_keys=True) + "\n")


def compute() -> list:
    """Run every golden setting; return the curves (:class:`april_jax.studies.report.Curve`)."""
    import envs
    from april_jax.methods import experts
    from april_jax.studies import paper

    curves = []
    for label, name, options, method, noise, expert in SETTINGS:
        env, params = envs.make(name, **options)
        if noise is not None:
            params = dataclasses.replace(params, noise_std=noise)
        kw = {}
        if expert is not None:
            kw["expert"] = experts.parse(expert, experts.env_for(expert, env), params)
        capacity = paper.SWARM_CAPACITY if name == "swarm" and method != "cmaes" else None
        if capacity is not None:
            kw["capacity"] = capacity
        c, _ = paper.run_method(method, env, params, label, runs=RUNS, points=ITERATIONS, seed=SEED,
                                progress=False, **kw)
        curves.append(c)
    return curves


def _rows(curves) -> list[dict]:
    from april_jax.studies import report

    out = []
    for c in curves:
        for row in report.tidy_rows(c):
            out.append(row)
    return out


def write(curves, folder: str = GOLDEN) -> None:
    """Write ``FOLDER/results.csv`` (full float precision) and its stamp."""
    from april_jax.studies import report, stamp

    rows = _rows(curves)
    columns = ["method", "setting", "run", "iteration", "value",
               *sorted({k for r in rows for k in r} - {"method", "setting", "run", "iteration", "value"})]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, restval="", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    report.write_text_atomic(os.path.join(folder, "results.csv"), buf.getvalue())
    stamp.write(folder, "golden", {"runs": RUNS, "iterations": ITERATIONS, "seed": SEED,
                                   "settings": [list(map(str, s)) for s in SETTINGS]}, 0.0)


def read(folder: str = GOLDEN) -> dict:
    """The committed golden values: ``{(method, setting, column): (R, T) array}``."""
    with open(os.path.join(folder, "results.csv"), encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    out: dict = {}
    for r in rows:
        for col, x in r.items():
            if col in ("method", "setting", "run", "iteration") or x == "":
                continue
            out.setdefault((r["method"], r["setting"], col), {})[(int(r["run"]), int(r["iteration"]))] = float(x)
    arrays = {}
    for k, cells in out.items():
        a = np.full((RUNS, ITERATIONS), np.nan)
        for (run, it), x in cells.items():
            a[run, it - 1] = x
        arrays[k] = a
    return arrays


def compare(curves, golden: dict) -> list[str]:
    """The differences between today's curves and the golden values (empty: none beyond ``RTOL``)."""
    today = {}
    for c in curves:
        today[(c.method, c.setting, "value")] = c.value
        for k, v in c.extras.items():
            today[(c.method, c.setting, k)] = v
    problems = []
    for k in sorted(set(today) | set(golden)):
        if k not in today or k not in golden:
            problems.append(f"{k}: {'not computed today' if k not in today else 'not in the golden file'}")
            continue
        a, b = np.asarray(today[k], float), golden[k]
        if a.shape != b.shape:
            problems.append(f"{k}: shape {a.shape}, golden {b.shape}")
            continue
        scale = max(np.nanmax(np.abs(b)), 1e-12)
        bad = ~(np.abs(a - b) <= RTOL * scale)
        if bad.any():
            r, t = np.argwhere(bad)[0]
            problems.append(f"{k}: {int(bad.sum())} of {bad.size} values moved beyond {RTOL:g} x {scale:.3g}; "
                            f"first run {r} query {t + 1}: {a[r, t]:.6g}, golden {b[r, t]:.6g}")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--update", action="store_true", help="rewrite tests/golden/ from today's code")
    mode.add_argument("--verify", action="store_true",
                      help="on a match, list this platform in tests/golden/platforms.json")
    args = ap.parse_args(argv)
    from april_jax import driver

    driver.use_compile_cache()
    curves = compute()
    if args.update:
        write(curves)
        add_platform(reset=True)
        print(f"golden: wrote {os.path.join(GOLDEN, 'results.csv')} on {platform()}")
        return 0
    problems = compare(curves, read())
    for p in problems:
        print(f"golden: {p}")
    print("golden: today's code gives the golden numbers" if not problems
          else f"golden: {len(problems)} curve(s) moved; regenerate the published results")
    if args.verify and not problems:
        add_platform()
        print(f"golden: listed {platform()} in {os.path.join(GOLDEN, 'platforms.json')}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

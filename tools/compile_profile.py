"""Where the test suite's time goes: tracing, lowering and compiling, per module and per program.

    APRIL_COMPILE_LOG=DIR python -m pytest -q ...      # tests/conftest.py writes DIR/*.jsonl
    python tools/compile_profile.py DIR [--top 25] [--tests 15]

Prints markdown tables: for each test module its wall time (the sum of its
tests' protocols, setup and teardown included) and the seconds spent
tracing, lowering to StableHLO, compiling with XLA (persistent-cache misses)
and reading compiled programs back (cache hits), in that process; then the
programs (by function name) of the largest total compile time, with how many
times and in how many modules each was compiled; then the tests of the
longest wall time, with their compile time. A test's subprocesses (the
CLI tests) are not in the log: their time is the module's wall time less
what the log accounts for. Tracing is timed per function, so a nested
function's tracing is counted in its caller's too: the trace column is an
upper bound.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os


def read(log_dir: str) -> list[dict]:
    """Every row of every worker's log in ``log_dir`` (``*.jsonl``, or gzipped ``*.jsonl.gz``)."""
    rows = []
    paths = glob.glob(os.path.join(log_dir, "*.jsonl")) + glob.glob(os.path.join(log_dir, "*.jsonl.gz"))
    for path in sorted(paths):
        with (gzip.open if path.endswith(".gz") else open)(path, "rt", encoding="utf-8") as f:
            rows.extend(json.loads(line) for line in f if line.strip())
    return rows


def _module(nodeid: str) -> str:
    return nodeid.split("::", 1)[0]


def _kind(row: dict) -> str:
    """trace, lower, compile (a cache miss, or no cache), hit (a cache read) or test."""
    if row["kind"] == "compile" and row.get("cache") == "hits":
        return "hit"
    return row["kind"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log_dir")
    ap.add_argument("--top", type=int, default=25, help="programs to list")
    ap.add_argument("--tests", type=int, default=15, help="tests to list")
    args = ap.parse_args(argv)
    rows = read(args.log_dir)
    if not rows:
        raise SystemExit(f"compile_profile: no *.jsonl or *.jsonl.gz rows in {args.log_dir}")
    tests = collections.defaultdict(collections.Counter)
    progs = collections.defaultdict(lambda: [0.0, 0, set()])
    for r in rows:
        kind = _kind(r)
        tests[r["test"]][kind] += r["s"]
        if kind == "compile":
            tests[r["test"]]["programs"] += 1
            p = progs[r["fun"]]
            p[0] += r["s"]
            p[1] += 1
            p[2].add(_module(r["test"]))
    modules = collections.defaultdict(collections.Counter)
    for test, c in tests.items():
        modules[_module(test)].update(c)
    total = sum(modules.values(), collections.Counter())

    def row(name, c):
        rest = c["test"] - c["trace"] - c["lower"] - c["compile"] - c["hit"]
        return (f"| {name} | {c['test']:.0f} | {c['trace']:.0f} | {c['lower']:.0f} | "
                f"{c['compile']:.0f} | {c['programs']:.0f} | {c['hit']:.0f} | {rest:.0f} |")

    print("| module | wall (s) | trace (s) | lower (s) | compile (s) | programs compiled | "
          "cache reads (s) | rest (s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for m, c in sorted(modules.items(), key=lambda kv: -kv[1]["test"]):
        print(row(m, c))
    print(row("**all**", total))
    print("\n| program | compile (s) | compiles | modules |\n|---|---:|---:|---:|")
    for fun, (sec, n, mods) in sorted(progs.items(), key=lambda kv: -kv[1][0])[:args.top]:
        print(f"| `{fun}` | {sec:.0f} | {n} | {len(mods)} |")
    print("\n| test | wall (s) | compile (s) | programs compiled |\n|---|---:|---:|---:|")
    for test, c in sorted(tests.items(), key=lambda kv: -kv[1]["test"])[:args.tests]:
        print(f"| `{test}` | {c['test']:.0f} | {c['compile']:.0f} | {c['programs']:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""APRIL on the JAX ecosystem's environments: gymnax and brax tasks (issue 19).

    python benchmarks/studies/ecosystem.py [--tasks gymnax:CartPole-v1 ...] [--runs 21]
        [--iterations 40] [--seed 0] [--out results/ecosystem] [--methods april cmaes]
        [--budget 200] [--resume] [--no-progress] [--spec-eps-only] [--docs docs/ecosystem.md]
    python benchmarks/studies/ecosystem.py --clusters [--tasks ...]
    python benchmarks/studies/ecosystem.py --update-docs docs/ecosystem.md [--out results/ecosystem]

Every task (default :data:`TASKS`: four gymnax tasks and one brax task) gets
APRIL and CMA-ES (``--methods``) for ``--runs`` independent runs of
``--iterations`` queries, and the baseline "best of random policies shown":
each run is shown random policies θ ~ N(0, I) one at a time, the emulated
expert keeps the better of (best so far, new) by the shown trajectory's
return, and the curve records the true performance of the kept policy,
evaluated as APRIL's is (the mean over 100 rollouts on a stochastic env,
the same evaluation keys). The expert is the env's: the higher return wins.

Writes, atomically (temporary file, fsync, rename; :mod:`april_jax.studies.report`):

* ``OUT/results.csv``: ``method,setting,run,iteration,value,length,return``
  (setting = the task; value = minus the return, lower is better as in every
  study; return = the mean return of the best policy so far), rewritten after
  every task, so an interrupted study keeps what it finished;
* ``OUT/wall.csv``: ``method,setting,runs,points,seconds,steps_run`` (the wall
  time of each method on each task; a method resumed from a finished
  checkpoint keeps the time it was measured with);
* ``OUT/ecosystem_<task>.png``: a figure per task (the return after each query).

Checkpoints go to ``OUT/checkpoints`` after every step; ``--resume``
continues. ``--docs PAGE`` (or ``--update-docs PAGE`` alone, without running
anything) regenerates the page's marked blocks from ``OUT``'s files: the
return after 10 / 20 / 40 queries beside the solved threshold and the wall
time, and the targets of issue 19 (CartPole-v1's median reaches 475 within
20 queries; APRIL beats CMA-ES at equal queries on at least four of five
tasks), and copies the figures beside the page.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import shlex
import shutil
import sys
import time

import numpy as np

from april_jax import use_compile_cache
from april_jax.studies import report, tables

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
"""The repository root: a page block's results folder is relative to it."""

TASKS = ("gymnax:CartPole-v1", "gymnax:Acrobot-v1", "gymnax:Pendulum-v1",
         "gymnax:MountainCarContinuous-v0", "brax:inverted_pendulum")
"""The study's tasks (issue 19)."""

RANDOM = "random policies, best shown"
"""The label of the random-policy baseline."""

QUERIES = (10, 20, 40)
"""The page's columns."""

TASK_EPS = {"gymnax:Acrobot-v1": 1.0}
"""Tasks whose sensorimotor vectors the default ε = 0.5 (docs/design.md §2) cuts into more clusters
than the buffer holds, and the ε APRIL also runs with there (label
:func:`eps_label`). Chosen before this study from a diagnostic, not from its
returns: at ε = 0.5 the trajectories of 41 random policies (an archive's worth)
already make 133 clusters on Acrobot-v1 (7 coordinates), past the 128 of the
buffer, and an 11-run study overflowed it in every run; at ε = 1.0 they make
44, a third of it (CartPole-v1: 11 at 0.5; Pendulum-v1: 118 at 0.5, and no run
overflowed). ``benchmarks/studies/ecosystem.py --clusters`` prints these counts."""


def eps_label(eps: float) -> str:
    """The method label of APRIL run with a task's own ε."""
    return f"APRIL, ε = {eps:g}"


def slug(task: str) -> str:
    """A file-name piece for a task: ``gymnax:CartPole-v1`` → ``gymnax_CartPole-v1``."""
    return task.replace(":", "_").replace("/", "_")


# --------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------

def random_baseline(env, params, runs: int, points: int, seed: int,
                    pool: int | None = None) -> report.Curve:
    """The best of the random policies shown, by the expert, evaluated as APRIL's.

    A pool of ``pool`` (default ``runs × points``, at most 1000) policies θ ~
    N(0, I); run r is shown ``points`` of them drawn with replacement, each rolled
    out once (the trajectory the expert sees); the kept one is replaced when the
    expert prefers the new trajectory; the curve is the kept policy's
    performance under :func:`april_jax.core.evaluate.evaluate` with run r's
    evaluation key (as the drive's methods: ``fold_in(key, r)`` of a fixed key).
    """
    import jax

    from april_jax.core.evaluate import default_eval_rollouts, evaluate
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout_jit

    policy = MLPPolicy.for_env(env)
    pool = min(1000, runs * points) if pool is None else pool
    key = jax.random.fold_in(jax.random.key(seed), 7919)
    k_theta, k_show, k_eval = jax.random.split(key, 3)
    thetas = policy.init(k_theta, (pool,))
    shown = rollout_jit(env, policy, thetas, k_show, params, 1, False, None).outcome
    shown = jax.tree.map(lambda x: x[:, 0], shown)  # (pool,) the trajectory the expert sees
    perf = evaluate(env, policy, thetas, k_eval, params, default_eval_rollouts(env))
    pick = np.random.default_rng(seed).integers(0, pool, size=(runs, points))
    kept = np.zeros((runs, points), np.int64)
    for r in range(runs):
        best = pick[r, 0]
        for t in range(points):
            new = pick[r, t]
            if t and bool(env.prefers(jax.tree.map(lambda x: x[new], shown),
                                      jax.tree.map(lambda x: x[best], shown))):
                best = new
            kept[r, t] = best
    value = np.asarray(perf.value)[kept]
    extras = {k: np.asarray(v)[kept] for k, v in perf.extras.items()}
    return report.Curve(RANDOM, "", value, extras)


def run_task(task: str, args) -> tuple[list[report.Curve], dict]:
    """Every method on one task → (curves, {method: (seconds, steps run)})."""
    import jax

    import envs
    from april_jax.driver import drive
    from april_jax.studies import paper as studies

    env, params = envs.make(task)
    curves, wall = [], {}
    t0 = time.perf_counter()
    rand = random_baseline(env, params, args.runs, args.iterations, args.seed)
    rand.setting = task
    wall[RANDOM] = (time.perf_counter() - t0, args.iterations)
    curves.append(rand)
    print(f"  {task} {RANDOM}: {args.runs} runs x {args.iterations} in "
          f"{wall[RANDOM][0]:.1f} s")

    def one(label, method, ck_name):
        t0 = time.perf_counter()
        res = drive(method, jax.random.key(args.seed), params, args.runs, args.iterations,
                    checkpoint=os.path.join(args.out, "checkpoints", ck_name),
                    resume=args.resume, progress=False if args.no_progress else None)
        sec = time.perf_counter() - t0
        curves.append(report.Curve(label, task, res.value, res.extras, res.health))
        wall[label] = (sec, len(res.seconds))
        msg = f"  {task} {label}: {args.runs} runs x {args.iterations} in {sec:.1f} s"
        if len(res.seconds) > 1:
            msg += (f" (first step, with compilation, {res.seconds[0]:.1f} s; later steps "
                    f"median {np.median(res.seconds[1:]):.2f} s)")
        print(msg)

    for m in args.methods:
        one(studies.LABELS[m], studies.make_method(m, env, args.iterations, budget=args.budget),
            f"{m}_{slug(task)}.npz")
    eps = TASK_EPS.get(task)
    if eps is not None and "april" in args.methods and not args.spec_eps_only:
        one(eps_label(eps), studies.make_method("april", env, args.iterations,
                                                budget=args.budget, eps=eps),
            f"april_eps{eps:g}_{slug(task)}.npz")
    return curves, wall


def cluster_counts(task: str, eps_values=(0.5, 0.75, 1.0, 1.5), policies: int = 41,
                   seed: int = 0) -> dict:
    """The number of ε-means clusters (the leader rule of docs/design.md §2, written out
    here in NumPy) that ``policies`` random policies θ ~ N(0, I), one trajectory
    each, make at each ε: the diagnostic behind :data:`TASK_EPS`."""
    import jax

    import envs
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout_jit

    env, params = envs.make(task)
    policy = MLPPolicy.for_env(env)
    thetas = policy.init(jax.random.key(seed), (policies,))
    tr = rollout_jit(env, policy, thetas, jax.random.key(seed + 1), params, 1, True, None)
    sm, valid = np.asarray(tr.sensorimotor)[:, 0], np.asarray(tr.valid)[:, 0]
    counts = {}
    for eps in eps_values:
        centres = np.zeros((0, sm.shape[-1]), np.float32)
        for i in range(sm.shape[0]):
            for x in sm[i][valid[i]]:
                if len(centres) == 0 or np.min(np.linalg.norm(centres - x, axis=1)) >= eps:
                    centres = np.vstack([centres, x])
        counts[eps] = len(centres)
    return counts


def _write_wall(path: str, wall: dict, runs: int, points: int) -> None:
    """Merge ``{(method, task): (seconds, steps run)}`` into ``path``: an entry that
    ran no step now (resumed from a finished checkpoint) keeps the old time."""
    rows = {}
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            for row in csv.DictReader(f):
                rows[(row["method"], row["setting"])] = row
    for (method, task), (sec, steps) in wall.items():
        old = rows.get((method, task))
        if steps == 0 and old is not None:
            continue
        rows[(method, task)] = {"method": method, "setting": task, "runs": runs,
                                "points": points, "seconds": f"{sec:.1f}", "steps_run": steps}
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["method", "setting", "runs", "points", "seconds",
                                        "steps_run"], lineterminator="\n")
    w.writeheader()
    for row in rows.values():
        w.writerow(row)
    report.write_text_atomic(path, buf.getvalue())


def read_health(path: str, curves: list[report.Curve]) -> None:
    """Attach the per-run counts of ``path`` (a results_health.csv) to the curves
    read back from results.csv, so that rewriting the results keeps them."""
    if not os.path.exists(path):
        return
    with open(path, encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    for c in curves:
        mine = sorted((r for r in rows if (r["method"], r["setting"]) == (c.method, c.setting)),
                      key=lambda r: int(r["run"]))
        if len(mine) == c.runs:
            keys = [k for k in mine[0] if k not in ("method", "setting", "run") and mine[0][k]]
            c.health = {k: np.asarray([int(r[k]) for r in mine], np.int64) for k in keys}


def _merge(old: list[report.Curve], new: list[report.Curve]) -> list[report.Curve]:
    """``old`` with every (method, setting) of ``new`` replaced or added."""
    keys = {(c.method, c.setting) for c in new}
    return [c for c in old if (c.method, c.setting) not in keys] + list(new)


def returns_curve(c: report.Curve) -> report.Curve:
    """The curve of the return (the ``return`` extra) under the same labels."""
    return report.Curve(c.method, c.setting, c.extras["return"])


def plot_task(path: str, task: str, curves: list[report.Curve], solved: float | None) -> bool:
    """The task's figure: the return of each method's best policy after each query."""
    title = task + ("" if solved is None else f" (solved at {solved:g})")
    return report.plot_curves(path, [(title, [returns_curve(c) for c in curves])],
                              "return of the best policy")


# --------------------------------------------------------------------------
# The page
# --------------------------------------------------------------------------

def solved_of(task: str) -> float | None:
    """The task's solved return (gymnasium's threshold; the brax task's in
    :data:`envs.brax_adapter.SOLVED`), or None."""
    if task.startswith("gymnax:"):
        from envs.gymnax_adapter import SOLVED
        return SOLVED.get(task[len("gymnax:"):])
    if task.startswith("brax:"):  # a fraction of the episode (the study's default length)
        from envs.brax_adapter import DEFAULT_EPISODE_LENGTH, SOLVED
        frac = SOLVED.get(task[len("brax:"):])
        return None if frac is None else frac * DEFAULT_EPISODE_LENGTH
    return None


def _cell(v: np.ndarray, solved: float | None) -> str:
    se = v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan")
    s = f"{v.mean():.1f} ± {se:.1f} (med {np.median(v):.1f}"
    if solved is not None:
        s += f"; solved {np.mean(v >= solved):.2f}"
    return s + ")"


def read_wall(path: str) -> dict:
    if not os.path.exists(path):
        return {}
    with open(path, encoding="utf-8") as f:
        return {(r["method"], r["setting"]): r for r in csv.DictReader(f)}


def results_table(curves: list[report.Curve], wall: dict,
                  queries=QUERIES) -> str:
    """Return after each of ``queries`` (mean ± se (median; fraction of runs solved)),
    the solved threshold and the wall time, one row per (task, method)."""
    lines = ["| task | solved at | method | runs | " + " | ".join(f"{t} queries" for t in queries)
             + " | wall time |", "|---|---|---|---|" + "---|" * len(queries) + "---|"]
    for c in curves:
        solved = solved_of(c.setting)
        ret = c.extras["return"]
        cells = [_cell(ret[:, t - 1], solved) if t <= c.points else "—" for t in queries]
        w = wall.get((c.method, c.setting))
        wt = f"{float(w['seconds']):.0f} s" if w else "—"
        lines.append(f"| {c.setting} | {'—' if solved is None else f'{solved:g}'} | "
                     f"{c.method} | {c.runs} | " + " | ".join(cells) + f" | {wt} |")
    return "\n".join(lines)


def targets_table(curves: list[report.Curve], queries=QUERIES) -> str:
    """Issue 19's targets, with the numbers that decide them."""
    by = {(c.method, c.setting): c for c in curves}
    tasks = list(dict.fromkeys(c.setting for c in curves))
    lines = []
    cp = by.get(("APRIL", "gymnax:CartPole-v1"))
    if cp is not None:
        med = np.median(cp.extras["return"], axis=0)
        hit = np.flatnonzero(med >= 475.0)
        first = int(hit[0]) + 1 if hit.size else None
        at20 = med[min(20, cp.points) - 1]
        ok = first is not None and first <= 20
        lines.append(f"- CartPole-v1, APRIL's median return reaches 475 within 20 queries: "
                     f"**{'met' if ok else 'not met'}** (median at 20 queries {at20:.1f}; "
                     + (f"first reaches 475 at query {first}" if first else
                        f"never within {cp.points}") + f"; {cp.runs} runs).")
    wins, rows, spec_wins = 0, [], 0
    for task in tasks:
        a, b = by.get(("APRIL", task)), by.get(("CMA-ES", task))
        if a is None or b is None:
            continue
        own = TASK_EPS.get(task)
        if own is not None and (eps_label(own), task) in by:
            ts = [t for t in queries if t <= min(a.points, b.points)]
            spec_wins += all(a.extras["return"][:, t - 1].mean() > b.extras["return"][:, t - 1].mean()
                             for t in ts)
            a = by[(eps_label(own), task)]
            task_label = f"{task} (ε = {own:g})"
        else:
            task_label = task
        ts = [t for t in queries if t <= min(a.points, b.points)]
        ma = [a.extras["return"][:, t - 1].mean() for t in ts]
        mb = [b.extras["return"][:, t - 1].mean() for t in ts]
        beat = all(x > y for x, y in zip(ma, mb))
        wins += beat
        if task_label == task:
            spec_wins += beat
        rows.append(f"| {task_label} | " + " | ".join(f"{x:.1f} / {y:.1f}" for x, y in zip(ma, mb))
                    + f" | {'yes' if beat else 'no'} |")
    if rows:
        n = len(rows)
        lines.append(f"- APRIL beats CMA-ES at equal queries (higher mean return at each of "
                     f"{', '.join(map(str, queries))} queries) on at least four of five tasks: "
                     + (f"**{'met' if wins >= 4 else 'not met'}** (APRIL higher on {wins} of "
                        f"{n})." if n >= 5 or wins >= 4 or n - wins > 1 else
                        f"**not decided** (APRIL higher on {wins} of the {n} tasks measured)."))
        if any(TASK_EPS.get(t) is not None and (eps_label(TASK_EPS[t]), t) in by for t in tasks):
            lines[-1] = lines[-1][:-2] + (f", with each task's ε of `TASK_EPS`; with the default "
                                          f"ε = 0.5 everywhere on {spec_wins} of {n}).")
        lines += ["", "| task | " + " | ".join(f"APRIL / CMA-ES at {t}" for t in queries)
                  + " | APRIL higher at each |", "|---|" + "---|" * (len(queries) + 1)] + rows
    return "\n".join(lines)


def health_lines(path: str, tasks=None) -> str:
    """One line per (method, task) of the health CSV: runs with dropped clusters
    (the 128-cluster buffer full) or non-finite trajectories."""
    if not os.path.exists(path):
        return ""
    with open(path, encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["method"], r["setting"]), []).append(r)
    cells = []
    missing = [t for t in (tasks or []) if not any(k[1] == t for k in groups)]
    for (method, task), rs in groups.items():
        drop = sum(int(r.get("dropped_clusters") or 0) > 0 for r in rs)
        bad = sum(int(r.get("nonfinite") or 0) > 0 for r in rs)
        cells.append(f"{method} {task}: {drop}/{len(rs)} runs dropped clusters, "
                     f"{bad}/{len(rs)} had non-finite trajectories")
    if missing:
        cells.append(f"{', '.join(missing)}: not in the file (a resumed command's rewrite "
                     "dropped them before read_health kept them; the study printed them, "
                     "see below)")
    return ("- Numerical health of APRIL (`results_health.csv`): " + "; ".join(cells) + ".") if cells else ""


def update_page(page: str, out: str) -> list[str]:
    """Regenerate the page's ``ecosystem-results`` / ``ecosystem-targets`` blocks
    (``<!-- begin: NAME | RESULTS_FOLDER -->``, the markers of
    :mod:`april_jax.studies.tables`) from the folder's results.csv and wall.csv, and copy
    the figures beside the page. Returns the names of the blocks rewritten."""
    with open(page, encoding="utf-8") as f:
        text = f.read()
    pieces, pos, changed = [], 0, []
    for b in tables.blocks(text):
        if b.name not in ("ecosystem-results", "ecosystem-targets"):
            continue
        folder = os.path.join(ROOT, shlex.split(b.args)[0]) if not os.path.isabs(
            shlex.split(b.args)[0]) else shlex.split(b.args)[0]
        path = os.path.join(folder, "results.csv")
        if not os.path.exists(path):
            print(f"{page}: {b.name} skipped (no {path})")
            continue
        curves = report.read_csv(path)
        if b.name == "ecosystem-results":
            body = results_table(curves, read_wall(os.path.join(folder, "wall.csv"))) + "\n"
        else:
            health = health_lines(os.path.join(folder, "results_health.csv"),
                                  list(dict.fromkeys(c.setting for c in curves)))
            body = targets_table(curves) + ("\n\n" + health if health else "") + "\n"
        if body != text[b.start:b.end]:
            changed.append(b.name)
        pieces += [text[pos:b.start], body]
        pos = b.end
        if b.name == "ecosystem-results":
            for task in dict.fromkeys(c.setting for c in curves):
                src = os.path.join(folder, f"ecosystem_{slug(task)}.png")
                if os.path.exists(src):
                    shutil.copyfile(src, os.path.join(os.path.dirname(os.path.abspath(page)),
                                                      f"ecosystem_{slug(task)}.png"))
    pieces.append(text[pos:])
    if changed:
        report.write_text_atomic(page, "".join(pieces))
    return changed


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/ecosystem")
    ap.add_argument("--methods", nargs="+", default=["april", "cmaes"],
                    choices=["april", "cmaes", "onebit", "april-utility"])
    ap.add_argument("--budget", type=int, default=200)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--spec-eps-only", action="store_true",
                    help="skip the extra APRIL run at a task's own ε (TASK_EPS)")
    ap.add_argument("--clusters", action="store_true",
                    help="only print how many ε-means clusters 41 random policies make "
                         "on each task at several ε (runs no study)")
    ap.add_argument("--docs", default=None, metavar="PAGE",
                    help="afterwards, regenerate this page's blocks from OUT")
    ap.add_argument("--update-docs", default=None, metavar="PAGE",
                    help="only regenerate this page's blocks from OUT (runs nothing)")
    args = ap.parse_args(argv)
    if args.update_docs:
        print(f"{args.update_docs}: regenerated {update_page(args.update_docs, args.out) or 'nothing'}")
        return 0
    for name in ("runs", "iterations", "budget"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be an integer >= 1, got {getattr(args, name)}")
    import envs

    for task in args.tasks:
        try:
            envs.check_name(task)
        except ValueError as err:
            ap.error(f"--tasks: {err}")
    if args.clusters:
        for task in args.tasks:
            counts = cluster_counts(task, seed=args.seed)
            print(f"{task}: 41 random policies make " + ", ".join(
                f"{n} clusters at eps {e:g}" for e, n in counts.items()))
        return 0
    use_compile_cache()
    path = os.path.join(args.out, "results.csv")
    curves = report.read_csv(path) if (args.resume and os.path.exists(path)) else []
    read_health(os.path.join(args.out, "results_health.csv"), curves)
    t_all = time.perf_counter()
    for task in args.tasks:
        new, wall = run_task(task, args)
        curves = _merge(curves, new)
        report.write_csv(path, curves)
        _write_wall(os.path.join(args.out, "wall.csv"),
                    {(m, task): w for m, w in wall.items()}, args.runs, args.iterations)
        fig = os.path.join(args.out, f"ecosystem_{slug(task)}.png")
        if plot_task(fig, task, new, solved_of(task)):
            print(f"wrote {fig}")
        print(results_table(new, read_wall(os.path.join(args.out, "wall.csv"))))
        report.print_health(new[1:])
    print(targets_table(curves))
    print(f"wrote {path}; ecosystem: total wall time {time.perf_counter() - t_all:.1f} s")
    if args.docs:
        print(f"{args.docs}: regenerated {update_page(args.docs, args.out) or 'nothing'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

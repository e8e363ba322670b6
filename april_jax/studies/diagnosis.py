"""Why more answers can hurt: the champion's shown value, wrong promotions, their survival.

    python benchmarks/studies/diagnosis.py [--runs 21] [--iterations 40] [--seed 0]
        [--settings "cancer 0.1" "mountain_car flip=0.2" "swarm dispersion" ...]
        [--out results/diagnosis]

APRIL's best policy is the last winner, judged on the one trajectory the
expert saw (docs/design.md §4). This study drives the paper's loop query by
query — the same keys, proposals, answers and updates as
:meth:`~april_jax.methods.loop.APRILMethod.step` — and records beside it, per
run and per query:

* ``shown``: the metric of the champion's *demonstration* (what every new
  demonstration is compared with) and ``expected``: the champion policy's
  expected metric (the mean over the run's fixed evaluation rollouts, the
  value the studies publish);
* for the new demonstration: its expected score, the answer given and the
  answer a perfect expert would give on the same two trajectories;
* ``promoted``: the new policy became the best; ``wrong``: it did while its
  expected score is below the old champion's. A wrong promotion's cause is
  ``flip`` when the answer differs from the perfect expert's on the shown
  pair, else ``dynamics`` (the answer was right about the trajectories, and
  the trajectories misrepresent the policies);
* ``missed``: a policy of higher expected score was rejected.

A wrong champion's survival is the number of queries it stays the best (a
champion still reigning at the last query is counted to the end, and marked
censored). Expected scores use the env's ``score`` (larger is better, the
Boltzmann expert's and the reference search's scalar), the metric's direction
otherwise; both are estimated on the same evaluation rollouts for the old and
the new policy (common random numbers), so the comparison carries no
evaluation noise of its own beyond the finite sample.

Writes ``OUT/diagnosis.csv`` (one row per setting, run and query) and prints
one table per setting (mean over runs at the given queries).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.core.keys import streams
from april_jax.core.rollout import rollout_jit
from april_jax.methods.experts import YES, EmulatedExpert

__all__ = ["SETTINGS", "COLUMNS", "parse_setting", "capacity_for", "diagnose", "classify", "survival",
           "summary_table", "read", "write", "tables", "run_arguments", "check_run_arguments",
           "main"]

SETTINGS = ("cancer 0", "cancer 0.05", "cancer 0.1", "cancer 0.2", "cancer flip=0.1",
            "mountain_car", "mountain_car flip=0.1", "mountain_car flip=0.2")
"""The default settings: ``ENV [σ] [TARGET] [TEACHER]`` (:func:`parse_setting`; a teacher as
``april run --expert`` reads it)."""


def parse_setting(text: str):
    """``ENV [σ] [TARGET] [TEACHER]`` → ``(env, params, expert or None)``.

    ``TARGET`` is the swarm's collective criterion (``aggregation``, the
    default, or ``dispersion``); the other envs have none.

    Raises:
      ValueError: an env other than cancer, mountain_car or swarm; a σ on an
        env without dynamics noise or outside [0, 1]; a target on an env
        other than the swarm; a teacher's bad text.
    """
    import envs
    from april_jax.methods import experts

    words = text.split()
    if not words or words[0] not in ("cancer", "mountain_car", "swarm"):
        raise ValueError(f"diagnosis: a setting starts with cancer, mountain_car or swarm, got {text!r}")
    from envs.swarm import TARGETS

    name, rest = words[0], words[1:]
    targets = [w for w in rest if w in TARGETS]
    rest = [w for w in rest if w not in TARGETS]
    options = {}
    if targets and name != "swarm":
        raise ValueError(f"diagnosis: a target ({targets[0]}) applies to the swarm only, got {text!r}")
    if len(targets) > 1:
        raise ValueError(f"diagnosis: one swarm target at most, got {text!r}")
    if name == "swarm":
        options["target"] = targets[0] if targets else "aggregation"
    env, params = envs.make(name, **options)
    expert = None
    for w in rest:
        try:
            noise = float(w)
        except ValueError:
            expert = experts.parse(w, experts.env_for(w, env), params)
            continue
        if not hasattr(params, "noise_std"):
            raise ValueError(f"diagnosis: {name} has no dynamics noise, got {text!r}")
        if not 0.0 <= noise <= 1.0:
            raise ValueError(f"diagnosis: the noise σ must be in [0, 1], got {noise} in {text!r}")
        params = dataclasses.replace(params, noise_std=noise)
    return env, params, expert


def capacity_for(env) -> int | None:
    """The cluster buffer K_max a study of ``env`` uses: the swarm study's
    :data:`~april_jax.studies.paper.SWARM_CAPACITY` for the swarm (its pooled
    vectors outgrow the default), ``None`` (the default, 128) otherwise."""
    from april_jax.studies import paper

    return paper.SWARM_CAPACITY if env.name == "swarm" else None


def _direction(env) -> tuple[bool, float]:
    """``(env offers score, sign of the metric when it does not)``."""
    from envs.base import offers

    if offers(env, "score"):
        return True, 1.0
    if not offers(env, "success_threshold"):
        raise ValueError(f"diagnose: env {env.name!r} needs score(outcome, params) or "
                         "success_threshold() to tell a better policy from a worse one")
    op, _ = env.success_threshold()
    return False, (-1.0 if op in ("<", "<=") else 1.0)


def _expected(env, method, params):
    """``(thetas (R, n), eval keys (R,)) -> (metric (R,), score (R,))`` over the eval rollouts."""
    scored, sign = _direction(env)

    def one(theta, key):
        traj = rollout_jit(env, method.policy, theta[None], key, params, method.eval_rollouts,
                           True, None)
        metric = jnp.mean(jnp.asarray(env.metric(traj.outcome), jnp.float32))
        score = (jnp.mean(jnp.asarray(env.score(traj.outcome, params), jnp.float32)) if scored
                 else sign * metric)
        return metric, score

    return jax.jit(jax.vmap(one))


def diagnose(env: Any, params: Any, *, expert: Any = None, runs: int = 21, queries: int = 40,
             seed: int = 0, budget: int = 200, capacity: int | None = None,
             options: dict | None = None) -> dict[str, np.ndarray]:
    """Drive APRIL query by query and record the champion's story.

    Args:
      env: the env.
      params: its params.
      expert: APRIL's jittable expert (default the env's emulated one).
      runs: independent runs R >= 1 (run r has the key it has in
        :func:`april_jax.driver.drive` with ``jax.random.key(seed)``).
      queries: queries T >= 1.
      seed: the study's seed.
      budget: the self-training budget.
      capacity: the cluster buffer K_max (default :func:`capacity_for` ``(env)``).
      options: APRIL's configuration beyond the paper's, by field name
        (:class:`~april_jax.methods.loop.APRILConfig`; issue 28's remedies).

    Returns:
      ``{name: (R, T) array}``: ``shown``, ``expected`` (the champion's metrics
      after each query), ``success`` (its evaluation rollouts' success rate),
      ``answers`` (the expert's answers so far: the queries, unless
      ``promotion="evidence"`` asked a pair again), ``new_score``,
      ``old_score`` (expected scores of the new policy and of the champion
      before the query), ``answer_yes`` (the query's first answer),
      ``truth_yes``, ``promoted`` (bool), and ``wrong``, ``missed`` (bool) and
      ``cause`` (0 none, 1 dynamics, 2 flip) from :func:`classify`.

    Raises:
      ValueError: ``runs`` or ``queries`` not an integer >= 1; an env with
        neither ``score`` nor ``success_threshold``.
    """
    from april_jax._checks import check_int
    from april_jax.studies import paper

    check_int("runs", runs, 1, "diagnose")
    check_int("queries", queries, 1, "diagnose")
    _direction(env)  # before anything compiles
    method = paper.make_method("april", env, queries, budget=budget, expert=expert,
                               capacity=capacity_for(env) if capacity is None else capacity,
                               options=options)
    truthful = EmulatedExpert(env)
    state = method.init(jax.random.key(seed), params, runs)
    expected = _expected(env, method, params)
    propose = jax.jit(method.propose)
    update = jax.jit(method.update)

    @jax.jit
    def answers(state, proposal):
        k = jax.vmap(streams)(state.key).expert
        truth = jax.vmap(truthful)(k, proposal.outcome, method.shown_best(state, proposal))
        return method.ask(state, proposal), truth

    metric_of = jax.jit(jax.vmap(env.metric))
    best_theta = jax.jit(jax.vmap(lambda a: a.best_theta))
    _, old_score = expected(best_theta(state.archive), state.eval_key)
    rec = {k: [] for k in ("shown", "expected", "success", "answers", "new_score", "old_score",
                           "answer_yes", "truth_yes", "promoted")}
    for _ in range(queries):
        proposal = propose(state, params)
        code, truth = answers(state, proposal)
        _, new_score = expected(proposal.theta, state.eval_key)
        before = state.archive.ranking.best
        state, perf = update(state, proposal, code, params)
        champion_metric, champion_score = expected(best_theta(state.archive), state.eval_key)
        rec["shown"].append(metric_of(state.best_outcome))
        rec["expected"].append(perf.value[:, 0])
        rec["success"].append(perf.success[:, 0])
        rec["answers"].append(state.answers)
        rec["new_score"].append(new_score)
        rec["old_score"].append(old_score)
        rec["answer_yes"].append((code if code.ndim == 1 else code[:, 0]) == YES)
        rec["truth_yes"].append(truth)
        rec["promoted"].append(state.archive.ranking.best != before)
        old_score = champion_score
    out = {k: np.stack([np.asarray(x) for x in v], axis=1) for k, v in rec.items()}
    out.update(classify(out["promoted"], out["new_score"], out["old_score"], out["answer_yes"],
                        out["truth_yes"]))
    return out


def classify(promoted, new_score, old_score, answer_yes, truth_yes) -> dict[str, np.ndarray]:
    """Wrong promotions and missed ones, and the cause of each wrong promotion.

    Args:
      promoted: (R, T) bool, the new policy became the best.
      new_score, old_score: (R, T) the new policy's and the old champion's expected scores.
      answer_yes, truth_yes: (R, T) bool, the answer given and the perfect expert's.

    Returns:
      ``wrong`` (promoted, new < old), ``missed`` (not promoted, new > old), and
      ``cause``: 2 where a wrong promotion followed a flipped answer (given ≠
      perfect), 1 where it followed a right one (the dynamics misled), else 0.
    """
    promoted = np.asarray(promoted, bool)
    new_score, old_score = np.asarray(new_score, float), np.asarray(old_score, float)
    wrong = promoted & (new_score < old_score)
    missed = ~promoted & (new_score > old_score)
    flipped = np.asarray(answer_yes, bool) != np.asarray(truth_yes, bool)
    cause = np.where(wrong, np.where(flipped, 2, 1), 0).astype(np.int8)
    return {"wrong": wrong, "missed": missed, "cause": cause}


def survival(promoted, wrong) -> tuple[np.ndarray, np.ndarray]:
    """How long each wrong champion stays the best.

    Args:
      promoted: (R, T) bool, a new champion at query t.
      wrong: (R, T) bool, that promotion was wrong.

    Returns:
      ``(queries, censored)``, one entry per wrong promotion (run-major): the
      queries it reigned (the query of its promotion counts as one) and
      whether it still reigned after the last query.
    """
    promoted, wrong = np.asarray(promoted, bool), np.asarray(wrong, bool)
    lengths, censored = [], []
    for r in range(promoted.shape[0]):
        changes = np.flatnonzero(promoted[r])
        for i, t in enumerate(changes):
            if not wrong[r, t]:
                continue
            end = changes[i + 1] if i + 1 < len(changes) else promoted.shape[1]
            lengths.append(int(end - t))
            censored.append(i + 1 == len(changes))
    return np.asarray(lengths, int), np.asarray(censored, bool)


def summary_table(d: dict[str, np.ndarray], at: Sequence[int]) -> str:
    """A markdown table of one setting: per query count, mean over runs."""
    runs = d["shown"].shape[0]
    lines = ["| queries | champion shown | champion expected | gap (expected − shown) "
             "| runs with gap > 0 | promotions | wrong: dynamics | wrong: flip | missed |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for q in at:
        t = q - 1
        gap = d["expected"][:, t] - d["shown"][:, t]
        # A deterministic env's evaluation repeats the demonstration: its mean differs from it
        # by float32 rounding only (a few ulps), which is no gap.
        scale = np.maximum(np.abs(d["expected"][:, t]), 1.0)
        gap = np.where(np.abs(gap) <= 64 * np.finfo(np.float32).eps * scale, 0.0, gap)
        upto = slice(0, q)
        per_run = lambda x: np.sum(x[:, upto], axis=1).mean()  # noqa: E731
        lines.append(
            f"| {q} | {d['shown'][:, t].mean():.4g} | {d['expected'][:, t].mean():.4g} "
            f"| {gap.mean():.3g} ± {gap.std(ddof=1) / np.sqrt(runs) if runs > 1 else 0:.2g} "
            f"| {int(np.sum(gap > 0))}/{runs} | {per_run(d['promoted']):.2f} "
            f"| {per_run(d['cause'] == 1):.2f} | {per_run(d['cause'] == 2):.2f} "
            f"| {per_run(d['missed']):.2f} |")
    length, censored = survival(d["promoted"], d["wrong"])
    if length.size:
        lines.append(f"\nwrong champions: {length.size} in {runs} runs; they reigned "
                     f"{length.mean():.1f} queries on average (median {np.median(length):g}); "
                     f"{int(censored.sum())} still reigned at query {d['shown'].shape[1]}")
    else:
        lines.append("\nwrong champions: none")
    return "\n".join(lines)


COLUMNS = ("shown", "expected", "success", "answers", "new_score", "old_score", "answer_yes",
           "truth_yes", "promoted", "wrong", "missed", "cause")
"""The columns of ``diagnosis.csv`` after ``setting,run,iteration`` (see :func:`diagnose`)."""

_FLOATS = ("shown", "expected", "success", "new_score", "old_score")
_INTS = ("answers",)  # int32 beyond int8's range


def read(folder: str) -> dict[str, dict[str, np.ndarray]]:
    """``FOLDER/diagnosis.csv`` back as ``{setting: {column: (R, T) array}}`` (no pickle).

    A ``diagnosis.csv.gz`` is read when there is no ``diagnosis.csv`` (the
    compressed copy the repository keeps of a file over 2 MB; a fresh run wins).
    """
    import csv

    from april_jax.studies.report import open_text, results_file

    with open_text(results_file(folder, "diagnosis.csv")) as f:
        rows = list(csv.DictReader(f))
    out: dict[str, dict[str, np.ndarray]] = {}
    for setting in dict.fromkeys(r["setting"] for r in rows):
        mine = [r for r in rows if r["setting"] == setting]
        runs = 1 + max(int(r["run"]) for r in mine)
        queries = max(int(r["iteration"]) for r in mine)
        have = [c for c in COLUMNS if c in mine[0]]  # older files: no success, no answers
        d = {c: np.zeros((runs, queries), float if c in _FLOATS else
                         np.int32 if c in _INTS else np.int8) for c in have}
        for r in mine:
            for c in have:
                d[c][int(r["run"]), int(r["iteration"]) - 1] = float(r[c]) if c in _FLOATS else int(r[c])
        if "answers" not in d:  # one answer per query before the evidence rule
            d["answers"] = np.broadcast_to(np.arange(1, queries + 1, dtype=np.int32),
                                           (runs, queries)).copy()
        for c in ("answer_yes", "truth_yes", "promoted", "wrong", "missed"):
            d[c] = d[c].astype(bool)
        out[setting] = d
    return out


def tables(folder: str, settings: Sequence[str] | None = None,
           at: Sequence[int] | None = None) -> str:
    """The summary tables of ``folder``'s settings (all, or ``settings``), each under its name."""
    results = read(folder)
    names = list(settings) if settings else list(results)
    missing = [n for n in names if n not in results]
    if missing:
        raise ValueError(f"diagnosis: settings {missing} not in {folder} (it has {list(results)})")
    parts = []
    for n in names:
        d = results[n]
        marks = [q for q in (at or (5, 10, 20, 40)) if q <= d["shown"].shape[1]]
        parts.append(f"**{n}** ({d['shown'].shape[0]} runs)\n\n{summary_table(d, marks)}")
    return "\n\n".join(parts)


def write(path: str, results: dict[str, dict[str, np.ndarray]]) -> None:
    """Write ``{setting: record}`` as ``diagnosis.csv`` to ``path`` (atomically; :func:`read`)."""
    import csv
    import io

    from april_jax.studies.report import write_text_atomic

    cols = COLUMNS
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")  # quotes a setting with a comma (a teacher's text)
    out.writerow(["setting", "run", "iteration", *cols])
    for setting, d in results.items():
        runs, queries = d["shown"].shape
        for r in range(runs):
            for t in range(queries):
                cells = [f"{float(d[c][r, t]):.6g}" if d[c].dtype.kind == "f" else str(int(d[c][r, t]))
                         for c in cols]
                out.writerow([setting, r, t + 1, *cells])
    write_text_atomic(path, buf.getvalue())


def run_arguments(ap: argparse.ArgumentParser) -> None:
    """Add ``--runs --iterations --seed --budget`` (this study's and the remedies')."""
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=int, default=200)


def check_run_arguments(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Exit with a usage error naming the first of ``--runs --iterations --budget`` below 1."""
    for name in ("runs", "iterations", "budget"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be an integer >= 1, got {getattr(args, name)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    run_arguments(ap)
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS))
    ap.add_argument("--at", type=int, nargs="+", default=[5, 10, 20, 40])
    ap.add_argument("--out", default="results/diagnosis")
    args = ap.parse_args(argv)
    check_run_arguments(ap, args)
    at = [q for q in args.at if 1 <= q <= args.iterations] or [args.iterations]
    parsed = []
    for s in args.settings:
        try:
            parsed.append((s, *parse_setting(s)))
        except ValueError as err:
            ap.error(f"--settings: {err}")
    from april_jax.driver import use_compile_cache

    use_compile_cache()
    os.makedirs(args.out, exist_ok=True)
    results = {}
    t_all = time.perf_counter()
    for text, env, params, expert in parsed:
        t0 = time.perf_counter()
        results[text] = diagnose(env, params, expert=expert, runs=args.runs,
                                 queries=args.iterations, seed=args.seed, budget=args.budget)
        print(f"\n## {text} ({args.runs} runs, {time.perf_counter() - t0:.0f} s)\n")
        print(summary_table(results[text], at), flush=True)
        write(os.path.join(args.out, "diagnosis.csv"), results)
    from april_jax.studies import stamp

    stamp.write(args.out, "diagnosis", {"runs": args.runs, "iterations": args.iterations,
                                        "seed": args.seed, "budget": args.budget,
                                        "settings": list(results)}, time.perf_counter() - t_all)
    print(f"\nwrote {os.path.join(args.out, 'diagnosis.csv')}")
    return 0

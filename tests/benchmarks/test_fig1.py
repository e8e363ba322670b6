"""The Fig. 1 study script end to end on a tiny configuration: its CSV, its
resume, and that the two AEUS solvers (the active-set path and FISTA from
the archive's solution) drive the same study."""

from __future__ import annotations

import csv
import importlib.util
import json
import os

import numpy as np
import pytest
from close import assert_close_f32


def _script():
    """The study behind benchmarks/paper/fig1_artificial.py (a thin wrapper over
    :mod:`april_jax.studies.artificial`, whose ``main`` it runs)."""
    from april_jax.studies import artificial

    spec = importlib.util.spec_from_file_location(
        "fig1_artificial", os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks", "paper",
                                        "fig1_artificial.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main is artificial.main
    return artificial


def _text(path):
    with open(path) as f:
        return f.read()


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_fig1_csv_resume_and_solvers(tmp_path, capsys):
    fig1 = _script()
    out = str(tmp_path / "a")
    argv = ["--dims", "4", "--runs", "3", "--iterations", "6", "--out", out]
    fig1.main(argv)
    rows = _rows(os.path.join(out, "results.csv"))
    assert list(rows[0]) == ["method", "dim", "run", "iteration", "value", "rescaled"]
    rescaled = np.array([float(r["rescaled"]) for r in rows])
    assert np.all((rescaled >= 0) & (rescaled <= 1))  # (v − pool min) / (pool max − pool min)
    with open(os.path.join(out, "timing.json")) as f:
        parts = json.load(f)["parts"]
    assert sorted((m, d) for m, d, _ in parts) == sorted((m, 4) for m in fig1.METHODS)
    assert len(rows) == 4 * 3 * 6
    assert {r["method"] for r in rows} == set(fig1.METHODS)
    assert sorted({int(r["iteration"]) for r in rows}) == list(range(1, 7))
    values = np.array([float(r["value"]) for r in rows])
    assert np.all(np.isfinite(values)) and np.all(np.abs(values) <= 1.0)  # |⟨u, w*⟩| ≤ ‖u‖₁‖w*‖∞ ≤ 1
    # u_best only improves: the value never drops along a run.
    for method in fig1.METHODS:
        for run in range(3):
            v = [float(r["value"]) for r in rows if r["method"] == method and int(r["run"]) == run]
            assert np.all(np.diff(v) >= 0), (method, run, v)
    capsys.readouterr()

    # Resume: every part is read back, nothing recomputed, the same CSV.
    before = _text(os.path.join(out, "results.csv"))
    fig1.main(argv + ["--resume"])
    assert "4 of 4 (method, dimension) parts already" in capsys.readouterr().err
    assert _text(os.path.join(out, "results.csv")) == before
    with pytest.raises(SystemExit, match="other settings"):
        fig1.main(["--dims", "4", "--runs", "3", "--iterations", "5", "--out", out, "--resume"])

    # Issue 21's two join the finished study: the CSV keeps the four, unchanged, and adds them.
    fig1.main(argv + ["--methods", "EUBO", "Thompson", "--resume"])
    err_out = capsys.readouterr()
    assert "also keeping AEUS eEUS Random Max-Coord" in err_out.err
    assert "AEUS − eEUS" in err_out.out  # the claims table still prints with the new methods present
    table = err_out.out  # the summary table: tables.FIG1_METHODS' order, the new two last
    assert table.index("| 4 | Max-Coord |") < table.index("| 4 | EUBO |") < table.index("| 4 | Thompson |")
    merged = _rows(os.path.join(out, "results.csv"))
    assert {r["method"] for r in merged} == set(fig1.ALL_METHODS) and len(merged) == 6 * 3 * 6
    assert [r for r in merged if r["method"] in fig1.METHODS] == rows
    for method in fig1.BAYES_METHODS:
        for run in range(3):
            v = [float(r["value"]) for r in merged if r["method"] == method and int(r["run"]) == run]
            assert len(v) == 6 and np.all(np.diff(v) >= 0), (method, run, v)
    with open(os.path.join(out, "timing.json")) as f:
        assert len(json.load(f)["parts"]) == 6

    # FISTA from the archive's solution picks the same points as the path.
    out_b = str(tmp_path / "b")
    fig1.main(["--dims", "4", "--runs", "3", "--iterations", "6", "--out", out_b, "--methods", "AEUS",
               "--warm", "archive"])
    a = [float(r["value"]) for r in rows if r["method"] == "AEUS"]
    b = [float(r["value"]) for r in _rows(os.path.join(out_b, "results.csv"))]
    # The two warm starts are two programs: ⟨u_best, w*⟩ to float32 reordering; a
    # different pick would move a value by far more.
    assert_close_f32(np.asarray(b), np.asarray(a))


@pytest.mark.parametrize("bad", [["--runs", "0"], ["--iterations", "1000"], ["--dims", "1"],
                                 ["--devices", "0"]])
def test_fig1_bad_arguments(bad, capsys):
    with pytest.raises(SystemExit):
        _script().main(bad)
    assert bad[0] in capsys.readouterr().err


# --------------------------------------------------------------------------- #
# Issue 21's EUBO and Thompson in the study's loop
# --------------------------------------------------------------------------- #

def _state(fig1, key, pool, iterations):
    """A fresh run on any pool (init_state's, for a pool of any size)."""
    import jax
    import jax.numpy as jnp

    from april_jax.ranking import archive as A
    k0, k_run = jax.random.split(key)
    m, dim = pool.shape
    first = jax.random.randint(k0, (), 0, m).astype(jnp.int32)
    ranking = A.add(A.init_ranking(iterations + 1, dim), pool[first], jnp.bool_(False))
    return fig1.RunState(ranking, jnp.zeros(m, bool).at[first].set(True), first,
                         jnp.zeros((1, dim), jnp.float32), k_run)


def _picks(step, state, w_star, pool, iterations):
    """Each iteration's pick (the newly queried index), checking that it was not queried before."""
    picks = []
    for _ in range(iterations):
        new, _ = step(state, w_star, pool)
        added = np.asarray(new.queried) & ~np.asarray(state.queried)
        assert np.all(np.asarray(new.queried) >= np.asarray(state.queried))
        assert np.all(added.sum(axis=-1) == 1)  # one new point, never an already-queried one
        picks.append(np.argmax(added, axis=-1))
        state = new
    return np.array(picks)  # (iterations,) or (iterations, runs)


@pytest.mark.parametrize("method", ["EUBO", "Thompson"])
def test_bayes_methods_new_points_deterministic_vmap_equals_loop(method):
    import jax

    from april_jax.studies import fig1
    dim, runs, its = 6, 3, 8
    keys = jax.random.split(jax.random.key(5), runs)
    w_star, pools = jax.vmap(lambda k: fig1.make_problem(k, dim, "l1"))(keys)
    pools = pools[:, :60]  # a small pool: the picks must run out of obvious choices
    states = jax.vmap(lambda k, p: _state(fig1, jax.random.fold_in(k, 1), p, its))(keys, pools)
    one = fig1.make_step(method, None)
    batched = jax.jit(jax.vmap(one))
    picks = _picks(batched, states, w_star, pools, its)
    assert np.array_equal(picks, _picks(batched, states, w_star, pools, its))  # deterministic
    single = jax.jit(one)
    for r in range(runs):
        alone = _picks(single, jax.tree.map(lambda x: x[r], states), w_star[r], pools[r], its)
        assert np.array_equal(alone, picks[:, r]), (method, r, alone, picks[:, r])


def test_eubo_pick_is_the_numpy_closed_form_argmax():
    import math

    import jax

    from april_jax.ranking import bayes
    from april_jax.studies import fig1
    dim, its = 5, 7
    w_star, pool = fig1.make_problem(jax.random.key(11), dim, "l1")
    pool = pool[:40]
    state = _state(fig1, jax.random.key(12), pool, its)
    step = jax.jit(fig1.make_step("EUBO", None))
    erf = np.vectorize(math.erf)
    p64 = np.asarray(pool, np.float64)
    fit = jax.jit(bayes.laplace)
    for _ in range(its):
        post = fit(state.ranking)
        mu = np.asarray(post.mean, np.float64)
        cov = np.asarray(post.covariance(dim), np.float64)
        x = p64 - p64[int(state.best)]
        m = x @ mu
        sd = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", x, cov, x), 0.0))
        z = m / np.where(sd > 0, sd, 1.0)
        ei = np.where(sd > 0, m * 0.5 * (1 + erf(z / math.sqrt(2))) + sd * np.exp(-0.5 * z * z)
                      / math.sqrt(2 * math.pi), np.maximum(m, 0.0))
        want = int(np.argmax(np.where(np.asarray(state.queried), -np.inf, ei)))
        new, _ = step(state, w_star, pool)
        got = int(np.argmax(np.asarray(new.queried) & ~np.asarray(state.queried)))
        assert got == want, (got, want, ei[got], ei[want])
        state = new


def test_bayes_methods_beat_random():
    import jax

    from april_jax.studies import fig1
    dim, runs, its = 10, 24, 10
    keys = jax.random.split(jax.random.fold_in(jax.random.key(2), dim), runs)
    final = {}
    for method in ("Random", "EUBO", "Thompson"):
        v, (lo, hi) = fig1.run_method(method, dim, keys, iterations=its, pool="l1", warm="path")
        final[method] = ((v[:, -1] - lo) / (hi - lo)).mean()
    # A 16-run pilot: Random 0.77, EUBO 0.91, Thompson 0.89 after 10 comparisons (s.e. ~0.02).
    assert final["EUBO"] > final["Random"] + 0.05, final
    assert final["Thompson"] > final["Random"] + 0.05, final

"""benchmarks/paper/fig1_botorch.py: its argument checks (no torch needed) and, with
BoTorch installed, one tiny run of the Fig. 1 protocol beside our EUBO."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import warnings

import numpy as np
import pytest


def _script(name):
    spec = importlib.util.spec_from_file_location(
        name, os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks", "paper", f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _fake_fig1(path, dim=4, runs=3, iterations=5):
    """A results.csv with EUBO rows only (the checks read nothing else)."""
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "results.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "dim", "run", "iteration", "value", "rescaled"])
        for r in range(runs):
            for i in range(1, iterations + 1):
                w.writerow(["EUBO", dim, r, i, 0.1, 0.5])
                w.writerow(["AEUS", 7, r, i, 0.1, 0.5])  # another method's d: not EUBO's
    return str(path)


@pytest.mark.parametrize("bad, flag", [
    (["--dims", "7"], "--dims"),           # only AEUS has d = 7
    (["--runs", "4"], "--runs"),           # 3 runs in the file
    (["--runs", "0"], "--runs"),
    (["--iterations", "6"], "--iterations"),  # 5 comparisons in the file
    (["--iterations", "0"], "--iterations"),
    (["--kernels", "matern"], "--kernels"),
])
def test_bad_arguments_name_the_flag(bad, flag, tmp_path, capsys):
    fig1 = _fake_fig1(tmp_path / "fig1")
    with pytest.raises(SystemExit) as e:
        _script("fig1_botorch").main(["--fig1", fig1, "--dims", "4", "--runs", "3", "--iterations", "5",
                                      "--out", str(tmp_path / "out")] + bad)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert flag in err
    assert not os.path.exists(tmp_path / "out")  # refused before any work


def test_checkpoint_round_trip_and_other_settings(tmp_path):
    bench = _script("fig1_botorch")
    part = {"value": np.arange(6.0).reshape(2, 3), "pick": np.array([[1, 2, 3], [4, 5, 6]]),
            "kinds": np.array('{"NumericalWarning: jitter": 2}'), "done": np.int64(1)}
    settings = {"dim": 4, "kernel": "rbf", "runs": 2}
    bench.save_part(str(tmp_path), 4, "rbf", part, settings)
    back = bench.load_part(str(tmp_path), 4, "rbf", settings)
    assert set(back) == set(part) and all(np.array_equal(back[k], part[k]) for k in part)
    assert bench.load_part(str(tmp_path), 4, "linear", settings) is None
    with pytest.raises(SystemExit, match="other settings"):
        bench.load_part(str(tmp_path), 4, "rbf", {**settings, "runs": 3})


def test_tiny_run_beside_ours(tmp_path, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit.script's FutureWarning at gpytorch's import
        pytest.importorskip("botorch")
    fig1_dir = str(tmp_path / "fig1")
    _script("fig1_artificial").main(["--dims", "10", "--runs", "2", "--iterations", "3",
                                     "--methods", "EUBO", "--out", fig1_dir])
    out = str(tmp_path / "out")
    bench = _script("fig1_botorch")
    bench.main(["--fig1", fig1_dir, "--dims", "10", "--runs", "1", "--iterations", "3", "--out", out])
    printed = capsys.readouterr().out
    assert "Issue 21's target" in printed
    with open(os.path.join(out, "results.csv")) as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == list(bench.COLUMNS)
    assert {(r["method"], r["kernel"]) for r in rows} == {("april_jax", "linear"), ("botorch", "linear"),
                                                          ("botorch", "rbf")}
    assert len(rows) == 3 * 3
    with open(os.path.join(out, "timing.json")) as f:
        timing = json.load(f)
    assert timing["max_abs_diff_ours_vs_fig1"]["10"]["rounded"] == 0.0  # recomputed = the file

    # The picks: unqueried pool points (distinct, not u_0), and the values ⟨u_best, w*⟩ of the same run.
    w, pool, first, _ = bench.problems(10, {"seed": 0, "pool": "l1", "runs": 2, "iterations": 3}, 1)[0]
    for kernel in bench.KERNELS:
        with np.load(os.path.join(out, "partial", f"botorch_{kernel}_d10.npz"), allow_pickle=False) as z:
            picks, values = z["pick"][0], z["value"][0]
        assert len(set(picks.tolist())) == 3 and first not in picks and np.all((0 <= picks) & (picks < 1000))
        utility = pool.astype(np.float64) @ w.astype(np.float64)
        best = np.maximum.accumulate(np.concatenate([[utility[first]], utility[picks]]))[1:]
        np.testing.assert_allclose(values, best)

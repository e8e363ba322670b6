"""The Fig. 1 study script end to end on a tiny configuration: its CSV, its
resume, and that the two AEUS solvers (the active-set path and FISTA from
the archive's solution) drive the same study."""

from __future__ import annotations

import csv
import json
import importlib.util
import os

import numpy as np
import pytest


def _script():
    spec = importlib.util.spec_from_file_location(
        "fig1_artificial", os.path.join(os.path.dirname(__file__), "..", "benchmarks", "fig1_artificial.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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

    # FISTA from the archive's solution picks the same points as the path.
    out_b = str(tmp_path / "b")
    fig1.main(["--dims", "4", "--runs", "3", "--iterations", "6", "--out", out_b, "--methods", "AEUS",
               "--warm", "archive"])
    a = [r["value"] for r in rows if r["method"] == "AEUS"]
    b = [r["value"] for r in _rows(os.path.join(out_b, "results.csv"))]
    assert a == b


@pytest.mark.parametrize("bad", [["--runs", "0"], ["--iterations", "1000"], ["--dims", "1"],
                                 ["--devices", "0"]])
def test_fig1_bad_arguments(bad, capsys):
    with pytest.raises(SystemExit):
        _script().main(bad)
    assert bad[0] in capsys.readouterr().err

"""Tidy CSVs, summary tables and the claims' "catches up" reading."""

import importlib.util
import os

import numpy as np
import pytest

from april_jax.studies import report


def _curves():
    rng = np.random.default_rng(0)
    a = report.Curve("APRIL", "0.1", rng.uniform(0, 5, (4, 6)),
                     {"survival": rng.uniform(0, 1, (4, 6))})
    b = report.Curve("CMA-ES", "0.1", rng.uniform(0, 5, (4, 6)),
                     {"survival": rng.uniform(0, 1, (4, 6))})
    return a, b


def test_csv_round_trip_is_tidy_and_atomic(tmp_path):
    a, b = _curves()
    path = tmp_path / "out" / "results.csv"
    report.write_csv(str(path), [a, b])
    lines = path.read_text().splitlines()
    assert lines[0] == "method,setting,run,iteration,value,survival"
    assert len(lines) == 1 + 2 * 4 * 6
    assert lines[1].startswith("APRIL,0.1,0,1,")
    assert os.listdir(path.parent) == ["results.csv"]  # no temporary file left
    back = report.read_csv(str(path))
    assert [c.method for c in back] == ["APRIL", "CMA-ES"]
    np.testing.assert_allclose(back[0].value, a.value, rtol=1e-5)
    np.testing.assert_allclose(back[1].extras["survival"], b.extras["survival"], rtol=1e-5)


def test_summary_table_numbers():
    value = np.array([[3.0, 1.0], [5.0, 0.05], [4.0, 0.0]])
    c = report.Curve("APRIL", "0", value, {"survival": np.array([[0, 1], [0, 0], [1, 1.0]])})
    table = report.summary_table([c], ("<", 0.1), wanted=(1, 2), extra="survival")
    row = table.splitlines()[2]
    # t = 1: mean 4, se = std([3,5,4]) / sqrt(3) = 1 / sqrt(3)
    assert row.startswith("| APRIL | 0 | 4 ± 0.577 (med 4; succ 0.00; survival 0.33) |")
    # t = 2: mean 0.35, two of three below 0.1
    assert "0.35 ± " in row and "succ 0.67; survival 0.67" in row
    assert report.checkpoints(12) == [5, 10]


def test_catches_up_reading():
    spec = importlib.util.spec_from_file_location(
        "claims", os.path.join(os.path.dirname(__file__), "..", "..", "tools", "claims.py"))
    claims = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(claims)
    fast = report.Curve("IRL", "s", np.tile([1.0, 1.0, 1.0, 1.0], (3, 1)))
    slow = report.Curve("APRIL", "s", np.array([[5.0, 3.0, 1.0, 1.0]] * 3))
    never = report.Curve("CMA-ES", "s", np.array([[5.0, 4.0, 0.5, 3.0]] * 3))
    assert claims.catches_up(slow, fast) == 3
    assert claims.catches_up(never, fast) is None  # dips below, then falls behind again
    with pytest.raises(AttributeError):
        claims.catches_up(slow, None)


def test_health_counts_go_to_their_own_csv_and_table(tmp_path):
    sick = report.Curve("APRIL", "0", np.zeros((3, 2)),
                        health={"nonfinite": [0, 2, 0], "unconverged": [5, 0, 1]})
    clean = report.Curve("CMA-ES", "0", np.zeros((3, 2)))
    path = tmp_path / "results.csv"
    report.write_csv(str(path), [sick, clean])
    import csv
    with open(tmp_path / "results_health.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["run"] for r in rows] == ["0", "1", "2"]  # the curve without counts has none
    assert [r["nonfinite"] for r in rows] == ["0", "2", "0"]
    table = report.health_table([sick, clean])
    assert "| APRIL | 0 | 1/3, 2 (2) | 2/3, 6 (5) |" in table
    assert "CMA-ES" not in table
    assert report.health_table([clean]) == ""

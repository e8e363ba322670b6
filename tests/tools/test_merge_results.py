"""tools/merge_results.py: several study folders become one results.csv."""

import csv
import importlib.util
import os

import numpy as np
import pytest

from april_jax.studies import report

_spec = importlib.util.spec_from_file_location(
    "_tool_merge_results", os.path.join(os.path.dirname(__file__), "..", "..", "tools", "merge_results.py"))
merge_results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(merge_results)


def _study(folder, curves):
    report.write_csv(os.path.join(folder, "results.csv"), curves)


def test_merge_keeps_every_row_of_every_folder(tmp_path):
    rng = np.random.default_rng(0)
    a = report.Curve("APRIL", "0", rng.random((3, 4)), {"survival": rng.random((3, 4))})
    b = report.Curve("IRL", "0", rng.random((2, 2)), {"survival": rng.random((2, 2))})
    c = report.Curve("APRIL", "0.1", rng.random((3, 4)), {"survival": rng.random((3, 4))})
    for name, curves in (("one", [a]), ("two", [b]), ("three", [c])):
        os.makedirs(tmp_path / name)
        _study(str(tmp_path / name), curves)
    out = tmp_path / "all"
    merge_results.main([str(tmp_path / n) for n in ("one", "two", "three")] + ["--out", str(out)])
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 4 + 2 * 2 + 3 * 4          # every (run, iteration) of every curve
    got = {(r["method"], r["setting"], int(r["run"]), int(r["iteration"])): float(r["value"])
           for r in rows}
    for curve in (a, b, c):
        for run in range(curve.runs):
            for it in range(curve.points):
                assert got[(curve.method, curve.setting, run, it + 1)] == pytest.approx(
                    curve.value[run, it], rel=1e-5)


def test_the_same_pair_twice_is_refused(tmp_path):
    a = report.Curve("APRIL", "0", np.ones((2, 3)))
    for name in ("one", "two"):
        os.makedirs(tmp_path / name)
        _study(str(tmp_path / name), [a])
    with pytest.raises(SystemExit, match="'APRIL' at setting '0' is in both"):
        merge_results.main([str(tmp_path / "one"), str(tmp_path / "two"), "--out",
                            str(tmp_path / "all")])
    with pytest.raises(SystemExit, match="no results at"):
        merge_results.main([str(tmp_path / "missing"), "--out", str(tmp_path / "all")])


def test_a_shorter_curve_reads_a_dash_past_its_end():
    long = report.Curve("APRIL", "0", np.array([[3.0, 2.0, 1.0, 0.0], [1.0, 1.0, 1.0, 1.0]]))
    short = report.Curve("IRL", "0", np.array([[0.5, 0.0], [0.5, 1.0]]))
    table = report.summary_table([long, short], ("<", 0.1), wanted=[2, 4])
    rows = {line.split("|")[1].strip(): [cell.strip() for cell in line.split("|")[3:-1]]
            for line in table.splitlines()[2:]}
    assert rows["IRL"][1] == "—" and rows["APRIL"][1].startswith("0.5 ± 0.5")
    assert rows["IRL"][0].startswith("0.5 ± 0.5") and rows["APRIL"][0].startswith("1.5 ± 0.5")


def test_one_panel_draws_every_curve_labelled_by_method_and_setting(tmp_path, monkeypatch):
    rng = np.random.default_rng(1)
    a = report.Curve("APRIL", "mountain_car aeus", rng.random((3, 4)))
    b = report.Curve("APRIL", "mountain_car eubo", rng.random((3, 4)))
    for name, curve in (("a", a), ("b", b)):
        os.makedirs(tmp_path / name)
        _study(str(tmp_path / name), [curve])
    drawn = {}
    monkeypatch.setattr(report, "plot_curves",
                        lambda path, panels, ylabel: drawn.update(panels=panels) or True)
    merge_results.main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "m"),
                        "--figure", str(tmp_path / "f.png"), "--one-panel", "both"])
    (title, curves), = drawn["panels"]
    assert title == "both"
    assert [c.method for c in curves] == ["APRIL, mountain_car aeus", "APRIL, mountain_car eubo"]
    np.testing.assert_allclose(curves[1].value, b.value, rtol=1e-5)

"""The health printout: unconverged AEUS solves are an informational line, not a
column of the health table (benchmarks/studies/unconverged.py: they change no
self-training choice on cancer), and their counts are still printed."""

import numpy as np

from april_jax.studies import report


def _curve(health):
    return report.Curve("APRIL", "0.1", np.zeros((3, 2)), health=health)


def test_unconverged_solves_leave_the_table_and_get_their_own_line(capsys):
    c = _curve({"nonfinite": [0, 0, 0], "dropped_clusters": [0, 0, 0],
                "unconverged": [1, 0, 96]})
    report.print_health([c])
    out = capsys.readouterr().out
    table = [line for line in out.splitlines() if line.startswith("|")]
    assert "| APRIL | 0.1 | 0/3, 0 (0) | 0/3, 0 (0) |" in table  # nothing is wrong: 0
    assert not any("unconverged" in line for line in table)
    info = [line for line in out.splitlines() if "unconverged" in line]
    assert len(info) == 1 and not info[0].startswith("|")
    assert "APRIL 0.1: 2/3 runs, 97 (96)" in info[0]
    assert "benchmarks/studies/unconverged.py" in info[0]
    assert c.health["unconverged"].tolist() == [1, 0, 96]  # the counts themselves are kept


def test_real_trouble_still_shows_in_the_table(capsys):
    report.print_health([_curve({"nonfinite": [0, 2, 0], "dropped_clusters": [0, 0, 0],
                                 "unconverged": [0, 0, 0]})])
    out = capsys.readouterr().out
    assert "| APRIL | 0.1 | 1/3, 2 (2) | 0/3, 0 (0) |" in out
    assert "unconverged" not in out  # none: no line


def test_a_curve_with_only_unconverged_counts_prints_no_table(capsys):
    report.print_health([_curve({"unconverged": [5, 0, 0]}),
                         report.Curve("CMA-ES", "0.1", np.zeros((3, 2)))])
    out = capsys.readouterr().out
    assert "|" not in out
    assert "APRIL 0.1: 1/3 runs, 5 (5)" in out

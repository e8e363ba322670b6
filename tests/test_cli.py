"""The ``april`` console script's demo and its argument errors."""

import pytest

from april_jax import cli


def test_demo_prints_a_summary_and_writes_a_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    assert cli.main(["demo", "--policies", "50", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "50 random policies (37 parameters)" in out and "success rate" in out
    assert (tmp_path / "demo_mountain_car.png").stat().st_size > 10_000


def test_demo_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        cli.main(["demo", "--policies", "0"])
    assert "--policies must be an integer >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["demo", "--env", "cartpole"])
    assert "invalid choice: 'cartpole'" in capsys.readouterr().err

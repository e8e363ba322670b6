"""The ``april`` console script: demo, run, and their argument errors."""

import pytest

from april_jax import cli, driver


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


def _csv(path):
    import csv
    with open(path) as f:
        return list(csv.DictReader(f))


def test_run_writes_tidy_results_and_a_table(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("APRIL_JAX_CACHE", "off")  # keep the test's own cache settings
    out = tmp_path / "mc"
    args = ["run", "--env", "mountain_car", "--method", "onebit", "--runs", "2",
            "--iterations", "5", "--out", str(out), "--no-progress"]
    assert cli.main(args) == 0
    text = capsys.readouterr().out
    assert "(1+1)-ES one-bit on mountain_car" in text and "| 5 queries |" in text
    rows = _csv(out / "results.csv")
    assert list(rows[0]) == ["method", "setting", "run", "iteration", "value"]
    assert len(rows) == 2 * 5
    assert {r["iteration"] for r in rows} == {"1", "2", "3", "4", "5"}
    assert all(0 < float(r["value"]) <= 1000 for r in rows)
    # The checkpoint lets a finished run resume at once with the same numbers.
    assert cli.main(args + ["--resume"]) == 0
    assert _csv(out / "results.csv") == rows


def test_run_on_cancer_adds_survival(tmp_path, monkeypatch):
    monkeypatch.setenv("APRIL_JAX_CACHE", "off")
    out = tmp_path / "c"
    assert cli.main(["run", "--env", "cancer", "--method", "onebit", "--runs", "2",
                     "--iterations", "3", "--noise", "0.1", "--out", str(out),
                     "--no-progress"]) == 0
    rows = _csv(out / "results.csv")
    assert list(rows[0]) == ["method", "setting", "run", "iteration", "value", "survival"]
    assert {r["setting"] for r in rows} == {"0.1"}
    assert all(0.0 <= float(r["survival"]) <= 1.0 for r in rows)


def test_run_rejects_bad_arguments(tmp_path, capsys):
    base = ["run", "--env", "mountain_car", "--method", "april", "--out", str(tmp_path)]
    with pytest.raises(SystemExit):
        cli.main(base + ["--runs", "0"])
    assert "--runs must be an integer >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(base + ["--noise", "-1"])
    assert "--noise must be a finite number >= 0" in capsys.readouterr().err
    assert cli.main(base + ["--noise", "0.1"]) == 2
    assert "--noise applies to cancer only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["run", "--env", "mountain_car", "--method", "ppo", "--out", str(tmp_path)])
    assert "invalid choice: 'ppo'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(base + ["--expert", "flip=2"])
    assert "flip must be a number in [0, 1]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(base + ["--expert", "eps=0.1,temperature=3"])
    assert "'temperature=3' is not KEY=VALUE" in capsys.readouterr().err
    swarm = ["run", "--env", "swarm", "--method", "april", "--out", str(tmp_path)]
    assert cli.main(swarm + ["--expert", "gamma=0.9"]) == 2
    assert "needs a per-step score" in capsys.readouterr().err
    irl = ["run", "--env", "mountain_car", "--method", "irl", "--out", str(tmp_path)]
    assert cli.main(irl + ["--expert", "flip=0.1", "--equal", "tie"]) == 2
    assert "--expert, --equal apply to APRIL only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(base + ["--best", "first"])
    assert "invalid choice: 'first'" in capsys.readouterr().err
    assert cli.main(irl + ["--criterion", "eubo"]) == 2
    assert "--criterion apply to APRIL only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(base + ["--criterion", "ei"])
    assert "invalid choice: 'ei'" in capsys.readouterr().err


def test_run_with_a_teacher_on_the_tiny_budget(tmp_path, capsys, monkeypatch):
    """``--expert`` reaches APRIL: a teacher that skips every query learns nothing."""
    monkeypatch.setenv("APRIL_JAX_CACHE", "off")
    out = tmp_path / "skip"
    assert cli.main(["run", "--env", "cancer", "--method", "april", "--runs", "2",
                     "--iterations", "3", "--budget", "22", "--expert", "skip=1e9",
                     "--out", str(out), "--no-progress"]) == 0
    rows = _csv(out / "results.csv")
    assert {r["setting"] for r in rows} == {"0 skip=1e9"}
    for run in ("0", "1"):
        values = {r["value"] for r in rows if r["run"] == run}
        assert len(values) == 1, values  # the first demonstration stays the best


def test_run_capacity_reaches_the_method(tmp_path, capsys, monkeypatch):
    """``--capacity`` (APRIL, IRL) reaches make_method; the swarm defaults to its study's."""
    from april_jax.studies import paper as studies

    seen = []

    class Captured(Exception):
        pass

    def fake_run_method(name, env, params, setting, **kwargs):
        seen.append((name, setting, kwargs.get("capacity")))
        raise Captured

    monkeypatch.setattr(studies, "run_method", fake_run_method)
    monkeypatch.setattr(driver, "use_compile_cache", lambda path=None: None)
    out = ["--out", str(tmp_path)]
    for argv, want in ((["--env", "mountain_car", "--method", "april"], None),
                       (["--env", "mountain_car", "--method", "april", "--capacity", "64"], 64),
                       (["--env", "swarm", "--method", "april", "--criterion", "eubo"], 256),
                       (["--env", "swarm", "--method", "irl", "--capacity", "128"], 128),
                       (["--env", "swarm", "--method", "cmaes"], None)):
        with pytest.raises(Captured):
            cli.main(["run", *argv, *out])
        assert seen[-1][2] == want, (argv, seen[-1])
    assert studies.SWARM_CAPACITY == 256
    assert cli.main(["run", "--env", "cancer", "--method", "cmaes", "--capacity", "64", *out]) == 2
    assert "--capacity applies to APRIL and IRL only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["run", "--env", "cancer", "--method", "april", "--capacity", "0", *out])
    assert "--capacity must be an integer >= 1" in capsys.readouterr().err


_DEVICES = """
import sys
import jax
from april_jax.cli import main, run
seen = []
run._reproduce = lambda args: seen.append(jax.device_count()) or 0  # stop before any study
main(["reproduce", "--quick", *sys.argv[1:]])
print("devices", seen[0])
"""


@pytest.mark.parametrize("flags, xla, want", [
    ([], None, None),                       # every CPU core
    (["--devices", "3"], None, 3),
    ([], "--xla_force_host_platform_device_count=5", 5),            # an explicit XLA_FLAGS
    (["--devices", "2"], "--xla_force_host_platform_device_count=5", 2),  # --devices wins
])
def test_the_cli_uses_every_core_unless_told(flags, xla, want):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    if xla is not None:
        env["XLA_FLAGS"] = xla
    r = subprocess.run([sys.executable, "-c", _DEVICES, *flags], capture_output=True, text=True,
                       env=env, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-2:] == ["devices", str(want or os.cpu_count())]


def test_reproduce_rejects_quick_with_all_and_bad_devices(capsys):
    for argv in (["reproduce", "--quick", "--all"], ["reproduce", "--devices", "0"]):
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        assert e.value.code == 2
    err = capsys.readouterr().err
    assert "not allowed with argument" in err and "--devices" in err

"""studies.fig2 wiring: the cancer expert, IRL's iterations and budget (no study is run)."""

import numpy as np
import pytest

from april_jax.studies import paper as studies
from april_jax.studies import report


def test_fig2_runs_irl_for_its_own_iterations_with_its_budget(monkeypatch):
    calls = []

    def fake_run_method(name, env, params, setting, *, runs, points, **kwargs):
        calls.append((name, env.preference, env.trajectory, float(params.noise_std), points,
                      kwargs.get("irl_budget"), kwargs.get("budget")))
        return report.Curve(name, setting, np.zeros((runs, points))), 0.0

    monkeypatch.setattr(studies, "run_method", fake_run_method)
    studies.fig2((0.0, 0.1), runs=2, iterations=40, out=None,
                 methods=("april", "irl", "irl-goal", "cmaes"))
    assert [c[0] for c in calls] == ["april", "irl", "irl-goal", "cmaes"] * 2
    for name, preference, trajectory, _, points, irl_budget, budget in calls:
        assert (preference, trajectory) == ("final_sum", "treatment")
        assert points == (studies.IRL_ITERATIONS if name.startswith("irl") else 40)
        assert irl_budget == studies.IRL_BUDGET == 2000 and budget == 200
    assert sorted({c[3] for c in calls}) == [0.0, 0.1]
    calls.clear()
    studies.fig2((0.0,), runs=2, iterations=5, out=None, methods=("irl",), irl_iterations=None,
                 preference="survival")
    assert calls == [("irl", "survival", "treatment", 0.0, 5, 2000, 200)]


def test_make_method_gives_the_budget_to_irl_goal_only():
    import envs

    env, _ = envs.make("cancer")
    irl = studies.make_method("irl", env, 10, irl_budget=2000)
    strong = studies.make_method("irl-goal", env, 10, irl_budget=2000)
    assert irl.config.es.budget == 200 and strong.config.es.budget == 2000
    assert strong.config.select == "closest" and irl.config.select == "last"
    with pytest.raises(ValueError, match="method must be one of"):
        studies.make_method("irl-best", env, 10)


def test_an_executor_runs_the_pairs_at_once_and_keeps_their_order(monkeypatch):
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    lock, running, most = threading.Lock(), [0], [0]

    def fake_run_method(name, env, params, setting, *, runs, points, **kwargs):
        with lock:
            running[0] += 1
            most[0] = max(most[0], running[0])
        time.sleep(0.05 if name == "april" else 0.01)  # the first pair ends last
        with lock:
            running[0] -= 1
        value = np.full((runs, points), float(params.noise_std) + len(name))
        return report.Curve(name, setting, value), 0.0

    monkeypatch.setattr(studies, "run_method", fake_run_method)
    methods = ("april", "irl", "cmaes")
    alone = studies.fig2((0.0, 0.1), runs=2, iterations=3, out=None, methods=methods)
    assert most[0] == 1
    with ThreadPoolExecutor(2) as pool:
        both = studies.fig2((0.0, 0.1), runs=2, iterations=3, out=None, methods=methods,
                            executor=pool)
    assert most[0] == 2
    assert [(c.method, c.setting) for c in both] == [(c.method, c.setting) for c in alone] == [
        (m, s) for s in ("0", "0.1") for m in methods]
    for a, b in zip(alone, both):
        np.testing.assert_array_equal(a.value, b.value)

"""benchmarks/studies/ecosystem.py's verdicts (issue 19) on synthetic curves.

The curves are made here with known means, so which task APRIL "beats CMA-ES"
on is known without the study's code; the verdict text is read back.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np

from april_jax.studies import report

_spec = importlib.util.spec_from_file_location(
    "_bench_ecosystem", os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks", "studies", "ecosystem.py"))
eco = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(eco)

RUNS, POINTS = 3, 40


def _curve(method, task, level):
    """A curve whose return is ``level`` at every query in every run."""
    ret = np.full((RUNS, POINTS), float(level))
    return report.Curve(method, task, -ret, {"return": ret})


def test_targets_count_each_tasks_own_eps_and_say_the_spec_count():
    tasks = list(eco.TASKS)
    acro = "gymnax:Acrobot-v1"
    assert acro in eco.TASK_EPS
    curves = []
    for t in tasks:
        curves.append(_curve("CMA-ES", t, 0.0))
        # APRIL at the default eps wins everywhere but on Acrobot and one other task
        curves.append(_curve("APRIL", t, -1.0 if t in (acro, tasks[-1]) else 1.0))
    curves.append(_curve(eco.eps_label(eco.TASK_EPS[acro]), acro, 2.0))  # its own eps wins
    text = eco.targets_table(curves)
    line = next(s for s in text.splitlines() if "four of five" in s)
    assert "**met** (APRIL higher on 4 of 5, with each task's ε" in line
    assert "ε = 0.5 everywhere on 3 of 5)." in line
    assert f"| {acro} (ε = 1) | 2.0 / 0.0" in text

    # without the variant the verdict is the default eps's count alone
    plain = [c for c in curves if c.method != eco.eps_label(eco.TASK_EPS[acro])]
    line = next(s for s in eco.targets_table(plain).splitlines() if "four of five" in s)
    assert line.endswith("**not met** (APRIL higher on 3 of 5).")


def test_cartpole_target_reads_the_median_run():
    ret = np.zeros((RUNS, POINTS))
    ret[:2, 14:] = 500.0  # two of three runs balance from query 15 on: the median does
    c = report.Curve("APRIL", "gymnax:CartPole-v1", -ret, {"return": ret})
    line = eco.targets_table([c]).splitlines()[0]
    assert "**met**" in line and "first reaches 475 at query 15" in line
    ret[1, :] = 0.0  # now only one run does: the median never reaches 475
    line = eco.targets_table([report.Curve("APRIL", "gymnax:CartPole-v1", -ret,
                                           {"return": ret})]).splitlines()[0]
    assert "**not met**" in line and "never within 40" in line

"""The golden run (tools/golden.py): today's code gives the committed numbers.

The first test runs ``tools/golden.py`` in a subprocess under the XLA flags a
user gets (the suite compiles with its own, tests/conftest.py). A change that
moves any result — a key, a rule, a solver tolerance — fails here, to be
followed by ``python tools/golden.py --update`` and the regeneration of the
published results (``april reproduce --all``). The tolerance, float32 rounding
on another CPU and no more, is justified in the tool's docstring; the second
test checks that the comparison sees a move just beyond it and lets rounding
pass.

The golden numbers are exact on the platforms that reproduced them
(tests/golden/platforms.json: CPU model, vector instruction sets, jax and
jaxlib): built for other vector units, a near-tie may be decided the other way
and a run diverge (the tool's docstring has the measurement). Elsewhere the
first test is skipped, naming the platform, unless ``APRIL_GOLDEN_STRICT=1``
(``.ci/run`` sets it).
"""

import importlib.util
import os
import subprocess
import sys

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "_tool_golden", os.path.join(os.path.dirname(__file__), "..", "..", "tools", "golden.py"))
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)
ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")


def test_todays_code_gives_the_golden_numbers():
    here = golden.platform()
    if here not in golden.platforms() and os.environ.get("APRIL_GOLDEN_STRICT") != "1":
        pytest.skip(f"the golden numbers were reproduced on {golden.platforms()}, not on {here}: "
                    "run `python tools/golden.py --verify` to check this platform "
                    "(APRIL_GOLDEN_STRICT=1 compares anyway)")
    committed = golden.read()
    assert len(committed) >= len(golden.SETTINGS)  # every setting has at least its value column
    # In a subprocess with the XLA flags a user gets: the suite compiles with its own flags
    # (tests/conftest.py), under which the swarm's numbers move by rounding.
    env = {**os.environ, "XLA_FLAGS": os.environ.get("APRIL_USER_XLA_FLAGS", "")}
    out = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "golden.py")], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0 and "today's code gives the golden numbers" in out.stdout, \
        out.stdout + out.stderr[-4000:]


def test_the_comparison_sees_a_move_and_lets_rounding_pass():
    from april_jax.studies.report import Curve

    committed = golden.read()
    (method, setting, _), value = next((k, v) for k, v in committed.items() if k[2] == "value")
    extras = {k[2]: v for k, v in committed.items() if k[:2] == (method, setting) and k[2] != "value"}

    def curves(v):
        out = []
        for m, s in {k[:2] for k in committed}:
            if (m, s) == (method, setting):
                out.append(Curve(m, s, v, extras))
            else:
                out.append(Curve(m, s, committed[(m, s, "value")],
                                 {k[2]: x for k, x in committed.items() if k[:2] == (m, s) and k[2] != "value"}))
        return out

    scale = np.nanmax(np.abs(value))
    rounded = value + 10 * np.finfo(np.float32).eps * scale  # ten float32 ulps of the scale
    assert golden.compare(curves(rounded), committed) == []
    moved = value.copy()
    moved[1, 4] += 3 * golden.RTOL * scale
    problems = golden.compare(curves(moved), committed)
    assert len(problems) == 1 and "run 1 query 5" in problems[0]


def test_the_platforms_that_reproduced_the_golden_file_are_named():
    listed = golden.platforms()
    assert listed, "tests/golden/platforms.json names no platform"
    for p in listed:
        assert set(p) == {"cpu", "isa", "jax", "jaxlib"} and all(isinstance(v, str) for v in p.values())
    here = golden.platform()
    assert set(here) == {"cpu", "isa", "jax", "jaxlib"} and here["cpu"]

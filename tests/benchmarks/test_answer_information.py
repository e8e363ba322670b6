"""benchmarks/studies/answer_information.py: the bits a flipped answer carries."""

import importlib.util
import math
import os

import pytest

_spec = importlib.util.spec_from_file_location(
    "_bench_answer_information",
    os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks", "studies", "answer_information.py"))
info = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(info)


def test_the_channel_closed_forms():
    # A fair question through a binary symmetric channel: 1 - H(p); H(0.2) = 0.7219 bits.
    h02 = -(0.2 * math.log2(0.2) + 0.8 * math.log2(0.8))
    assert info.bits(0.5, 0.2) == pytest.approx(1 - h02) and 1 - h02 == pytest.approx(0.2781, abs=1e-4)
    assert info.bits(0.3, 0.0) == pytest.approx(info.entropy(0.3))   # a perfect answer: all of H(q)
    assert info.bits(0.3, 0.5) == pytest.approx(0.0, abs=1e-12)       # a coin: nothing
    assert info.entropy(0.0) == 0.0 == info.entropy(1.0) and info.entropy(0.5) == 1.0
    # Fewer bits the noisier the answer, for the same question.
    assert info.bits(0.25, 0.1) > info.bits(0.25, 0.2) > info.bits(0.25, 0.3) > 0


def test_it_reads_the_committed_results_and_prints_a_row_per_setting(capsys):
    assert info.main([]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert len(rows) == 1 + len(info.SETTINGS)
    assert all(r.split(" | ")[0].lstrip("| ") in {s[0] for s in info.SETTINGS} for r in rows[1:])

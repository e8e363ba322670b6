"""tools/compile_profile.py: the suite's compile log summed per module, program and test."""

import gzip
import importlib.util
import json
import os

import pytest

_spec = importlib.util.spec_from_file_location(
    "compile_profile", os.path.join(os.path.dirname(__file__), "..", "..", "tools", "compile_profile.py"))
compile_profile = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compile_profile)


def _write(folder, name, rows):
    with (gzip.open if name.endswith(".gz") else open)(os.path.join(folder, name), "wt",
                                                        encoding="utf-8") as f:
        f.writelines(json.dumps(r) + "\n" for r in rows)


def test_it_sums_each_module_program_and_test_from_every_workers_log(tmp_path, capsys):
    a, b = "tests/m_a.py::t1", "tests/m_b.py::t2"
    _write(tmp_path, "gw0.jsonl", [
        {"test": a, "kind": "trace", "fun": "f", "s": 1.0},
        {"test": a, "kind": "lower", "fun": "jit(f)", "s": 2.0},
        {"test": a, "kind": "compile", "fun": "jit(f)", "s": 30.0, "cache": "misses"},
        {"test": a, "kind": "test", "s": 40.0},
    ])
    _write(tmp_path, "gw1.jsonl.gz", [  # a committed log is gzipped
        {"test": b, "kind": "compile", "fun": "jit(f)", "s": 0.25, "cache": "hits"},
        {"test": b, "kind": "compile", "fun": "jit(g)", "s": 4.0, "cache": None},
        {"test": b, "kind": "test", "s": 10.0},
    ])
    assert compile_profile.main([str(tmp_path), "--top", "5", "--tests", "5"]) == 0
    out = capsys.readouterr().out
    # module a: wall 40 = trace 1 + lower 2 + compile 30 + rest 7; one program compiled
    assert "| tests/m_a.py | 40 | 1 | 2 | 30 | 1 | 0 | 7 |" in out
    # module b: a cache read is not a compile; 10 - 4 - 0.25 = 5.75 s rest
    assert "| tests/m_b.py | 10 | 0 | 0 | 4 | 1 | 0 | 6 |" in out
    assert "| **all** | 50 | 1 | 2 | 34 | 2 | 0 | 13 |" in out
    assert "| `jit(f)` | 30 | 1 | 1 |" in out and "| `jit(g)` | 4 | 1 | 1 |" in out
    assert out.index(f"`{a}`") < out.index(f"`{b}`")  # longest test first


def test_an_empty_folder_is_an_error_that_names_it(tmp_path):
    with pytest.raises(SystemExit, match="no \\*.jsonl or \\*.jsonl.gz rows in"):
        compile_profile.main([str(tmp_path)])

"""The generated result tables (april_jax/studies/tables.py via tools/claims.py).

Each table is built from a small synthetic results.csv and read back; its
numbers are checked against statistics computed here in plain Python
(statistics module), not with the code that made the table.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import os
import random
import re
import statistics

import pytest

from april_jax.studies import tables

TOOLS = os.path.join(os.path.dirname(__file__), "..", "..", "tools")


def _module(name):
    spec = importlib.util.spec_from_file_location(f"_tool_{name}", os.path.join(TOOLS, f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


claims = _module("claims")

RUNS, ITERS = 5, 12


def _write(path, rows, extra=()):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "setting", "run", "iteration", "value", *extra])
        for r in rows:
            w.writerow(r)


def _synthetic(folder):
    """Cancer (two noise levels, with survival) and mountain car in one file, as
    the ablations write; returns {(method, setting): {"value": [[...]], "survival": ...}}."""
    rng = random.Random(0)
    data, rows = {}, []
    for setting in ("0", "0.1", "mountain_car"):
        for method in ("APRIL", "CMA-ES"):
            value = [[0.0] * ITERS for _ in range(RUNS)]
            surv = [[0.0] * ITERS for _ in range(RUNS)]
            for r in range(RUNS):
                for t in range(ITERS):
                    if setting == "mountain_car":
                        v = float(rng.choice([1000, rng.randint(100, 400)]))
                    else:  # a few successes (M + W < 0.1), mostly not
                        v = round(rng.choice([0.05, rng.uniform(0.5, 7.0)]), 4)
                    value[r][t] = v
                    surv[r][t] = round(rng.uniform(0, 1), 3)
                    rows.append([method, setting, r, t + 1, v]
                                + ([] if setting == "mountain_car" else [surv[r][t]]))
            data[(method, setting)] = {"value": value,
                                       "survival": None if setting == "mountain_car" else surv}
    # mountain car rows have an empty survival cell, as report.write_csv leaves it
    rows = [r + [""] * (6 - len(r)) for r in rows]
    os.makedirs(folder, exist_ok=True)
    _write(os.path.join(folder, "results.csv"), rows, extra=("survival",))
    return data


def _swarm(folder):
    rng = random.Random(1)
    data, rows = {}, []
    for target, sign in (("aggregation", 1), ("dispersion", -1)):
        for method in ("random policies, best shown", "APRIL"):
            value = [[sign * round(rng.uniform(0.2, 5.0), 5) for _ in range(ITERS)]
                     for _ in range(RUNS)]
            for r in range(RUNS):
                for t in range(ITERS):
                    rows.append([method, target, r, t + 1, value[r][t]])
            data[(method, target)] = value
    os.makedirs(folder, exist_ok=True)
    _write(os.path.join(folder, "results.csv"), rows)
    return data


def _rows(md):
    """Markdown table lines -> (header cells, [cells...])."""
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    cells = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines]
    assert set(lines[1]) <= set("|-"), lines[1]
    return cells[0], cells[2:]


def _num(s):
    return float(s.replace("\u2212", "-"))


def _close(printed, exact, sig=3):
    """``printed`` is ``exact`` shown to ``sig`` significant digits (or 2 below 0.01)."""
    if abs(exact) < 0.01:
        return math.isclose(printed, exact, abs_tol=5e-4)
    return math.isclose(printed, exact, rel_tol=0.5 * 10 ** (1 - sig) * 1.01, abs_tol=1e-12)


def _stats(col):
    mean = statistics.fmean(col)
    se = statistics.stdev(col) / math.sqrt(len(col))
    return mean, se, statistics.median(col)


CELL = re.compile(r"^(\S+) ± (\S+) \(med (\S+); succ (\S+)(?:; survival (\S+))?\)$")


def test_summary_tables_match_plain_python(tmp_path):
    data = _synthetic(str(tmp_path / "abl"))
    md = tables.markdown(tables.load(str(tmp_path / "abl")), queries=[1, 5, 12])
    parts = md.split("\n\n")
    assert len(parts) == 2  # one table per task: cancer, then mountain car
    seen = set()
    for part in parts:
        head, body = _rows(part)
        assert head == ["method", "setting", "1 queries", "5 queries", "12 queries"]
        for cells in body:
            method, setting = cells[:2]
            d = data[(method, setting)]
            threshold = 1000.0 if setting == "mountain_car" else 0.1
            for t, cell in zip((1, 5, 12), cells[2:]):
                m = CELL.match(cell)
                assert m, cell
                col = [d["value"][r][t - 1] for r in range(RUNS)]
                mean, se, med = _stats(col)
                assert _close(float(m[1]), mean) and _close(float(m[2]), se), (cell, mean, se)
                assert _close(float(m[3]), med), (cell, med)
                succ = sum(v < threshold for v in col) / RUNS
                assert float(m[4]) == pytest.approx(succ, abs=0.005)
                if d["survival"] is None:
                    assert m[5] is None
                else:
                    surv = statistics.fmean(d["survival"][r][t - 1] for r in range(RUNS))
                    assert float(m[5]) == pytest.approx(surv, abs=0.005)
            seen.add((method, setting))
    assert seen == set(data)


def test_filters_and_default_columns(tmp_path):
    _synthetic(str(tmp_path / "abl"))
    curves = tables.load(str(tmp_path / "abl" / "results.csv"))
    md = tables.markdown(curves, settings=["0"], methods=["CMA-ES"])
    head, body = _rows(md)
    assert "\n\n" not in md
    assert head[2:] == ["5 queries", "10 queries"]  # the checkpoints within 12 iterations
    assert [c[:2] for c in body] == [["CMA-ES", "0"]]
    with pytest.raises(ValueError, match="no curve left"):
        tables.markdown(curves, settings=["0.7"])
    with pytest.raises(ValueError, match="outside"):
        tables.markdown(curves, queries=[13])


def test_swarm_table_matches_plain_python(tmp_path):
    data = _swarm(str(tmp_path / "swarm"))
    md = tables.markdown(tables.load(str(tmp_path / "swarm")), queries=[2, 12])
    head, body = _rows(md)
    assert head == ["target", "method", "2 queries", "12 queries"]
    assert [(c[1], c[0]) for c in body] == list(data)
    for cells in body:
        value = data[(cells[1], cells[0])]
        for t, cell in zip((2, 12), cells[2:]):
            m = re.match(r"^(\S+) ± (\S+) \((\S+)\)$", cell)
            assert m, cell
            mean, se, med = _stats([value[r][t - 1] for r in range(RUNS)])
            for printed, exact in zip(m.groups(), (mean, se, med)):
                assert abs(_num(printed) - exact) <= 5e-4 + 1e-12, (cell, exact)
            if cells[0] == "dispersion":
                assert cell.startswith("\u2212")  # typographic minus, as the docs show


def test_task_of():
    assert [tables.task_of(s) for s in ("0", "0.05", "cancer flip 0.1", "mountain_car",
                                        "mountain_car boltzmann 20", "dispersion",
                                        "0.1 eubo", "aggregation thompson")] == [
        "cancer", "cancer", "cancer", "mountain_car", "mountain_car", "swarm", "cancer", "swarm"]
    for bad in ("pendulum", "eubo 0.1"):
        with pytest.raises(ValueError, match="task"):
            tables.task_of(bad)


PAGE = """# A page

Text before, kept as it is.

<!-- begin: cancer | abl --settings 0 --queries 5 10 -->
| stale | table |
<!-- end: cancer -->

Between the blocks.

```
<!-- begin: example | nowhere -->
an example in a code fence is not a block
```

<!-- begin: gone | missing-study -->
| kept |
<!-- end: gone -->
Text after.
"""


def test_update_rewrites_only_the_blocks(tmp_path):
    _synthetic(str(tmp_path / "abl"))
    page = tmp_path / "page.md"
    page.write_text(PAGE, encoding="utf-8")
    r = tables.update(str(page), check=True, root=str(tmp_path))
    assert r.changed == ["cancer"] and r.skipped == []
    assert r.missing == [("gone", os.path.join("missing-study", "results.csv"))]
    assert page.read_text(encoding="utf-8") == PAGE  # --check writes nothing

    r = tables.update(str(page), root=str(tmp_path))
    assert r.changed == ["cancer"] and r.unchanged == [] and [n for n, _ in r.missing] == ["gone"]
    text = page.read_text(encoding="utf-8")
    want = (tables.markdown(tables.load(str(tmp_path / "abl")), settings=["0"], queries=[5, 10])
            + "\n\n<sub>Generated from `abl/` (no stamp.json: commit unknown).</sub>")
    begin = "<!-- begin: cancer | abl --settings 0 --queries 5 10 -->\n"
    assert begin + want + "\n<!-- end: cancer -->" in text
    # everything outside the regenerated block is byte for byte the same
    a, b = PAGE.index(begin) + len(begin), PAGE.index("<!-- end: cancer -->")
    assert text == PAGE[:a] + want + "\n" + PAGE[b:]
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".tmp-")]

    r = tables.update(str(page), root=str(tmp_path))
    assert r.changed == [] and r.unchanged == ["cancer"]


def _stamp(folder, sha):
    with open(os.path.join(folder, "stamp.json"), "w", encoding="utf-8") as f:
        json.dump({"study": "abl", "commit": sha, "dirty": False, "devices": 2, "platform": "cpu",
                   "date": "2026-12-20T10:00:00Z", "settings": {}}, f)


def test_the_provenance_line_names_the_stamps_commit_and_the_readme_needs_one(tmp_path, capsys):
    _synthetic(str(tmp_path / "abl"))
    _synthetic(str(tmp_path / "other"))
    _stamp(str(tmp_path / "abl"), "a" * 40)
    page = tmp_path / "README.md"
    page.write_text("<!-- begin: one | abl --settings 0 --queries 5 -->\n<!-- end: one -->\n"
                    "<!-- begin: two | other --settings 0 --queries 5 -->\n<!-- end: two -->\n",
                    encoding="utf-8")
    r = tables.update(str(page), root=str(tmp_path))
    assert r.commits == {"one": "a" * 40, "two": None}
    text = page.read_text(encoding="utf-8")
    assert "<sub>Generated from `abl/`: results of commit `aaaaaaaaaa`, 2 cpu device(s), 2026-12-20.</sub>" in text
    # The README's tables must share one stamped commit.
    assert claims.main(["--root", str(tmp_path), "--update", str(page), "--check"]) == 1
    assert "do not all come from one commit" in capsys.readouterr().out
    _stamp(str(tmp_path / "other"), "b" * 40)
    assert claims.main(["--root", str(tmp_path), "--update", str(page)]) == 1  # a, b: two commits
    _stamp(str(tmp_path / "other"), "a" * 40)
    assert claims.main(["--root", str(tmp_path), "--update", str(page)]) == 0
    assert claims.main(["--root", str(tmp_path), "--update", str(page), "--check"]) == 0
    assert "every README table is from commit aaaaaaaaaa" in capsys.readouterr().out


def test_archived_blocks_are_kept_and_the_ages_block_lists_the_old_ones(tmp_path, capsys):
    _synthetic(str(tmp_path / "abl"))
    _stamp(str(tmp_path / "abl"), "a" * 40)
    readme = tmp_path / "README.md"
    readme.write_text("<!-- begin: head | abl --settings 0 --queries 5 -->\n<!-- end: head -->\n",
                      encoding="utf-8")
    docs = tmp_path / "docs"
    docs.mkdir()
    old = "<!-- begin: old | gone-study --archived 1234567890ab -->\n| as printed |\n<!-- end: old -->\n"
    (docs / "study.md").write_text(old, encoding="utf-8")
    (docs / "index.md").write_text("<!-- begin: ages | --ages README.md docs -->\n<!-- end: ages -->\n",
                                   encoding="utf-8")
    pages = [str(readme), str(docs / "study.md"), str(docs / "index.md")]
    assert claims.main(["--root", str(tmp_path), "--update", *pages]) == 0
    assert (docs / "study.md").read_text(encoding="utf-8") == old  # kept as printed
    assert "old archived (as printed at commit 1234567890" in capsys.readouterr().out
    ages = (docs / "index.md").read_text(encoding="utf-8")
    assert "README's commit `aaaaaaaaaa`" in ages
    assert "| docs/study.md | old | `gone-study` | `1234567890` |" in ages
    assert "head" not in ages  # the README's own block has the README's commit
    assert claims.main(["--root", str(tmp_path), "--update", *pages, "--check"]) == 0


def test_a_compressed_results_file_reads_as_the_plain_one(tmp_path):
    import gzip
    import shutil

    _synthetic(str(tmp_path / "abl"))
    plain = tables.markdown(tables.load(str(tmp_path / "abl")))
    os.makedirs(tmp_path / "packed")
    with open(tmp_path / "abl" / "results.csv", "rb") as f, gzip.open(tmp_path / "packed" / "results.csv.gz",
                                                                       "wb") as g:
        shutil.copyfileobj(f, g)
    assert tables.markdown(tables.load(str(tmp_path / "packed"))) == plain


def test_a_block_rendered_by_another_script_is_left_alone(tmp_path):
    # ecosystem.py renders its own blocks from a results folder tables cannot read.
    _synthetic(str(tmp_path / "abl"))
    page = tmp_path / "page.md"
    text = ("<!-- begin: eco | abl --by benchmarks/studies/ecosystem.py -->\n| its own |\n<!-- end: eco -->\n"
            "<!-- begin: cancer | abl --settings 0 --queries 5 -->\n<!-- end: cancer -->\n")
    page.write_text(text, encoding="utf-8")
    r = tables.update(str(page), root=str(tmp_path))
    assert r.changed == ["cancer"] and r.skipped == [("eco", "rendered by benchmarks/studies/ecosystem.py")]
    assert page.read_text(encoding="utf-8").startswith(
        "<!-- begin: eco | abl --by benchmarks/studies/ecosystem.py -->\n| its own |\n<!-- end: eco -->\n")
    page.write_text("<!-- begin: eco | abl --by -->\n<!-- end: eco -->\n", encoding="utf-8")
    with pytest.raises(ValueError, match="--by: expected one argument"):
        tables.update(str(page), root=str(tmp_path))


def test_update_refuses_broken_markers(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("<!-- begin: x | abl -->\n| a |\n", encoding="utf-8")
    with pytest.raises(ValueError, match="no '<!-- end: x -->'"):
        tables.update(str(page), root=str(tmp_path))
    page.write_text("<!-- begin: x | abl -->\n<!-- end: x -->\n"
                    "<!-- begin: x | abl -->\n<!-- end: x -->\n", encoding="utf-8")
    with pytest.raises(ValueError, match="twice"):
        tables.update(str(page), root=str(tmp_path))


def test_command_line(tmp_path, capsys):
    data = _synthetic(str(tmp_path / "abl"))
    assert claims.main(["--markdown", str(tmp_path / "abl"), "--settings", "mountain_car",
                        "--queries", "12"]) == 0
    head, body = _rows(capsys.readouterr().out)
    assert head == ["method", "setting", "12 queries"]
    col = [data[("APRIL", "mountain_car")]["value"][r][11] for r in range(RUNS)]
    assert _close(float(CELL.match(body[0][2])[1]), statistics.fmean(col))

    page = tmp_path / "page.md"
    page.write_text(PAGE, encoding="utf-8")
    # A block without its results fails, with or without --check.
    assert claims.main(["--root", str(tmp_path), "--update", str(page)]) == 1
    assert "gone FAILS: its results" in capsys.readouterr().out
    page.write_text(PAGE.replace("<!-- begin: gone | missing-study -->\n| kept |\n<!-- end: gone -->\n", ""),
                    encoding="utf-8")
    assert claims.main(["--root", str(tmp_path), "--update", str(page), "--check"]) == 1
    assert claims.main(["--root", str(tmp_path), "--update", str(page)]) == 0
    assert claims.main(["--root", str(tmp_path), "--update", str(page), "--check"]) == 0
    assert claims.main(["--root", str(tmp_path), "--update", str(page), "--block", "nosuch"]) == 2
    out = capsys.readouterr().out
    assert "cancer is stale" in out and "cancer regenerated" in out and "cancer up to date" in out
    assert "no block named nosuch" in out


# --------------------------------------------------------------------------- #
# Fig. 1's tables (its own tidy format: method, dim, run, iteration, value, rescaled)
# --------------------------------------------------------------------------- #

FIG1_METHODS = ("AEUS", "eEUS", "Random", "Max-Coord")


def _fig1_rows(md):
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert set(lines[1]) <= set("|-:"), lines[1]
    cells = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines]
    return cells[0], cells[2:]


def _fig1_synthetic(folder, runs=4, iters=12, dims=(3, 7)):
    os.makedirs(folder, exist_ok=True)
    rng = random.Random(7)
    data = {}
    with open(os.path.join(folder, "results.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "dim", "run", "iteration", "value", "rescaled"])
        for d in dims:
            for m in FIG1_METHODS:
                rows = [[round(rng.random(), 6) for _ in range(iters)] for _ in range(runs)]
                data[(m, d)] = rows
                for r in range(runs):
                    for i in range(iters):
                        w.writerow([m, d, r, i + 1, 0.5, rows[r][i]])
    with open(os.path.join(folder, "timing.json"), "w") as f:
        f.write('{"parts": [' + ", ".join(f'["{m}", {d}, {10 * d + k}.5]' for d in dims
                                         for k, m in enumerate(FIG1_METHODS)) + "]}")
    return data


def test_fig1_tables_match_plain_python(tmp_path):
    data = _fig1_synthetic(str(tmp_path / "fig1"))
    fig1 = tables.load_fig1(str(tmp_path / "fig1"))
    head, body = _fig1_rows(tables.fig1_summary_table(fig1, [1, 5, 12]))
    assert head == ["d", "method", "n=1", "n=5", "n=12", "time (s)"]
    assert [(int(c[0]), c[1]) for c in body] == [(d, m) for d in (3, 7) for m in FIG1_METHODS]
    for cells in body:
        d, m = int(cells[0]), cells[1]
        assert cells[-1] == f"{10 * d + FIG1_METHODS.index(m)}.5"
        for n, cell in zip((1, 5, 12), cells[2:5]):
            col = [data[(m, d)][r][n - 1] for r in range(4)]
            mean, se = statistics.fmean(col), statistics.stdev(col) / math.sqrt(4)
            assert cell == f"{mean:.3f} ± {se:.3f}", (cell, mean, se)
    head, body = _fig1_rows(tables.fig1_claims_table(fig1))
    assert head[:3] == ["d", "AEUS n=10", "AEUS n=12"] and "AEUS − eEUS n=10" in head
    for cells in body:
        d = int(cells[0])
        row = dict(zip(head, cells))
        diff = [data[("AEUS", d)][r][9] - data[("eEUS", d)][r][9] for r in range(4)]
        mean, se = statistics.fmean(diff), statistics.stdev(diff) / math.sqrt(4)
        assert row["AEUS − eEUS n=10"] == f"{mean:+.3f} ± {se:.3f}".replace("-", "\u2212")
        diff = [data[("Max-Coord", d)][r][4] - data[("AEUS", d)][r][4] for r in range(4)]
        mean, se = statistics.fmean(diff), statistics.stdev(diff) / math.sqrt(4)
        assert row["Max-Coord − AEUS n=5"] == f"{mean:+.3f} ± {se:.3f}".replace("-", "\u2212")


def test_fig1_blocks_and_bad_files(tmp_path):
    _fig1_synthetic(str(tmp_path / "fig1"))
    page = tmp_path / "page.md"
    page.write_text("<!-- begin: a | fig1 --queries 5 12 -->\nold\n<!-- end: a -->\n"
                    "<!-- begin: b | fig1 --claims -->\nold\n<!-- end: b -->\n", encoding="utf-8")
    r = tables.update(str(page), root=str(tmp_path))
    assert r.changed == ["a", "b"]
    text = page.read_text(encoding="utf-8")
    assert "| d | method | n=5 | n=12 | time (s) |" in text and "AEUS − Random n=12" in text
    assert tables.update(str(page), check=True, root=str(tmp_path)).changed == []
    # A headline: some dimensions and methods, in the study's order, without the time column.
    head, body = _fig1_rows(tables.fig1_summary_table(tables.load_fig1(str(tmp_path / "fig1")),
                                                      [5], dims=["7"], methods=["Random", "AEUS"]))
    assert head == ["d", "method", "n=5"] and [c[:2] for c in body] == [["7", "AEUS"], ["7", "Random"]]
    with open(tmp_path / "fig1" / "results.csv", "a") as f:
        f.write("AEUS,3,0,1,0.5,0.5\n")  # a duplicate row
    with pytest.raises(ValueError, match="appears twice"):
        tables.load_fig1(str(tmp_path / "fig1"))


def test_best_rules_block_pairs_runs_and_matches_plain_python(tmp_path):
    """A ``--rules best`` block: each setting X beside 'X, best utility', run r
    with run r; the numbers recomputed here with the statistics module."""
    rng = random.Random(3)
    rows, data = [], {}
    for setting in ("mountain_car flip 0.2", "mountain_car flip 0.2, best utility"):
        value = [[float(rng.choice([1000, rng.randint(100, 400)])) for _ in range(ITERS)]
                 for _ in range(RUNS)]
        data[setting] = value
        rows += [["APRIL, x", setting, r, t + 1, value[r][t]]
                 for r in range(RUNS) for t in range(ITERS)]
    os.makedirs(tmp_path / "rob")
    _write(str(tmp_path / "rob" / "results.csv"), rows)
    page = tmp_path / "page.md"
    page.write_text("<!-- begin: pairs | rob --rules best --queries 4 12 -->\n"
                    "<!-- end: pairs -->\n", encoding="utf-8")
    assert tables.update(str(page), root=str(tmp_path)).changed == ["pairs"]
    lines = [x for x in page.read_text(encoding="utf-8").splitlines() if x.startswith("| mountain")]
    assert len(lines) == 2
    last, util = data["mountain_car flip 0.2"], data["mountain_car flip 0.2, best utility"]
    for line, q in zip(lines, (4, 12)):
        a = [last[r][q - 1] for r in range(RUNS)]
        b = [util[r][q - 1] for r in range(RUNS)]
        d = [y - x for x, y in zip(a, b)]
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[:2] == ["mountain_car flip 0.2", str(q)]
        for cell, xs in zip(cells[2:5], (a, b, d)):
            mean, se = (float(v) for v in cell.split(" ± "))
            assert math.isclose(mean, statistics.mean(xs), rel_tol=5e-3, abs_tol=1e-9)  # 3 digits
            assert math.isclose(se, statistics.stdev(xs) / math.sqrt(RUNS), rel_tol=0.05)  # 2 digits
        assert cells[5] == f"{sum(x != y for x, y in zip(a, b))}/{RUNS}"
        for cell, xs in zip(cells[6:8], (a, b)):  # at the top: fewer than 1000 steps
            assert cell == f"{sum(x < 1000 for x in xs) / RUNS:.0%}"


def test_criteria_block_pairs_aeus_with_eubo(tmp_path):
    """A ``--rules eubo`` block pairs 'X aeus' with 'X eubo' run for run (april run
    --criterion settings); recomputed here with the statistics module."""
    rng = random.Random(5)
    rows, data = [], {}
    for setting in ("0 aeus", "0 eubo", "0 thompson"):
        value = [[rng.uniform(0.0, 3.0) for _ in range(ITERS)] for _ in range(RUNS)]
        data[setting] = value
        rows += [["APRIL", setting, r, t + 1, value[r][t]] for r in range(RUNS) for t in range(ITERS)]
    os.makedirs(tmp_path / "crit")
    _write(str(tmp_path / "crit" / "results.csv"), rows)
    page = tmp_path / "page.md"
    page.write_text("<!-- begin: e | crit --rules eubo --queries 3 -->\n<!-- end: e -->\n"
                    "<!-- begin: t | crit --rules thompson --queries 3 -->\n<!-- end: t -->\n",
                    encoding="utf-8")
    assert tables.update(str(page), root=str(tmp_path)).changed == ["e", "t"]
    text = page.read_text(encoding="utf-8")
    assert "| setting | queries | aeus | eubo | eubo − aeus | runs differing |" in text
    assert "| setting | queries | aeus | thompson | thompson − aeus | runs differing |" in text
    for name in ("eubo", "thompson"):
        block = text.split(f"begin: {name[0]} |")[1]
        line = next(x for x in block.splitlines() if x.startswith("| 0 | 3 |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        a = [data["0 aeus"][r][2] for r in range(RUNS)]
        d = [data[f"0 {name}"][r][2] - a[r] for r in range(RUNS)]
        mean, se = (float(v) for v in cells[4].split(" ± "))
        assert math.isclose(mean, statistics.mean(d), rel_tol=5e-3, abs_tol=1e-9)
        assert math.isclose(se, statistics.stdev(d) / math.sqrt(RUNS), rel_tol=0.05)


def test_a_selection_block_shows_each_rules_mean_and_success(tmp_path):
    folder = tmp_path / "sel"
    folder.mkdir()
    rows = [("mc", 10, "oracle", 120.0, 1.0), ("mc", 10, "held", 415.96, 0.6667),
            ("mc", 40, "oracle", 110.0, 1.0), ("mc", 40, "held", 200.0, 0.95)]
    with open(folder / "selection.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["setting", "queries", "rule", "runs", "mean", "success"])
        for s, t, rule, m, ok in rows:
            w.writerow([s, t, rule, 21, m, ok])
    page = tmp_path / "page.md"
    page.write_text("<!-- begin: sel | sel/selection.csv -->\n<!-- end: sel -->\n", encoding="utf-8")
    assert tables.update(str(page), root=str(tmp_path)).changed == ["sel"]
    text = page.read_text(encoding="utf-8")
    assert "| setting | queries | oracle | held |" in text
    assert "| mc | 10 | 120 (100%) | 416 (67%) |" in text and "| mc | 40 | 110 (100%) | 200 (95%) |" in text

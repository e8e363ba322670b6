"""The remedies study's reading of its records: values at an answer count, paired tables."""

import numpy as np
import pytest

from april_jax.studies import diagnosis, remedies


def _record(rng, runs, queries, answers=None):
    d = {c: rng.normal(size=(runs, queries)) for c in ("shown", "expected", "new_score",
                                                       "old_score")}
    d["success"] = (rng.random((runs, queries)) < 0.5).astype(float)
    d["answers"] = (np.tile(np.arange(1, queries + 1), (runs, 1)) if answers is None
                    else answers)
    for c in ("answer_yes", "truth_yes", "promoted"):
        d[c] = rng.random((runs, queries)) < 0.5
    d.update(diagnosis.classify(d["promoted"], d["new_score"], d["old_score"], d["answer_yes"],
                                d["truth_yes"]))
    return d


def test_value_at_takes_the_last_query_within_the_answers_against_a_plain_loop():
    rng = np.random.default_rng(0)
    answers = np.cumsum(rng.integers(1, 4, size=(5, 12)), axis=1)
    answers[:, -1] = np.maximum(answers[:, -1], 20)
    d = _record(rng, 5, 12, answers)
    for a in (1, 3, 10, 20):
        got = remedies.value_at(d, a)
        for r in range(5):
            within = [t for t in range(12) if answers[r, t] <= a]
            want = d["expected"][r, within[-1]] if within else np.nan
            np.testing.assert_equal(got[r], want)
    with pytest.raises(ValueError, match="stop before 21 answers"):
        remedies.value_at(d, 21)


def test_paired_tables_show_each_variants_paired_difference(tmp_path):
    from april_jax.studies import tables

    rng = np.random.default_rng(1)
    paper = _record(rng, 4, 40)
    other = _record(rng, 4, 40, np.tile(np.arange(2, 82, 2), (4, 1)))  # two answers a query
    folder = tmp_path / "results" / "remedies"
    folder.mkdir(parents=True)
    diagnosis.write(str(folder / "diagnosis.csv"),
                    {"cancer 0.1 / paper": paper, "cancer 0.1 / evidence": other})
    text = remedies.paired_tables(str(folder), at=[10, 20, 40])
    # Written out: at 20 answers the evidence runs are at query 10, the paper's at 20.
    diff = other["expected"][:, 9] - paper["expected"][:, 19]
    se = diff.std(ddof=1) / 2
    assert f"{other['expected'][:, 9].mean():.4g} ({diff.mean():+.3g} ± {se:.2g})" in text
    assert f"| **paper** | {paper['expected'][:, 9].mean():.4g} |" in text
    assert "| 2.00 |" in text and "| 1.00 |" in text  # answers per query
    # The worst later − earlier change of the paper's curve, in paired standard errors.
    worst = -np.inf
    for a in range(10, 41):
        for b in range(a + 1, 41):
            x = paper["expected"][:, b - 1] - paper["expected"][:, a - 1]
            worst = max(worst, x.mean() / (x.std(ddof=1) / 2))
    assert f"| {worst:+.1f} |" in text.splitlines()[4]
    page = tmp_path / "page.md"
    page.write_text("<!-- begin: rem | results/remedies/diagnosis.csv --paired --queries 10 40 -->"
                    "\n<!-- end: rem -->\n")
    res = tables.update(str(page), root=str(tmp_path))
    assert res.changed == ["rem"] and "**cancer 0.1** (4 runs, paired seeds)" in page.read_text()
    with pytest.raises(ValueError, match="not in"):
        remedies.paired_tables(str(folder), ["mountain_car"])
    # The repository keeps a large file compressed: the gzip copy alone reads the same.
    import gzip
    raw = (folder / "diagnosis.csv").read_bytes()
    (folder / "diagnosis.csv.gz").write_bytes(gzip.compress(raw, mtime=0))
    (folder / "diagnosis.csv").unlink()
    assert remedies.paired_tables(str(folder), at=[10, 20, 40]) == text


def test_the_figure_draws_every_setting(tmp_path):
    pytest.importorskip("matplotlib")
    rng = np.random.default_rng(2)
    diagnosis.write(str(tmp_path / "diagnosis.csv"),
                    {"cancer 0.1 / paper": _record(rng, 3, 12),
                     "cancer 0.1 / fresh+expected": _record(rng, 3, 12),
                     "mountain_car / paper": _record(rng, 3, 12)})
    path = remedies.plot(str(tmp_path))
    assert path.endswith("remedies.png") and (tmp_path / "remedies.png").stat().st_size > 1000
    # The note on fresh variants follows the settings shown, not the whole file.
    assert "two new trajectories" in remedies.paired_tables(str(tmp_path), ["cancer 0.1"], [10])
    assert "two new trajectories" not in remedies.paired_tables(str(tmp_path), ["mountain_car"],
                                                                [10])

"""The diagnosis study (april_jax.studies.diagnosis): the loop it drives is APRIL's,
and its counts of wrong promotions and their survival are right."""


import jax
import numpy as np
import pytest
from close import assert_close_f32
from tiny_env import Reach, ScoredReach

from april_jax.driver import drive
from april_jax.methods.experts import NoisyExpert
from april_jax.studies import diagnosis
from april_jax.studies import paper as studies

ENV = ScoredReach()
PARAMS = ENV.default_params()


def test_it_drives_the_loop_that_drive_drives_and_sees_the_flips():
    expert = NoisyExpert(ENV, 0.3)
    d = diagnosis.diagnose(ENV, PARAMS, expert=expert, runs=3, queries=6, seed=1, budget=42)
    method = studies.make_method("april", ENV, 6, budget=42, expert=expert)
    res = drive(method, jax.random.key(1), PARAMS, 3, 6, progress=False, devices=1)
    # Another program (propose, answer and update jitted apart), the same maths.
    assert_close_f32(d["expected"], res.value)
    assert d["shown"].shape == d["promoted"].shape == (3, 6)
    flipped = d["answer_yes"] != d["truth_yes"]
    assert flipped.any()  # 18 answers at p = 0.3: P(no flip) = 0.7**18 < 0.002
    # A deterministic env: a policy's evaluation is its demonstration, so a right answer
    # about the shown pair is right about the policies and every wrong promotion is a flip.
    assert_close_f32(d["shown"], d["expected"])
    assert not np.any(d["cause"] == 1)
    assert np.all((d["cause"] == 2) == d["wrong"]) and np.all(d["wrong"] <= flipped)


def test_classify_against_a_plain_loop():
    rng = np.random.default_rng(0)
    shape = (4, 9)
    promoted, answer, truth = (rng.random(shape) < 0.5 for _ in range(3))
    new, old = rng.normal(size=shape), rng.normal(size=shape)
    got = diagnosis.classify(promoted, new, old, answer, truth)
    for r in range(shape[0]):
        for t in range(shape[1]):
            wrong = bool(promoted[r, t]) and new[r, t] < old[r, t]
            assert got["wrong"][r, t] == wrong
            assert got["missed"][r, t] == (not promoted[r, t] and new[r, t] > old[r, t])
            assert got["cause"][r, t] == (0 if not wrong else 2 if answer[r, t] != truth[r, t] else 1)


def test_survival_counts_a_reign_to_the_next_promotion_or_the_end():
    promoted = np.array([[1, 0, 0, 1, 0, 1, 0],
                         [0, 1, 0, 0, 0, 0, 0]], bool)
    wrong = np.array([[1, 0, 0, 0, 0, 1, 0],
                      [0, 1, 0, 0, 0, 0, 0]], bool)
    length, censored = diagnosis.survival(promoted, wrong)
    assert length.tolist() == [3, 2, 6]  # queries 1-3; 6-7 (to the end); 2-7
    assert censored.tolist() == [False, True, True]


def test_a_bad_setting_is_named():
    with pytest.raises(ValueError, match="starts with cancer"):
        diagnosis.parse_setting("reach 0.1")
    with pytest.raises(ValueError, match="no dynamics noise"):
        diagnosis.parse_setting("mountain_car 0.1")
    with pytest.raises(ValueError, match="one swarm target at most"):
        diagnosis.parse_setting("swarm dispersion aggregation")
    with pytest.raises(ValueError, match="applies to the swarm only"):
        diagnosis.parse_setting("cancer dispersion")
    with pytest.raises(ValueError, match="needs score"):
        diagnosis.diagnose(Reach(), PARAMS, runs=1, queries=1)


def test_a_swarm_setting_names_its_target_and_gets_the_swarm_studys_buffer():
    for text, target in (("swarm", "aggregation"), ("swarm dispersion", "dispersion")):
        env, _, expert = diagnosis.parse_setting(text)
        assert (env.name, env.target, expert) == ("swarm", target, None)
        assert diagnosis.capacity_for(env) == studies.SWARM_CAPACITY == 256
    env, _, _ = diagnosis.parse_setting("cancer 0.1")
    assert diagnosis.capacity_for(env) is None


def test_its_csv_reads_back_and_renders_as_a_generated_block(tmp_path):
    from april_jax.studies import tables

    rng = np.random.default_rng(1)
    d = {c: rng.normal(size=(3, 5)) for c in ("shown", "expected", "new_score", "old_score")}
    d["success"] = rng.random((3, 5))
    d["answers"] = np.cumsum(rng.integers(1, 4, size=(3, 5)), axis=1)
    for c in ("answer_yes", "truth_yes", "promoted"):
        d[c] = rng.random((3, 5)) < 0.5
    d.update(diagnosis.classify(d["promoted"], d["new_score"], d["old_score"], d["answer_yes"],
                                d["truth_yes"]))
    folder = tmp_path / "results" / "diagnosis"
    folder.mkdir(parents=True)
    diagnosis.write(str(folder / "diagnosis.csv"), {"cancer 0.1": d})
    back = diagnosis.read(str(folder))["cancer 0.1"]
    for c in diagnosis.COLUMNS:
        np.testing.assert_allclose(back[c], d[c], rtol=1e-5)  # written with 6 significant digits
    page = tmp_path / "page.md"
    page.write_text('<!-- begin: diag | results/diagnosis/diagnosis.csv --settings "cancer 0.1" '
                    '--queries 2 5 -->\n<!-- end: diag -->\n')
    res = tables.update(str(page), root=str(tmp_path))
    assert res.changed == ["diag"] and res.missing == []
    text = page.read_text()
    assert "**cancer 0.1** (3 runs)" in text and "| 5 |" in text and "| 2 |" in text
    promotions = d["promoted"][:, :5].sum(axis=1).mean()
    assert f"| {promotions:.2f} |" in text
    # A file written before the answers and success columns reads back with one answer per query.
    old = [c for c in diagnosis.COLUMNS if c not in ("answers", "success")]
    lines = (folder / "diagnosis.csv").read_text().splitlines()
    head = lines[0].split(",")
    keep = [head.index(c) for c in ["setting", "run", "iteration", *old]]
    (folder / "diagnosis.csv").write_text(
        "\n".join(",".join(line.split(",")[i] for i in keep) for line in lines) + "\n")
    back = diagnosis.read(str(folder))["cancer 0.1"]
    np.testing.assert_array_equal(back["answers"], np.tile(np.arange(1, 6), (3, 1)))
    assert "success" not in back

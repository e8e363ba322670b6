"""A person as the expert: sessions, the log, resume, replay, fallible experts.

In-process tests drive :class:`april_jax.person.session.Session` on the tiny
Reach env with scripted answers; the end-to-end tests run ``april
interactive`` / ``april replay`` as a user would, through piped stdin and
through a pseudo-terminal, on mountain car with a small self-training budget.
"""

import dataclasses
import io
import json
import os
import select
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from close import assert_close_f32
from tiny_env import Reach

import april_jax
import envs
from april_jax import person as ia
from april_jax.core.es import ESConfig
from april_jax.methods.experts import BoltzmannExpert, EmulatedExpert, NoisyExpert
from april_jax.methods.loop import APRILConfig
from april_jax.person.log import outcome_dict, same_outcome

ENV = Reach()
PARAMS = ENV.default_params()
CONFIG = APRILConfig(es=ESConfig(budget=62))
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


# Every in-process session has the same archive (room for ITERATIONS answers), so the tests
# share its compiled programs; a test that wants fewer answers passes ``run(iterations=k)``.
ITERATIONS = 8


def _session(path, iterations=ITERATIONS, seed=3, **kw):
    return ia.Session(ENV, PARAMS, str(path), seed=seed, iterations=iterations, config=CONFIG,
                      notify=kw.pop("notify", lambda m: None), **kw)


def _person(answers: str):
    out = io.StringIO()
    return ia.TerminalExpert(stdin=io.StringIO(answers), stdout=out, png=None), out


def _leaves(state):
    out = []
    for x in jax.tree.leaves(state):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x = jax.random.key_data(x)
        out.append(np.asarray(x))
    return out


def _assert_same_state(a, b):
    for x, y in zip(_leaves(a), _leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def _records(path):
    with open(path) as f:
        return [json.loads(line) for line in f]


# ----- the session and its log ----------------------------------------------

def test_a_session_with_an_emulated_expert_is_the_batched_run(tmp_path):
    # The same expert interface: the interactive pipeline with the emulated
    # expert is run 0 of april_jax.run with the same seed. The session's three
    # jitted pieces and the run's one step are two programs: to float32
    # reordering (another answer or accepted offspring would move them by far more).
    s = _session(tmp_path / "log.jsonl")
    assert s.run(ia.EmulatedAnswers(EmulatedExpert(ENV))) == "done"
    res = april_jax.run(ENV, CONFIG, key=3, runs=1, iterations=ITERATIONS, progress=False)
    assert_close_f32(s.state.archive.theta, res.state.archive.theta)
    assert_close_f32(s.state.archive.ranking.alpha, res.state.archive.ranking.alpha)
    assert_close_f32(np.asarray([r["value"] for r in s.answers]), res.value[0])
    recs = _records(tmp_path / "log.jsonl")
    assert recs[0]["type"] == "session" and recs[0]["seed"] == 3 and recs[0]["env"] == "reach"
    assert [r["iteration"] for r in recs[1:]] == list(range(1, 9))
    assert all(r["expert"] == "emulated" and r["answer"] in "yn" for r in recs[1:])
    # Each logged answer is the emulated expert's verdict on the logged outcomes.
    for r in recs[1:]:
        better = r["outcome"]["distance"] < r["best_outcome"]["distance"]
        assert (r["answer"] == "y") == better


def test_terminal_expert_reasks_on_bad_keys_and_logs_every_answer(tmp_path):
    expert, out = _person("y\nmaybe\n\nN\nskip\nyes\n")
    s = _session(tmp_path / "log.jsonl")
    assert s.run(expert, iterations=4) == "done"
    text = out.getvalue()
    assert text.count("'maybe' is not an answer") == 1 and text.count("'' is not an answer") == 1
    assert text.count("--- query") == 4 and "query 4 of 4" in text
    assert [r["answer"] for r in _records(tmp_path / "log.jsonl")[1:]] == ["y", "n", "s", "y"]
    assert all(r["expert"] == "person" and r["seconds"] >= 0
               for r in _records(tmp_path / "log.jsonl")[1:])


def test_quit_and_resume_is_the_uninterrupted_session(tmp_path):
    script = ["y", "n", "s", "y", "n", "n"]
    whole = _session(tmp_path / "whole.jsonl")
    shown = []
    whole.run(_person("\n".join(script) + "\n")[0], iterations=6,
              on_query=lambda q: shown.append(q.new.candidate))

    first = _session(tmp_path / "split.jsonl")
    assert first.run(_person("y\nn\ns\nq\n")[0]) == "quit"
    assert first.done == 3 and len(_records(tmp_path / "split.jsonl")) == 4
    resumed = _session(tmp_path / "split.jsonl")
    assert resumed.done == 3
    _assert_same_state(resumed.state, first.state)  # same archive, bit for bit
    seen = []
    assert resumed.run(_person("y\nn\nn\n")[0], iterations=6,
                       on_query=lambda q: seen.append(q.new.candidate)) == "done"
    assert seen == shown[3:]  # the same next candidates
    _assert_same_state(resumed.state, whole.state)
    strip = lambda recs: [{k: v for k, v in r.items() if k not in ("time", "seconds", "created")}  # noqa: E731
                          for r in recs]
    assert strip(_records(tmp_path / "split.jsonl")) == strip(_records(tmp_path / "whole.jsonl"))


def test_end_of_input_keeps_the_answers_given(tmp_path):
    s = _session(tmp_path / "log.jsonl")
    with pytest.raises(EOFError):
        s.run(_person("n\ny\n")[0])
    assert [r["answer"] for r in _records(tmp_path / "log.jsonl")[1:]] == ["n", "y"]
    assert _session(tmp_path / "log.jsonl").done == 2


def test_skip_learns_nothing_but_moves_to_a_new_candidate(tmp_path):
    s = _session(tmp_path / "log.jsonl")
    q1 = s.query()
    before = s.state
    s.answer(q1, "s")
    after = s.state
    for name in ("archive", "best_outcome", "queries", "eval_key"):
        _assert_same_state(getattr(before, name), getattr(after, name))
    assert not np.array_equal(jax.random.key_data(before.key), jax.random.key_data(after.key))
    assert s.query().new.candidate != q1.new.candidate
    rec = _records(tmp_path / "log.jsonl")[1]
    assert rec["answer"] == "s" and rec["value"] is None


def test_a_failed_write_changes_nothing_and_a_retry_logs_once(tmp_path, monkeypatch):
    """The log line is written (and fsynced) before the session takes the
    answer: a disk that fails mid-line leaves the session and the log as they
    were, and answering the same query again logs it once."""
    from april_jax.person import log as plog

    path = tmp_path / "log.jsonl"
    s = _session(path)
    s.answer(s.query(), "y")
    q = s.query()
    state, best, text = s.state, s.best, path.read_bytes()

    def full_disk(p, line):
        with open(p, "a") as f:
            f.write(line[:25])  # part of the line reaches the file, then the write fails
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(plog, "append_line", full_disk)
    with pytest.raises(OSError, match="No space"):
        s.answer(q, "n")
    _assert_same_state(s.state, state)
    assert s.done == 1 and len(s.history) == 1 and s.best is best
    assert path.read_bytes() == text  # the partial line was cut off again
    monkeypatch.undo()
    rec = s.answer(q, "n")
    assert [r["iteration"] for r in _records(path)[1:]] == [1, 2] and rec["answer"] == "n"
    whole = _session(tmp_path / "whole.jsonl")
    whole.answer(whole.query(), "y")
    whole.answer(whole.query(), "n")
    _assert_same_state(s.state, whole.state)  # the answer was applied once
    _assert_same_state(_session(path).state, s.state)


def test_replay_rebuilds_the_archive_and_the_learned_utility(tmp_path):
    s = _session(tmp_path / "log.jsonl")
    s.run(ia.EmulatedAnswers(EmulatedExpert(ENV)))
    rep = ia.replay(str(tmp_path / "log.jsonl"), env=ENV, params=PARAMS, config=CONFIG)
    _assert_same_state(rep.session.state, s.state)
    assert rep.session.mismatches == []
    assert rep.agreement == 1.0 and rep.counts["y"] + rep.counts["n"] == 8
    # The learned utility ranks the best demonstration above every loser it beat.
    ranking = jax.tree.map(lambda x: x[0], s.state.archive.ranking)
    best = int(ranking.best)
    assert rep.utility.shape == (int(ranking.count),)
    assert np.all(rep.utility[best] >= rep.utility - 1e-6)
    # Against RankSVM solved afresh: the constraints rebuilt by hand from the
    # log's answers (docs/design.md §1: "y" puts the new demonstration above the best,
    # which it replaces), problem (P) solved by cvxpy in float64. The archive's
    # solve stops at a duality gap g <= tol·F, so ‖w − w*‖ <= sqrt(2·tol·F)
    # and each utility is off by at most ‖u_i‖ times that.
    u = np.asarray(ranking.u, np.float64)[:int(ranking.count)]
    answers = [r["answer"] for r in _records(tmp_path / "log.jsonl")[1:]]
    rows, champion = [], 0
    for i, answer in enumerate(answers, start=1):
        if np.array_equal(u[i], u[champion]):
            continue  # a duplicate of the best adds no constraint
        rows.append(u[i] - u[champion] if answer == "y" else u[champion] - u[i])
        champion = i if answer == "y" else champion
    assert champion == best and len(rows) == int(ranking.n_constraints)
    cp = pytest.importorskip("cvxpy")
    w = cp.Variable(u.shape[1])
    hinge = cp.sum(cp.pos(1 - np.array(rows) @ w))
    problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(w) + 100.0 * hinge))
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    from april_jax.ranking.ranksvm import DEFAULT_TOL
    bound = np.linalg.norm(u, axis=1) * np.sqrt(2 * (DEFAULT_TOL + 1e-5) * problem.value)
    assert np.all(np.abs(rep.utility - u @ w.value) <= bound), (rep.utility, u @ w.value, bound)
    assert "8 answers" in rep.summary() and "100%" in rep.summary()


def test_replay_with_a_flipping_expert_disagrees_every_time(tmp_path):
    s = _session(tmp_path / "log.jsonl")
    s.run(ia.EmulatedAnswers(NoisyExpert(ENV, 1.0), name="flip=1"), iterations=5)
    rep = ia.replay(str(tmp_path / "log.jsonl"), env=ENV, params=PARAMS, config=CONFIG)
    assert rep.agreement == 0.0


# ----- a damaged or foreign log --------------------------------------------

def test_a_corrupted_last_line_is_moved_aside_and_earlier_answers_kept(tmp_path):
    path = tmp_path / "log.jsonl"
    s = _session(path)
    s.run(_person("y\nn\nq\n")[0])
    with open(path, "a") as f:
        f.write('{"type": "answer", "iteration": 3, "ans')
    messages = []
    resumed = _session(path, notify=messages.append)
    assert resumed.done == 2
    _assert_same_state(resumed.state, s.state)
    assert len(messages) == 1 and "line 4" in messages[0] and "2 answer(s)" in messages[0]
    assert (tmp_path / "log.jsonl.bad").read_text().startswith('{"type": "answer", "iteration": 3')
    assert len(_records(path)) == 3  # the log is whole again, and appendable
    resumed.run(_person("n\n")[0], iterations=3)
    assert [r["answer"] for r in _records(path)[1:]] == ["y", "n", "n"]


def test_a_corrupted_middle_line_is_an_error_naming_it(tmp_path):
    path = tmp_path / "log.jsonl"
    _session(path).run(_person("y\nn\nq\n")[0])
    lines = path.read_text().splitlines()
    lines[1] = lines[1][:40]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ia.LogError, match="line 2"):
        _session(path)
    lines[1] = json.dumps({**json.loads(lines[2]), "iteration": 1, "answer": "maybe"})
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ia.LogError, match="answer must be one of"):
        ia.read_log(str(path))


def test_a_log_of_another_session_is_refused(tmp_path):
    path = tmp_path / "log.jsonl"
    _session(path).run(_person("y\nq\n")[0])
    with pytest.raises(ia.LogError, match="seed"):
        _session(path, seed=4)
    with pytest.raises(ia.LogError, match="config"):
        ia.Session(ENV, PARAMS, str(path), seed=3, iterations=ITERATIONS,
                   config=APRILConfig(es=ESConfig(budget=82)))
    recs = _records(path)
    recs[1]["theta"][0] += 1.0
    path.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    with pytest.raises(ia.LogError, match="candidate id"):
        _session(path)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="iterations must be an integer >= 1"):
        ia.Session(ENV, PARAMS, "/nonexistent/x.jsonl", iterations=0)
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        ia.Session(ENV, PARAMS, "/nonexistent/x.jsonl", seed=-1)
    with pytest.raises(ia.LogError, match="cannot read"):
        ia.read_log("/nonexistent/x.jsonl")


# ----- fallible experts and the view ---------------------------------------

def _mc_outcome(steps):
    return envs.MountainCarOutcome(jnp.bool_(True), jnp.int32(steps), jnp.float32(0.5))


def test_boltzmann_expert_follows_the_logistic_law():
    env, params = envs.make("mountain_car")
    keys = jax.random.split(jax.random.key(0), 20000)
    for beta, d in ((20.0, 20), (20.0, -40), (5.0, 0)):
        e = BoltzmannExpert(env, beta)
        p = float(jnp.mean(jax.vmap(lambda k: e(k, _mc_outcome(200 - d), _mc_outcome(200)))(keys)))
        assert abs(p - 1 / (1 + np.exp(-d / beta))) < 0.015
    # Unreached beats nothing short of the top: the score is the reference's.
    e = BoltzmannExpert(env, 1.0)
    fail = envs.MountainCarOutcome(jnp.bool_(False), jnp.int32(1000), jnp.float32(0.4))
    assert bool(e(keys[0], _mc_outcome(999), fail))
    with pytest.raises(ValueError, match="BoltzmannExpert: beta must be"):
        BoltzmannExpert(env, 0.0)
    with pytest.raises(ValueError, match="no trajectory score"):
        BoltzmannExpert(ENV, 1.0)


def test_text_plot_puts_marks_on_their_rows():
    rows = ia.text_plot([("o", np.full(10, 1.0)), ("*", np.full(10, -1.0))], width=10, height=3)
    assert rows == ["o" * 10, " " * 10, "*" * 10]
    rows = ia.text_plot([("o", np.zeros(4)), ("*", np.zeros(4))], width=8, height=3)
    assert rows[1] == "#" * 8
    ramp = ia.text_plot([("*", np.linspace(-1, 1, 5))], width=5, height=5)
    assert [r.index("*") for r in ramp] == [4, 3, 2, 1, 0]
    # A trajectory that ended early leaves the rest of the shared time axis blank.
    rows = ia.text_plot([("*", [0.0, 0.0, np.nan, np.nan])], width=8, height=3)
    assert rows[1] == "****    "


def test_the_view_shows_both_outcomes_and_a_plot_per_coordinate(tmp_path):
    s = _session(tmp_path / "log.jsonl")
    q = s.query()
    text = ia.render(q)
    assert f"query 1 of {ITERATIONS}" in text and text.count("distance") == 1
    assert text.count("sensorimotor[") == ENV.sensorimotor_dim
    assert q.new.candidate in text and s.best.candidate in text

    # The coordinates plotted are the ones the env names, under its labels.
    @dataclasses.dataclass(frozen=True)
    class Labelled(Reach):
        def sensorimotor_labels(self):
            return (("steering", 1),)

    text = ia.render(dataclasses.replace(q, env=Labelled()))
    assert "sensorimotor[" not in text and text.count("steering (scaled") == 1
    plot = text.split("steering (scaled", 1)[1].splitlines()[1:8]
    new_row = np.round((1 - q.new.sm[0, 1]) / 2 * 6)  # where step 0 of coordinate 1 is drawn
    assert plot[int(new_row)][len("  +1 |")] in "*#"


# ----- end to end: the command line ----------------------------------------

CLI = [sys.executable, "-m", "april_jax.cli.main"]
MC = ["interactive", "--env", "mountain_car", "--budget", "42", "--no-figure"]


def _env():
    env = dict(os.environ)
    env.setdefault("APRIL_JAX_CACHE", os.path.join(ROOT, ".jax_cache"))
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(args, stdin="", timeout=300):
    return subprocess.run(CLI + args, input=stdin, capture_output=True, text=True,
                          timeout=timeout, env=_env(), cwd=ROOT)


def _main(capsys, args):
    """``april ARGS`` in this process: its exit status (argparse's refusals exit)."""
    from april_jax import cli

    capsys.readouterr()
    try:
        return cli.main(args)
    except SystemExit as e:
        return e.code


def test_cli_piped_session_resume_end_of_input_and_replay(tmp_path, capsys):
    log = str(tmp_path / "mc.jsonl")
    # Sized for 4 answers from the start, so the resumed process runs the programs this
    # one compiled (the compile cache); the archive's growth on resume is the tie part's.
    r = _cli(MC + ["--log", log, "--iterations", "4"], stdin="y\nwhat\nn\n")
    assert r.returncode == 0, r.stderr
    assert "end of input: 2 answers saved" in r.stdout and "Traceback" not in r.stderr
    assert "'what' is not an answer" in r.stdout
    with open(log, "a") as f:
        f.write('{"type":"answer","iter')  # a crash mid-write
    r = _cli(MC + ["--log", log, "--iterations", "4"], stdin="equal\ns\n")
    assert r.returncode == 0, r.stderr
    assert "(resuming)" in r.stdout and "session complete: 4 answers" in r.stdout
    assert "line 4 is not a complete record" in r.stdout and os.path.exists(log + ".bad")
    assert [x["answer"] for x in _records(log)[1:]] == ["y", "n", "e", "s"]
    r = _cli(["replay", log, "--json", str(tmp_path / "summary.json")])
    assert r.returncode == 0, r.stderr
    assert "4 answers (1 y, 1 n, 1 equal, 1 skipped)" in r.stdout
    assert json.loads((tmp_path / "summary.json").read_text())["counts"] == {
        "y": 1, "n": 1, "e": 1, "s": 1}
    # The refusals, in this process (the console script's own entry point, as a
    # process would call it: each exits 2 before anything compiles).
    assert _main(capsys, MC + ["--log", log, "--seed", "1"]) == 2
    assert "seed" in capsys.readouterr().err
    assert _main(capsys, ["interactive", "--env", "mountain_car", "--log", log, "--expert", "flip=2"]) == 2
    assert "must be a number in [0, 1]" in capsys.readouterr().err
    fresh = str(tmp_path / "myopic.jsonl")
    assert _main(capsys, ["interactive", "--env", "mountain_car", "--log", fresh, "--expert", "gamma=0.9"]) == 2
    err = capsys.readouterr().err
    assert "gamma < 1 (Myopic)" in err and "april run" in err
    assert not os.path.exists(fresh)  # refused before any session (or log) exists
    assert _main(capsys, MC + ["--log", log, "--equal", "tie"]) == 2  # the log was written under skip
    assert "equal='tie'" in capsys.readouterr().err
    assert _main(capsys, MC + ["--log", log, "--equal", "half"]) == 2
    assert "invalid choice: 'half'" in capsys.readouterr().err

    # --equal tie is logged, and the same session resumes without the flag
    tie = str(tmp_path / "tie.jsonl")
    r = _cli(MC + ["--log", tie, "--iterations", "1", "--equal", "tie"], stdin="e\n")
    assert r.returncode == 0, r.stderr
    assert "equal='tie'" in _records(tie)[0]["config"]
    r = _cli(MC + ["--log", tie, "--iterations", "2"], stdin="y\n")
    assert r.returncode == 0, r.stderr
    assert "(resuming)" in r.stdout and "session complete: 2 answers" in r.stdout
    assert "the archive grows from 1 to 2 answers" in r.stdout + r.stderr
    assert [x["answer"] for x in _records(tie)[1:]] == ["e", "y"]


_ON_A_TTY = (
    "import fcntl, os, signal, sys, termios\n"
    # A shell without job control starts background jobs with SIGINT ignored,
    # and children inherit that; a terminal's Ctrl-C must reach this one.
    "signal.signal(signal.SIGINT, signal.SIG_DFL)\n"
    "os.setsid()\n"
    "fcntl.ioctl(0, termios.TIOCSCTTY, 0)  # the pty becomes the controlling terminal\n"
    "os.execv(sys.executable, [sys.executable, '-m', 'april_jax.cli.main', *sys.argv[1:]])\n")


def _pty_session(args, keys, timeout=300):
    """Run the CLI on a pseudo-terminal; send each key once its prompt is shown."""
    master, slave = os.openpty()
    proc = subprocess.Popen([sys.executable, "-c", _ON_A_TTY, *args], stdin=slave,
                            stdout=slave, stderr=slave, env=_env(), cwd=ROOT)
    os.close(slave)
    out, sent = b"", 0
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 1.0)
            if ready:
                try:
                    chunk = os.read(master, 65536)
                except OSError:  # EIO: the child closed the terminal
                    break
                if not chunk:
                    break
                out += chunk
            elif proc.poll() is not None:
                break  # exited, and nothing left to read
            if sent < len(keys) and out.count(b"[q]uit: ") > sent:
                os.write(master, keys[sent])
                sent += 1
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    return rc, out.decode("utf-8", "replace")


def test_cli_on_a_terminal_bad_key_quit_resume_and_ctrl_c(tmp_path):
    log = str(tmp_path / "tty.jsonl")
    rc, out = _pty_session(MC + ["--log", log, "--iterations", "4"], [b"x\n", b"y\n", b"q\n"])
    assert rc == 0 and "'x' is not an answer" in out, out[-2000:]
    assert "quit: 1 answer saved" in out
    shown = out.rsplit("--- query 2 of 4: new candidate ", 1)[1][:8]
    rc, out = _pty_session(MC + ["--log", log], [b"n\n", b"\x03"])
    assert rc == 0 and "Traceback" not in out, out[-2000:]
    assert f"--- query 2 of 4: new candidate {shown}" in out  # the same next candidate
    assert "interrupted: 2 answers saved" in out
    assert [x["answer"] for x in _records(log)[1:]] == ["y", "n"]


def test_a_log_from_before_the_best_rule_still_resumes(tmp_path):
    """Logs written before APRILConfig had ``best`` carry a config repr without
    it: they were written under ``best='last_winner'`` and resume under it,
    and only under it."""
    path = tmp_path / "log.jsonl"
    _session(path).run(_person("y\nq\n")[0])
    recs = _records(path)
    assert ", best='last_winner'" in recs[0]["config"]
    recs[0]["config"] = recs[0]["config"].replace(", best='last_winner'", "")
    path.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    assert _session(path).done == 1
    with pytest.raises(ia.LogError, match="config"):
        ia.Session(ENV, PARAMS, str(path), seed=3, iterations=ITERATIONS,
                   config=dataclasses.replace(CONFIG, best="utility"))
    # Nor did logs from before issue 28's options carry those (their defaults then).
    later = (", best_rollouts=None, champion='stored', promotion='answer', promotion_alpha=0.1,"
             " max_asks=3, bayes_factor=3.0")
    assert later in recs[0]["config"]
    recs[0]["config"] = recs[0]["config"].replace(later, "")
    path.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    assert _session(path).done == 1
    with pytest.raises(ia.LogError, match="config"):
        ia.Session(ENV, PARAMS, str(path), seed=3, iterations=ITERATIONS,
                   config=dataclasses.replace(CONFIG, bayes_factor=20.0))


def test_outcomes_with_array_fields_are_logged_as_lists():
    """An adapter's outcome holds its final observation (an array): it is
    logged as a list and compared element by element on resume."""
    from typing import NamedTuple

    class Out(NamedTuple):
        ret: jax.Array
        done: jax.Array
        final_obs: jax.Array

    out = Out(jnp.float32(9.5), jnp.bool_(True), jnp.asarray([0.25, -1.5, 3.0], jnp.float32))
    logged = json.loads(json.dumps(outcome_dict(out)))
    assert logged == {"ret": 9.5, "done": True, "final_obs": [0.25, -1.5, 3.0]}
    assert same_outcome(logged, outcome_dict(out))
    moved = outcome_dict(out._replace(final_obs=jnp.asarray([0.25, -1.5, 3.1])))
    assert not same_outcome(logged, moved)
    assert not same_outcome(logged, {**logged, "final_obs": [0.25, -1.5]})

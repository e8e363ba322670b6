"""``april web`` at the HTTP level: the token, answers taken once, progress, kill -9.

In-process tests drive the Starlette app with its TestClient on mountain car
with a small self-training budget (the settings of ``april web --env
mountain_car --budget 22 --iterations 4``, so every test here, the browser
tests and the ``april web`` subprocesses share one set of compiled programs
through the persistent cache); the last test runs ``april web`` itself under
uvicorn, kills it with SIGKILL between answers and restarts it.
"""

import dataclasses
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
from close import assert_close_f32

pytest.importorskip("starlette")
pytest.importorskip("httpx")

import envs  # noqa: E402
from april_jax import person as ia  # noqa: E402
from april_jax.core.es import ESConfig  # noqa: E402
from april_jax.methods.loop import APRILConfig  # noqa: E402
from april_jax.person import views as web_views  # noqa: E402
from april_jax.person import web  # noqa: E402

with warnings.catch_warnings():
    # starlette 1.x asks for its httpx fork (httpx2) for the TestClient and
    # warns when it runs on httpx, which still works (the [test] extra installs httpx).
    from starlette.exceptions import StarletteDeprecationWarning
    warnings.simplefilter("ignore", StarletteDeprecationWarning)
    from starlette.testclient import TestClient  # noqa: E402
from tiny_env import Reach  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BUDGET, ITERATIONS, SEED = 22, 4, 0
CONFIG = APRILConfig(es=ESConfig(budget=BUDGET))
TOKEN = "test-token-0123456789"
STRIP = ("time", "seconds", "created")


def records(path):
    with open(path) as f:
        return [json.loads(line) for line in f]


def stripped(path):
    """The log without its wall-clock fields: what must match bit for bit."""
    return [{k: v for k, v in r.items() if k not in STRIP} for r in records(path)]


def mountain_car_session(log, iterations=ITERATIONS):
    env, params = envs.make("mountain_car")
    return ia.Session(env, params, str(log), seed=SEED, iterations=iterations, config=CONFIG,
                      notify=lambda m: None)


def wait_for(client_get, status, timeout=300.0):
    """Poll ``/api/state`` until its status is ``status``; return the state."""
    t0 = time.monotonic()
    while True:
        st = client_get()
        if st["status"] == status:
            return st
        assert st["status"] in ("training", "query"), st.get("error")
        assert time.monotonic() - t0 < timeout, f"no {status!r} within {timeout} s: {st}"
        time.sleep(0.05)


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    log = tmp_path_factory.mktemp("web") / "log.jsonl"
    page = web.WebSession(mountain_car_session(log), ITERATIONS)
    page.start()
    client = TestClient(web.make_app(page, TOKEN), headers={"X-April-Token": TOKEN})
    get = lambda: client.get("/api/state").json()  # noqa: E731
    return client, get, log


# ----- safety ---------------------------------------------------------------

def test_every_request_needs_the_token(served):
    client, get, _ = served
    bare = TestClient(client.app)
    for method, path in (("GET", "/"), ("GET", "/app.js"), ("GET", "/style.css"),
                         ("GET", "/api/state"), ("GET", "/api/events"),
                         ("POST", "/api/answer"), ("POST", "/api/stop"), ("GET", "/nothing")):
        for headers, params in (({}, {}), ({"X-April-Token": "wrong"}, {}),
                                ({}, {"token": TOKEN[:-1]})):
            r = bare.request(method, path, headers=headers, params=params)
            assert r.status_code == 403, (method, path, headers, params)
            assert "token" in r.text
    assert bare.get("/api/state", params={"token": TOKEN}).status_code == 200
    page = bare.get("/", params={"token": TOKEN})
    assert page.status_code == 200 and f'content="{TOKEN}"' in page.text
    assert page.headers["referrer-policy"] == "no-referrer"
    assert "default-src 'none'" in page.headers["content-security-policy"]
    # Offline: the page loads nothing from elsewhere.
    for name in web.STATIC:
        text = client.get("/" + ("" if name == "index.html" else name)).text
        assert "http://" not in text and "https://" not in text and "//cdn" not in text


def test_no_request_names_a_file(served):
    client, _, _ = served
    for path in ("/web_static/app.js", "/static/app.js", "/../interactive.py", "/web.py",
                 "/%2e%2e/web.py"):
        assert client.get(path).status_code == 404, path


# ----- answers ----------------------------------------------------------------

def test_an_answer_is_taken_once_and_stale_ids_get_409(served):
    client, get, log = served
    st = wait_for(get, "query")
    q = st["query"]
    assert q["id"] == f"{q['iteration']}-{q['new']['candidate']}"
    assert st["answers"] == 0 and len(records(log)) == 1
    r = client.post("/api/answer", json={"id": q["id"], "answer": "y"})
    assert r.status_code == 200 and r.json()["duplicate"] is False
    assert len(records(log)) == 2  # written before the response
    # A double submit, a second tab with another answer: the first answer's result.
    for again in ("y", "n"):
        d = client.post("/api/answer", json={"id": q["id"], "answer": again})
        assert d.status_code == 200
        assert d.json() == {**r.json(), "duplicate": True}
    assert len(records(log)) == 2
    rec = records(log)[1]
    assert rec["answer"] == "y" and rec["candidate"] == q["new"]["candidate"]
    # Stale or unknown ids, while training and once the next query is open.
    for state in ("training", "query"):
        if state == "query":
            nxt = wait_for(get, "query")["query"]
            assert nxt["iteration"] == 2 and nxt["best"]["iteration"] == 1  # "y": new is best
        for qid in ("2-deadbeef", "1-deadbeef", "9-" + q["new"]["candidate"], "x"):
            s = client.post("/api/answer", json={"id": qid, "answer": "n"})
            assert s.status_code == 409 and "stale or unknown" in s.json()["error"], qid
    assert len(records(log)) == 2


@pytest.mark.parametrize("body, message", [
    (b"not json", "must be a JSON object"),
    (b"[1, 2]", "must be a JSON object"),
    (b'{"answer": "y"}', "id must be the query's id"),
    (b'{"id": 3, "answer": "y"}', "id must be the query's id"),
    (b'{"id": "1-abc", "answer": "maybe"}', "answer must be one of y, n, e, s"),
    (b'{"id": "1-abc", "answer": "q"}', "answer must be one of y, n, e, s"),
    (b'{"id": "1-abc", "answer": "y", "file": "/etc/passwd"}', "unknown field(s) file"),
    (b'{"id": "' + b"x" * 5000 + b'", "answer": "y"}', "at most 4096"),
    (b"\xff\xfe", "must be a JSON object"),
])
def test_malformed_answers_get_400_with_a_message(served, body, message):
    client, _, log = served
    n = len(records(log))
    r = client.post("/api/answer", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 400 and message in r.json()["error"]
    assert len(records(log)) == n


def _post_answer(app, headers, chunks):
    """POST /api/answer straight into the ASGI app, its body from ``chunks``
    (an iterator of bytes) → (status, JSON body, chunks the app read)."""
    import asyncio

    read, sent = [0], []

    async def receive():
        chunk = next(chunks, None)
        if chunk is None:
            return {"type": "http.request", "body": b"", "more_body": False}
        read[0] += 1
        return {"type": "http.request", "body": chunk, "more_body": True}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "POST", "scheme": "http", "path": "/api/answer",
             "raw_path": b"/api/answer", "query_string": b"", "root_path": "",
             "headers": [(b"x-april-token", TOKEN.encode()),
                         (b"content-type", b"application/json"), *headers],
             "client": ("127.0.0.1", 50000), "server": ("127.0.0.1", 80)}
    asyncio.run(app(scope, receive, send))
    status = next(m["status"] for m in sent if m["type"] == "http.response.start")
    body = b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body")
    return status, json.loads(body), read[0]


def test_a_body_over_the_cap_is_refused_without_being_read(served):
    client, _, log = served
    n = len(records(log))
    endless = lambda: iter(lambda: b"x" * 1000, None)  # noqa: E731  a body that never ends
    # Its Content-Length says too much: refused before a byte is read.
    status, out, read = _post_answer(client.app, [(b"content-length", b"1000000000")], endless())
    assert status == 400 and "at most 4096" in out["error"] and read == 0
    # No length (chunked), or a length that lies: refused once the cap is passed.
    for headers in ([], [(b"content-length", b"100")]):
        status, out, read = _post_answer(client.app, headers, endless())
        assert status == 400 and "at most 4096" in out["error"] and read == 5
    # Under the cap, in many small chunks: read in full and parsed.
    body = json.dumps({"id": "1-deadbeef", "answer": "maybe"}).encode()
    status, out, read = _post_answer(client.app, [], iter([body[i:i + 3]
                                                          for i in range(0, len(body), 3)]))
    assert status == 400 and "answer must be one of" in out["error"] and read == -(-len(body) // 3)
    assert len(records(log)) == n


def test_progress_is_streamed_and_the_history_grows(served):
    client, get, log = served
    q = wait_for(get, "query")["query"]
    assert client.post("/api/answer", json={"id": q["id"], "answer": "s"}).status_code == 200
    with client.stream("GET", "/api/events") as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        events = [json.loads(line[len("data: "):]) for line in r.iter_lines()
                  if line.startswith("data: ")]
    total = 1 + CONFIG.es.generations
    assert events[-1]["status"] == "query" and events[-1]["answers"] == 2
    assert all(e["progress"]["total"] == total for e in events)
    done = [e["progress"]["done"] for e in events]
    assert done == sorted(done) and done[-1] == total
    st = get()
    assert [h["answer"] for h in st["history"]] == ["y", "s"]
    assert all(h["thumb"] and all(0 <= x <= 1 and 0 <= y <= 1 for line in h["thumb"]
                                  for x, y in line) for h in st["history"])
    assert st["history"][1]["value"] is None  # a skip learns nothing: no performance
    assert st["history"][0]["value"] == records(log)[1]["value"]


def _person(answers):
    return ia.TerminalExpert(stdin=io.StringIO("".join(a + "\n" for a in answers)),
                             stdout=io.StringIO(), png=None)


def test_the_page_session_is_the_terminal_session(served, tmp_path):
    # The page's log (answers y, s so far, then n, n) against the terminal's
    # Session given the same answers, and against a session begun in the
    # terminal, continued in the page, and finished in the terminal again:
    # the same log, bit for bit (same candidates, same outcomes).
    client, get, log = served
    while True:
        st = get()
        if st["status"] == "done":
            break
        if st["status"] == "query":
            assert client.post("/api/answer", json={"id": st["query"]["id"],
                                                    "answer": "n"}).status_code == 200
        time.sleep(0.05)
    assert "learned utility" in st["summary"] and st["query"] is None
    answers = [r["answer"] for r in records(log)[1:]]
    assert answers == ["y", "s", "n", "n"]
    assert all(r["expert"] == "person" for r in records(log)[1:])

    terminal = mountain_car_session(tmp_path / "terminal.jsonl")
    assert terminal.run(_person(answers), ITERATIONS) == "done"
    assert stripped(tmp_path / "terminal.jsonl") == stripped(log)

    mixed = tmp_path / "mixed.jsonl"
    assert mountain_car_session(mixed).run(_person(["y", "s", "q"]), ITERATIONS) == "quit"
    page = web.WebSession(mountain_car_session(mixed), ITERATIONS)
    page.start()
    c = TestClient(web.make_app(page, TOKEN), headers={"X-April-Token": TOKEN})
    q = wait_for(lambda: c.get("/api/state").json(), "query")["query"]
    assert q["id"] == f"3-{records(log)[3]['candidate']}"
    assert c.post("/api/answer", json={"id": q["id"], "answer": "n"}).status_code == 200
    assert c.post("/api/stop").json() == {"stopped": True, "answers": 3}
    assert mountain_car_session(mixed).run(_person(["n"]), ITERATIONS) == "done"
    assert stripped(mixed) == stripped(log)


def test_a_stop_just_after_an_answer_is_final(tmp_path):
    # The terminal line an answer prints comes once the next query's
    # self-training has started; a stop there must not be undone by it.
    log = tmp_path / "log.jsonl"
    page = web.WebSession(mountain_car_session(log), ITERATIONS)
    page.start()
    q = wait_for(page.state, "query")["query"]
    page.notify = lambda msg: page.stop()
    status, out = page.answer(q["id"], "y")
    assert status == 200 and out["duplicate"] is False
    page.join()
    st = page.state()
    assert st["status"] == "stopped" and st["query"] is None and st["answers"] == 1
    worker = page._worker
    page.start()  # nothing starts after a stop
    assert page._worker is worker and page.state()["status"] == "stopped"
    assert [r["answer"] for r in records(log)[1:]] == ["y"]


def test_the_same_answer_from_two_threads_at_once_is_logged_once(tmp_path):
    import threading

    log = tmp_path / "log.jsonl"
    page = web.WebSession(mountain_car_session(log), ITERATIONS)
    page.start()
    q = wait_for(page.state, "query")["query"]
    gate, results = threading.Barrier(2), []

    def submit(answer):
        gate.wait()
        results.append(page.answer(q["id"], answer))

    threads = [threading.Thread(target=submit, args=(a,)) for a in ("y", "n")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    page.stop()
    page.join()
    assert [status for status, _ in results] == [200, 200]
    first, again = sorted((out for _, out in results), key=lambda out: out["duplicate"])
    assert first["duplicate"] is False and again == {**first, "duplicate": True}
    assert [r["answer"] for r in records(log)[1:]] == [first["answer"]]
    assert page.session.done == 1


# ----- views --------------------------------------------------------------------

def test_views_retrace_the_judged_trajectory_in_physical_units(tmp_path):
    env, params = envs.make("cancer")
    params = dataclasses.replace(params, noise_std=0.1)  # stochastic: the key matters
    s = ia.Session(env, params, str(tmp_path / "c.jsonl"), seed=1, iterations=2,
                   config=APRILConfig(es=ESConfig(budget=22)), notify=lambda m: None)
    shown = s.best
    tr = web_views.trace(env, s.method.policy, shown.theta, shown.key, params)
    # a rollout with record_states vs the session's demonstration: two programs
    assert_close_f32(tr.sensorimotor, shown.sm)
    np.testing.assert_array_equal(tr.valid, shown.valid)
    v = web_views.view(env, params, s.method.policy, shown)
    assert v["kind"] == "patient" and v["frames"] == env.horizon(params) + 1
    tumour, tox, dose = (np.array([np.nan if x is None else x for x in series["values"]],
                                  float) for series in v["series"])
    assert tumour[0] == pytest.approx(params.tumor0) and tox[0] == pytest.approx(params.toxicity0)
    # M and W in real units agree with the scaled view below the scaling bound ...
    scaled = (shown.sm[:, :2] + 1) / 2 * params.state_bound
    below = np.stack([tumour[:-1], tox[:-1]], -1) < params.state_bound
    np.testing.assert_allclose(np.stack([tumour[:-1], tox[:-1]], -1)[below], scaled[below],
                               rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(dose[:-1], (shown.sm[:, 2] + 1) / 2, rtol=1e-5)  # 5 digits
    assert tumour[-1] + tox[-1] == pytest.approx(shown.outcome["final_sum"], rel=1e-4)
    # ... and death is marked in the month after the last one lived.
    if shown.outcome["alive"]:
        assert v["death"] is None
    else:
        assert v["death"] == shown.outcome["months_lived"] + 1


def test_mountain_car_view_shows_the_car_on_its_hill(tmp_path):
    s = mountain_car_session(tmp_path / "m.jsonl")
    env, params = s.env, s.params
    v = web_views.view(env, params, s.method.policy, s.best)
    pos = np.array(v["series"][0]["values"], float)
    assert v["kind"] == "hill" and v["frames"] == s.best.steps + 1 == pos.size
    assert pos[0] == pytest.approx(params.start_position)
    assert params.min_position <= pos.min() and pos.max() == pytest.approx(
        s.best.outcome["max_position"], abs=1e-4)
    lo, hi = params.min_position, params.goal_position
    np.testing.assert_allclose(pos[:-1], lo + (s.best.sm[:s.best.steps, 0] + 1) / 2 * (hi - lo),
                               atol=1e-5)
    assert v["hill"]["goal"] == pytest.approx(hi) and len(v["hill"]["x"]) == len(v["hill"]["y"])


def test_swarm_view_shows_the_robots_where_the_physics_put_them():
    import jax

    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout

    env, params = envs.make("swarm", num_robots=3)
    params = dataclasses.replace(params, horizon=6)
    policy = MLPPolicy.for_env(env)
    theta, key = policy.init(jax.random.key(1)), jax.random.key(2)
    traj = rollout(env, policy, theta[None], key, params)
    shown = ia.Shown(1, np.asarray(theta), {}, None, np.asarray(traj.sensorimotor[0, 0]),
                     np.asarray(traj.valid[0, 0]), key)
    v = web_views.view(env, params, policy, shown)
    tr = web_views.trace(env, policy, theta, key, params)
    np.testing.assert_allclose(tr.sensorimotor.reshape(-1, env.sensorimotor_dim),
                               shown.sm, atol=1e-6)
    assert v["kind"] == "plane" and v["frames"] == params.horizon + 1
    robots = np.array(v["robots"], float)  # (frames, N, 2)
    np.testing.assert_allclose(robots[0], env.start_positions(jax.random.key(env.layout_seed)),
                               atol=1e-4)
    end = robots[-1]
    assert np.linalg.norm(end - end.mean(0), axis=-1).mean() == pytest.approx(
        float(traj.outcome.spread[0, 0]), abs=1e-4)
    assert v["time"]["values"][-1] == pytest.approx(params.horizon * env.timestep)
    spread = np.array(v["series"][0]["values"], float)
    assert spread[-1] == pytest.approx(float(traj.outcome.spread[0, 0]), abs=1e-4)
    assert len(v["thumb"]) == 3  # one trail per robot


@dataclasses.dataclass(frozen=True)
class ReachWithView(Reach):
    """Reach supplying its own view (the contract's optional ``physical_view``)."""

    def physical_view(self, states, actions, params):
        frames = np.shape(states.x)[0]
        return envs.PhysicalView(
            kind="series", time=envs.Series("step", "", np.arange(frames)),
            series=(envs.Series("position", "m", states.x),
                    envs.Series("time left", "", params.horizon - states.t)))


def test_any_env_gets_a_generic_view_and_may_supply_its_own():
    import jax

    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout

    env = Reach()
    params = env.default_params()
    policy = MLPPolicy.for_env(env)
    theta, key = policy.init(jax.random.key(4)), jax.random.key(5)
    traj = rollout(env, policy, theta[None], key, params)
    n = int(traj.length[0, 0])
    shown = ia.Shown(1, np.asarray(theta), {}, None, np.asarray(traj.sensorimotor[0, 0]),
                     np.asarray(traj.valid[0, 0]), key)
    v = web_views.view(env, params, policy, shown)
    assert v["kind"] == "series" and v["frames"] == n == params.horizon
    assert [x["name"] for x in v["series"]] == ["sensorimotor[0]", "sensorimotor[1]"]
    np.testing.assert_allclose(np.array(v["series"][1]["values"], float),
                               np.asarray(traj.sensorimotor[0, 0, :, 1]), atol=1e-5)
    own = web_views.view(ReachWithView(), params, policy, shown)
    assert own["kind"] == "series" and own["frames"] == n + 1
    position, left = own["series"]
    assert position["name"] == "position" and position["unit"] == "m"
    assert left["values"] == list(range(params.horizon, -1, -1))
    x = np.array(position["values"], float)
    assert x[0] == 0.0
    # The policy's first input is the position: the scaled view, one step behind.
    np.testing.assert_allclose(x[:-1], np.asarray(traj.sensorimotor[0, 0, :, 0]), atol=1e-5)
    assert abs(x[-1] - params.target) == pytest.approx(
        float(traj.outcome.distance[0, 0]), abs=1e-5)


# ----- the command, killed and restarted -------------------------------------------

def _start(log, *extra):
    env = {**os.environ, "PYTHONUNBUFFERED": "1",
           "APRIL_JAX_CACHE": os.environ.get("APRIL_JAX_CACHE",
                                             os.path.join(ROOT, ".jax_cache"))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "april_jax.cli.main", "web", "--env", "mountain_car", "--log",
         str(log), "--budget", str(BUDGET), "--iterations", str(ITERATIONS), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=ROOT)
    seen = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 300:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        m = re.search(r"open (http://127\.0\.0\.1:(\d+)/\?token=(\S+))", line)
        if m:
            return proc, f"http://127.0.0.1:{m.group(2)}", m.group(3), seen
    proc.kill()
    raise AssertionError("april web printed no URL:\n" + "".join(seen))


def test_kill_9_between_answers_then_restart_resumes(tmp_path):
    # Killed while it self-trains the next query, right after acknowledging an
    # answer; the restarted command holds that answer and takes it once.
    import httpx

    log = tmp_path / "log.jsonl"
    proc, base, token, _ = _start(log)
    try:
        with httpx.Client(base_url=base, headers={"X-April-Token": token}, timeout=30) as c:
            assert httpx.get(base + "/api/state").status_code == 403
            q1 = wait_for(lambda: c.get("/api/state").json(), "query")["query"]
            r = c.post("/api/answer", json={"id": q1["id"], "answer": "y"})
            assert r.status_code == 200 and r.json()["duplicate"] is False
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
        proc.stdout.close()
    assert [r["answer"] for r in records(log)[1:]] == ["y"]

    proc, base, token, out = _start(log)
    try:
        assert "(resuming)" in "".join(out) and "1 answer in the log" in "".join(out)
        with httpx.Client(base_url=base, headers={"X-April-Token": token}, timeout=30) as c:
            st = c.get("/api/state").json()
            assert st["answers"] == 1 and st["status"] == "training"
            assert [(h["iteration"], h["answer"], h["candidate"]) for h in st["history"]] == \
                [(1, "y", q1["new"]["candidate"])]
            # The answer, re-sent after the restart: its first result, no new line.
            again = c.post("/api/answer", json={"id": q1["id"], "answer": "n"})
            assert again.status_code == 200
            assert again.json() == {**r.json(), "duplicate": True}
            assert c.post("/api/stop").json() == {"stopped": True, "answers": 1}
        # Stopped while it self-trains: it waits for XLA, then exits cleanly (an
        # interpreter leaving a daemon thread inside XLA could SIGSEGV).
        assert proc.wait(300) == 0
        tail = proc.stdout.read()
        assert "stopped: 1 answer saved" in tail, tail
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
    assert [r["answer"] for r in records(log)[1:]] == ["y"]
    # april replay reads the log the page wrote.
    rep = ia.replay(str(log), config=CONFIG)
    assert rep.counts == {"y": 1, "n": 0, "e": 0, "s": 0} and rep.session.best.iteration == 1


def test_bad_command_lines_name_the_parameter(tmp_path, capsys):
    from april_jax import cli

    with pytest.raises(SystemExit):
        cli.main(["web", "--env", "mountain_car", "--log", str(tmp_path / "l"), "--port",
                  "70000"])
    assert "--port must be an integer in [0, 65535]" in capsys.readouterr().err
    assert cli.main(["web", "--env", "mountain_car", "--log", str(tmp_path / "l"),
                     "--target", "dispersion"]) == 2
    assert "--target and --robots apply to swarm only" in capsys.readouterr().err
    assert not (tmp_path / "l").exists()


# ----- views: the page draws the rollout's own states ----------------------------

def _stepped(env, policy, theta, key, params):
    """One trajectory stepped in Python with env.step and the rollout's key
    schedule (trajectory key ``split(key, 1)[0]``, step t ``fold_in(·, t)``):
    the state before every step, then the final one, and every action."""
    import jax

    k = jax.random.split(key, 1)[0]
    state = env.reset(k, params).state
    states, actions = [state], []
    for t in range(env.horizon(params)):
        inputs = env.policy_input(env.observation(state, params), params)
        action = env.action_from_output(policy.apply(theta, inputs))
        actions.append(np.asarray(action))
        state = env.step(jax.random.fold_in(k, t), state, action, params).state
        states.append(state)
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *states), \
        np.stack(actions)


@pytest.mark.parametrize("name", ["cancer", "mountain_car"])
def test_view_states_are_the_states_of_a_python_loop_over_env_step(name):
    import jax

    from april_jax.core.policy import MLPPolicy

    env, params = envs.make(name)
    if name == "cancer":
        params = dataclasses.replace(params, noise_std=0.2)  # the keys matter
    else:
        params = dataclasses.replace(params, max_steps=150)
    policy = MLPPolicy.for_env(env)
    theta, key = policy.init(jax.random.key(7)), jax.random.key(8)
    tr = web_views.trace(env, policy, theta, key, params)
    states, actions = _stepped(env, policy, theta, key, params)
    assert jax.tree.structure(tr.states) == jax.tree.structure(states)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6),
                 tr.states, states)
    np.testing.assert_allclose(tr.actions, actions, rtol=1e-5, atol=1e-6)
    # ... and the page's quantities are those states', frame by frame.
    shown = ia.Shown(1, np.asarray(theta), {}, None, tr.sensorimotor, tr.valid, key)
    v = web_views.view(env, params, policy, shown)
    first = np.array(v["series"][0]["values"], float)
    want = states.tumor if name == "cancer" else states.position
    assert first.size == v["frames"] == tr.length + 1
    np.testing.assert_allclose(first, want[:first.size], rtol=1e-4, atol=1e-5)


def test_a_discounted_env_is_viewed_as_the_env_it_wraps():
    import jax

    from april_jax.core.policy import MLPPolicy

    env, params = envs.make("cancer")
    policy = MLPPolicy.for_env(env)
    theta, key = policy.init(jax.random.key(3)), jax.random.key(4)
    shown = ia.Shown(1, np.asarray(theta), {}, None, None, None, key)
    plain = web_views.view(env, params, policy, shown)
    wrapped = web_views.view(envs.Discounted(env, 0.9), params, policy, shown)
    assert wrapped == plain and plain["kind"] == "patient"

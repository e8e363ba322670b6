"""``april web``: the interactive session as a local web page.

The page shows the two behaviours of a query side by side, animated in
physical units (:mod:`april_jax.person.views`), and takes the person's answers.
Behind it is the terminal's :class:`~april_jax.person.session.Session`, unchanged:
the same JSON Lines log, resume and ``april replay``, so a session begun in the
terminal goes on in the page and back, bit for bit.

**Server.** Starlette on uvicorn (the ``[web]`` extra); the page is three
files shipped in ``april_jax/person/web_static`` (no CDN, no build step). It speaks
JSON with named fields:

* ``GET /`` the page; ``GET /app.js``, ``GET /style.css`` its code;
* ``GET /api/state`` everything the page shows: ``status`` (``training``,
  ``query``, ``done``, ``stopped`` or ``error``), the open ``query`` (its
  ``id`` and both views), self-training ``progress``, the ``history``;
* ``GET /api/events`` self-training progress as server-sent events, one
  ``data:`` line of JSON per change, ending once the query is ready;
* ``POST /api/answer`` ``{"id": QUERY_ID, "answer": "y" | "n" | "e" | "s"}``;
* ``POST /api/stop`` ends the server (every answer is already in the log).

**Safety.** It binds 127.0.0.1 unless told otherwise. Every request must carry
the session's random token (``?token=`` or the ``X-April-Token`` header),
else 403. An answer names its query: the open query's id applies it (its log
line is written and fsynced before the response); an id already answered
returns that first answer's result and writes nothing; any other id gets 409;
a malformed body gets 400 with a message, and so does a body over 4,096 bytes,
refused by its Content-Length or as soon as reading passes the cap (it is
never read in full). No request names a file: the page's
three files are fixed routes. The query id is ``ITERATION-CANDIDATE`` (the
candidate is a hash of θ), so the same query has the same id after a restart.
"""

from __future__ import annotations

import asyncio
import dataclasses
import html
import importlib.resources
import json
import secrets
import threading
import time
import traceback
from collections.abc import Callable

from april_jax.person import views as web_views
from april_jax.person.log import ANSWERS
from april_jax.person.replay import summarise
from april_jax.person.session import Query, Session, Shown, fitness_calls

__all__ = ["WebSession", "make_app", "serve"]

STATIC = ("index.html", "app.js", "style.css")
MAX_BODY = 4096
"""Bytes an answer's body may have."""

_TYPES = {"index.html": "text/html; charset=utf-8", "app.js": "text/javascript; charset=utf-8",
          "style.css": "text/css; charset=utf-8"}


def query_id(iteration: int, candidate: str) -> str:
    """The id of the query that asks answer ``iteration`` about ``candidate``."""
    return f"{iteration}-{candidate}"


class WebSession:
    """A :class:`~april_jax.person.session.Session` served to a page: one open query at a time.

    Self-training runs in a worker thread; :meth:`state` and :meth:`answer`
    are safe to call from any thread.

    Args:
      session: the session (fresh or resumed from its log).
      iterations: answers the log should hold at the end (<= its capacity).
      notify: a callable for lines to the terminal.
    """

    def __init__(self, session: Session, iterations: int,
                 notify: Callable[[str], None] | None = None):
        if iterations > session.capacity:
            raise ValueError(f"WebSession: iterations must be <= the archive's capacity "
                             f"{session.capacity}, got {iterations}")
        self.session, self.iterations = session, iterations
        self.notify = notify or (lambda msg: None)
        self.on_stop: Callable[[], None] = lambda: None
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._status = "training"
        self._version = 0
        self._progress = (0, fitness_calls(session.method))
        self._query: Query | None = None
        self._views: dict[str, dict] = {}
        self._shown_at = 0.0
        self._error: str | None = None
        self._summary: str | None = None
        self._worker: threading.Thread | None = None

    # ----- the worker

    def start(self) -> None:
        """Build the history's thumbnails, then self-train the first query (in a thread).

        Nothing starts once the session is stopped.
        """
        with self._lock:
            self._spawn()

    def _spawn(self) -> None:
        """Start the worker, unless stopped (call with the lock held, so that a
        :meth:`stop` comes before the check or after the worker has started)."""
        if self._status == "stopped":
            return
        self._worker = threading.Thread(target=self._work, name="april-web-query", daemon=True)
        self._worker.start()

    def join(self, announce: Callable[[str], None] | None = None) -> None:
        """Wait for the worker's self-training to end (its result is then unused).

        JAX computations cannot be cancelled, and an interpreter that exits
        while a daemon thread is inside XLA can crash (SIGSEGV), so the server
        waits for it before returning. The log already holds every answer.
        """
        w = self._worker
        if w is not None and w.is_alive():
            if announce is not None:
                announce("april web: waiting for the running self-training to end")
            w.join()

    def _view(self, shown: Shown) -> dict:
        key = query_id(shown.iteration, shown.candidate)
        if key not in self._views:
            s = self.session
            self._views[key] = web_views.view(s.env, s.params, s.method.policy, shown)
        return self._views[key]

    def _set(self, **fields) -> bool:
        """Set fields of the state and tell the waiters → False, changing
        nothing, once the session is stopped (a stop is final)."""
        with self._changed:
            if self._status == "stopped":
                return False
            for k, v in fields.items():
                setattr(self, "_" + k, v)
            self._version += 1
            self._changed.notify_all()
            return True

    def _work(self) -> None:
        s = self.session
        try:
            for shown in s.history:
                self._view(shown)
            if s.done >= self.iterations:
                self._finish()
                return
            if not self._set(status="training", progress=(0, self._progress[1])):
                return  # stopped before it began
            q = s.query(progress=lambda done, total: self._set(progress=(done, total)))
            q = dataclasses.replace(q, total=self.iterations)
            self._view(q.new)
            self._view(q.best)
            with self._changed:
                if self._status == "stopped":  # stopped while it trained: nothing to show
                    return
                self._status, self._query = "query", q
                self._shown_at = time.perf_counter()
                self._version += 1
                self._changed.notify_all()
        except Exception as err:  # shown on the page and the terminal
            self.notify("april web: self-training failed:\n" + traceback.format_exc())
            self._set(status="error", error=f"{type(err).__name__}: {err}")

    def _finish(self) -> None:
        summary = summarise(self.session).summary()
        self.notify(f"session complete: {self.session.done} answers in {self.session.log}\n"
                    + summary)
        self._set(status="done", query=None, summary=summary)

    # ----- what the page reads

    def _answered(self) -> dict[str, dict]:
        return {query_id(r["iteration"], r["candidate"]): r for r in self.session.answers
                if "candidate" in r}

    def _shown_json(self, shown: Shown) -> dict:
        return {"iteration": shown.iteration, "candidate": shown.candidate,
                "outcome": shown.outcome, "steps": shown.steps, "view": self._view(shown)}

    def progress(self) -> dict:
        """The small status the event stream sends."""
        with self._lock:
            done, total = self._progress
            return {"status": self._status, "version": self._version,
                    "answers": self.session.done, "progress": {"done": done, "total": total}}

    def state(self) -> dict:
        """Everything the page shows, as plain JSON values."""
        with self._lock:
            s = self.session
            q = self._query if self._status == "query" else None
            history = []
            for shown, rec in zip(s.history, s.answers):
                v = self._views.get(query_id(shown.iteration, shown.candidate))
                history.append({"iteration": rec["iteration"], "answer": rec["answer"],
                                "candidate": rec.get("candidate"), "value": rec.get("value"),
                                "thumb": v["thumb"] if v else []})
            done, total = self._progress
            return {
                "status": self._status, "version": self._version, "env": s.env.name,
                "log": s.log, "seed": s.seed, "answers": s.done, "iterations": self.iterations,
                "progress": {"done": done, "total": total},
                "query": None if q is None else {
                    "id": query_id(q.iteration, q.new.candidate), "iteration": q.iteration,
                    "total": q.total, "chain": q.chain, "new": self._shown_json(q.new),
                    "best": self._shown_json(q.best)},
                "history": history,
                "metric": "the best policy's true performance (the env's metric, lower is "
                          "better)",
                "summary": self._summary, "error": self._error}

    def wait_changed(self, version: int, timeout: float) -> None:
        """Block until the state's version differs from ``version`` (or ``timeout`` s)."""
        with self._changed:
            self._changed.wait_for(lambda: self._version != version, timeout)

    # ----- answers

    def answer(self, qid: str, answer: str) -> tuple[int, dict]:
        """Apply ``answer`` to query ``qid`` once → (HTTP status, JSON body).

        200 with ``duplicate: false`` when applied (its log line fsynced),
        200 with ``duplicate: true`` and the first answer when ``qid`` was
        answered before (nothing written), 409 for any other id. The answer
        and the next query's self-training start under one lock hold, so
        answers from several threads apply once, and a :meth:`stop` is never
        undone by the next query.

        Raises:
          OSError: the log could not be written; nothing changed and the
            query is still open.
        """
        with self._lock:
            first = self._answered().get(qid)
            if first is not None:
                return 200, _result(first, duplicate=True, answers=self.session.done)
            q = self._query if self._status == "query" else None
            current = None if q is None else query_id(q.iteration, q.new.candidate)
            if qid != current:
                where = (f"the open query is {current!r}" if current else
                         f"no query is open (status {self._status!r})")
                return 409, {"error": f"query {qid!r} is stale or unknown; {where}"}
            rec = self.session.answer(q, answer, expert="person",
                                      seconds=time.perf_counter() - self._shown_at)
            self._query = None
            self._status = "training"
            self._version += 1
            self._changed.notify_all()
            self._spawn()
        self.notify(f"answer {rec['iteration']}/{self.iterations}: {answer} "
                    f"(saved in {self.session.log})")
        return 200, _result(rec, duplicate=False, answers=self.session.done)

    def stop(self) -> dict:
        """Stop the session (the log already holds every answer) and the server."""
        with self._lock:
            if self._status not in ("done",):
                self._status = "stopped"
            self._query = None
            self._version += 1
            self._changed.notify_all()
        self.on_stop()
        return {"stopped": True, "answers": self.session.done}


def _result(rec: dict, duplicate: bool, answers: int) -> dict:
    return {"id": query_id(rec["iteration"], rec["candidate"]), "iteration": rec["iteration"],
            "answer": rec["answer"], "value": rec.get("value"), "duplicate": duplicate,
            "answers": answers}


# --------------------------------------------------------------------------
# The Starlette app
# --------------------------------------------------------------------------

def _static(name: str) -> str:
    return (importlib.resources.files("april_jax.person") / "web_static" / name).read_text("utf-8")


_HEADERS = [(b"cache-control", b"no-store"), (b"x-content-type-options", b"nosniff"),
            (b"referrer-policy", b"no-referrer"), (b"x-frame-options", b"DENY"),
            (b"content-security-policy",
             b"default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
             b"connect-src 'self'; base-uri 'none'; form-action 'none'")]


class _TokenGate:
    """ASGI middleware: 403 for any request without the token; safety headers on every reply."""

    def __init__(self, app, token: str):
        self.app, self.token = app, token.encode()

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        from starlette.requests import Request
        from starlette.responses import PlainTextResponse

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                message = {**message, "headers": [*message.get("headers", []), *_HEADERS]}
            await send(message)

        req = Request(scope)
        given = req.query_params.get("token") or req.headers.get("x-april-token") or ""
        if not secrets.compare_digest(given.encode(), self.token):
            reply = PlainTextResponse("403 forbidden: this page needs the token that "
                                      "`april web` printed (the URL's ?token=...)\n", 403)
            return await reply(scope, receive, send_with_headers)
        return await self.app(scope, receive, send_with_headers)


async def _read_capped(request) -> bytes | None:
    """The request's body, or None as soon as it is known to exceed :data:`MAX_BODY`
    bytes: from its Content-Length before reading anything, else while reading
    (a chunked body, or one longer than it said), so no more than ``MAX_BODY``
    bytes and one chunk are ever held."""
    length = request.headers.get("content-length")
    if length is not None and (not length.isdigit() or int(length) > MAX_BODY):
        return None
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_BODY:
            return None
    return bytes(body)


def make_app(web: WebSession, token: str):
    """The Starlette application serving ``web`` behind ``token``."""
    from starlette.applications import Starlette
    from starlette.concurrency import run_in_threadpool
    from starlette.responses import JSONResponse, Response, StreamingResponse
    from starlette.routing import Route

    files = {name: _static(name) for name in STATIC}
    page = files["index.html"].replace("{{TOKEN}}", html.escape(token, quote=True))

    async def index(request):
        return Response(page, media_type=_TYPES["index.html"])

    def asset(name):
        async def serve_asset(request):
            return Response(files[name], media_type=_TYPES[name])
        return serve_asset

    async def state(request):
        return JSONResponse(await run_in_threadpool(web.state))

    async def events(request):
        async def stream():
            version = -1
            while True:
                snap = web.progress()
                if snap["version"] != version:
                    version = snap["version"]
                    yield f"data: {json.dumps(snap)}\n\n"
                if snap["status"] != "training":
                    return
                await run_in_threadpool(web.wait_changed, version, 1.0)
                if await request.is_disconnected():
                    return
        return StreamingResponse(stream(), media_type="text/event-stream")

    def bad(message: str):
        return JSONResponse({"error": message}, status_code=400)

    async def answer(request):
        body = await _read_capped(request)
        if body is None:
            return bad(f"the body has more than {MAX_BODY} bytes; an answer has at most "
                       f"{MAX_BODY}")
        try:
            data = json.loads(body.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as err:
            return bad(f"the body must be a JSON object {{\"id\": ..., \"answer\": ...}} "
                       f"({err})")
        if not isinstance(data, dict):
            return bad("the body must be a JSON object {\"id\": ..., \"answer\": ...}, got "
                       f"{type(data).__name__}")
        unknown = sorted(set(data) - {"id", "answer"})
        if unknown:
            return bad(f"unknown field(s) {', '.join(unknown)}; an answer has id and answer")
        qid, ans = data.get("id"), data.get("answer")
        if not isinstance(qid, str) or not qid:
            return bad(f"id must be the query's id (a non-empty string), got {qid!r}")
        if ans not in ANSWERS:
            return bad(f"answer must be one of {', '.join(ANSWERS)} (y: new is better, "
                       f"n: best is better, e: equally good, s: can't tell), got {ans!r}")
        status, out = await run_in_threadpool(web.answer, qid, ans)
        return JSONResponse(out, status_code=status)

    async def stop(request):
        return JSONResponse(await run_in_threadpool(web.stop))

    routes = [Route("/", index), Route("/app.js", asset("app.js")),
              Route("/style.css", asset("style.css")), Route("/api/state", state),
              Route("/api/events", events), Route("/api/answer", answer, methods=["POST"]),
              Route("/api/stop", stop, methods=["POST"])]
    return _TokenGate(Starlette(routes=routes), token)


def serve(web: WebSession, host: str = "127.0.0.1", port: int = 0, token: str | None = None,
          open_browser: bool = False, announce: Callable[[str], None] = print) -> str:
    """Serve ``web`` until stopped (the page's Stop, Ctrl-C) → ``'stopped'`` or ``'done'``.

    ``port`` 0 picks a free port. ``announce`` gets the page's URL (with its
    token) once the server is listening.
    """
    import socket

    import uvicorn

    token = token or secrets.token_urlsafe(18)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as err:
        sock.close()
        raise ValueError(f"--host {host} --port {port}: cannot listen there "
                         f"({err.strerror})") from err
    sock.listen(64)
    bound = sock.getsockname()[1]
    shown_host = f"[{host}]" if ":" in host else host
    url = f"http://{shown_host}:{bound}/?token={token}"
    config = uvicorn.Config(make_app(web, token), log_level="warning", access_log=False,
                            lifespan="off")
    server = uvicorn.Server(config)
    web.on_stop = lambda: setattr(server, "should_exit", True)

    web.start()
    announce(url)  # the socket listens already: connections wait for the loop
    if open_browser:
        import webbrowser
        threading.Thread(target=webbrowser.open, args=(url,), daemon=True).start()
    try:
        asyncio.run(server.serve(sockets=[sock]))
    finally:
        sock.close()
        web.join(announce)
    return web.state()["status"]

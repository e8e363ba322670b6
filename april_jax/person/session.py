"""A person as the expert: an APRIL session at the terminal, its log, resume and replay.

One APRIL run (run 0 of ``april run --seed S``) in which every query goes to
an :class:`Expert` outside jit: a person at the terminal
(:class:`TerminalExpert`), or one of the jittable emulated experts of
:mod:`april_jax.methods.loop` (:class:`EmulatedAnswers` wraps ``EmulatedExpert``,
``NoisyExpert``, ``BoltzmannExpert``), so a study can put the whole pipeline,
log included, under a fallible emulated person.

An iteration is the batched loop's step split in three jitted pieces: the
proposal (self-training on AEUS, :meth:`APRILMethod.propose`), the
demonstration of the proposed θ with the iteration's key (what the expert is
shown), and the update with the answer (:meth:`APRILMethod.update`).

**Answers.** ``y``: the new demonstration is better than the best so far;
``n``: it is not; ``e``: they are equally good (what APRIL does with it is
``APRILConfig.equal``: by default nothing, as a skip, or a tie constraint);
``s``: can't tell — the demonstration is dropped, nothing is learned, and only
the run's key moves on (the next proposal is a new one); ``q``: quit. A skip
counts as an answer towards ``iterations``.

**The log** is JSON Lines, one object per line, appended and fsynced the
moment an answer is given. Line 1 is the session header (``"type":
"session"``: format, env and its params, seed, archive capacity, the
configuration); every other line is an answer record (``"type": "answer"``:
``iteration``, ``answer``, ``time``, ``seconds`` taken, ``expert``, the
demonstrated ``theta`` and its ``candidate`` id, the ``outcome`` shown, the
best's ``best_iteration`` and ``best_outcome``, and ``value``/``success``, the
true performance of the best policy after the answer). ``theta`` and the
answer are all a rebuild needs: the demonstration's key follows from the seed
and the iterations before it, so :class:`Session` replays a log step by step
through the same jitted programs — the same archive, bit for bit, and so the
same next candidate — without re-running self-training.

A log whose last line does not parse (a crash mid-write, an editor) keeps
every answer before it: the bad line is moved to ``LOG.bad`` and the session
says so. A bad line anywhere else is an error (later answers depend on it).
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import math
import numbers
import os
import sys
import time
from functools import partial
from typing import Any, Callable, NamedTuple, Protocol, TextIO

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.methods.loop import (EQUAL, NO, YES, APRILConfig, APRILMethod, Proposal, _int, _nonfinite,
                            answer_code)
from april_jax.core.policy import MLPPolicy
from april_jax.studies.report import write_text_atomic
from april_jax.core.rollout import rollout_jit

__all__ = [
    "ANSWERS",
    "FORMAT",
    "EmulatedAnswers",
    "Expert",
    "LogError",
    "LogContents",
    "Query",
    "Replay",
    "Session",
    "TerminalExpert",
    "read_log",
    "replay",
    "summarise",
    "text_plot",
]

FORMAT = "april-jax-log/1"
"""The ``format`` field of a log's header."""

ANSWERS = ("y", "n", "e", "s")
"""The answers a log records: better, not better, equal, can't tell (skip)."""

_KEYS = {"y": "y", "yes": "y", "n": "n", "no": "n", "e": "e", "equal": "e", "s": "s",
         "skip": "s", "q": "q", "quit": "q"}

_CODES = {"y": YES, "n": NO, "e": EQUAL}


class LogError(ValueError):
    """A log that cannot be read or does not belong to this session."""


# --------------------------------------------------------------------------
# The log
# --------------------------------------------------------------------------

class LogContents(NamedTuple):
    """A parsed log: header, answer records, and a dropped bad last line."""

    header: dict
    answers: list[dict]
    bad_line: tuple[int, str] | None


def _plain(value):
    """A JSON value from an array or number (bool, int, float kept apart); an
    array of one or more dimensions (e.g. an adapter's final observation)
    becomes nested lists."""
    a = np.asarray(value)
    if a.ndim:
        return [_plain(x) for x in a]
    if a.dtype == bool:
        return bool(a)
    if np.issubdtype(a.dtype, np.integer):
        return int(a)
    return float(a)


def _outcome_dict(outcome) -> dict:
    if hasattr(outcome, "_asdict"):
        return {k: _plain(v) for k, v in outcome._asdict().items()}
    return {"value": _plain(outcome)}


def _params_dict(params) -> dict:
    if dataclasses.is_dataclass(params):
        out = {}
        for f in dataclasses.fields(params):
            v = getattr(params, f.name)
            out[f.name] = _plain(v) if np.ndim(v) == 0 else np.asarray(v).tolist()
        return out
    return {"repr": repr(params)}


def candidate_id(theta) -> str:
    """8 hex digits naming a policy (a hash of its float32 parameters)."""
    return hashlib.sha1(np.asarray(theta, np.float32).tobytes()).hexdigest()[:8]


def _check_answer_record(rec: dict, lineno: int, path: str, expected_iteration: int) -> None:
    where = f"{path}: line {lineno}"
    if rec.get("type") != "answer":
        raise LogError(f"{where}: expected an answer record, got type {rec.get('type')!r}")
    if rec.get("answer") not in ANSWERS:
        raise LogError(f"{where}: answer must be one of {ANSWERS}, got {rec.get('answer')!r}")
    if rec.get("iteration") != expected_iteration:
        raise LogError(f"{where}: iteration must be {expected_iteration} (answers are "
                       f"consecutive), got {rec.get('iteration')!r}")
    theta = rec.get("theta")
    if not isinstance(theta, list) or not all(
            isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x)
            for x in theta):
        raise LogError(f"{where}: theta must be a list of finite numbers")


def read_log(path: str) -> LogContents:
    """Parse and check a session log (raises :class:`LogError`).

    A last line that is not valid JSON (or not a complete record) is returned
    as ``bad_line`` instead of raising; every earlier line must be good.
    """
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as err:
        raise LogError(f"{path}: cannot read the log ({err.strerror})") from err
    lines = raw.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    records, bad = [], None
    for i, line in enumerate(lines, start=1):
        try:
            rec = json.loads(line.decode("utf-8"))
            if not isinstance(rec, dict):
                raise ValueError("not an object")
            if i > 1:
                _check_answer_record(rec, i, path, expected_iteration=i - 1)
        except (ValueError, UnicodeDecodeError) as err:
            if i == len(lines) and i > 1:
                bad = (i, line.decode("utf-8", "replace"))
                break
            if isinstance(err, LogError):
                raise
            raise LogError(f"{path}: line {i} is not a valid JSON record ({err}); the log "
                           f"cannot be replayed past it") from err
        records.append(rec)
    if not records:
        raise LogError(f"{path}: the log is empty (no session header)")
    header = records[0]
    if header.get("type") != "session" or header.get("format") != FORMAT:
        raise LogError(f"{path}: line 1 is not an april-jax session header "
                       f"(format {FORMAT!r})")
    for field in ("env", "seed", "capacity", "config"):
        if field not in header:
            raise LogError(f"{path}: the session header lacks {field!r}")
    return LogContents(header, records[1:], bad)


def _append(path: str, record: dict) -> None:
    """Append one record as a line, durably (one write, then fsync)."""
    data = (json.dumps(record, separators=(",", ":")) + "\n").encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


# --------------------------------------------------------------------------
# The jitted pieces of an iteration (one run, leading run axis of 1)
# --------------------------------------------------------------------------

class Demo(NamedTuple):
    """A demonstration as the expert sees it (arrays; outcome a pytree)."""

    behaviour: Any
    outcome: Any
    sm: jax.Array       # (T, S)
    valid: jax.Array    # (T,)


def _first(tree):
    return jax.tree.map(lambda x: x[0], tree)


@partial(jax.jit, static_argnums=0)
def _propose(method: APRILMethod, state, params):
    p = method.propose(state, params)
    return p.theta[0], p.chain[0], p.fitness[0]


@partial(jax.jit, static_argnums=0)
def _show(method: APRILMethod, state, theta, params) -> Demo:
    k_demo = jax.random.split(state.key[0], 3)[2]
    clusters = _first(state.archive.clusters)
    beh, outcome, sm, valid = method._demonstrate_one(clusters, theta, k_demo, params)
    return Demo(beh, outcome, sm, valid)


@partial(jax.jit, static_argnums=0)
def _show_first(method: APRILMethod, key, params):
    """The iteration-0 demonstration of run 0 (θ0 ~ N(0, I)), for display."""
    k_run = jax.random.split(key, 1)[0]
    k_theta, k_demo, _, _ = method._init_keys(k_run)
    theta = method.policy.init(k_theta)
    traj = rollout_jit(method.env, method.policy, theta[None, :], k_demo, params, 1, False, None)
    outcome = jax.tree.map(lambda x: x[0, 0], traj.outcome)
    return theta, outcome, traj.sensorimotor[0, 0], traj.valid[0, 0]


def _demo_key(state):
    """The demonstration key of the iteration at ``state`` (as ``_show`` draws it)."""
    return jax.random.split(state.key[0], 3)[2]


# Self-training progress: a reporting copy of the method calls the host after
# each batched fitness evaluation; the listener is set only around a query.
_LISTENER: list = []


def _tick(_values) -> None:
    if _LISTENER:
        fn, count, total = _LISTENER[0]
        count[0] += 1
        fn(min(count[0], total), total)


class _listening:
    def __init__(self, fn, total):
        self.entry = (fn, [0], total)

    def __enter__(self):
        _LISTENER[:] = [self.entry]

    def __exit__(self, *exc):
        _LISTENER.clear()


@dataclasses.dataclass(frozen=True)
class _Reporting(APRILMethod):
    """:class:`APRILMethod` whose self-training fitness reports each call to the host."""

    def _fitness(self, arch, params, draw_keys=None):
        inner = super()._fitness(arch, params, draw_keys)

        def fitness(thetas, keys):
            value, aux = inner(thetas, keys)
            jax.debug.callback(_tick, value)
            return value, aux

        return fitness


def _fitness_calls(method: APRILMethod) -> int:
    """Batched fitness evaluations of one self-training search."""
    es = method.config.es
    if method.config.optimizer == "cmaes":
        from april_jax.methods import cmaes
        return max(1, es.budget // cmaes.CMAESConfig(method.policy.num_params).popsize)
    return 1 + es.generations


def _next_key(key):
    return jax.random.split(key, 3)[0]


@partial(jax.jit, static_argnums=0)
def _commit(method: APRILMethod, state, theta, demo: Demo, answer, params):
    chains = method.config.es.chains
    proposal = Proposal(
        theta=theta[None], behaviour=jax.tree.map(lambda x: x[None], demo.behaviour),
        outcome=jax.tree.map(lambda x: x[None], demo.outcome),
        trajectory_sm=demo.sm[None], trajectory_valid=demo.valid[None],
        fitness=jnp.zeros((1,), jnp.float32), sigma=jnp.zeros((1, chains), jnp.float32),
        unconverged=jnp.zeros((1,), jnp.int32), chain=jnp.zeros((1,), jnp.int32),
        key=jax.vmap(_next_key)(state.key), nonfinite=_nonfinite(demo.sm, demo.valid)[None])
    return method.update(state, proposal, answer[None], params)


@jax.jit
def _skip(state):
    return dataclasses.replace(state, key=jax.vmap(_next_key)(state.key))


@partial(jax.jit, static_argnums=0)
def _emulated_answer(expert, key, new, best):
    return expert(jax.random.fold_in(key, 1), new, best)


# --------------------------------------------------------------------------
# Queries and experts
# --------------------------------------------------------------------------

@dataclasses.dataclass
class Shown:
    """One demonstration on the host: what a person is shown."""

    iteration: int
    theta: np.ndarray
    outcome: dict
    outcome_tree: Any
    sm: np.ndarray
    valid: np.ndarray
    key: Any = None      # the demonstration's rollout key (to re-trace it in physical units)

    @property
    def candidate(self) -> str:
        return candidate_id(self.theta)

    @property
    def steps(self) -> int:
        return int(self.valid.sum())


@dataclasses.dataclass
class Query:
    """What the expert is asked: is ``new`` better than ``best``?"""

    iteration: int          # 1-based: the answer this query asks for
    total: int              # answers the session wants
    new: Shown
    best: Shown
    chain: int              # the ES chain the proposal came from (0: the best's)
    key: jax.Array          # the run's key at this iteration (emulated experts)
    env: Any
    params: Any
    demo: Demo | None = None  # the demonstration as the archive will take it


class Expert(Protocol):
    """Anything that answers queries: ``ask(query) -> 'y' | 'n' | 's' | 'q'``.

    ``name`` is written into every answer record.
    """

    name: str

    def ask(self, query: Query) -> str: ...


@dataclasses.dataclass
class EmulatedAnswers:
    """A jittable expert of :mod:`april_jax.methods.loop` behind the :class:`Expert` interface.

    Its random key is ``fold_in(run key, 1)``, as in :meth:`APRILMethod.step`.
    ``echo``: a stream for one line per answer (None: silent).
    """

    expert: Any
    name: str = "emulated"
    echo: TextIO | None = None

    def ask(self, query: Query) -> str:
        from april_jax.methods.experts import answer_name
        code = int(answer_code(_emulated_answer(self.expert, query.key, query.new.outcome_tree,
                                                query.best.outcome_tree)))
        ans = answer_name(code)
        if self.echo is not None:
            print(f"query {query.iteration}/{query.total}: new {_brief(query.new.outcome)} vs "
                  f"best {_brief(query.best.outcome)} -> {ans}", file=self.echo, flush=True)
        return ans


def _fmt(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    return f"{v:.4g}"


def _brief(outcome: dict) -> str:
    return " ".join(f"{k}={_fmt(v)}" for k, v in outcome.items())


VIEWS = {
    "mountain_car": (("position", 0), ("velocity", 1), ("force", 2)),
    "cancer": (("tumour M", 0), ("toxicity W", 1), ("dose", 2)),
}
"""Per env: the sensorimotor coordinates a view plots (label, index); all
coordinates are scaled to [-1, 1] (SPEC §2). Other envs plot every coordinate."""


def _view(env) -> tuple[tuple[str, int], ...]:
    return VIEWS.get(env.name, tuple((f"sensorimotor[{i}]", i)
                                     for i in range(env.sensorimotor_dim)))


def text_plot(series: list[tuple[str, np.ndarray]], width: int = 64, height: int = 7,
              lo: float = -1.0, hi: float = 1.0) -> list[str]:
    """A small character plot of one or more series over time.

    ``series``: (mark, values) pairs of equal length T (NaN: no value, e.g.
    after the trajectory ended); column c shows step ``c·T // width``, so
    series share one time axis. Each is drawn with its one-character mark;
    where marks overlap ``#`` is drawn. Rows span [lo, hi] top to bottom.
    """
    grid = [[" "] * width for _ in range(height)]
    for mark, values in series:
        values = np.asarray(values, float)
        if values.size == 0:
            continue
        idx = np.minimum((np.arange(width) * values.size) // width, values.size - 1)
        cols = values[idx]
        rows = np.round((hi - cols) / (hi - lo) * (height - 1))
        for c, r in enumerate(rows):
            if not np.isfinite(r):
                continue
            r = int(min(max(r, 0), height - 1))
            cell = grid[r][c]
            grid[r][c] = mark if cell in (" ", mark) else "#"
    return ["".join(row) for row in grid]


def render(query: Query) -> str:
    """The terminal view of a query: key numbers and a text plot per coordinate."""
    new, best = query.new, query.best
    names = list(new.outcome)
    shown_rows = [(f"new   {new.candidate}", new), (f"best  {best.candidate}", best)]
    cells = [[_fmt(shown.outcome[n]) for n in names] for _, shown in shown_rows]
    # wide enough for every name and value (a gymnax outcome holds a vector)
    width = max(12, *(len(n) for n in names), *(len(c) for row in cells for c in row))
    steps = "length" not in names  # an outcome with its own length needs no second one
    head = (f"{'':16}" + "".join(f"{n:>{width + 2}}" for n in names)
            + (f"{'length':>9}" if steps else ""))
    rows = [head]
    for (label, shown), row in zip(shown_rows, cells):
        rows.append(f"{label:16}" + "".join(f"{c:>{width + 2}}" for c in row)
                    + (f"{shown.steps:>9}" if steps else ""))
    origin = "the best's chain" if query.chain == 0 else f"restart chain {query.chain}"
    out = [f"--- query {query.iteration} of {query.total}: new candidate {new.candidate} "
           f"(from {origin}); best so far from iteration {best.iteration} ---", *rows]
    T = max(new.sm.shape[0], 1)
    for label, i in _view(query.env):
        lines = text_plot([("o", np.where(best.valid, best.sm[:, i], np.nan)),
                           ("*", np.where(new.valid, new.sm[:, i], np.nan))])
        out.append(f"{label} (scaled to [-1, 1]; * new, o best, # both; time ->, "
                   f"{T} steps; blank after the end)")
        for j, line in enumerate(lines):
            tick = "+1" if j == 0 else ("-1" if j == len(lines) - 1 else "  ")
            out.append(f"  {tick} |{line}")
    return "\n".join(out)


def write_view_png(path: str, query: Query) -> bool:
    """The query as a figure (new beside the best); False without matplotlib."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    view = _view(query.env)
    fig, axes = plt.subplots(1, len(view), figsize=(4.2 * len(view), 3.4), squeeze=False)
    for ax, (label, i) in zip(axes[0], view):
        for shown, style, name in ((query.best, "--", f"best (iteration {query.best.iteration})"),
                                   (query.new, "-", "new")):
            y = shown.sm[shown.valid, i]
            ax.plot(np.arange(y.size), y, style, lw=1.4, label=name)
        ax.set(xlabel="time step", ylabel=f"{label} (scaled)", ylim=(-1.05, 1.05))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"query {query.iteration}/{query.total} — new: {_brief(query.new.outcome)}"
                 f"\nbest: {_brief(query.best.outcome)}", fontsize=9)
    fig.tight_layout()
    from april_jax.studies.report import save_figure

    save_figure(fig, path, dpi=100)
    return True


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


@dataclasses.dataclass
class TerminalExpert:
    """A person at the terminal: shows each query, reads ``y``/``n``/``s``/``q``.

    Anything else is asked again. End of input raises ``EOFError`` (the
    session has saved every answer by then). ``png``: where to write the
    figure of each query (None: none).
    """

    stdin: TextIO = None
    stdout: TextIO = None
    png: str | None = None
    name: str = "person"

    def __post_init__(self):
        self.stdin = self.stdin or sys.stdin
        self.stdout = self.stdout or sys.stdout

    def ask(self, query: Query) -> str:
        out = self.stdout
        print("", file=out)
        print(render(query), file=out)
        if self.png is not None:
            if write_view_png(self.png, query):
                print(f"figure: {self.png}", file=out)
            else:
                print("(install the [plot] extra for a figure of each query)", file=out)
        while True:
            print("Is the new behaviour better than the best so far? "
                  "[y]es / [n]o / [e]qual / [s]kip (can't tell) / [q]uit: ", end="", file=out, flush=True)
            line = self.stdin.readline()
            if line == "":
                print("", file=out)
                raise EOFError
            if not _isatty(self.stdin):
                print(line.strip(), file=out)  # a scripted answer, echoed for the record
            key = _KEYS.get(line.strip().lower())
            if key is not None:
                return key
            print(f"  {line.strip()!r} is not an answer: type y, n, e, s or q", file=out)


# --------------------------------------------------------------------------
# The session
# --------------------------------------------------------------------------

class Session:
    """One APRIL run driven by an :class:`Expert`, logged to (and resumed from) ``log``.

    Args:
      env, params: the env (``envs`` contract) and its params.
      log: path of the JSON Lines log; if it exists the session resumes from
        it (it must have been written for the same env, params, seed and
        configuration), else it is created with a header.
      seed: the run's seed (run 0 of ``april run --seed``).
      iterations: answers the session wants; sizes the archive (``iterations
        + 1`` demonstrations). A resumed log keeps its archive size unless
        ``iterations`` is larger.
      config: :class:`APRILConfig` (the loop's defaults).
      notify: a callable for messages (a dropped bad line, a resize);
        default: print to stderr.

    Raises:
      LogError: the log cannot be read or belongs to another session.
      ValueError: bad arguments.
    """

    def __init__(self, env, params, log: str, *, seed: int = 0, iterations: int = 20,
                 config: APRILConfig | None = None, notify: Callable[[str], None] | None = None):
        _int("seed", seed, 0, "Session")
        _int("iterations", iterations, 1, "Session")
        config = APRILConfig() if config is None else config
        if not isinstance(config, APRILConfig):
            raise ValueError(f"Session: config must be an APRILConfig, got {config!r}")
        if hasattr(env, "check_params"):
            env.check_params(params)
        notify = notify or (lambda msg: print(msg, file=sys.stderr))
        header = _header(env, params, seed, iterations, config)
        contents = None
        if os.path.exists(log):
            contents = read_log(log)
            _check_header(log, contents.header, header)
            if contents.bad_line is not None:
                _drop_bad_line(log, contents, notify)
            header = contents.header
        capacity = max(int(header["capacity"]), iterations)
        if capacity > header["capacity"]:
            notify(f"note: the archive grows from {header['capacity']} to {capacity} answers; "
                   f"the rebuilt archive equals the logged one up to float rounding")
        self._build(env, params, log, header, capacity, config, notify)
        for rec in (contents.answers if contents else []):
            self._replay_one(rec)
        if contents is None:
            write_text_atomic(log, json.dumps(header, separators=(",", ":")) + "\n")

    @classmethod
    def rebuild(cls, log: str, env, params, config: APRILConfig,
                notify: Callable[[str], None] | None = None) -> "Session":
        """A session rebuilt from ``log`` without writing to it (a bad last line is skipped)."""
        notify = notify or (lambda msg: print(msg, file=sys.stderr))
        contents = read_log(log)
        header = contents.header
        _check_header(log, header, _header(env, params, header["seed"], 1, config))
        if contents.bad_line is not None:
            notify(f"{log}: line {contents.bad_line[0]} is not a complete record; replaying "
                   f"the {len(contents.answers)} answers before it")
        self = cls.__new__(cls)
        self._build(env, params, log, header, max(int(header["capacity"]),
                                                   len(contents.answers)), config, notify)
        for rec in contents.answers:
            self._replay_one(rec)
        return self

    def _build(self, env, params, log, header, capacity, config, notify) -> None:
        self.env, self.params, self.log = env, params, log
        self.seed, self.config, self.notify = int(header["seed"]), config, notify
        self.header, self.capacity = header, capacity
        self.method = APRILMethod(env, MLPPolicy.for_env(env), capacity, config)
        self.answers: list[dict] = []
        self.mismatches: list[int] = []
        key = jax.random.key(self.seed)
        self.state = self.method.init(key, params, 1)
        theta, outcome, sm, valid = _show_first(self.method, key, params)
        k_first = self.method._init_keys(jax.random.split(key, 1)[0])[1]
        first = Shown(0, np.asarray(theta), _outcome_dict(outcome), outcome, np.asarray(sm),
                      np.asarray(valid), k_first)
        self.demos: list[Shown] = [first]     # by archive index
        self.history: list[Shown] = []        # every answered query's new demonstration
        self._best = 0
        self._reporting = _Reporting(self.method.env, self.method.policy, self.method.queries,
                                     self.method.config, self.method.expert)

    @property
    def best(self) -> Shown:
        """The best demonstration so far."""
        return self.demos[self._best]

    @property
    def done(self) -> int:
        """Answers in the log (skips included)."""
        return len(self.answers)

    def _demo(self, theta: np.ndarray, iteration: int) -> tuple[Demo, Shown]:
        demo = _show(self.method, self.state, jnp.asarray(theta, jnp.float32), self.params)
        shown = Shown(iteration, np.asarray(theta, np.float32), _outcome_dict(demo.outcome),
                      demo.outcome, np.asarray(demo.sm), np.asarray(demo.valid),
                      _demo_key(self.state))
        return demo, shown

    def _apply(self, demo: Demo, shown: Shown, answer: str):
        if answer == "s":
            self.state = _skip(self.state)
            return None
        before = int(self.state.archive.ranking.count[0])
        self.state, perf = _commit(self.method, self.state, jnp.asarray(shown.theta), demo,
                                   jnp.int32(_CODES[answer]), self.params)
        if int(self.state.archive.ranking.count[0]) > before:  # not an ignored "equal"
            self.demos.append(shown)
        self._best = int(self.state.archive.ranking.best[0])
        return perf

    def _replay_one(self, rec: dict) -> None:
        theta = np.asarray(rec["theta"], np.float32)
        if theta.shape != (self.method.policy.num_params,):
            raise LogError(f"{self.log}: iteration {rec['iteration']}: theta has {theta.size} "
                           f"numbers, the policy has {self.method.policy.num_params}")
        if "candidate" in rec and rec["candidate"] != candidate_id(theta):
            raise LogError(f"{self.log}: iteration {rec['iteration']}: theta does not match "
                           f"its candidate id {rec['candidate']!r} (edited?)")
        demo, shown = self._demo(theta, rec["iteration"])
        logged = rec.get("outcome")
        if logged is not None and not _same_outcome(logged, shown.outcome):
            self.mismatches.append(rec["iteration"])
        self._apply(demo, shown, rec["answer"])
        self.answers.append(rec)
        self.history.append(shown)

    # ----- live

    def query(self, progress: Callable[[int, int], None] | None = None) -> Query:
        """Self-train, demonstrate and return the next query (jitted; seconds).

        ``progress(done, total)``, if given, is called from JAX's host-callback
        thread after each batched fitness evaluation of self-training: once
        for the start points, then once per generation (``total`` = 1 +
        generations). The reporting search is another compiled program:
        JAX's persistent compilation cache keys it by the callback's address,
        which changes from process to process, so a new process compiles it
        again; without ``progress`` the plain, cacheable one runs, as before.
        The callback only reads the fitness values; ``tests/test_web.py``
        checks that both give the same log, bit for bit.
        """
        if progress is None:
            theta, chain, _ = _propose(self.method, self.state, self.params)
        else:
            with _listening(progress, _fitness_calls(self.method)):
                theta, chain, _ = jax.block_until_ready(
                    _propose(self._reporting, self.state, self.params))
        demo, shown = self._demo(np.asarray(theta), self.done + 1)
        return Query(iteration=self.done + 1, total=self.capacity, new=shown, best=self.best,
                     chain=int(chain), key=self.state.key[0], env=self.env, params=self.params,
                     demo=demo)

    def answer(self, query: Query, answer: str, *, expert: str = "person",
               seconds: float | None = None) -> dict:
        """Apply an answer to ``query`` and append its record to the log."""
        if answer not in ANSWERS:
            raise ValueError(f"Session.answer: answer must be one of {ANSWERS}, got {answer!r}")
        if query.iteration != self.done + 1:
            raise ValueError(f"Session.answer: query {query.iteration} is stale (the session "
                             f"is at answer {self.done + 1})")
        best_before = self.best
        demo, shown = query.demo, query.new
        if demo is None:  # a query built by hand: demonstrate its θ now
            demo, shown = self._demo(query.new.theta, query.iteration)
        perf = self._apply(demo, shown, answer)
        rec = {"type": "answer", "iteration": query.iteration, "answer": answer,
               "time": _now(), "seconds": None if seconds is None else round(seconds, 3),
               "expert": expert, "candidate": shown.candidate, "chain": query.chain,
               "theta": [float(x) for x in shown.theta], "outcome": shown.outcome,
               "best_iteration": best_before.iteration, "best_outcome": best_before.outcome,
               "value": None if perf is None else float(perf.value[0, 0]),
               "success": None if perf is None else float(perf.success[0, 0])}
        _append(self.log, rec)
        self.answers.append(rec)
        self.history.append(shown)
        return rec

    def run(self, expert: Expert, iterations: int | None = None,
            on_query: Callable[[Query], None] | None = None) -> str:
        """Ask ``expert`` until the log holds ``iterations`` answers → ``'done'`` or ``'quit'``.

        End of input (``EOFError``) and Ctrl-C (``KeyboardInterrupt``)
        propagate; every answer given before them is in the log.
        """
        iterations = self.capacity if iterations is None else iterations
        _int("iterations", iterations, 1, "Session.run")
        if iterations > self.capacity:
            raise ValueError(f"Session.run: iterations must be <= the archive's capacity "
                             f"{self.capacity}, got {iterations}")
        while self.done < iterations:
            q = dataclasses.replace(self.query(), total=iterations)
            if on_query is not None:
                on_query(q)
            t0 = time.perf_counter()
            a = expert.ask(q)
            if a == "q":
                return "quit"
            self.answer(q, a, expert=expert.name, seconds=time.perf_counter() - t0)
        return "done"


def _header(env, params, seed, capacity, config) -> dict:
    from april_jax import __version__
    import envs

    return {"type": "session", "format": FORMAT, "env": env.name,
            "env_options": envs.options(env), "params": _params_dict(params), "seed": seed, "capacity": capacity,
            "budget": config.es.budget, "config": repr(config), "april_jax": __version__,
            "created": _now()}


#: APRILConfig fields added after logs were first written, with their
#: default's repr: a log whose config has no such field was written under
#: that default, and it matches a session that keeps the default.
_LATER_CONFIG_FIELDS = {"best": "'last_winner'", "equal": "'skip'"}


def _same_config(old, new: str) -> bool:
    if not isinstance(old, str):
        return False
    for name, default in _LATER_CONFIG_FIELDS.items():
        if f" {name}=" not in old and f"({name}=" not in old:
            new = new.replace(f", {name}={default}", "")
    return old == new


def _check_header(log: str, old: dict, new: dict) -> None:
    for field in ("env", "env_options", "params", "seed", "config"):
        # A log from before env options were logged was written with the
        # env's options of then; only an env without options matches it.
        mine = old.get(field, {} if field == "env_options" else None)
        if field == "config" and _same_config(mine, new[field]):
            continue
        if mine != new[field]:
            raise LogError(f"{log}: the log was written for {field} {mine!r}, this "
                           f"session has {new[field]!r}; use another log or the same settings")
    _int("capacity", old.get("capacity"), 1, f"{log}: the header's")


def _drop_bad_line(log: str, contents: LogContents, notify) -> None:
    lineno, text = contents.bad_line
    with open(log + ".bad", "a", encoding="utf-8") as f:
        f.write(text + "\n")
    lines = [json.dumps(r, separators=(",", ":")) for r in [contents.header, *contents.answers]]
    write_text_atomic(log, "\n".join(lines) + "\n")
    notify(f"{log}: line {lineno} is not a complete record (a crash while writing?); it was "
           f"moved to {log}.bad and the {len(contents.answers)} answer(s) before it are kept")


def _same_outcome(logged: dict, rebuilt: dict) -> bool:
    if set(logged) != set(rebuilt):
        return False
    return all(_same_value(logged[k], v) for k, v in rebuilt.items())


def _same_value(w, v) -> bool:
    if isinstance(v, list) or isinstance(w, list):
        return (isinstance(v, list) and isinstance(w, list) and len(v) == len(w)
                and all(_same_value(a, b) for a, b in zip(w, v)))
    if isinstance(v, float) or isinstance(w, float):
        return math.isclose(float(v), float(w), rel_tol=1e-4, abs_tol=1e-5)
    return v == w


# --------------------------------------------------------------------------
# Replay
# --------------------------------------------------------------------------

@dataclasses.dataclass
class Replay:
    """What a log teaches: the rebuilt archive, the learned utility, a summary.

    Attributes:
      session: the rebuilt :class:`Session` (``session.state`` holds the archive).
      counts: answers by kind (``y``, ``n``, ``e``, ``s``).
      utility: (demonstrations,) the learned utility ⟨w, u_i⟩ of each
        archived demonstration (archive order: iteration 0 first), ``w`` the
        archive's RankSVM solution.
      iterations: (demonstrations,) the iteration each came from.
      agreement: fraction of the ``y``/``n`` answers the env's emulated expert
        gives too on the logged outcomes (None if there are none).
      value: (answers,) the best policy's true performance (the env's metric)
        after each answer (NaN after a skip).
    """

    session: Session
    counts: dict
    utility: np.ndarray
    iterations: np.ndarray
    agreement: float | None
    value: np.ndarray

    def as_dict(self) -> dict:
        """The summary as plain JSON values (``april replay --json``)."""
        s = self.session
        return {"log": s.log, "env": s.env.name, "seed": s.seed, "answers": s.done,
                "counts": self.counts, "best_iteration": s.best.iteration,
                "best_outcome": s.best.outcome, "agreement": self.agreement,
                "value": [None if np.isnan(v) else float(v) for v in self.value],
                "utility": [float(u) for u in self.utility],
                "iterations": [int(i) for i in self.iterations]}

    def summary(self) -> str:
        s = self.session
        best = s.best
        lines = [f"{s.log}: {s.env.name}, seed {s.seed}, {s.done} answers "
                 f"({self.counts['y']} y, {self.counts['n']} n, {self.counts['e']} equal, "
                 f"{self.counts['s']} skipped)"]
        if s.mismatches:
            lines.append(f"  warning: the rebuilt outcomes differ from the logged ones at "
                         f"iterations {s.mismatches[:10]} (another version or machine?)")
        lines.append(f"  best demonstration: iteration {best.iteration}, candidate "
                     f"{best.candidate}: {_brief(best.outcome)}")
        finite = self.value[np.isfinite(self.value)]
        if finite.size:
            lines.append(f"  the best policy's true performance (the env's metric, lower is "
                         f"better): {finite[-1]:.4g}")
        if self.agreement is not None:
            lines.append(f"  agreement with the env's emulated expert: {self.agreement:.0%} of "
                         f"the y/n answers")
        order = np.argsort(-self.utility, kind="stable")
        lines.append("  learned utility <w, u> of the archived demonstrations, best first:")
        for rank, i in enumerate(order[:8]):
            lines.append(f"    {rank + 1}. iteration {int(self.iterations[i]):>3}  utility "
                         f"{self.utility[i]:+.4f}  {_brief(s.demos[i].outcome)}")
        if order.size > 8:
            lines.append(f"    ... and {order.size - 8} more")
        ranking = s.state.archive.ranking
        lines.append(f"  archive: {int(ranking.count[0])} demonstrations, "
                     f"{int(ranking.n_constraints[0])} constraints, "
                     f"{int(s.state.archive.clusters.count[0])} sensorimotor clusters, "
                     f"RankSVM objective {float(ranking.objective[0]):.4g}")
        return "\n".join(lines)


def replay(log: str, env=None, params=None, config: APRILConfig | None = None,
           notify: Callable[[str], None] | None = None) -> Replay:
    """Rebuild the archive and the learned utility of a session log (never writes it).

    ``env``/``params`` default to the registered env the log names and its
    default params; ``config`` to the loop's defaults with the log's
    self-training budget (a log written with another configuration needs it
    given).
    """
    header = read_log(log).header
    if env is None:
        import envs
        env, default = envs.make(header["env"], **header.get("env_options", {}))
        params = default if params is None else params
    elif params is None:
        params = env.default_params()
    if config is None:
        from april_jax.core.es import ESConfig
        budget = header.get("budget", ESConfig().budget)
        _int("budget", budget, 1, f"{log}: the header's")
        config = APRILConfig(es=ESConfig(budget=budget))
    return summarise(Session.rebuild(log, env, params, config, notify))


def summarise(session: Session) -> Replay:
    """The :class:`Replay` summary of a live or rebuilt session."""
    env = session.env
    ranking = jax.tree.map(lambda x: x[0], session.state.archive.ranking)
    w = np.asarray(ranking.alpha @ ranking.rows())
    utility = np.asarray(ranking.u)[:int(ranking.count)] @ w
    counts = {a: sum(r["answer"] == a for r in session.answers) for a in ANSWERS}
    kind = type(session.demos[0].outcome_tree)
    agree = []
    for r in session.answers:
        if r["answer"] in ("s", "e") or not r.get("best_outcome") or not hasattr(kind, "_fields"):
            continue
        new = kind(**{k: jnp.asarray(v) for k, v in r["outcome"].items()})
        best = kind(**{k: jnp.asarray(v) for k, v in r["best_outcome"].items()})
        agree.append(bool(env.prefers(new, best)) == (r["answer"] == "y"))
    value = np.array([np.nan if r.get("value") is None else r["value"]
                      for r in session.answers], float)
    return Replay(session=session, counts=counts, utility=utility,
                  iterations=np.array([d.iteration for d in session.demos]),
                  agreement=float(np.mean(agree)) if agree else None, value=value)

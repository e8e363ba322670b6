"""A person as the expert: one APRIL run asked query by query, logged, resumable.

One APRIL run (run 0 of ``april run --seed S``) in which every query goes to
an :class:`Expert` outside jit: a person at the terminal
(:class:`~april_jax.person.terminal.TerminalExpert`) or on a page
(:mod:`april_jax.person.web`), or one of the jittable experts of
:mod:`april_jax.methods` behind :class:`EmulatedAnswers` (``EmulatedExpert``,
``NoisyExpert``, ``BoltzmannExpert``, the teachers), so a study can put the
whole pipeline, log included, under a fallible emulated person.

An iteration is the batched loop's step split in three jitted pieces: the
proposal (self-training, :meth:`APRILMethod.propose`), the demonstration of
the proposed θ with the query's key (what the expert is shown), and the update
with the answer (:meth:`APRILMethod.update`). Every key comes from
:mod:`april_jax.core.keys`, as in the loop.

**Answers.** ``y``: the new demonstration is better than the best so far;
``n``: it is not; ``e``: they are equally good (what APRIL does with it is
``APRILConfig.equal``: by default nothing, as a skip, or a tie constraint);
``s``: can't tell — the demonstration is dropped, nothing is learned, and only
the run's key moves on (the next proposal is a new one); ``q``: quit. A skip
counts as an answer towards ``iterations``.

**The log** (:mod:`april_jax.person.log`) gets one record per answer, written
and fsynced before the session takes the answer: a failed write leaves the
session as it was, and the same query can be answered again. A log holds all
a rebuild needs, so :class:`Session` resumes from it by replaying it step by
step through the same jitted programs — the same archive, bit for bit, and so
the same next candidate — without re-running self-training.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple, Protocol, TextIO

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_choice, check_int
from april_jax.core import keys
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout_jit
from april_jax.methods.experts import EQUAL, NO, YES, answer_code, answer_name
from april_jax.methods.loop import APRILConfig, APRILMethod, Proposal
from april_jax.methods.selftraining import nonfinite_count
from april_jax.person.log import (
    ANSWERS,
    LogError,
    answer_record,
    append_record,
    candidate_id,
    check_header,
    create_log,
    drop_bad_line,
    header,
    outcome_dict,
    read_log,
    same_outcome,
)
from april_jax.person.terminal import brief

__all__ = [
    "Demo",
    "EmulatedAnswers",
    "Expert",
    "Query",
    "Session",
    "Shown",
    "fitness_calls",
]

_CODES = {"y": YES, "n": NO, "e": EQUAL}


# --------------------------------------------------------------------------
# The jitted pieces of an iteration (one run, leading run axis of 1)
# --------------------------------------------------------------------------

class Demo(NamedTuple):
    """A demonstration as the archive takes it (device arrays).

    Attributes:
      behaviour: its trajectory's :class:`~april_jax.core.behaviour.Behaviour`.
      outcome: the env outcome (a pytree).
      sm: (T, S) the scaled sensorimotor vectors.
      valid: (T,) the steps before the trajectory ended.
    """

    behaviour: Any
    outcome: Any
    sm: jax.Array
    valid: jax.Array


def _first(tree):
    return jax.tree.map(lambda x: x[0], tree)


@partial(jax.jit, static_argnums=0)
def _propose(method: APRILMethod, state, params):
    p = method.propose(state, params)
    return p.theta[0], p.chain[0], p.fitness[0]


@partial(jax.jit, static_argnums=0)
def _show(method: APRILMethod, state, theta, params) -> Demo:
    k_demo = keys.streams(state.key[0]).demo
    clusters = _first(state.archive.clusters)
    beh, outcome, sm, valid = method.demonstrate(clusters, theta, k_demo, params)
    return Demo(beh, outcome, sm, valid)


@partial(jax.jit, static_argnums=0)
def _show_first(method: APRILMethod, key, params):
    """The iteration-0 demonstration of run 0 (θ0 ~ N(0, I)), for display."""
    k = keys.start(keys.runs(key, 1)[0])
    theta = method.policy.init(k.theta)
    traj = rollout_jit(method.env, method.policy, theta[None, :], k.demo, params, 1, False, None)
    outcome = jax.tree.map(lambda x: x[0, 0], traj.outcome)
    return theta, outcome, traj.sensorimotor[0, 0], traj.valid[0, 0]


def _demo_key(state):
    """The demonstration key of the iteration at ``state`` (as ``_show`` draws it)."""
    return keys.streams(state.key[0]).demo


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

    def fitness(self, arch, params, draw_keys=None):
        inner = super().fitness(arch, params, draw_keys)

        def fitness(thetas, ks):
            value, aux = inner(thetas, ks)
            jax.debug.callback(_tick, value)
            return value, aux

        return fitness


def fitness_calls(method: APRILMethod) -> int:
    """Batched fitness evaluations of one self-training search: the ``total``
    that :meth:`Session.query` reports progress against."""
    es = method.config.es
    if method.config.optimizer == "cmaes":
        from april_jax.methods import cmaes
        return max(1, es.budget // cmaes.CMAESConfig(method.policy.num_params).popsize)
    return 1 + es.generations


def _next_key(key):
    return keys.streams(key).next


@partial(jax.jit, static_argnums=0)
def _commit(method: APRILMethod, state, theta, demo: Demo, answer, params):
    chains = method.config.es.chains
    proposal = Proposal(
        theta=theta[None], behaviour=jax.tree.map(lambda x: x[None], demo.behaviour),
        outcome=jax.tree.map(lambda x: x[None], demo.outcome),
        trajectory_sm=demo.sm[None], trajectory_valid=demo.valid[None],
        fitness=jnp.zeros((1,), jnp.float32), sigma=jnp.zeros((1, chains), jnp.float32),
        unconverged=jnp.zeros((1,), jnp.int32), chain=jnp.zeros((1,), jnp.int32),
        key=jax.vmap(_next_key)(state.key), nonfinite=nonfinite_count(demo.sm, demo.valid)[None])
    return method.update(state, proposal, answer[None], params)


@jax.jit
def _skip(state):
    return dataclasses.replace(state, key=jax.vmap(_next_key)(state.key))


@partial(jax.jit, static_argnums=0)
def _emulated_answer(expert, key, new, best):
    return expert(keys.streams(key).expert, new, best)



# --------------------------------------------------------------------------
# Queries and experts
# --------------------------------------------------------------------------

@dataclasses.dataclass
class Shown:
    """One demonstration on the host: what a person is shown.

    Attributes:
      iteration: the answer it was demonstrated for (0: θ0).
      theta: (n,) float32, the demonstrated policy.
      outcome: its outcome as the log writes it (:func:`~april_jax.person.log.outcome_dict`).
      outcome_tree: the same outcome as the env's pytree.
      sm: (T, S) the scaled sensorimotor vectors.
      valid: (T,) the steps before the trajectory ended.
      key: the demonstration's rollout key (to re-trace it in physical units).
    """

    iteration: int
    theta: np.ndarray
    outcome: dict
    outcome_tree: Any
    sm: np.ndarray
    valid: np.ndarray
    key: Any = None

    @property
    def candidate(self) -> str:
        """8 hex digits naming the policy (:func:`~april_jax.person.log.candidate_id`)."""
        return candidate_id(self.theta)

    @property
    def steps(self) -> int:
        """The trajectory's length in steps."""
        return int(self.valid.sum())


@dataclasses.dataclass
class Query:
    """What the expert is asked: is ``new`` better than ``best``?

    Attributes:
      iteration: 1-based, the answer this query asks for.
      total: the answers the session wants.
      new, best: the new demonstration and the best so far.
      chain: the ES chain the proposal came from (0: the best's, >= 1: a restart).
      key: the run's key at this query (what :func:`april_jax.core.keys.streams` takes).
      env, params: the env and its params.
      demo: the new demonstration as the archive will take it (None: it is
        demonstrated again from ``new.theta`` when answered).
    """

    iteration: int
    total: int
    new: Shown
    best: Shown
    chain: int
    key: jax.Array
    env: Any
    params: Any
    demo: Demo | None = None


class Expert(Protocol):
    """Anything that answers queries: ``ask(query) -> 'y' | 'n' | 'e' | 's' | 'q'``.

    ``name`` is written into every answer record.
    """

    name: str

    def ask(self, query: Query) -> str: ...


@dataclasses.dataclass
class EmulatedAnswers:
    """A jittable expert of :mod:`april_jax.methods.experts` behind the :class:`Expert` interface.

    Its random key is the query's ``keys.streams(key).expert``, as in
    :meth:`APRILMethod.step`, so a session under it is run 0 of the batched run.

    Attributes:
      expert: ``expert(key, new_outcome, best_outcome)`` → a bool or an answer code.
      name: written into every answer record.
      echo: a stream for one line per answer (None: silent).
    """

    expert: Any
    name: str = "emulated"
    echo: TextIO | None = None

    def ask(self, query: Query) -> str:
        """The expert's answer to ``query`` → ``'y' | 'n' | 'e' | 's'``."""
        code = int(answer_code(_emulated_answer(self.expert, query.key, query.new.outcome_tree,
                                                query.best.outcome_tree)))
        ans = answer_name(code)
        if self.echo is not None:
            print(f"query {query.iteration}/{query.total}: new {brief(query.new.outcome)} vs "
                  f"best {brief(query.best.outcome)} -> {ans}", file=self.echo, flush=True)
        return ans



# --------------------------------------------------------------------------
# The session
# --------------------------------------------------------------------------

class _After(NamedTuple):
    """What an answer would make of the session, not yet taken."""

    state: Any
    perf: Any           # None after a skip
    archived: bool      # the demonstration joined the archive (not a skip or an ignored "equal")
    best: int           # the best's index in the archive


def _print_stderr(msg: str) -> None:
    print(msg, file=sys.stderr)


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
      ValueError: bad arguments; ``config.promotion`` other than ``"answer"`` or
        ``config.champion`` other than ``"stored"``.
    """

    def __init__(self, env, params, log: str, *, seed: int = 0, iterations: int = 20,
                 config: APRILConfig | None = None, notify: Callable[[str], None] | None = None):
        check_int("seed", seed, 0, "Session")
        check_int("iterations", iterations, 1, "Session")
        config = APRILConfig() if config is None else config
        if not isinstance(config, APRILConfig):
            raise ValueError(f"Session: config must be an APRILConfig, got {config!r}")
        if config.promotion != "answer":
            raise ValueError(f"Session: config.promotion must be 'answer' in a person's session, "
                             f"got {config.promotion!r} (the evidence and surprise rules ask a pair "
                             "again, which the session does not do yet)")
        if config.champion != "stored":
            raise ValueError(f"Session: config.champion must be 'stored' in a person's session, "
                             f"got {config.champion!r} (a fresh champion shows two new "
                             "trajectories per answer, which the session does not do yet)")
        if hasattr(env, "check_params"):
            env.check_params(params)
        notify = notify or _print_stderr
        head = header(env, params, seed, iterations, config)
        contents = None
        if os.path.exists(log):
            contents = read_log(log)
            check_header(log, contents.header, head)
            if contents.bad_line is not None:
                drop_bad_line(log, contents, notify)
            head = contents.header
        capacity = max(int(head["capacity"]), iterations)
        if capacity > head["capacity"]:
            notify(f"note: the archive grows from {head['capacity']} to {capacity} answers; "
                   f"the rebuilt archive equals the logged one up to float rounding")
        self._build(env, params, log, head, capacity, config, notify)
        for rec in (contents.answers if contents else []):
            self._replay_one(rec)
        if contents is None:
            create_log(log, head)

    @classmethod
    def rebuild(cls, log: str, env, params, config: APRILConfig,
                notify: Callable[[str], None] | None = None) -> Session:
        """A session rebuilt from ``log`` without writing to it (a bad last line is skipped).

        Raises:
          LogError: the log cannot be read or belongs to another session.
        """
        notify = notify or _print_stderr
        contents = read_log(log)
        head = contents.header
        check_header(log, head, header(env, params, head["seed"], 1, config))
        if contents.bad_line is not None:
            notify(f"{log}: line {contents.bad_line[0]} is not a complete record; replaying "
                   f"the {len(contents.answers)} answers before it")
        self = cls.__new__(cls)
        self._build(env, params, log, head, max(int(head["capacity"]),
                                                 len(contents.answers)), config, notify)
        for rec in contents.answers:
            self._replay_one(rec)
        return self

    def _build(self, env, params, log, head, capacity, config, notify) -> None:
        self.env, self.params, self.log = env, params, log
        self.seed, self.config, self.notify = int(head["seed"]), config, notify
        self.header, self.capacity = head, capacity
        self.method = APRILMethod(env, MLPPolicy.for_env(env), capacity, config)
        self.answers: list[dict] = []
        self.mismatches: list[int] = []
        key = jax.random.key(self.seed)
        self.state = self.method.init(key, params, 1)
        theta, outcome, sm, valid = _show_first(self.method, key, params)
        k_first = keys.start(keys.runs(key, 1)[0]).demo
        first = Shown(0, np.asarray(theta), outcome_dict(outcome), outcome, np.asarray(sm),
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
        shown = Shown(iteration, np.asarray(theta, np.float32), outcome_dict(demo.outcome),
                      demo.outcome, np.asarray(demo.sm), np.asarray(demo.valid),
                      _demo_key(self.state))
        return demo, shown

    def _after(self, demo: Demo, shown: Shown, answer: str) -> _After:
        """The session after ``answer``, computed without changing the session."""
        if answer == "s":
            return _After(_skip(self.state), None, False, self._best)
        before = int(self.state.archive.ranking.count[0])
        state, perf = _commit(self.method, self.state, jnp.asarray(shown.theta), demo,
                              jnp.int32(_CODES[answer]), self.params)
        archived = int(state.archive.ranking.count[0]) > before  # not an ignored "equal"
        return _After(state, perf, archived, int(state.archive.ranking.best[0]))

    def _take(self, after: _After, shown: Shown, rec: dict) -> None:
        """Take an answer whose record is in the log."""
        self.state = after.state
        if after.archived:
            self.demos.append(shown)
        self._best = after.best
        self.answers.append(rec)
        self.history.append(shown)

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
        if logged is not None and not same_outcome(logged, shown.outcome):
            self.mismatches.append(rec["iteration"])
        self._take(self._after(demo, shown, rec["answer"]), shown, rec)

    # ----- live

    def query(self, progress: Callable[[int, int], None] | None = None) -> Query:
        """Self-train, demonstrate and return the next query (jitted; seconds).

        ``progress(done, total)``, if given, is called from JAX's host-callback
        thread after each batched fitness evaluation of self-training: once
        for the start points, then once per generation (``total`` =
        :func:`fitness_calls`). The reporting search is another compiled
        program: JAX's persistent compilation cache keys it by the callback's
        address, which changes from process to process, so a new process
        compiles it again; without ``progress`` the plain, cacheable one runs,
        as before. The callback only reads the fitness values;
        ``tests/person/test_web.py`` checks that both give the same log, bit for bit.
        """
        if progress is None:
            theta, chain, _ = _propose(self.method, self.state, self.params)
        else:
            with _listening(progress, fitness_calls(self.method)):
                theta, chain, _ = jax.block_until_ready(
                    _propose(self._reporting, self.state, self.params))
        demo, shown = self._demo(np.asarray(theta), self.done + 1)
        return Query(iteration=self.done + 1, total=self.capacity, new=shown, best=self.best,
                     chain=int(chain), key=self.state.key[0], env=self.env, params=self.params,
                     demo=demo)

    def answer(self, query: Query, answer: str, *, expert: str = "person",
               seconds: float | None = None) -> dict:
        """Answer ``query``: its record is appended to the log (and fsynced), then taken.

        Args:
          query: the open query (from :meth:`query`).
          answer: ``y``, ``n``, ``e`` or ``s``.
          expert: the expert's name, for the record.
          seconds: how long the answer took (None: not measured).

        Returns:
          The answer's record, as logged.

        Raises:
          ValueError: a bad answer, or a stale query (answered already).
          OSError: the log could not be written; the session is unchanged (the
            log too), and the query can be answered again.
        """
        check_choice("answer", answer, ANSWERS, "Session.answer")
        if query.iteration != self.done + 1:
            raise ValueError(f"Session.answer: query {query.iteration} is stale (the session "
                             f"is at answer {self.done + 1})")
        best_before = self.best
        demo, shown = query.demo, query.new
        if demo is None:  # a query built by hand: demonstrate its θ now
            demo, shown = self._demo(query.new.theta, query.iteration)
        after = self._after(demo, shown, answer)
        perf = after.perf
        rec = answer_record(
            iteration=query.iteration, answer=answer, seconds=seconds, expert=expert,
            candidate=shown.candidate, chain=query.chain, theta=shown.theta,
            outcome=shown.outcome, best_iteration=best_before.iteration,
            best_outcome=best_before.outcome,
            value=None if perf is None else float(perf.value[0, 0]),
            success=None if perf is None else float(perf.success[0, 0]))
        append_record(self.log, rec)
        self._take(after, shown, rec)
        return rec

    def run(self, expert: Expert, iterations: int | None = None,
            on_query: Callable[[Query], None] | None = None) -> str:
        """Ask ``expert`` until the log holds ``iterations`` answers → ``'done'`` or ``'quit'``.

        Args:
          expert: the :class:`Expert`.
          iterations: answers the log should hold (default the archive's capacity).
          on_query: called with each query before it is asked.

        End of input (``EOFError``) and Ctrl-C (``KeyboardInterrupt``)
        propagate; every answer given before them is in the log.
        """
        iterations = self.capacity if iterations is None else iterations
        check_int("iterations", iterations, 1, "Session.run")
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

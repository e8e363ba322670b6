"""The JSON Lines log of a session: its format, reading it back, the durable append.

The log is JSON Lines, one object per line, appended and fsynced the moment an
answer is given. Line 1 is the session header (``"type": "session"``: format,
env and its options and params, seed, archive capacity, budget, the
configuration); every other line is an answer record (``"type": "answer"``:
``iteration``, ``answer``, ``time``, ``seconds`` taken, ``expert``, the
demonstrated ``theta`` and its ``candidate`` id, the ES ``chain``, the
``outcome`` shown, the best's ``best_iteration`` and ``best_outcome``, and
``value``/``success``, the true performance of the best policy after the
answer). ``theta`` and the answer are all a rebuild needs: the
demonstration's key follows from the seed and the iterations before it
(:func:`april_jax.core.keys.streams`).

A log whose last line does not parse (a crash mid-write, an editor) keeps
every answer before it (:func:`drop_bad_line`); a bad line anywhere else is an
error, since later answers depend on it.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import math
import numbers
import os
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from april_jax._checks import check_int
from april_jax._io import append_line, write_text_atomic

__all__ = [
    "ANSWERS",
    "FORMAT",
    "LogContents",
    "LogError",
    "answer_record",
    "append_record",
    "candidate_id",
    "check_header",
    "create_log",
    "drop_bad_line",
    "header",
    "outcome_dict",
    "read_log",
    "same_outcome",
]

FORMAT = "april-jax-log/1"
"""The ``format`` field of a log's header."""

ANSWERS = ("y", "n", "e", "s")
"""The answers a log records: better, not better, equal, can't tell (skip)."""


class LogError(ValueError):
    """A log that cannot be read or does not belong to this session."""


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


def outcome_dict(outcome) -> dict:
    """An env outcome as the log writes it: a named tuple's fields as plain
    JSON values (arrays as nested lists), anything else as ``{"value": ...}``."""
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


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


# --------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------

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
    """Parse and check a session log.

    Args:
      path: the log.

    Returns:
      Its :class:`LogContents`. A last line that is not valid JSON (or not a
      complete record) is returned as ``bad_line`` instead of raising; every
      earlier line must be good.

    Raises:
      LogError: the file cannot be read, is empty, has no session header, or
        has a bad line before the last.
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
    head = records[0]
    if head.get("type") != "session" or head.get("format") != FORMAT:
        raise LogError(f"{path}: line 1 is not an april-jax session header "
                       f"(format {FORMAT!r})")
    for field in ("env", "seed", "capacity", "config"):
        if field not in head:
            raise LogError(f"{path}: the session header lacks {field!r}")
    return LogContents(head, records[1:], bad)


# --------------------------------------------------------------------------
# The header
# --------------------------------------------------------------------------

def header(env, params, seed: int, capacity: int, config) -> dict:
    """The header of a session's log (line 1).

    Args:
      env, params: the env and its params.
      seed: the run's seed.
      capacity: answers the archive has room for.
      config: the session's :class:`~april_jax.methods.loop.APRILConfig`.

    Returns:
      The header as plain JSON values.
    """
    import envs
    from april_jax import __version__

    return {"type": "session", "format": FORMAT, "env": env.name,
            "env_options": envs.options(env), "params": _params_dict(params), "seed": seed,
            "capacity": capacity, "budget": config.es.budget, "config": repr(config),
            "april_jax": __version__, "created": _now()}


#: APRILConfig fields added after logs were first written, with their
#: default's repr: a log whose config has no such field was written under
#: that default, and it matches a session that keeps the default.
_LATER_CONFIG_FIELDS = {"best": "'last_winner'", "equal": "'skip'", "best_rollouts": "None",
                        "champion": "'stored'", "promotion": "'answer'",
                        "promotion_alpha": "0.1", "max_asks": "3", "bayes_factor": "3.0"}


def _same_config(old, new: str) -> bool:
    if not isinstance(old, str):
        return False
    for name, default in _LATER_CONFIG_FIELDS.items():
        if f" {name}=" not in old and f"({name}=" not in old:
            new = new.replace(f", {name}={default}", "")
    return old == new


def check_header(log: str, old: dict, new: dict) -> None:
    """Check that the log's header ``old`` belongs to the session of header ``new``.

    Env, env options, params, seed and configuration must match (a
    configuration field added since the log was written matches its default).

    Raises:
      LogError: a field differs (named), or the log's capacity is not an
        integer >= 1.
    """
    for field in ("env", "env_options", "params", "seed", "config"):
        # A log from before env options were logged was written with the
        # env's options of then; only an env without options matches it.
        mine = old.get(field, {} if field == "env_options" else None)
        if field == "config" and _same_config(mine, new[field]):
            continue
        if mine != new[field]:
            raise LogError(f"{log}: the log was written for {field} {mine!r}, this "
                           f"session has {new[field]!r}; use another log or the same settings")
    try:
        check_int("capacity", old.get("capacity"), 1, f"{log}: the header's")
    except ValueError as err:
        raise LogError(str(err)) from None


# --------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------

def _line(record: dict) -> str:
    return json.dumps(record, separators=(",", ":"))


def create_log(path: str, head: dict) -> None:
    """Write a new log holding only ``head`` (atomically)."""
    write_text_atomic(path, _line(head) + "\n")


def answer_record(*, iteration: int, answer: str, seconds: float | None, expert: str,
                  candidate: str, chain: int, theta, outcome: dict, best_iteration: int,
                  best_outcome: dict, value: float | None, success: float | None) -> dict:
    """An answer record (the fields of the module docstring, in the log's order),
    stamped with the current time; ``seconds`` is rounded to milliseconds."""
    return {"type": "answer", "iteration": iteration, "answer": answer, "time": _now(),
            "seconds": None if seconds is None else round(seconds, 3), "expert": expert,
            "candidate": candidate, "chain": chain, "theta": [float(x) for x in theta],
            "outcome": outcome, "best_iteration": best_iteration, "best_outcome": best_outcome,
            "value": value, "success": success}


def append_record(path: str, record: dict) -> None:
    """Append ``record`` as one line, durably (:func:`april_jax._io.append_line`).

    All or nothing: if the write or its fsync fails (or is interrupted), the
    file is cut back to its length before, so that a retry does not log the
    record twice.

    Raises:
      OSError: the write failed (the log is as it was).
    """
    size = os.path.getsize(path)
    try:
        append_line(path, _line(record))
    except BaseException:
        try:
            os.truncate(path, size)
        except OSError:
            pass
        raise


def drop_bad_line(log: str, contents: LogContents, notify: Callable[[str], None]) -> None:
    """Move a log's bad last line to ``LOG.bad`` and rewrite the log without it.

    Args:
      log: the log's path.
      contents: what :func:`read_log` read from it (``bad_line`` set).
      notify: called once with a message saying what was moved.
    """
    lineno, text = contents.bad_line
    with open(log + ".bad", "a", encoding="utf-8") as f:
        f.write(text + "\n")
    lines = [_line(r) for r in [contents.header, *contents.answers]]
    write_text_atomic(log, "\n".join(lines) + "\n")
    notify(f"{log}: line {lineno} is not a complete record (a crash while writing?); it was "
           f"moved to {log}.bad and the {len(contents.answers)} answer(s) before it are kept")


def same_outcome(logged: dict, rebuilt: dict) -> bool:
    """Whether a logged outcome is the rebuilt one: the same fields, integers
    and bools equal, floats within 1e-4 relative (1e-5 absolute)."""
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

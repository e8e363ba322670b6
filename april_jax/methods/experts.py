"""Every expert APRIL can ask, and the answers they give.

An expert is a frozen, hashable (a static jit argument) ``expert(key,
new_outcome, best_outcome)`` that answers "is the new demonstration better than
the best so far?" with a bool (``True``: it is) or an int32 answer code
(:data:`YES`, :data:`NO`, :data:`EQUAL`, :data:`SKIP`); the APRIL loop
(:mod:`april_jax.methods.loop`) takes either, and :func:`check_answers` says
what it refuses.

* :class:`EmulatedExpert`: the env's own answer, ``env.prefers(new, best)``
  (docs/design.md §5);
* :class:`NoisyExpert`: the emulated answer, flipped with probability ``flip``;
* :class:`BoltzmannExpert`: "new is better" with probability
  ``sigmoid((s(new) − s(best)) / beta)``, ``s`` the env's trajectory score.

B-Pref ("SimTeacher", Lee et al., 2021) describes a fallible person by six
teachers, each reading the two trajectories' scores ``s(new)``, ``s(best)``
(the env's trajectory score, :func:`april_jax.methods.reference.trajectory_score`,
larger is better, in the env's own units: steps on mountain car, M + W on cancer):

* :func:`Mistake` ``(eps)``: the right answer, flipped with probability ``eps``
  (:class:`NoisyExpert`);
* :func:`Rational` ``(beta)``: "new is better" with probability
  ``sigmoid((s(new) − s(best)) / beta)`` (:class:`BoltzmannExpert`;
  ``beta`` is a temperature in score units, B-Pref's β is its inverse);
* :func:`Equal` ``(threshold)``: "equal" when ``|s(new) − s(best)| < threshold``;
* :func:`Skip` ``(threshold)``: no answer when both scores are ``≤ threshold``;
* :func:`Myopic` ``(gamma)``: later steps weigh more (``Σ_t γ^{n−1−t} r_t``);
  it reads the discounted per-step score of an env wrapped in
  :class:`envs.Discounted` with the same γ (cancer and mountain car have a
  per-step score), and is refused with an error on any other env;
* :class:`SimTeacher` ``(beta, gamma, eps, skip, equal)``: all of them at once,
  applied in B-Pref's order: skip, then equal (on the undiscounted scores),
  then the rational (or perfect) answer, then the mistake, and "equal"
  overrides the result.

:func:`parse` reads the CLI's ``--expert`` specification (and :func:`env_for`
wraps the env for a myopic one).

References:
  Akrour, Schoenauer & Sebag (2012), APRIL, §2.2 (the expert's answer);
  Lee, Smith, Dragan & Abbeel (2021), B-Pref; docs/design.md §5.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_real
from april_jax.core.rollout import check_env

__all__ = ["NO", "YES", "EQUAL", "SKIP", "answer_code", "answer_name", "check_answers",
           "check_expert", "EmulatedExpert", "NoisyExpert", "BoltzmannExpert",
           "SimTeacher", "Equal", "Skip", "Myopic", "Mistake", "Rational", "parse",
           "parse_fields", "env_for", "TEACHER_KEYS"]

# --------------------------------------------------------------------------
# Answers
# --------------------------------------------------------------------------

NO, YES, EQUAL, SKIP = 0, 1, 2, 3
"""The answers an expert can give, as int32 codes: the best so far is better
(``NO``), the new demonstration is better (``YES``), they are equally good
(``EQUAL``), or no answer (``SKIP``: the query is spent, the archive unchanged).
An expert may also return a bool (``True`` = ``YES``)."""

_NAMES = {NO: "n", YES: "y", EQUAL: "e", SKIP: "s"}
_CODES_TEXT = "a bool or an int32 code (NO=0, YES=1, EQUAL=2, SKIP=3; True is YES)"


def answer_name(code: int) -> str:
    """An answer code as the log's letter: ``y``, ``n``, ``e`` (equal) or ``s`` (skip)."""
    try:
        return _NAMES[int(code)]
    except KeyError:
        raise ValueError(f"answer_name: code must be one of {sorted(_NAMES)}, got {code!r}") from None


def check_answers(answer: Any, where: str, *, shape: tuple[int, ...] | None = None,
                  name: str = "answer") -> None:
    """Raise unless ``answer`` holds answers: bools, or integer codes 0..3.

    The dtype and the shape are checked always; the values only where they
    can be read. ``answer`` may be concrete (a Python bool or int, a NumPy or
    JAX array), traced (inside jit or vmap) or abstract (what ``jax.eval_shape``
    returns). A traced code outside 0..3 cannot be refused: the loop treats it
    as :data:`SKIP` (the query is spent, the archive unchanged).

    Args:
      answer: the answer(s).
      where: the function or class the message names.
      shape: the shape the answers must have (None: any).
      name: what the message calls ``answer``.

    Raises:
      TypeError: not an array of bools or integers; a float (a probability or
        a score) is not an answer: threshold it first (``p > 0.5``).
      ValueError: the shape is not ``shape``, or a concrete code is outside 0..3.
    """
    if isinstance(answer, (numbers.Number, np.generic)):
        answer = np.asarray(answer)
    dtype = getattr(answer, "dtype", None)
    if dtype is None or not hasattr(answer, "shape"):
        raise TypeError(f"{where}: {name} must be {_CODES_TEXT}, got {type(answer).__name__}")
    is_bool = jnp.issubdtype(dtype, jnp.bool_)
    if not (is_bool or jnp.issubdtype(dtype, jnp.integer)):
        raise TypeError(f"{where}: {name} must be {_CODES_TEXT}, got dtype {dtype} (a float "
                        f"would be cast to an int code silently; threshold it, e.g. p > 0.5)")
    if shape is not None and tuple(answer.shape) != tuple(shape):
        raise ValueError(f"{where}: {name} must have shape {tuple(shape)}, got {tuple(answer.shape)}")
    if is_bool or isinstance(answer, (jax.ShapeDtypeStruct, jax.core.Tracer)):
        return
    codes = np.asarray(answer)
    bad = (codes < NO) | (codes > SKIP)
    if np.any(bad):
        raise ValueError(f"{where}: {name} must be {_CODES_TEXT}, got the code "
                         f"{int(codes[bad].flat[0])}")


def answer_code(answer: Any) -> jax.Array:
    """An expert's answer as an int32 code (:data:`YES`, :data:`NO`, :data:`EQUAL`,
    :data:`SKIP`): a bool is ``YES`` or ``NO``, an integer passes through.

    Raises:
      TypeError, ValueError: as :func:`check_answers` (a float; a concrete code
        outside 0..3).
    """
    check_answers(answer, "answer_code")
    return jnp.asarray(answer).astype(jnp.int32)


def check_expert(expert: Any, where: str) -> None:
    """Raise ``TypeError`` unless ``expert`` can be an expert: callable as
    ``expert(key, new_outcome, best_outcome)`` and hashable.

    What it returns is checked where the outcomes' shapes are known (the APRIL
    loop's ``init``, with ``jax.eval_shape`` and :func:`check_answers`).

    Raises:
      TypeError: a string (a specification: :func:`parse` reads it), a class
        rather than an instance, not callable with three arguments, or not
        hashable (the expert is a static jit argument).
    """
    if isinstance(expert, str):
        raise TypeError(f"{where}: expert must be an expert, not the string {expert!r}; for a "
                        f"specification use april_jax.methods.experts.parse({expert!r}, env)")
    if isinstance(expert, type):
        raise TypeError(f"{where}: expert must be an expert instance, e.g. {expert.__name__}(env), "
                        f"got the class {expert.__name__}")
    if not callable(expert):
        raise TypeError(f"{where}: expert must be callable as expert(key, new_outcome, "
                        f"best_outcome) (EmulatedExpert(env), SimTeacher(env, ...), ...), got "
                        f"{type(expert).__name__}")
    try:
        hash(expert)
    except TypeError:
        raise TypeError(f"{where}: expert must be hashable (a frozen dataclass or a function: it "
                        f"is a static jit argument), got {type(expert).__name__}") from None
    try:
        signature = inspect.signature(expert)
    except (TypeError, ValueError):  # a builtin without a signature: trust it
        return
    try:
        signature.bind(None, None, None)
    except TypeError:
        raise TypeError(f"{where}: expert must take three arguments, expert(key, new_outcome, "
                        f"best_outcome); {type(expert).__name__} takes {signature}") from None


# --------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------

def _hashable_params(env: Any, params: Any, where: str) -> Any:
    if params is None:
        params = env.default_params()
    try:
        hash(params)
    except TypeError as err:
        raise TypeError(f"{where}: params must be hashable (Python numbers, not arrays)") from err
    return params


def _needs_score(env: Any, where: str) -> None:
    from april_jax.methods.reference import has_trajectory_score
    if not has_trajectory_score(env):
        raise ValueError(f"{where}: env {env.name!r} has no trajectory score; give it a "
                         f"score(outcome, params) method (larger is better)")


def _check_myopic(env: Any, gamma: float, where: str) -> None:
    from envs.myopic import Discounted, has_step_score
    if isinstance(env, Discounted):
        if float(env.gamma) != float(gamma):
            raise ValueError(f"{where}: gamma = {gamma:g} but the env is Discounted with gamma = "
                             f"{env.gamma:g}; use the same")
        return
    name = getattr(env, "name", env)
    if has_step_score(env):
        raise ValueError(
            f"{where}: gamma < 1 (Myopic) reads the discounted per-step score: wrap the env, "
            f"env = envs.Discounted(env, {gamma:g}), and run APRIL on the wrapped env")
    raise ValueError(
        f"{where}: gamma < 1 (Myopic) needs a per-step score, and env {name!r} has none "
        f"(step_score(state, next_state, params); cancer and mountain_car have one)")


# --------------------------------------------------------------------------
# The emulated expert and its fallible variants
# --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class EmulatedExpert:
    """The env's own expert: ``env.prefers(new, best)`` (docs/design.md §5).

    Raises:
      TypeError: ``env`` is not an environment (:func:`~april_jax.core.rollout.check_env`).
    """

    env: Any

    def __post_init__(self):
        check_env(self.env, "EmulatedExpert")

    def __call__(self, key: jax.Array, new: Any, best: Any) -> jax.Array:
        del key
        return jnp.asarray(self.env.prefers(new, best), bool)


@dataclasses.dataclass(frozen=True)
class NoisyExpert:
    """The emulated expert, whose answer is flipped with probability ``flip``.

    Attributes:
      env: the env.
      flip: the probability of a flipped answer, in [0, 1].

    Raises:
      TypeError: ``env`` is not an environment, ``flip`` not a real number.
      ValueError: ``flip`` outside [0, 1] (or NaN).
    """

    env: Any
    flip: float = 0.1

    def __post_init__(self):
        check_env(self.env, "NoisyExpert")
        check_real("flip", self.flip, "NoisyExpert", low=0.0, high=1.0)

    def __call__(self, key: jax.Array, new: Any, best: Any) -> jax.Array:
        answer = jnp.asarray(self.env.prefers(new, best), bool)
        return answer ^ jax.random.bernoulli(key, self.flip)


@dataclasses.dataclass(frozen=True)
class BoltzmannExpert:
    """A fallible expert that errs more on close calls (Boltzmann / Bradley–Terry).

    It prefers the new demonstration with probability
    ``sigmoid((s(new) − s(best)) / beta)``, where ``s`` is the env's
    trajectory score in its own units, consistent with ``env.prefers``
    (:func:`april_jax.methods.reference.trajectory_score`: mountain car −steps, or
    −1000 − 1000·(goal − highest position) short of the top; cancer −(M + W)
    for a survivor, −100 − months short of the horizon for a death). So
    ``beta`` is in steps on mountain car and in units of M + W on cancer; ties
    are a coin flip.

    Attributes:
      env: the env.
      beta: the temperature (a finite number > 0); small is nearly the emulated expert.
      params: the env params the score reads (default ``env.default_params()``);
        must be hashable (Python numbers), as the expert is a static argument.

    Raises:
      TypeError: ``env`` is not an environment, ``beta`` not a real number,
        ``params`` not hashable.
      ValueError: ``beta`` not finite and > 0; the env has no trajectory score.
    """

    env: Any
    beta: float = 1.0
    params: Any = None

    def __post_init__(self):
        where = "BoltzmannExpert"
        check_env(self.env, where)
        check_real("beta", self.beta, where, low=0.0, high=math.inf, low_open=True,
                   high_open=True)
        object.__setattr__(self, "params", _hashable_params(self.env, self.params, where))
        _needs_score(self.env, where)

    def __call__(self, key: jax.Array, new: Any, best: Any) -> jax.Array:
        from april_jax.methods.reference import trajectory_score
        d = trajectory_score(self.env, new, self.params) - trajectory_score(
            self.env, best, self.params)
        return jax.random.bernoulli(key, jax.nn.sigmoid(d / jnp.float32(self.beta)))


# --------------------------------------------------------------------------
# B-Pref's simulated teachers
# --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class SimTeacher:
    """B-Pref's simulated teacher: skip, equal, myopic, rational and mistake at once.

    Attributes:
      env: the env (its trajectory score and, for a perfect answer, ``prefers``).
      beta: the rational teacher's temperature in score units (> 0), or None
        for the perfect answer ``env.prefers(new, best)``.
      gamma: the myopic discount in (0, 1]; below 1 the yes/no answer (perfect
        or rational) compares ``outcome.discounted`` of an env wrapped in
        :class:`envs.Discounted` with this γ (skip and equal read the
        undiscounted score, as in B-Pref).
      eps: probability in [0, 1] of flipping the yes/no answer (a mistake).
      skip: no answer (:data:`SKIP`) when both scores are ``≤ skip`` (a
        finite number); None (default) never skips.
      equal: "equal" (:data:`EQUAL`) when the scores differ by less than
        ``equal`` (finite, ≥ 0; 0, the default, never).
      params: the env params the score reads (default ``env.default_params()``;
        hashable).

    With every option off it answers exactly as the emulated expert. The
    random draws are two uniforms of the key (``jax.random.uniform(key,
    (2,))``): the first decides the rational answer, the second the mistake.

    Raises:
      TypeError: ``env`` is not an environment (a name: ``envs.make(name)``),
        a setting is not a real number (a bool, a string), ``params`` is not
        hashable.
      ValueError: a setting outside its range (or NaN); a setting that reads
        the score on an env without one; ``gamma < 1`` on an env that is not
        :class:`envs.Discounted` with the same γ.
    """

    env: Any
    beta: float | None = None
    gamma: float = 1.0
    eps: float = 0.0
    skip: float | None = None
    equal: float = 0.0
    params: Any = None

    def __post_init__(self):
        where = type(self).__name__
        check_env(self.env, where)
        inf = math.inf
        check_real("beta", self.beta, where, low=0.0, high=inf, low_open=True, high_open=True,
                   allow_none=True)
        check_real("gamma", self.gamma, where, low=0.0, high=1.0, low_open=True)
        check_real("eps", self.eps, where, low=0.0, high=1.0)
        check_real("skip", self.skip, where, low=-inf, high=inf, low_open=True, high_open=True,
                   allow_none=True)
        check_real("equal", self.equal, where, low=0.0, high=inf, high_open=True)
        object.__setattr__(self, "params", _hashable_params(self.env, self.params, where))
        if self.beta is not None or self.skip is not None or self.equal > 0:
            _needs_score(self.env, where)
        if self.gamma < 1.0:
            _check_myopic(self.env, self.gamma, where)

    def __call__(self, key: jax.Array, new: Any, best: Any) -> jax.Array:
        from april_jax.methods.reference import trajectory_score
        u_rational, u_mistake = jax.random.uniform(key, (2,))
        needs_score = self.beta is not None or self.skip is not None or self.equal > 0
        if needs_score:
            s_new = trajectory_score(self.env, new, self.params)
            s_best = trajectory_score(self.env, best, self.params)
            d = s_new - s_best
        if self.gamma < 1.0:  # myopic: the yes/no answer reads the discounted sums
            d_yes = new.discounted - best.discounted
            perfect = d_yes > 0
        else:
            d_yes = d if needs_score else None
            perfect = jnp.asarray(self.env.prefers(new, best), bool)
        if self.beta is None:
            yes = perfect
        else:
            yes = u_rational < jax.nn.sigmoid(d_yes / jnp.float32(self.beta))
        yes = yes ^ (u_mistake < jnp.float32(self.eps))
        code = jnp.where(yes, YES, NO).astype(jnp.int32)
        if self.equal > 0:
            code = jnp.where(jnp.abs(d) < jnp.float32(self.equal), EQUAL, code)
        if self.skip is not None:
            code = jnp.where(jnp.maximum(s_new, s_best) <= jnp.float32(self.skip), SKIP, code)
        return code.astype(jnp.int32)


def Equal(env: Any, threshold: float, params: Any = None) -> SimTeacher:
    """B-Pref's "equal" teacher: ``EQUAL`` when ``|s(new) − s(best)| < threshold``,
    otherwise the perfect answer (a :class:`SimTeacher` with only ``equal``).

    Raises:
      TypeError, ValueError: ``threshold`` not a finite number > 0; as :class:`SimTeacher`.
    """
    check_real("threshold", threshold, "Equal", low=0.0, high=math.inf, low_open=True,
               high_open=True)
    return SimTeacher(env, equal=threshold, params=params)


def Skip(env: Any, threshold: float, params: Any = None) -> SimTeacher:
    """B-Pref's "skip" teacher: ``SKIP`` when both scores are ``≤ threshold``,
    otherwise the perfect answer (a :class:`SimTeacher` with only ``skip``).

    Raises:
      TypeError, ValueError: ``threshold`` not a finite number; as :class:`SimTeacher`.
    """
    check_real("threshold", threshold, "Skip", low=-math.inf, high=math.inf, low_open=True,
               high_open=True)
    return SimTeacher(env, skip=threshold, params=params)


def Myopic(env: Any, gamma: float, params: Any = None) -> SimTeacher:
    """B-Pref's myopic teacher: the trajectory whose per-step scores, step t of n
    weighed ``γ^(n−1−t)``, sum higher is better. ``env`` must be
    :class:`envs.Discounted` ``(inner, gamma)`` (refused with an error otherwise);
    ``gamma = 1`` is the perfect teacher on any env."""
    return SimTeacher(env, gamma=gamma, params=params)


def Mistake(env: Any, eps: float) -> NoisyExpert:
    """B-Pref's "mistake" teacher: :class:`NoisyExpert` ``(env, flip=eps)``.

    Raises:
      TypeError, ValueError: ``eps`` not a number in [0, 1]; as :class:`NoisyExpert`.
    """
    check_real("eps", eps, "Mistake", low=0.0, high=1.0)
    return NoisyExpert(env, eps)


def Rational(env: Any, beta: float, params: Any = None) -> BoltzmannExpert:
    """B-Pref's rational (Bradley–Terry) teacher: :class:`BoltzmannExpert`
    ``(env, beta)``, ``beta`` a temperature in score units (B-Pref's β is ``1 / beta``)."""
    return BoltzmannExpert(env, beta, params)


TEACHER_KEYS = {"eps": "eps", "flip": "eps", "mistake": "eps",
             "beta": "beta", "boltzmann": "beta", "rational": "beta",
             "equal": "equal", "skip": "skip", "gamma": "gamma", "myopic": "gamma"}
"""The keys of an ``--expert`` specification and the :class:`SimTeacher` field each sets."""


def parse(spec: str, env: Any, params: Any = None) -> Any:
    """A teacher from the CLI's ``--expert`` text.

    ``emulated`` is the env's expert; otherwise comma-separated ``KEY=VALUE``
    settings of :class:`SimTeacher`: ``eps`` (alias ``flip``, ``mistake``),
    ``beta`` (``boltzmann``, ``rational``), ``equal``, ``skip``, ``gamma``
    (``myopic``). One ``flip=P`` alone is :class:`NoisyExpert`
    and one ``boltzmann=B`` alone :class:`BoltzmannExpert`
    (the answers the robustness study measured); anything else is a
    :class:`SimTeacher`. Raises ``ValueError`` naming the bad setting.
    """
    fields = parse_fields(spec)
    if fields is None:
        return EmulatedExpert(env)
    if list(fields) == ["eps"]:
        return NoisyExpert(env, fields["eps"])
    if list(fields) == ["beta"]:
        return BoltzmannExpert(env, fields["beta"], params)
    return SimTeacher(env, params=params, **fields)


def env_for(spec: str, env: Any) -> Any:
    """The env a teacher of ``spec`` needs: ``envs.Discounted(env, gamma)`` for a
    myopic one (``gamma < 1``) on an env with a per-step score, else ``env``."""
    from envs.myopic import Discounted, has_step_score
    gamma = (parse_fields(spec) or {}).get("gamma", 1.0)
    if gamma < 1.0 and has_step_score(env) and not isinstance(env, Discounted):
        return Discounted(env, gamma)
    return env


def parse_fields(spec: str) -> dict | None:
    """The :class:`SimTeacher` fields of an ``--expert`` text (None for ``emulated``);
    checks the syntax and each value's range, with no env."""
    if not isinstance(spec, str):
        raise TypeError(f"--expert: the specification must be a string (emulated or "
                        f"KEY=VALUE[,KEY=VALUE...]), got {type(spec).__name__}")
    text = spec.strip()
    if text == "emulated":
        return None
    if not text:
        raise ValueError("--expert: empty; give emulated or KEY=VALUE[,KEY=VALUE...] with KEY "
                         f"one of {', '.join(TEACHER_KEYS)}")
    fields: dict = {}
    typed: dict = {}
    for part in text.split(","):
        key, eq, value = part.strip().partition("=")
        if key not in TEACHER_KEYS or not eq:
            raise ValueError(f"--expert: {part.strip()!r} is not KEY=VALUE with KEY one of "
                             f"{', '.join(TEACHER_KEYS)} (or the whole text 'emulated')")
        field = TEACHER_KEYS[key]
        if field in fields:
            raise ValueError(f"--expert: {field} is given twice")
        try:
            x = float(value)
        except ValueError:
            raise ValueError(f"--expert {key}={value}: not a number") from None
        fields[field] = x
        typed[field] = key
    allowed = {"eps": ("a number in [0, 1]", lambda x: 0.0 <= x <= 1.0),
               "beta": ("a finite number > 0", lambda x: 0.0 < x < math.inf),
               "equal": ("a finite number > 0", lambda x: 0.0 < x < math.inf),
               "skip": ("a finite number", math.isfinite),
               "gamma": ("a number in (0, 1]", lambda x: 0.0 < x <= 1.0)}
    for field, x in fields.items():
        what, ok = allowed[field]
        if not ok(x):
            raise ValueError(f"--expert {typed[field]}={x:g}: {typed[field]} must be {what}")
    return fields

"""Simulated teachers: B-Pref's vocabulary (Lee et al., 2021) for APRIL's expert.

B-Pref ("SimTeacher") describes a fallible person by six teachers, each reading
the two trajectories' scores ``s(new)``, ``s(best)`` (the env's trajectory
score, :func:`april_jax.methods.reference.trajectory_score`, larger is better, in the
env's own units: steps on mountain car, M + W on cancer):

* :func:`Mistake` ``(eps)``: the right answer, flipped with probability ``eps``
  (:class:`april_jax.methods.loop.NoisyExpert`);
* :func:`Rational` ``(beta)``: "new is better" with probability
  ``sigmoid((s(new) − s(best)) / beta)`` (:class:`april_jax.methods.loop.BoltzmannExpert`;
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

Every teacher is a frozen, hashable, jittable ``teacher(key, new_outcome,
best_outcome)`` returning an int32 answer code (:data:`april_jax.methods.loop.YES`,
``NO``, ``EQUAL``, ``SKIP``) or a bool; APRIL's loop takes either.
:func:`parse` reads the CLI's ``--expert`` specification (and :func:`env_for`
wraps the env for a myopic one).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any

import jax
import jax.numpy as jnp

from april_jax.methods.loop import EQUAL, NO, SKIP, YES, BoltzmannExpert, EmulatedExpert, NoisyExpert

__all__ = ["SimTeacher", "Equal", "Skip", "Myopic", "Mistake", "Rational", "parse",
           "parse_fields", "env_for", "SPEC_KEYS", "answer_name"]

_NAMES = {NO: "n", YES: "y", EQUAL: "e", SKIP: "s"}


def answer_name(code: int) -> str:
    """An answer code as the log's letter: ``y``, ``n``, ``e`` (equal) or ``s`` (skip)."""
    try:
        return _NAMES[int(code)]
    except KeyError:
        raise ValueError(f"answer_name: code must be one of {sorted(_NAMES)}, got {code!r}") from None


def _real(name: str, value: Any, where: str, lo: float, hi: float, lo_open: bool) -> float:
    """``value`` as a float in ``(lo, hi]`` (``lo_open``) or ``[lo, hi]``, else ValueError."""
    ok = not isinstance(value, bool) and isinstance(value, numbers.Real) and not math.isnan(value)
    if not (ok and (lo < value if lo_open else lo <= value) and value <= hi):
        raise ValueError(f"{where}: {name} must be a number in {'(' if lo_open else '['}{lo:g}, "
                         f"{hi:g}], got {value!r}")
    return float(value)


def _hashable_params(env: Any, params: Any, where: str) -> Any:
    if params is None:
        params = env.default_params()
    try:
        hash(params)
    except TypeError as err:
        raise ValueError(f"{where}: params must be hashable (Python numbers, not arrays)") from err
    return params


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
      skip: no answer (:data:`~april_jax.methods.loop.SKIP`) when both scores are
        ``≤ skip``; None (default) never skips.
      equal: "equal" (:data:`~april_jax.methods.loop.EQUAL`) when the scores differ by
        less than ``equal`` (≥ 0; 0, the default, never).
      params: the env params the score reads (default ``env.default_params()``;
        hashable).

    With every option off it answers exactly as the emulated expert. The
    random draws are two uniforms of the key (``jax.random.uniform(key,
    (2,))``): the first decides the rational answer, the second the mistake.
    """

    env: Any
    beta: float | None = None
    gamma: float = 1.0
    eps: float = 0.0
    skip: float | None = None
    equal: float = 0.0
    params: Any = None
    jittable = True

    def __post_init__(self):
        where = type(self).__name__
        if self.beta is not None:
            _real("beta", self.beta, where, 0.0, math.inf, lo_open=True)
            if not math.isfinite(float(self.beta)):
                raise ValueError(f"{where}: beta must be a finite number > 0 or None, "
                                 f"got {self.beta!r}")
        _real("gamma", self.gamma, where, 0.0, 1.0, lo_open=True)
        _real("eps", self.eps, where, 0.0, 1.0, lo_open=False)
        if self.skip is not None:
            if isinstance(self.skip, bool) or not isinstance(self.skip, numbers.Real) or not (
                    math.isfinite(float(self.skip))):
                raise ValueError(f"{where}: skip must be a finite number or None, got {self.skip!r}")
        _real("equal", self.equal, where, 0.0, math.inf, lo_open=False)
        if not math.isfinite(float(self.equal)):
            raise ValueError(f"{where}: equal must be a finite number >= 0, got {self.equal!r}")
        object.__setattr__(self, "params", _hashable_params(self.env, self.params, where))
        from april_jax.methods.reference import has_trajectory_score
        if (self.beta is not None or self.skip is not None or self.equal > 0) and \
                not has_trajectory_score(self.env):
            raise ValueError(f"{where}: env {self.env.name!r} has no trajectory score; give it "
                             f"a score(outcome, params) method (larger is better)")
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
    otherwise the perfect answer (a :class:`SimTeacher` with only ``equal``)."""
    if isinstance(threshold, numbers.Real) and not isinstance(threshold, bool) and threshold <= 0:
        raise ValueError(f"Equal: threshold must be a finite number > 0, got {threshold!r}")
    return SimTeacher(env, equal=threshold, params=params)


def Skip(env: Any, threshold: float, params: Any = None) -> SimTeacher:
    """B-Pref's "skip" teacher: ``SKIP`` when both scores are ``≤ threshold``,
    otherwise the perfect answer (a :class:`SimTeacher` with only ``skip``)."""
    return SimTeacher(env, skip=threshold, params=params)


def Myopic(env: Any, gamma: float, params: Any = None) -> SimTeacher:
    """B-Pref's myopic teacher: the trajectory whose per-step scores, step t of n
    weighed ``γ^(n−1−t)``, sum higher is better. ``env`` must be
    :class:`envs.Discounted` ``(inner, gamma)`` (refused with an error otherwise);
    ``gamma = 1`` is the perfect teacher on any env."""
    return SimTeacher(env, gamma=gamma, params=params)


def Mistake(env: Any, eps: float) -> NoisyExpert:
    """B-Pref's "mistake" teacher: :class:`~april_jax.methods.loop.NoisyExpert` ``(env, flip=eps)``."""
    return NoisyExpert(env, eps)


def Rational(env: Any, beta: float, params: Any = None) -> BoltzmannExpert:
    """B-Pref's rational (Bradley–Terry) teacher: :class:`~april_jax.methods.loop.BoltzmannExpert`
    ``(env, beta)``, ``beta`` a temperature in score units (B-Pref's β is ``1 / beta``)."""
    return BoltzmannExpert(env, beta, params)


SPEC_KEYS = {"eps": "eps", "flip": "eps", "mistake": "eps",
             "beta": "beta", "boltzmann": "beta", "rational": "beta",
             "equal": "equal", "skip": "skip", "gamma": "gamma", "myopic": "gamma"}
"""The keys of an ``--expert`` specification and the :class:`SimTeacher` field each sets."""


def parse(spec: str, env: Any, params: Any = None) -> Any:
    """A teacher from the CLI's ``--expert`` text.

    ``emulated`` is the env's expert; otherwise comma-separated ``KEY=VALUE``
    settings of :class:`SimTeacher`: ``eps`` (alias ``flip``, ``mistake``),
    ``beta`` (``boltzmann``, ``rational``), ``equal``, ``skip``, ``gamma``
    (``myopic``). One ``flip=P`` alone is :class:`~april_jax.methods.loop.NoisyExpert`
    and one ``boltzmann=B`` alone :class:`~april_jax.methods.loop.BoltzmannExpert`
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
    text = spec.strip()
    if text == "emulated":
        return None
    if not text:
        raise ValueError("--expert: empty; give emulated or KEY=VALUE[,KEY=VALUE...] with KEY "
                         f"one of {', '.join(SPEC_KEYS)}")
    fields: dict = {}
    typed: dict = {}
    for part in text.split(","):
        key, eq, value = part.strip().partition("=")
        if key not in SPEC_KEYS or not eq:
            raise ValueError(f"--expert: {part.strip()!r} is not KEY=VALUE with KEY one of "
                             f"{', '.join(SPEC_KEYS)} (or the whole text 'emulated')")
        field = SPEC_KEYS[key]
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

"""The environment contract shared by every april-jax task.

An environment is a frozen, hashable description object (no arrays inside, so
it can be a static argument of ``jax.jit``) with pure functions

    reset(key, params)                 -> StepResult
    step(key, state, action, params)   -> StepResult

key first, params last (the gymnax convention). ``params`` is a registered
pytree dataclass: fields that fix a shape or a loop length (the horizon) are
static metadata, everything else (physical constants, noise) is a leaf that a
study may ``vmap`` over. There is no auto-reset: once ``done`` is true the
trajectory has ended and every later step is masked out by the rollout.

``observation(state, params)`` and ``is_done(state, params)`` derive the
observation and the end flag from a state (``StepResult`` carries both, and the
rollout carries only the state through time).

Besides the dynamics an environment declares what the rest of APRIL needs:

* ``policy_input(obs, params)``: the policy's inputs, scaled to [-1, 1];
* ``action_from_output(output)``: the map from the network's raw output to a
  physical action (SPEC §5);
* ``sensorimotor(obs, action, params)``: the step's sensorimotor vector, each
  coordinate scaled to [-1, 1] (SPEC §2);
* ``outcome(final, params)``: a named summary of one trajectory, read from its
  final state, with what the expert and the metric need (an env keeps any
  running quantity it needs, e.g. the highest position so far, in its state,
  so the rollout never stores per-step states);
* ``prefers(a, b)``: the emulated expert, true where outcome ``a`` is strictly
  better than outcome ``b``;
* ``metric(outcome)``: the reported performance of a trajectory (lower is
  better for both paper tasks), and ``success(outcome)``;
* optionally ``report(outcome)``: a dict of further per-trajectory quantities
  the studies record beside the metric (cancer: ``survival``); default none;
* optionally ``score(outcome, params)``: a scalar, larger is better, consistent
  with ``prefers``, for the reference search and the Boltzmann expert;
* optionally ``step_score(state, next_state, params)``: a scalar per step,
  larger is better, whose sum over a trajectory ranks like ``score`` (up to a
  constant), for B-Pref's myopic teacher (:mod:`envs.myopic`).

A multi-agent env (``num_agents = N > 1``, the swarm) runs one shared policy
on every agent: its observation is (N, obs_dim) and its action (N, action_dim);
``policy_input`` and ``sensorimotor`` act per agent (on the last axis).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any, Generic, NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import numpy as np

State = TypeVar("State")
Params = TypeVar("Params")
Outcome = TypeVar("Outcome")


class StepResult(NamedTuple, Generic[State]):
    """What ``reset`` and ``step`` return.

    Attributes:
      obs: the observation the policy sees next (physical units), shape (obs_dim,).
      state: the full environment state.
      done: true once the trajectory has ended (absorbing).
    """

    obs: jax.Array
    state: Any
    done: jax.Array


def pytree_dataclass(cls):
    """A frozen dataclass registered as a pytree.

    Fields declared with ``static_field()`` are treedef metadata (hashable,
    a change retraces); all others are leaves.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    return jax.tree_util.register_dataclass(cls)


def static_field(**kwargs):
    """A dataclass field that is static pytree metadata (fixes shapes)."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def check_concrete(name: str, value: Any, *, minimum: float, strict: bool,
                   where: str) -> None:
    """Raise ``ValueError`` if a concrete numeric ``value`` is out of range.

    Tracers and abstract values are skipped: validation happens at the Python
    boundary, before anything compiles, never inside a traced computation.
    """
    if isinstance(value, jax.core.Tracer):
        return
    if isinstance(value, numbers.Number) or isinstance(value, (np.ndarray, np.generic)):
        arr = np.asarray(value, dtype=float)
    elif isinstance(value, jax.Array):
        try:
            arr = np.asarray(value, dtype=float)
        except Exception as err:  # abstract arrays cannot be read back
            raise TypeError(f"{where}: {name} must be a number, got {value!r}") from err
    else:
        return
    bad = ~np.isfinite(arr) | ((arr <= minimum) if strict else (arr < minimum))
    if np.any(bad):
        op = ">" if strict else ">="
        raise ValueError(
            f"{where}: {name} must be finite and {op} {minimum}, got {value!r}"
        )


def check_int(name: str, value: Any, minimum: int, where: str, *,
              allow_none: bool = False) -> int | None:
    """Return ``value`` as an int; raise ``ValueError`` unless it is an integer
    (not a bool) ``>= minimum`` (or None, with ``allow_none``).

    The one integer check of the project: the envs use it, and the algorithm
    (``april_jax._checks``) re-exports it, since envs import nothing from april_jax.
    """
    if allow_none and value is None:
        return None
    if (isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral)
            or value < minimum):
        raise ValueError(f"{where}: {name} must be an integer >= {minimum}"
                         f"{' or None' if allow_none else ''}, got {value!r}")
    return int(value)


def check_positive_int(name: str, value: Any, where: str) -> None:
    """Raise ``ValueError`` unless ``value`` is an integer (not a bool) >= 1."""
    check_int(name, value, 1, where)


def check_real(name: str, value: Any, where: str, *, low: float | None = None,
               high: float | None = None, low_open: bool = False, high_open: bool = False,
               allow_none: bool = False) -> float | None:
    """Return ``value`` as a float; raise unless it is a real number in range.

    The one "a real number, not a bool, not NaN" check of the project (the envs
    use it; ``april_jax._checks`` re-exports it).

    Args:
      name: the parameter's name, as the user spells it.
      value: what the user gave.
      where: the function or class the message names, e.g. ``"APRILConfig"``.
      low, high: the bounds (``None``: unbounded on that side).
      low_open, high_open: exclude the bound itself.
      allow_none: accept ``None`` (returned as is).

    Returns:
      ``float(value)``, or ``None`` when ``allow_none`` and ``value is None``.

    Raises:
      TypeError: ``value`` is a bool, a string or any non-real (a NumPy or JAX
        scalar of a real dtype is accepted).
      ValueError: ``value`` is NaN or outside the range.
    """
    if allow_none and value is None:
        return None
    rng = _range_text(low, high, low_open, high_open)
    if isinstance(value, (np.ndarray, jax.Array)) and np.shape(value) == () and not isinstance(
            value, jax.core.Tracer) and np.issubdtype(np.asarray(value).dtype, np.number):
        value = np.asarray(value).item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{where}: {name} must be a real number {rng}"
                        f"{' or None' if allow_none else ''}, got {value!r} "
                        f"({type(value).__name__})")
    v = float(value)
    bad = math.isnan(v)
    if low is not None:
        bad = bad or (v <= low if low_open else v < low)
    if high is not None:
        bad = bad or (v >= high if high_open else v > high)
    if bad:
        raise ValueError(f"{where}: {name} must be a real number {rng}, got {value!r}")
    return v


def _range_text(low, high, low_open, high_open) -> str:
    if low is None and high is None:
        return "(finite or infinite, not NaN)"
    if high is None:
        return f"{'>' if low_open else '>='} {low}"
    if low is None:
        return f"{'<' if high_open else '<='} {high}"
    return f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"


def check_bool(name: str, value: Any, where: str) -> bool:
    """Return ``value`` if it is a bool (Python or NumPy); raise ``TypeError`` otherwise."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{where}: {name} must be True or False, got {value!r}")
    return bool(value)


def check_choice(name: str, value: Any, choices, where: str):
    """Return ``value`` if it is one of ``choices``; raise ``ValueError`` naming them."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{where}: {name} must be one of "
                         + ", ".join(repr(c) for c in choices) + f", got {value!r}")
    return value


class Environment(Generic[State, Params, Outcome]):
    """Base class of the contract; subclasses are frozen dataclasses."""

    #: registry name, e.g. "mountain_car"
    name: str = ""
    #: length of the observation (= number of policy inputs)
    obs_dim: int = 0
    #: length of the sensorimotor vector of a step
    sensorimotor_dim: int = 0
    #: length of the physical action vector (1 for both paper tasks)
    action_dim: int = 1
    #: hidden units of the paper's policy network for this task
    default_hidden: int = 0
    #: True if ``step`` draws random numbers (the paper then uses K = 11)
    stochastic: bool = False
    #: agents that share one policy (the swarm's robots); with N > 1 the
    #: observation is (N, obs_dim), the action (N, action_dim) and the
    #: sensorimotor vector (N, sensorimotor_dim), per agent
    num_agents: int = 1

    def default_params(self) -> Params:
        raise NotImplementedError

    def horizon(self, params: Params) -> int:
        """Maximal number of steps of a trajectory (static)."""
        raise NotImplementedError

    def reset(self, key: jax.Array, params: Params) -> StepResult:
        raise NotImplementedError

    def step(self, key: jax.Array, state: State, action: jax.Array,
             params: Params) -> StepResult:
        raise NotImplementedError

    def observation(self, state: State, params: Params) -> jax.Array:
        raise NotImplementedError

    def is_done(self, state: State, params: Params) -> jax.Array:
        raise NotImplementedError

    def _result(self, state: State, params: Params) -> StepResult:
        return StepResult(self.observation(state, params), state,
                          self.is_done(state, params))

    def policy_input(self, obs: jax.Array, params: Params) -> jax.Array:
        raise NotImplementedError

    def action_from_output(self, output: jax.Array) -> jax.Array:
        raise NotImplementedError

    def sensorimotor(self, obs: jax.Array, action: jax.Array,
                     params: Params) -> jax.Array:
        raise NotImplementedError

    def outcome(self, final: State, params: Params) -> Outcome:
        raise NotImplementedError

    def prefers(self, a: Outcome, b: Outcome) -> jax.Array:
        raise NotImplementedError

    def metric(self, outcome: Outcome) -> jax.Array:
        raise NotImplementedError

    def success(self, outcome: Outcome) -> jax.Array:
        raise NotImplementedError

    def report(self, outcome: Outcome) -> dict[str, jax.Array]:
        """Further per-trajectory quantities recorded beside the metric (optional)."""
        del outcome
        return {}

    def check_params(self, params: Params) -> None:
        """Validate concrete parameter values; raise ``ValueError`` if bad."""

    def check_action(self, action: Any) -> None:
        """Validate an action's shape (Python level, before compiling)."""
        shape = np.shape(action)
        if shape not in ((), (self.action_dim,)):
            raise ValueError(
                f"{self.name}.step: action must be a scalar or have shape "
                f"({self.action_dim},), got shape {shape}"
            )


class ReturnExpert:
    """The expert and the metrics of an env scored by its return (the adapters).

    A mixin for an :class:`Environment` whose outcome has ``ret`` (the
    episode's return) and ``length`` fields and which has a ``solved``
    attribute (the return that counts as solved, or None): the expert prefers
    the higher return, the metric is minus the return (lower is better, as for
    every env here), success is reaching ``solved``.
    """

    def prefers(self, a, b) -> jax.Array:
        return a.ret > b.ret

    def metric(self, outcome) -> jax.Array:
        return -outcome.ret

    def success(self, outcome) -> jax.Array:
        if self.solved is None:
            return jnp.zeros(jnp.shape(outcome.ret), bool)
        return outcome.ret >= self.solved

    def success_threshold(self) -> tuple[str, float]:
        """``(op, value)`` on the metric (minus the return) for the studies' tables."""
        return ("<=", -self.solved) if self.solved is not None else ("<", -float("inf"))

    def score(self, outcome, params) -> jax.Array:
        """The return (larger is better; the reference search and the Boltzmann expert)."""
        del params
        return outcome.ret

    def report(self, outcome) -> dict[str, jax.Array]:
        return {"return": outcome.ret, "length": outcome.length}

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
  physical action (docs/design.md §5);
* ``sensorimotor(obs, action, params)``: the step's sensorimotor vector, each
  coordinate scaled to [-1, 1] (docs/design.md §2);
* ``outcome(final, params)``: a named summary of one trajectory, read from its
  final state, with what the expert and the metric need (an env keeps any
  running quantity it needs, e.g. the highest position so far, in its state:
  the rollout records per-step states only when asked, for the page);
* ``prefers(a, b)``: the emulated expert, true where outcome ``a`` is strictly
  better than outcome ``b``;
* ``metric(outcome)``: the reported performance of a trajectory (lower is
  better for every env here), and ``success(outcome)``.

The optional methods (docs/environments.md, "The optional methods"): what the
library asks an env, so that it never tests an env's name. The base class's
:class:`Environment` has a default for some and a stub for the others;
:func:`offers` tells whether an env has one.

* ``report(outcome)``: further per-trajectory quantities the studies record
  beside the metric (cancer: ``survival``); default none;
* ``score(outcome, params)``: the expert's scalar, larger is better,
  consistent with ``prefers``, for the reference search and the Boltzmann
  expert;
* ``step_score(state, next_state, params)``: a scalar per step, larger is
  better, whose sum over a trajectory ranks like ``score`` (up to a constant),
  for B-Pref's myopic teacher (:mod:`envs.myopic`);
* ``success_threshold()``: ``(op, value)`` on the metric that counts as a
  success, for the studies' tables;
* ``sensorimotor_labels()``: ``((label, index), ...)``, the coordinates a
  plot of the learner's view shows; default every ``sensorimotor[i]``;
* ``physical_view(states, actions, params)``: a :class:`PhysicalView`, what
  the web page draws of one trajectory in physical units.

An env with a params dataclass whose defaults are the paper's values names it
``params_type`` (and the field holding the horizon, ``horizon_field``); the
base class then supplies ``default_params``, ``horizon`` and ``check_params``.

A multi-agent env (``num_agents = N > 1``, the swarm) runs one shared policy
on every agent: its observation is (N, obs_dim) and its action (N, action_dim);
``policy_input`` and ``sensorimotor`` act per agent (on the last axis).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any, ClassVar, Generic, NamedTuple, TypeVar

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


class Series(NamedTuple):
    """One physical quantity over the frames of a trajectory (the page's plots).

    Attributes:
      name: what it is, e.g. ``"tumour size M"``.
      unit: its unit (``""``: none).
      values: (frames,), one value per frame; NaN where it has none (the
        action after the last step).
      lo, hi: the plot's axis; ``None``: the finite values' min / max.
    """

    name: str
    unit: str
    values: np.ndarray
    lo: float | None = None
    hi: float | None = None


class PhysicalView(NamedTuple):
    """What the web page draws of one trajectory (:meth:`Environment.physical_view`).

    Attributes:
      kind: the scene the page draws, named by what it shows (the page knows
        scenes, not envs): ``"hill"`` (a car on a hill curve, needs
        ``scene["hill"]``), ``"patient"`` (a patient's months, ``scene["death"]``),
        ``"plane"`` (robots on a plane, ``scene["robots"]``, ``"radius"``,
        ``"extent"``) or ``"series"`` (the series alone).
      time: the clock: ``name`` is its label (``"step"``, ``"month"``), one
        value per frame.
      series: the quantities plotted under the scene.
      scene: what the scene draws besides (None: nothing), JSON-ready (NumPy
        arrays are rounded for the page); ``"robots"`` ((frames, N, 2) positions on a
        plane of half-width ``"extent"``) is sketched as trails in the
        thumbnail.
      sketch: how many of ``series`` the thumbnail sketches otherwise.
    """

    kind: str
    time: Series
    series: tuple
    scene: dict | None = None
    sketch: int = 1


def offers(env: Any, method: str) -> bool:
    """Whether ``env`` has the optional contract method ``method`` (e.g. ``"score"``).

    True where ``getattr(env, method)`` is callable and, for the optional
    methods without a default (:data:`OPTIONAL`), is not the stub of
    :class:`Environment` (an env need not subclass it: duck typing is enough).
    """
    fn = getattr(env, method, None)
    if not callable(fn):
        return False
    stub = Environment.__dict__.get(method) if method in OPTIONAL else None
    return stub is None or getattr(fn, "__func__", None) is not stub


OPTIONAL = ("score", "step_score", "success_threshold", "physical_view")
"""The optional methods of the contract that have no default (:func:`offers`)."""


class Environment(Generic[State, Params, Outcome]):
    """Base class of the contract; subclasses are frozen dataclasses.

    The required methods raise ``NotImplementedError`` here; of the optional
    ones (module docstring) ``report`` and ``sensorimotor_labels`` have a
    default, the others (:data:`OPTIONAL`) a stub that :func:`offers` does
    not count. With ``params_type`` set, ``default_params``, ``horizon`` and
    ``check_params`` come from the params class.
    """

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
    #: the params dataclass (its defaults the paper's values); with it the base
    #: class supplies ``default_params``, ``horizon`` and ``check_params``
    params_type: ClassVar[type | None] = None
    #: the static field of ``params_type`` that holds the horizon
    horizon_field: ClassVar[str] = "horizon"

    def default_params(self) -> Params:
        """The paper's parameters: ``params_type()``."""
        if self.params_type is None:
            raise NotImplementedError(f"{self.name}: default_params (or params_type)")
        return self.params_type()

    def horizon(self, params: Params) -> int:
        """Maximal number of steps of a trajectory (static): ``params.<horizon_field>``."""
        if self.params_type is None:
            raise NotImplementedError(f"{self.name}: horizon (or params_type)")
        return getattr(params, self.horizon_field)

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

    def sensorimotor_labels(self) -> tuple[tuple[str, int], ...]:
        """``(label, index)`` of the sensorimotor coordinates a plot shows (optional).

        What a person reads beside the scaled coordinates (every one in
        [-1, 1]), e.g. mountain car's ``(("position", 0), ("velocity", 1),
        ("force", 2))``. Default: every coordinate, labelled ``sensorimotor[i]``.
        """
        return tuple((f"sensorimotor[{i}]", i) for i in range(self.sensorimotor_dim))

    # ----- optional, no default: :func:`offers` is false for these stubs

    def score(self, outcome: Outcome, params: Params) -> jax.Array:
        """The expert's scalar of a trajectory, larger is better (optional).

        Consistent with :meth:`prefers` (``prefers(a, b)`` implies ``score(a) >
        score(b)``, in the env's own units), so that a mean over rollouts is a
        fitness: what the reference search maximises and the Boltzmann expert
        softens. Leaves of ``outcome`` may carry batch axes.
        """
        raise NotImplementedError(f"env {self.name!r} has no score(outcome, params)")

    def step_score(self, state: State, next_state: State, params: Params) -> jax.Array:
        """A scalar per step, larger is better, whose sum over a trajectory ranks
        like :meth:`score` up to a constant (optional; :mod:`envs.myopic`)."""
        raise NotImplementedError(f"env {self.name!r} has no step_score(state, next_state, params)")

    def success_threshold(self) -> tuple[str, float]:
        """``(op, value)``: a trajectory succeeds where ``metric op value``, with
        ``op`` one of ``"<"``, ``"<="`` (optional; the studies' tables)."""
        raise NotImplementedError(f"env {self.name!r} has no success_threshold()")

    def physical_view(self, states: State, actions: np.ndarray, params: Params) -> PhysicalView:
        """What the web page draws of one trajectory, in physical units (optional).

        Args:
          states: the env's state of every frame as NumPy leaves with a leading
            frame axis: the state before each valid step, then the state
            after the last one (frames = valid steps + 1).
          actions: (frames − 1, action_dim), or (frames − 1, N, action_dim)
            for N agents: the physical actions of the valid steps.
          params: the env's params.

        Returns:
          A :class:`PhysicalView`.
        """
        raise NotImplementedError(f"env {self.name!r} has no physical_view(states, actions, params)")

    def check_params(self, params: Params) -> None:
        """Validate concrete parameter values (Python level, before compiling).

        With ``params_type``: ``params`` must be one, and its own checks
        (``__post_init__``) run again on its current values; without, nothing.

        Raises:
          TypeError: ``params`` is not a ``params_type``.
          ValueError: a value is out of range (the params class's message).
        """
        if self.params_type is None:
            return
        if not isinstance(params, self.params_type):
            raise TypeError(f"{self.name}: params must be {self.params_type.__name__}, "
                            f"got {type(params).__name__}")
        post_init = getattr(self.params_type, "__post_init__", None)
        if post_init is not None:
            post_init(params)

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

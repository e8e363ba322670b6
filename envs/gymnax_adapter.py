"""gymnax environments behind the april-jax contract: ``envs.from_gymnax``.

    >>> import envs
    >>> env, params = envs.from_gymnax("CartPole-v1")      # or envs.make("gymnax:CartPole-v1")

``params`` is gymnax's own ``EnvParams`` (a pytree: every physical constant a
leaf a study may ``vmap`` over); the adapter is a frozen, hashable description
(a valid static ``jit`` argument) that holds the env's id, never the gymnax
object itself, so two adapters of the same id are equal and share compiled code.

What APRIL sees (issue 19):

* **Dynamics.** ``reset`` and ``step`` call gymnax's ``reset_env`` and
  ``step_env`` (no auto-reset) with the key they are given. The adapter's state
  carries the gymnax state, the last observation, the return so far, the step
  count and gymnax's ``terminated`` flag. The trajectory ends at
  ``terminated`` or after ``max_steps`` steps (default: the env's
  ``max_steps_in_episode``, which fixes the horizon) and then stays ended: a
  step after the end changes nothing (absorbing), as in our own envs.
* **Inputs.** ``policy_input`` is the flattened observation scaled to [-1, 1]
  by the observation space's bounds, ``(obs - centre) / half_width``, clipped.
  Where a bound is infinite (|bound| >= ``INFINITE``), the coordinate is
  divided by a fixed scale shipped in ``envs/gymnax_scales.json``: the 99th
  percentile of |obs| over every step of 1000 random policies θ ~ N(0, I) of the
  env's default network, written once by ``benchmarks/studies/gymnax_scales.py``
  (CartPole-v1: the cart's and the pole's velocities). ``obs_scale=`` sets
  those scales by hand for an env without a shipped entry.
* **Actions.** ``Discrete(2)``: one output, action 1 where tanh(o) > 0;
  ``Discrete(3)``: one output, thresholds at ±1/3 (0, 1, 2), as mountain car;
  ``Discrete(n > 3)``: argmax of n outputs. ``Box``: tanh of one output per
  coordinate, scaled to the bounds (which must be finite). The policy's output
  size (``action_dim``) follows.
* **Sensorimotor.** The scaled observation plus the scaled action
  (a discrete action a as 2a / (n − 1) − 1, a box action as tanh(o)).
* **Outcome.** The return, the length, whether gymnax terminated it, the
  final observation.
* **Randomness.** ``stochastic`` is true: gymnax's resets draw the start
  state from the key (every classic-control task does), so APRIL rolls each
  self-training candidate out K = 11 times and records the mean over 100
  evaluation rollouts (docs/design.md §3, §5).
* **Expert.** ``prefers``: the higher return (an expert who knows the task).
  The rewards never reach APRIL, only the expert.
* **Metric.** ``metric`` is the negated return (lower is better, as for every
  env of the project); ``report`` gives the return itself beside it, and
  ``success`` is a return of at least the env's solved threshold
  (gymnasium's ``reward_threshold``, :data:`SOLVED`), never where none is
  defined (Pendulum-v1).

Supported: gymnax envs whose observation space is a ``Box`` and whose action
space is ``Discrete`` or a ``Box`` with finite bounds; anything else is an
error that says so.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.base import Environment, ReturnExpert, StepResult, check_int, pytree_dataclass

__all__ = ["GymnaxEnv", "GymnaxOutcome", "GymnaxState", "INFINITE", "SCALES_PATH", "SOLVED",
           "from_gymnax", "gymnax_module", "gymnax_names", "load_scales", "space_bounds"]

SOLVED = {"CartPole-v1": 475.0, "Acrobot-v1": -100.0, "MountainCar-v0": -110.0,
          "MountainCarContinuous-v0": 90.0}
"""Return at which a task counts as solved: gymnasium's ``reward_threshold``
for the same id (Pendulum-v1 has none)."""

INFINITE = 1e6
"""An observation bound of at least this magnitude counts as infinite."""

SCALES_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "gymnax_scales.json")
"""The shipped scales of infinite observation bounds (``benchmarks/studies/gymnax_scales.py``)."""

DEFAULT_HIDDEN = 9
"""Hidden units of the policy network (mountain car's, docs/design.md §5)."""


def gymnax_module():
    """The ``gymnax`` package, imported on first use (an optional dependency).

    Raises:
      ImportError: gymnax is not installed (with the pip line that installs it).
    """
    try:
        import gymnax
    except ImportError as err:  # pragma: no cover - the test and bench extras install it
        raise ImportError("envs.from_gymnax needs gymnax: pip install 'april-jax[test]' "
                          "or pip install gymnax") from err
    return gymnax


def gymnax_names() -> tuple[str, ...]:
    """The ids ``gymnax.make`` accepts (``gymnax.registered_envs``)."""
    return tuple(gymnax_module().registered_envs)


@functools.cache
def load_scales(path: str = SCALES_PATH) -> dict:
    """The shipped scales: ``{env id: {"scale": [float or null per coordinate], ...}}``."""
    with open(path, encoding="utf-8") as f:
        return json.load(f)


@functools.lru_cache(maxsize=64)
def _make_gymnax(env_id: str, env_kwargs: tuple) -> Any:
    return gymnax_module().make(env_id, **dict(env_kwargs))[0]


@pytree_dataclass
class GymnaxState:
    env_state: Any  # gymnax's own state
    obs: jax.Array  # (obs_dim,) float32, the last observation, flattened
    ret: jax.Array  # float32, the return so far
    t: jax.Array  # int32, steps taken
    terminated: jax.Array  # bool, gymnax's terminated flag of the last step


class GymnaxOutcome(NamedTuple):
    """A trajectory's summary: what the expert and the metric read."""

    ret: jax.Array  # float32, the return
    length: jax.Array  # int32, steps taken
    terminated: jax.Array  # bool, ended by the env (not by the horizon)
    final_obs: jax.Array  # (obs_dim,) float32


def _last_axis(values: tuple, like: jax.Array) -> jax.Array:
    """``values`` as float32 shaped to broadcast along the last axis of ``like``
    (explicitly: the tests run with rank promotion raising)."""
    return jnp.reshape(jnp.asarray(values, jnp.float32), (1,) * (jnp.ndim(like) - 1) + (-1,))


def _space_name(space) -> str:
    return type(space).__name__


@dataclasses.dataclass(frozen=True)
class GymnaxEnv(ReturnExpert, Environment[GymnaxState, Any, GymnaxOutcome]):
    """A gymnax env as an april-jax env; build it with :func:`from_gymnax`.

    Attributes:
      env_id: gymnax's id of the env (``name`` is ``"gymnax:" + env_id``).
      env_kwargs: keyword arguments of ``gymnax.make``, as sorted pairs.
      max_steps: the horizon (static): the trajectory is cut after this many steps.
      obs_centre, obs_half: the policy input is ``(obs - centre) / half``, clipped.
      discrete: the number of discrete actions n, or 0 for a Box action space.
      action_low, action_high: the Box's bounds, flattened (empty when discrete).
      action_shape: the shape gymnax's ``step_env`` takes (``()`` when discrete).
      solved: the return at which the task is solved, or None.
      instance: a gymnax env object given instead of an id (compared by identity).
    """

    env_id: str = ""
    env_kwargs: tuple = ()
    max_steps: int = 1
    obs_centre: tuple = ()
    obs_half: tuple = ()
    discrete: int = 0
    action_low: tuple = ()
    action_high: tuple = ()
    action_shape: tuple = ()
    solved: float | None = None
    instance: Any = dataclasses.field(default=None, repr=False)
    name: str = ""
    obs_dim: int = 0
    sensorimotor_dim: int = 0
    action_dim: int = 1
    default_hidden: int = DEFAULT_HIDDEN
    stochastic: bool = True

    # -- the gymnax side ----------------------------------------------------

    @property
    def gymnax_env(self) -> Any:
        """The wrapped gymnax env object."""
        if self.instance is not None:
            return self.instance
        return _make_gymnax(self.env_id, self.env_kwargs)

    def make_options(self, changed_only: bool = False) -> dict:
        """The ``envs.make`` options of this env (its gymnax keyword arguments,
        and ``max_steps`` where it differs from the env's own)."""
        out = dict(self.env_kwargs)
        own = int(self.gymnax_env.default_params.max_steps_in_episode)
        if not changed_only or self.max_steps != own:
            out["max_steps"] = self.max_steps
        return out

    def default_params(self) -> Any:
        params = self.gymnax_env.default_params
        if int(params.max_steps_in_episode) != self.max_steps:
            params = params.replace(max_steps_in_episode=self.max_steps)
        return params

    def horizon(self, params: Any) -> int:
        return self.max_steps

    def check_params(self, params: Any) -> None:
        want = type(self.gymnax_env.default_params)
        if not isinstance(params, want):
            raise TypeError(f"{self.name}: params must be gymnax's {want.__name__} "
                            f"(env.default_params()), got {type(params).__name__}")
        steps = params.max_steps_in_episode
        if not isinstance(steps, jax.core.Tracer):
            try:
                steps = int(np.asarray(steps))
            except TypeError:  # abstract (eval_shape): nothing to check
                return
            if steps != self.max_steps:
                raise ValueError(
                    f"{self.name}: params.max_steps_in_episode is {steps} but the adapter's "
                    f"horizon is {self.max_steps}; set the horizon with "
                    f"envs.from_gymnax({self.env_id!r}, max_steps={steps})")

    def check_action(self, action: Any) -> None:
        shape = np.shape(action)
        width = 1 if self.discrete else int(np.prod(self.action_shape, dtype=int))
        if shape not in ((), (width,)):
            raise ValueError(f"{self.name}.step: action must be a scalar or have shape "
                             f"({width},), got shape {shape}")

    def _to_gymnax(self, action: jax.Array) -> jax.Array:
        if self.discrete:
            return jnp.reshape(action, ()).astype(jnp.int32)
        return jnp.reshape(action, self.action_shape).astype(jnp.float32)

    # -- dynamics -------------------------------------------------------------

    def observation(self, state: GymnaxState, params: Any) -> jax.Array:
        return state.obs

    def is_done(self, state: GymnaxState, params: Any) -> jax.Array:
        return state.terminated | (state.t >= self.max_steps)

    def reset(self, key: jax.Array, params: Any) -> StepResult:
        obs, env_state = self.gymnax_env.reset_env(key, params)
        state = GymnaxState(env_state=env_state,
                            obs=jnp.reshape(obs, (-1,)).astype(jnp.float32),
                            ret=jnp.zeros((), jnp.float32), t=jnp.zeros((), jnp.int32),
                            terminated=jnp.zeros((), bool))
        return self._result(state, params)

    def step(self, key: jax.Array, state: GymnaxState, action: jax.Array,
             params: Any) -> StepResult:
        self.check_action(action)
        obs, env_state, reward, terminated, _ = self.gymnax_env.step_env(
            key, state.env_state, self._to_gymnax(action), params)
        new = GymnaxState(
            env_state=env_state, obs=jnp.reshape(obs, (-1,)).astype(jnp.float32),
            ret=state.ret + jnp.reshape(reward, ()).astype(jnp.float32),
            t=state.t + 1, terminated=jnp.reshape(terminated, ()).astype(bool))
        done = self.is_done(state, params)  # absorbing: once done, nothing changes
        new = jax.tree.map(lambda o, n: jnp.where(done, o, n), state, new)
        return self._result(new, params)

    # -- what APRIL sees ----------------------------------------------------

    def policy_input(self, obs: jax.Array, params: Any) -> jax.Array:
        """The observation scaled to [-1, 1]: ``(obs - centre) / half``, clipped."""
        centre, half = _last_axis(self.obs_centre, obs), _last_axis(self.obs_half, obs)
        return jnp.clip((obs - centre) / half, -1.0, 1.0)

    def action_from_output(self, output: jax.Array) -> jax.Array:
        """Network output (..., action_dim) → the action: an index as a float
        (..., 1) for a discrete space, the Box action (..., d) otherwise."""
        n = self.discrete
        if n == 2:
            return (jnp.tanh(output) > 0.0).astype(jnp.float32)
        if n == 3:
            o = jnp.tanh(output)
            return jnp.where(o < -1.0 / 3.0, 0.0, jnp.where(o > 1.0 / 3.0, 2.0, 1.0))
        if n:
            return jnp.argmax(output, axis=-1, keepdims=True).astype(jnp.float32)
        low, high = _last_axis(self.action_low, output), _last_axis(self.action_high, output)
        return low + 0.5 * (jnp.tanh(output) + 1.0) * (high - low)

    def scaled_action(self, action: jax.Array) -> jax.Array:
        """The action scaled to [-1, 1] (its part of the sensorimotor vector)."""
        if self.discrete:
            return 2.0 * action / (self.discrete - 1) - 1.0
        low, high = _last_axis(self.action_low, action), _last_axis(self.action_high, action)
        return jnp.clip(2.0 * (action - low) / (high - low) - 1.0, -1.0, 1.0)

    def sensorimotor(self, obs: jax.Array, action: jax.Array, params: Any) -> jax.Array:
        return jnp.concatenate([self.policy_input(obs, params), self.scaled_action(action)],
                               axis=-1)

    def outcome(self, final: GymnaxState, params: Any) -> GymnaxOutcome:
        return GymnaxOutcome(ret=final.ret, length=final.t, terminated=final.terminated,
                             final_obs=final.obs)


def space_bounds(space, where: str) -> tuple[np.ndarray, np.ndarray]:
    """A gymnax Box space's ``(low, high)`` bounds, flattened to float64 vectors.

    Raises:
      ValueError: a lower bound above its upper bound (``where`` names the caller).
    """
    shape = tuple(space.shape)
    low = np.broadcast_to(np.asarray(space.low, np.float64), shape).reshape(-1)
    high = np.broadcast_to(np.asarray(space.high, np.float64), shape).reshape(-1)
    if np.any(low > high):
        raise ValueError(f"{where}: the space has a lower bound above its upper bound")
    return low, high


def from_gymnax(name_or_env: Any, *, max_steps: int | None = None,
                obs_scale: Any = None, **env_kwargs) -> tuple[GymnaxEnv, Any]:
    """Wrap a gymnax env as an april-jax env; return ``(env, default_params)``.

    Args:
      name_or_env: a gymnax id (``gymnax.registered_envs``, e.g. ``"CartPole-v1"``)
        or a gymnax env object of your own.
      max_steps: the horizon (default: the env's ``max_steps_in_episode``).
      obs_scale: per observation coordinate, the scale of an infinite bound
        (a sequence; ``None`` entries where the bound is finite). Default: the
        shipped scales of ``envs/gymnax_scales.json``.
      **env_kwargs: passed to ``gymnax.make`` (an id only).

    Raises:
      ValueError: an unknown id (the message lists gymnax's ids), an
        unsupported observation or action space (the message says what is
        supported), an infinite bound without a scale, a bad ``max_steps``.
    """
    where = "envs.from_gymnax"
    if isinstance(name_or_env, str):
        names = gymnax_names()
        if name_or_env not in names:
            raise ValueError(f"{where}: unknown gymnax env {name_or_env!r}; valid names are "
                             + ", ".join(repr(n) for n in names))
        env_id = name_or_env
        try:
            kwargs = tuple(sorted(env_kwargs.items()))
            hash(kwargs)
        except TypeError as err:
            raise ValueError(f"{where}: env_kwargs must be hashable values, got "
                             f"{env_kwargs!r}") from err
        try:
            genv = _make_gymnax(env_id, kwargs)
        except TypeError as err:
            raise ValueError(f"{where}({env_id!r}): gymnax.make rejected the options "
                             f"{sorted(env_kwargs)}: {err}") from err
        instance = None
    else:
        if env_kwargs:
            raise ValueError(f"{where}: env_kwargs ({', '.join(sorted(env_kwargs))}) apply to "
                             "an id, not to a gymnax env object")
        genv, instance, kwargs = name_or_env, name_or_env, ()
        missing = [m for m in ("reset_env", "step_env", "observation_space", "action_space",
                               "default_params") if not hasattr(genv, m)]
        if missing:
            raise ValueError(f"{where}: name_or_env must be a gymnax id or a gymnax env, got "
                             f"{type(genv).__name__} (missing {', '.join(missing)})")
        env_id = str(genv.name)
    gparams = genv.default_params
    own_steps = int(np.asarray(gparams.max_steps_in_episode))
    steps = own_steps if max_steps is None else check_int("max_steps", max_steps, 1, where)

    supported = ("supported: a Box observation space; a Discrete action space or a Box "
                 "with finite bounds")
    obs_space = genv.observation_space(gparams)
    if _space_name(obs_space) != "Box":
        raise ValueError(f"{where}({env_id!r}): observation space {_space_name(obs_space)} "
                         f"is not supported; {supported}")
    low, high = space_bounds(obs_space, f"{where}({env_id!r}) observation")
    infinite = ~np.isfinite(low) | ~np.isfinite(high) | (np.abs(low) >= INFINITE) | (
        np.abs(high) >= INFINITE)
    centre = np.where(infinite, 0.0, 0.5 * (low + high))
    half = np.where(infinite, 1.0, 0.5 * (high - low))
    half = np.where(half > 0, half, 1.0)  # a constant coordinate stays at 0
    if infinite.any():
        if obs_scale is None:
            shipped = load_scales()
            if env_id not in shipped:
                raise ValueError(
                    f"{where}({env_id!r}): observation coordinates {np.flatnonzero(infinite).tolist()} "
                    f"have infinite bounds and no shipped scale (envs/gymnax_scales.json has "
                    f"{', '.join(sorted(shipped))}); pass obs_scale=[...] or run "
                    f"benchmarks/studies/gymnax_scales.py {env_id}")
            obs_scale = shipped[env_id]["scale"]
        scale = list(obs_scale)
        if len(scale) != low.size:
            raise ValueError(f"{where}({env_id!r}): obs_scale must have {low.size} entries "
                             f"(one per observation coordinate), got {len(scale)}")
        for i in np.flatnonzero(infinite):
            s = scale[i]
            if s is None or not (isinstance(s, (int, float)) and 0 < s < INFINITE):
                raise ValueError(f"{where}({env_id!r}): obs_scale[{i}] must be a number in "
                                 f"(0, {INFINITE:g}) for an infinite bound, got {s!r}")
            half[i] = float(s)

    act_space = genv.action_space(gparams)
    kind = _space_name(act_space)
    if kind == "Discrete":
        n = int(act_space.n)
        if n < 2:
            raise ValueError(f"{where}({env_id!r}): Discrete({n}) has no choice to learn; "
                             f"{supported} with n >= 2")
        discrete, a_low, a_high, a_shape = n, (), (), ()
        outputs, motor = (1 if n <= 3 else n), 1
    elif kind == "Box":
        lo, hi = space_bounds(act_space, f"{where}({env_id!r}) action")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"{where}({env_id!r}): a Box action space with infinite bounds "
                             f"is not supported; {supported}")
        discrete, a_low, a_high = 0, tuple(map(float, lo)), tuple(map(float, hi))
        a_shape = tuple(int(s) for s in act_space.shape)
        outputs = motor = lo.size
    else:
        raise ValueError(f"{where}({env_id!r}): action space {kind} is not supported; "
                         f"{supported}")
    env = GymnaxEnv(
        env_id=env_id, env_kwargs=kwargs, max_steps=steps,
        obs_centre=tuple(map(float, centre)), obs_half=tuple(map(float, half)),
        discrete=discrete, action_low=a_low, action_high=a_high, action_shape=a_shape,
        solved=SOLVED.get(env_id) if instance is None else None, instance=instance,
        name=f"gymnax:{env_id}", obs_dim=int(low.size),
        sensorimotor_dim=int(low.size) + motor, action_dim=outputs)
    return env, env.default_params()

"""brax environments behind the april-jax contract: ``envs.from_brax``.

    >>> import envs
    >>> env, params = envs.from_brax("inverted_pendulum")   # or envs.make("brax:inverted_pendulum")

The adapter is a frozen, hashable description (name, backend, episode length,
brax's keyword arguments): the brax env object is built once per description
and never stored in it, so two adapters of the same description are equal and
share compiled code. ``params`` (:class:`BraxParams`) holds nothing to sweep:
a brax env's physics lives in its ``System``, fixed at construction.

What APRIL sees:

* **Dynamics.** brax's own ``reset(rng)`` and ``step(state, action)`` (no
  auto-reset wrapper). The trajectory ends at brax's ``done`` or after
  ``episode_length`` steps and then stays ended (absorbing).
* **Inputs.** Every brax observation is unbounded: each coordinate is divided
  by a fixed scale shipped in ``envs/brax_scales.json``, the 99th percentile
  of |obs| over every step of random policies θ ~ N(0, I) of the env's
  default network (``benchmarks/studies/gymnax_scales.py --brax NAME``, with the
  default backend and episode length), and clipped
  to [-1, 1]; ``obs_scale=`` sets them by hand.
* **Actions.** tanh of one output per actuator: brax's actions are in [-1, 1].
* **Sensorimotor** (the low-dimensional summary): the scaled observation
  coordinates ``summary`` (default :data:`SUMMARY` for the env, else the
  first four) plus the action itself for up to two actuators, or the mean
  and the root mean square (as 2·rms − 1) of the actions for more. So ε-means
  sees at most six coordinates whatever the robot: inverted_pendulum's is its
  whole state (cart position, pole angle, cart velocity, pole angular
  velocity) and the force.
* **Outcome, expert, metric.** As for gymnax (:mod:`envs.gymnax_adapter`):
  the return (brax's rewards summed over the live steps), the length, whether
  brax ended it, the final observation; the higher return wins; the metric is
  minus the return; ``success`` a return of at least ``solved``
  (inverted_pendulum: 0.95 × episode_length, gymnasium's 950 of 1000 for
  InvertedPendulum scaled to the episode).

CPU-feasible defaults (:data:`DEFAULT_BACKEND`, :data:`DEFAULT_EPISODE_LENGTH`)
were measured with ``benchmarks/studies/brax_backends.py``; see docs/ecosystem.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import json
import os
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.base import Environment, ReturnExpert, StepResult, check_int, pytree_dataclass

__all__ = ["BACKENDS", "BraxEnv", "BraxOutcome", "BraxParams", "BraxState",
           "DEFAULT_BACKEND", "DEFAULT_EPISODE_LENGTH", "SCALES_PATH", "SOLVED", "SUMMARY",
           "brax_names", "from_brax", "make_brax_env"]

BACKENDS = ("generalized", "positional", "spring", "mjx")
"""brax's physics pipelines."""

DEFAULT_BACKEND = "spring"
"""The default pipeline: the fastest on a 2-core CPU for inverted_pendulum
(``benchmarks/studies/brax_backends.py``: spring 117k env steps/s, generalized 64k,
positional 43k; docs/ecosystem.md)."""

DEFAULT_EPISODE_LENGTH = 100
"""The default horizon in control steps, 2 s of simulated time (brax trains
with 1000): APRIL's self-training rolls out 220 candidates × 11 trajectories
per query and run, so on a CPU the episode length sets the study's cost."""

SOLVED = {"inverted_pendulum": 0.95}
"""Solved return as a fraction of the episode length (gymnasium's
InvertedPendulum: 950 of 1000)."""

SUMMARY = {"inverted_pendulum": (0, 1, 2, 3)}
"""Observation coordinates of each env's sensorimotor summary."""

SCALES_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "brax_scales.json")
"""The shipped observation scales (``benchmarks/studies/gymnax_scales.py --brax``)."""

DEFAULT_HIDDEN = 9


def _load_brax_envs():
    from envs.swarm import check_physics_stack

    check_physics_stack()
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import brax.envs
    return brax.envs


def brax_names() -> tuple[str, ...]:
    """The names brax's registry knows (``brax.envs``)."""
    return tuple(sorted(_load_brax_envs()._envs))


@functools.lru_cache(maxsize=32)
def make_brax_env(name: str, backend: str, env_kwargs: tuple) -> Any:
    """``brax.envs.get_environment(name, backend=backend, **env_kwargs)``, built once per
    arguments (cached), quietly (brax's construction warnings are silenced)."""
    benvs = _load_brax_envs()
    with warnings.catch_warnings(), jax.ensure_compile_time_eval():
        warnings.simplefilter("ignore")
        return benvs.get_environment(name, backend=backend, **dict(env_kwargs))


@functools.cache
def load_scales(path: str = SCALES_PATH) -> dict:
    """The shipped scales: ``{name: {"scale": [float per coordinate], ...}}``."""
    if not os.path.exists(path):
        return {}
    with open(path, encoding="utf-8") as f:
        return json.load(f)


@pytree_dataclass
class BraxParams:
    """Nothing to sweep: a brax env's physics is fixed when it is built."""


@pytree_dataclass
class BraxState:
    inner: Any  # brax's State (pipeline state, obs, reward, done, metrics, info)
    ret: jax.Array  # float32, the return so far
    t: jax.Array  # int32, steps taken
    terminated: jax.Array  # bool, brax's done of the last step


class BraxOutcome(NamedTuple):
    ret: jax.Array
    length: jax.Array
    terminated: jax.Array
    final_obs: jax.Array


@dataclasses.dataclass(frozen=True)
class BraxEnv(ReturnExpert, Environment[BraxState, BraxParams, BraxOutcome]):
    """A brax env as an april-jax env; build it with :func:`from_brax`.

    Attributes:
      env_name: brax's name of the env (``name`` is ``"brax:" + env_name``).
      backend: the physics pipeline, one of :data:`BACKENDS`.
      episode_length: the horizon in control steps (static).
      env_kwargs: further keyword arguments of brax's env, as sorted pairs.
      obs_half: per observation coordinate, the scale it is divided by.
      summary: the observation coordinates of the sensorimotor summary.
      solved: the return at which the task is solved, or None.
    """

    env_name: str = ""
    backend: str = DEFAULT_BACKEND
    episode_length: int = DEFAULT_EPISODE_LENGTH
    env_kwargs: tuple = ()
    obs_half: tuple = ()
    summary: tuple = ()
    solved: float | None = None
    name: str = ""
    obs_dim: int = 0
    sensorimotor_dim: int = 0
    action_dim: int = 1
    default_hidden: int = DEFAULT_HIDDEN
    stochastic: bool = True
    params_type = BraxParams

    @property
    def brax_env(self) -> Any:
        """The wrapped brax env object."""
        return make_brax_env(self.env_name, self.backend, self.env_kwargs)

    def make_options(self, changed_only: bool = False) -> dict:
        """The ``envs.make`` options of this env."""
        out = {"backend": self.backend, "episode_length": self.episode_length,
               **dict(self.env_kwargs)}
        if changed_only:
            defaults = {"backend": DEFAULT_BACKEND, "episode_length": DEFAULT_EPISODE_LENGTH}
            out = {k: v for k, v in out.items() if defaults.get(k, object()) != v}
        return out

    def horizon(self, params: BraxParams) -> int:
        return self.episode_length

    def check_action(self, action: Any) -> None:
        shape = np.shape(action)
        if shape not in ((self.action_dim,),) + (((),) if self.action_dim == 1 else ()):
            raise ValueError(f"{self.name}.step: action must have shape ({self.action_dim},), "
                             f"got shape {shape}")

    def observation(self, state: BraxState, params: BraxParams) -> jax.Array:
        return state.inner.obs

    def is_done(self, state: BraxState, params: BraxParams) -> jax.Array:
        return state.terminated | (state.t >= self.episode_length)

    def reset(self, key: jax.Array, params: BraxParams) -> StepResult:
        with jax.numpy_rank_promotion("allow"):  # brax relies on implicit broadcasting
            inner = self.brax_env.reset(key)
        state = BraxState(inner=inner, ret=jnp.zeros((), jnp.float32),
                          t=jnp.zeros((), jnp.int32), terminated=jnp.zeros((), bool))
        return self._result(state, params)

    def step(self, key: jax.Array, state: BraxState, action: jax.Array,
             params: BraxParams) -> StepResult:
        del key  # brax's dynamics are deterministic
        self.check_action(action)
        act = jnp.reshape(action, (self.action_dim,)).astype(jnp.float32)
        with jax.numpy_rank_promotion("allow"):
            inner = self.brax_env.step(state.inner, act)
        new = BraxState(inner=inner,
                        ret=state.ret + jnp.reshape(inner.reward, ()).astype(jnp.float32),
                        t=state.t + 1, terminated=jnp.reshape(inner.done, ()) > 0)
        done = self.is_done(state, params)
        new = jax.tree.map(lambda o, n: jnp.where(done, o, n), state, new)
        return self._result(new, params)

    def policy_input(self, obs: jax.Array, params: BraxParams) -> jax.Array:
        half = jnp.reshape(jnp.asarray(self.obs_half, jnp.float32),
                           (1,) * (jnp.ndim(obs) - 1) + (-1,))
        return jnp.clip(obs / half, -1.0, 1.0)

    def action_from_output(self, output: jax.Array) -> jax.Array:
        return jnp.tanh(output)

    def sensorimotor(self, obs: jax.Array, action: jax.Array,
                     params: BraxParams) -> jax.Array:
        scaled = self.policy_input(obs, params)
        parts = [scaled[..., i] for i in self.summary]
        if self.action_dim <= 2:
            parts += [action[..., j] for j in range(self.action_dim)]
        else:
            parts += [jnp.mean(action, axis=-1),
                      2.0 * jnp.sqrt(jnp.mean(action**2, axis=-1)) - 1.0]
        return jnp.stack(parts, axis=-1)

    def outcome(self, final: BraxState, params: BraxParams) -> BraxOutcome:
        return BraxOutcome(ret=final.ret, length=final.t, terminated=final.terminated,
                           final_obs=final.inner.obs)


def from_brax(name: str, backend: str = DEFAULT_BACKEND,
              episode_length: int = DEFAULT_EPISODE_LENGTH, *, obs_scale: Any = None,
              summary: Any = None, **env_kwargs) -> tuple[BraxEnv, BraxParams]:
    """Wrap a brax env as an april-jax env; return ``(env, params)``.

    Args:
      name: a brax env name (``envs.brax_names()``, e.g. ``"inverted_pendulum"``).
      backend: the physics pipeline, one of :data:`BACKENDS`.
      episode_length: the horizon in control steps (>= 1).
      obs_scale: per observation coordinate, the scale it is divided by
        (default: the shipped ``envs/brax_scales.json``).
      summary: observation coordinates of the sensorimotor summary (default
        :data:`SUMMARY`, else the first four).
      **env_kwargs: passed to brax's env constructor.

    Raises:
      ValueError: naming the bad argument and the allowed values, before
        anything compiles.
    """
    where = "envs.from_brax"
    if backend not in BACKENDS:
        raise ValueError(f"{where}: backend must be one of {BACKENDS}, got {backend!r}")
    episode_length = check_int("episode_length", episode_length, 1, where)
    names = brax_names()
    if name not in names:
        raise ValueError(f"{where}: unknown brax env {name!r}; valid names are "
                         + ", ".join(repr(n) for n in names))
    try:
        kwargs = tuple(sorted(env_kwargs.items()))
        hash(kwargs)
    except TypeError as err:
        raise ValueError(f"{where}: env_kwargs must be hashable, got {env_kwargs!r}") from err
    try:
        benv = make_brax_env(name, backend, kwargs)
    except TypeError as err:
        raise ValueError(f"{where}({name!r}): brax rejected the options {sorted(env_kwargs)}: "
                         f"{err}") from err
    obs_size = benv.observation_size
    if not isinstance(obs_size, int):
        raise ValueError(f"{where}({name!r}): a dict observation ({obs_size}) is not "
                         "supported; supported: a flat observation vector")
    if obs_scale is None:
        shipped = load_scales()
        if name not in shipped:
            raise ValueError(f"{where}({name!r}): no shipped observation scale "
                             f"(envs/brax_scales.json has {', '.join(sorted(shipped)) or 'none'}); "
                             f"pass obs_scale=[...] ({obs_size} numbers) or run "
                             f"benchmarks/studies/gymnax_scales.py --brax {name}")
        obs_scale = shipped[name]["scale"]
    scale = [float(s) for s in obs_scale]
    if len(scale) != obs_size or not all(0 < s < float("inf") for s in scale):
        raise ValueError(f"{where}({name!r}): obs_scale must be {obs_size} finite numbers > 0, "
                         f"got {obs_scale!r}")
    summary = SUMMARY.get(name, tuple(range(min(4, obs_size)))) if summary is None else summary
    summary = tuple(int(i) for i in summary)
    if not summary or any(not 0 <= i < obs_size for i in summary):
        raise ValueError(f"{where}({name!r}): summary must be observation coordinates in "
                         f"[0, {obs_size}), got {summary!r}")
    acts = int(benv.action_size)
    frac = SOLVED.get(name)
    env = BraxEnv(env_name=name, backend=backend, episode_length=episode_length,
                  env_kwargs=kwargs, obs_half=tuple(scale), summary=summary,
                  solved=None if frac is None else frac * episode_length,
                  name=f"brax:{name}", obs_dim=int(obs_size),
                  sensorimotor_dim=len(summary) + (acts if acts <= 2 else 2),
                  action_dim=acts)
    return env, env.default_params()

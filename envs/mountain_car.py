"""Mountain car (Sutton & Barto), as docs/design.md §5 fixes it.

    v' = clip(v + force * a - gravity * cos(3 x), -max_speed, max_speed)
    x' = x + v'
    if x' <= min_position:  x' = min_position, v' = 0
    done when x' >= goal_position or after ``max_steps`` steps.

Deterministic, start (-0.5, 0). The action is the physical acceleration
a in {-1, 0, 1} (a float); the policy network's output o is squashed by tanh
and thresholded at +-1/3. The emulated expert prefers the trajectory that
reaches the top sooner; if neither does, the one whose highest position is
higher. The reported metric is the number of steps to the top (``max_steps``
if never). The env's own score, view and labels are the optional methods of
the contract (:mod:`envs.base`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.base import (
    Environment,
    PhysicalView,
    Series,
    StepResult,
    check_concrete,
    check_positive_int,
    pytree_dataclass,
    static_field,
)


@pytree_dataclass
class MountainCarParams:
    """Physical constants (leaves) and the horizon (static)."""

    force: float = 0.001
    gravity: float = 0.0025
    max_speed: float = 0.07
    min_position: float = -1.2
    goal_position: float = 0.5
    start_position: float = -0.5
    max_steps: int = static_field(default=1000)

    def __post_init__(self):
        check_positive_int("max_steps", self.max_steps, "MountainCarParams")
        for name in ("force", "gravity", "max_speed"):
            check_concrete(name, getattr(self, name), minimum=0.0, strict=True,
                           where="MountainCarParams")


@pytree_dataclass
class MountainCarState:
    position: jax.Array
    velocity: jax.Array
    time: jax.Array  # int32, steps taken so far
    max_position: jax.Array  # highest position so far (for the expert)
    # done (goal reached or horizon exhausted) is derived: ``env.is_done``.


class MountainCarOutcome(NamedTuple):
    """Summary of one trajectory for the expert and the metric."""

    reached: jax.Array  # bool
    steps: jax.Array  # int32, steps to the top (max_steps if never)
    max_position: jax.Array  # float, highest position visited


@dataclasses.dataclass(frozen=True)
class MountainCar(Environment[MountainCarState, MountainCarParams, MountainCarOutcome]):
    """The mountain car task. Stateless, hashable: a valid static jit argument."""

    name: str = "mountain_car"
    obs_dim: int = 2
    sensorimotor_dim: int = 3
    action_dim: int = 1
    default_hidden: int = 9
    stochastic: bool = False
    params_type = MountainCarParams
    horizon_field = "max_steps"

    def observation(self, state: MountainCarState, params: MountainCarParams) -> jax.Array:
        return jnp.stack([state.position, state.velocity], axis=-1)

    def reached(self, state: MountainCarState, params: MountainCarParams) -> jax.Array:
        return state.position >= params.goal_position

    def is_done(self, state: MountainCarState, params: MountainCarParams) -> jax.Array:
        return self.reached(state, params) | (state.time >= params.max_steps)

    def reset(self, key: jax.Array, params: MountainCarParams) -> StepResult:
        del key  # deterministic start
        state = MountainCarState(
            position=jnp.asarray(params.start_position, jnp.float32),
            velocity=jnp.zeros((), jnp.float32),
            time=jnp.zeros((), jnp.int32),
            max_position=jnp.asarray(params.start_position, jnp.float32),
        )
        return self._result(state, params)

    def step(self, key: jax.Array, state: MountainCarState, action: jax.Array,
             params: MountainCarParams) -> StepResult:
        del key  # deterministic dynamics
        self.check_action(action)
        a = jnp.reshape(action, ()).astype(jnp.float32)
        v = state.velocity + params.force * a - params.gravity * jnp.cos(3.0 * state.position)
        v = jnp.clip(v, -params.max_speed, params.max_speed)
        x = state.position + v
        at_wall = x <= params.min_position
        x = jnp.where(at_wall, params.min_position, x)
        v = jnp.where(at_wall, 0.0, v)
        new = MountainCarState(
            position=x.astype(jnp.float32), velocity=v.astype(jnp.float32),
            time=state.time + 1,
            max_position=jnp.maximum(state.max_position, x).astype(jnp.float32),
        )
        # Absorbing: once done, nothing changes.
        done = self.is_done(state, params)
        new = jax.tree.map(lambda o, n: jnp.where(done, o, n), state, new)
        return self._result(new, params)

    def policy_input(self, obs: jax.Array, params: MountainCarParams) -> jax.Array:
        """(position, velocity) scaled to [-1, 1] by the known bounds.

        Live states have positions in [min_position, goal_position) and
        velocities in [-max_speed, max_speed]. Written per coordinate so that
        XLA keeps the rollout loop free of stack/slice copies.
        """
        lo, hi = params.min_position, params.goal_position
        x = jnp.clip(2.0 * (obs[..., 0] - lo) / (hi - lo) - 1.0, -1.0, 1.0)
        v = jnp.clip(obs[..., 1] / params.max_speed, -1.0, 1.0)
        return jnp.stack([x, v], axis=-1)

    def action_from_output(self, output: jax.Array) -> jax.Array:
        o = jnp.tanh(output)
        return jnp.where(o < -1.0 / 3.0, -1.0, jnp.where(o > 1.0 / 3.0, 1.0, 0.0))

    def sensorimotor(self, obs: jax.Array, action: jax.Array,
                     params: MountainCarParams) -> jax.Array:
        return jnp.concatenate([self.policy_input(obs, params), action], axis=-1)

    def outcome(self, final: MountainCarState, params: MountainCarParams) -> MountainCarOutcome:
        reached = self.reached(final, params)
        steps = jnp.where(reached, final.time, params.max_steps)
        return MountainCarOutcome(
            reached=reached,
            steps=steps.astype(jnp.int32),
            max_position=final.max_position,
        )

    def prefers(self, a: MountainCarOutcome, b: MountainCarOutcome) -> jax.Array:
        both = a.reached & b.reached
        neither = ~a.reached & ~b.reached
        return jnp.where(
            both, a.steps < b.steps,
            jnp.where(neither, a.max_position > b.max_position, a.reached),
        )

    def score(self, outcome: MountainCarOutcome, params: MountainCarParams) -> jax.Array:
        """The expert's scalar (larger is better), consistent with :meth:`prefers`.

        ``−steps`` if the car reached the top, else ``−max_steps − max_steps ·
        (goal − highest position)``: any trajectory that reaches the top beats
        every one that does not, sooner beats later, and higher beats lower
        among the failures.
        """
        horizon = float(self.horizon(params))
        fail = -horizon - horizon * (params.goal_position - outcome.max_position)
        return jnp.where(outcome.reached, -outcome.steps.astype(jnp.float32), fail)

    def step_score(self, state: MountainCarState, next_state: MountainCarState,
                   params: MountainCarParams) -> jax.Array:
        """The per-step score (optional contract, :mod:`envs.myopic`): −1 per step
        taken; a trajectory that reaches the top sums to −steps."""
        del state, next_state, params
        return jnp.float32(-1.0)

    def metric(self, outcome: MountainCarOutcome) -> jax.Array:
        return outcome.steps.astype(jnp.float32)

    def success(self, outcome: MountainCarOutcome) -> jax.Array:
        return outcome.reached

    def success_threshold(self) -> tuple[str, float]:
        """Reached the top: steps < the default horizon (1000) (docs/design.md §7)."""
        return ("<", float(MountainCarParams().max_steps))

    def sensorimotor_labels(self) -> tuple[tuple[str, int], ...]:
        return (("position", 0), ("velocity", 1), ("force", 2))

    def physical_view(self, states: MountainCarState, actions: np.ndarray,
                      params: MountainCarParams) -> PhysicalView:
        """The car on the hill y = sin(3x) (the potential of the dynamics'
        ``−gravity cos(3x)`` term): position, velocity and acceleration per step."""
        frames = np.shape(states.position)[0]
        n = frames - 1
        lo, hi = float(params.min_position), float(params.goal_position)
        xs = np.linspace(lo, hi, 61)
        action = np.append(np.asarray(actions)[:n].reshape(n, -1)[:, 0], np.nan)
        speed = float(params.max_speed)
        return PhysicalView(
            kind="hill",
            time=Series("step", "", np.arange(frames)),
            series=(Series("position", "", states.position, lo, hi),
                    Series("velocity", "", states.velocity, -speed, speed),
                    Series("acceleration", "", action, -1.0, 1.0)),
            scene={"hill": {"x": xs, "y": np.sin(3.0 * xs), "goal": hi, "min": lo}})

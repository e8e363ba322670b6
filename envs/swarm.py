"""A swarm of disc robots on a plane, simulated with brax (docs/design.md §5 "Swarm").

``num_robots`` discs (default 8, radius 0.1, mass 1) move on a plane without
gravity. Each has two slide joints (x and y) driven by two motors, the
robot's two planar actuators, and viscous drag (``damping``), so a constant
full command settles at the top speed ``Swarm.top_speed`` (about gear /
damping: 0.48 per second and axis by default). Robots collide with each other (brax's contact model; there are no
walls). Brax resolves a contact once the discs overlap, with an impulse that
removes ``contact_erp`` of the overlap per step: two discs meeting head-on at
top speed overlap by at most one step's approach (about 0.1 at the defaults)
before they are pushed apart, and a disc squeezed by a whole aggregated swarm
stays about half a radius inside its neighbours. The physics is brax's
``spring`` pipeline, the fastest of brax's pipelines on a CPU (docs/design.md §5: on a
2-core CPU, 8 robots, spring ran about 90k environment steps/s, mjx 40k,
positional 30k, generalized about 250); ``benchmarks/paper/swarm.py`` measures this
env's own batched rollout.

Every robot runs the *same* policy network on its own local sensors
(``num_agents = num_robots``: the rollout applies one θ to every robot):

* the offset to its nearest neighbour (2),
* the offset to the centroid of its ``neighbours`` nearest neighbours (2),
* its own velocity (2),

offsets divided by ``sensor_range`` and velocities by the top speed, each
clipped to [-1, 1] (a saturating sensor). The network's two outputs go
through tanh to the motor commands in [-1, 1]. A step's sensorimotor vector
is, per robot, a rotation-invariant summary of those sensors and commands:
(distance to the nearest neighbour, distance to the local centroid, velocity
toward the local centroid, command toward it), each scaled to [-1, 1]; the
behaviour representation pools every robot's vectors over the trajectory
(docs/design.md §2: the rollout lays out the T x N robot-steps as one axis, time-major).

No reward exists. The emulated expert judges the *collective* at the end of
the episode, by the env's ``target``:

* ``aggregation`` (default): the smaller mean distance of the robots to the
  swarm's centroid wins. Metric: that mean distance (lower is better);
  success: below ``AGGREGATED`` (the discs nearly touch).
* ``dispersion``: the larger mean distance of each robot to its nearest
  neighbour wins. Metric: minus that mean distance (lower is better);
  success: every robot ends more than ``DISPERSED`` from its nearest neighbour
  on average.

Both quantities are recorded for every trajectory (``report``), whichever the
target, so a study shows which collective behaviour was learned.

Start: robots on a jittered grid inside the square [-start_spread,
start_spread]^2, one robot per cell, so no two overlap. With
``random_start=False`` (default) the layout is the same every episode (a
deterministic task, as the paper's mountain car; drawn once from
``layout_seed``); with ``random_start=True`` each reset draws a new jittered
layout and the env is stochastic (APRIL then rolls each candidate out 11 times).

Construct through ``envs.make("swarm", num_robots=8, target="aggregation")``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import math
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.base import (
    Environment,
    PhysicalView,
    Series,
    StepResult,
    check_concrete,
    check_int,
    check_positive_int,
    pytree_dataclass,
    static_field,
)

TARGETS = ("aggregation", "dispersion")
"""The emulated experts' collective criteria (``Swarm.target``)."""

AGGREGATED = 0.3
"""Aggregation succeeds below this mean distance to the centroid (8 touching
discs of radius 0.1 packed round their centroid sit about 0.2 from it)."""

DISPERSED = 3.0
"""Dispersion succeeds above this mean nearest-neighbour distance (random
policies: median 0.67, the best of 256 about 2.8)."""


SUPPORTED_PHYSICS = "brax >=0.14.2,<0.15 with mujoco and mujoco-mjx >=3.17,<4 (the same version)"
"""The physics stack the swarm is tested on (pyproject.toml's ranges)."""


def _version_tuple(version: str) -> tuple[int, ...]:
    """The leading numeric release of a version string: '3.17.0rc1' -> (3, 17, 0)."""
    parts = []
    for piece in version.split("."):
        digits = ""
        for char in piece:
            if not char.isdigit():
                break
            digits += char
        if not digits:
            break
        parts.append(int(digits))
        if len(digits) < len(piece):
            break
    return tuple(parts)


def physics_versions() -> dict[str, str | None]:
    """Installed versions of brax, mujoco and mujoco-mjx (None where missing)."""
    from importlib import metadata

    found: dict[str, str | None] = {}
    for name in ("brax", "mujoco", "mujoco-mjx"):
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def check_physics_stack(versions: dict[str, str | None] | None = None) -> None:
    """Raise a clear error when brax and mujoco are a pair that cannot work.

    brax 0.14's MJCF loader reads ``MjModel`` fields (``geom_solmix``) that
    mujoco 4 removed, so any mujoco >= 4 under brax < 0.15 fails deep in
    brax with an ``AttributeError``; mujoco and mujoco-mjx of different
    releases disagree on the model layout. ``versions`` defaults to what is
    installed (``physics_versions()``).
    """
    versions = physics_versions() if versions is None else versions
    brax, mujoco, mjx = versions.get("brax"), versions.get("mujoco"), versions.get("mujoco-mjx")
    found = f"found brax {brax}, mujoco {mujoco}, mujoco-mjx {mjx}"
    fix = f"supported: {SUPPORTED_PHYSICS}; e.g. pip install 'mujoco>=3.17,<4' 'mujoco-mjx>=3.17,<4'"
    if brax is None or mujoco is None or mjx is None:
        raise ImportError(f"envs.make('swarm') needs brax and mujoco: {found}; {fix}")
    brax_v, mujoco_v, mjx_v = map(_version_tuple, (brax, mujoco, mjx))
    if mujoco_v >= (4,) and brax_v < (0, 15):
        raise ImportError(f"envs.make('swarm'): brax {brax} cannot load models with "
                          f"mujoco {mujoco} (mujoco 4 removed fields brax 0.14 reads); "
                          f"{found}; {fix}")
    if brax_v < (0, 14, 2):
        raise ImportError(f"envs.make('swarm'): brax {brax} is older than the tested "
                          f"0.14.2; {found}; {fix}")
    if mujoco_v[:2] != mjx_v[:2]:
        raise ImportError(f"envs.make('swarm'): mujoco {mujoco} and mujoco-mjx {mjx} are "
                          f"different releases; {found}; {fix}")


def _load_brax():
    """Import brax quietly: mujoco.mjx prints to stdout when warp is missing,
    and brax warns that its pipelines are in maintenance mode."""
    check_physics_stack()
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from brax.io import mjcf
        from brax.spring import pipeline
    return mjcf, pipeline


def swarm_xml(num_robots: int, radius: float, damping: float, gear: float,
              timestep: float, contact_erp: float = 0.8) -> str:
    """The MJCF model of the swarm: one body with slide joints x, y per robot."""
    bodies, motors = [], []
    for i in range(num_robots):
        bodies.append(
            f'<body name="robot{i}">'
            f'<joint name="x{i}" type="slide" axis="1 0 0"/>'
            f'<joint name="y{i}" type="slide" axis="0 1 0"/>'
            f'<geom name="disc{i}" type="sphere" size="{radius!r}" mass="1"/>'
            "</body>")
        for axis in "xy":
            motors.append(f'<motor joint="{axis}{i}" gear="{gear!r}" ctrllimited="true" '
                          'ctrlrange="-1 1"/>')
    # brax's spring pipeline ignores joint damping; its ``vel_damping`` scales
    # every body's velocity by exp(vel_damping * timestep) per step (viscous
    # drag). ``baumgarte_erp`` is the fraction of a penetration its contact
    # impulses correct per step (brax's default 0.1 let pushed discs sink
    # deep into each other at this timestep).
    return (f'<mujoco model="swarm"><option timestep="{timestep!r}" gravity="0 0 0"/>'
            f'<custom><numeric name="vel_damping" data="{-damping!r}"/>'
            f'<numeric name="baumgarte_erp" data="{contact_erp!r}"/></custom>'
            f'<worldbody>{"".join(bodies)}</worldbody>'
            f'<actuator>{"".join(motors)}</actuator></mujoco>')


@functools.lru_cache(maxsize=16)
def brax_system(num_robots: int, radius: float, damping: float, gear: float,
                timestep: float, contact_erp: float):
    """The brax ``System`` of a swarm (built once per configuration)."""
    mjcf, _ = _load_brax()
    # Concrete arrays even when first asked for inside a traced function.
    with warnings.catch_warnings(), jax.ensure_compile_time_eval():
        warnings.simplefilter("ignore")
        return mjcf.loads(swarm_xml(num_robots, radius, damping, gear, timestep, contact_erp))


@pytree_dataclass
class SwarmParams:
    """Sensor scale (leaf) and horizon in control steps (static)."""

    sensor_range: float = 2.0
    horizon: int = static_field(default=100)

    def __post_init__(self):
        check_positive_int("horizon", self.horizon, "SwarmParams")
        check_concrete("sensor_range", self.sensor_range, minimum=0.0, strict=True,
                       where="SwarmParams")


@pytree_dataclass
class SwarmState:
    physics: Any  # brax.spring.base.State; q = (x0, y0, x1, y1, ...)
    t: jax.Array  # int32, control steps taken


class SwarmOutcome(NamedTuple):
    """The collective at the end of the episode (scalars per trajectory)."""

    spread: jax.Array  # mean distance of the robots to their centroid
    nn_distance: jax.Array  # mean distance of each robot to its nearest neighbour
    min_distance: jax.Array  # closest pair's centre distance (< 2 radius: overlap)


def _positions(state: SwarmState, num_robots: int) -> jax.Array:
    return state.physics.q.reshape(num_robots, 2)


def _neighbour_distances(pos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Offsets (N, N, 2) from each robot to every other, distances (N, N), self = inf."""
    offsets = pos[None, :, :] - pos[:, None, :]
    dist = jnp.sqrt(jnp.sum(offsets**2, axis=-1) + 1e-12)
    dist = jnp.where(jnp.eye(pos.shape[0], dtype=bool), jnp.inf, dist)
    return offsets, dist


@dataclasses.dataclass(frozen=True)
class Swarm(Environment[SwarmState, SwarmParams, SwarmOutcome]):
    """The swarm task. Hashable (no arrays inside): a valid static jit argument.

    Attributes:
      num_robots: N >= 2 robots, each driven by the shared policy.
      target: the emulated expert's criterion, one of :data:`TARGETS`.
      neighbours: how many nearest neighbours the centroid sensor averages
        (at most num_robots - 1 are).
      radius, damping, gear, timestep: the physics (see the module docstring).
      contact_erp: the fraction of an overlap brax's contact impulse removes
        per step, in (0, 1] (brax's own default, 0.1, let discs sink into each other).
      start_spread: half-width of the start square.
      random_start: a new start layout each reset (stochastic env).
      layout_seed: the fixed layout's seed when ``random_start`` is false.
    """

    num_robots: int = 8
    target: str = "aggregation"
    neighbours: int = 3
    radius: float = 0.1
    damping: float = 2.0
    gear: float = 1.0
    timestep: float = 0.1
    contact_erp: float = 0.8
    start_spread: float = 1.0
    random_start: bool = False
    layout_seed: int = 0
    name: str = "swarm"
    obs_dim: int = 6
    sensorimotor_dim: int = 4
    action_dim: int = 2
    default_hidden: int = 8
    params_type = SwarmParams

    def __post_init__(self):
        where = "envs.make('swarm')"
        check_physics_stack()
        for name, low in (("num_robots", 2), ("neighbours", 1)):
            value = getattr(self, name)
            check_int(name, value, low, where)
        if self.target not in TARGETS:
            raise ValueError(f"{where}: target must be one of {TARGETS}, got {self.target!r}")
        for name in ("radius", "damping", "gear", "timestep", "start_spread", "contact_erp"):
            check_concrete(name, getattr(self, name), minimum=0.0, strict=True, where=where)
        if self.contact_erp > 1.0:
            raise ValueError(f"{where}: contact_erp must be in (0, 1], got {self.contact_erp!r}")
        cell = 2.0 * self.start_spread / self._grid
        if cell <= 2.0 * self.radius:
            raise ValueError(
                f"{where}: start_spread must exceed radius x {self._grid} (the start "
                f"grid's side) = {self.radius * self._grid:g} so that {self.num_robots} "
                f"robots start apart, got {self.start_spread!r}")

    # -- description -------------------------------------------------------

    @property
    def num_agents(self) -> int:
        return self.num_robots

    @property
    def stochastic(self) -> bool:  # type: ignore[override]
        return self.random_start

    @property
    def _grid(self) -> int:
        return int(math.ceil(math.sqrt(self.num_robots)))

    @property
    def top_speed(self) -> float:
        """Terminal speed of one axis under a full command (about gear / damping)."""
        decay = math.exp(-self.damping * self.timestep)
        return self.gear * self.timestep * decay / (1.0 - decay)

    @property
    def system(self):
        return brax_system(self.num_robots, float(self.radius), float(self.damping),
                           float(self.gear), float(self.timestep), float(self.contact_erp))

    def check_action(self, action: Any) -> None:
        shape = np.shape(action)
        if shape != (self.num_robots, self.action_dim):
            raise ValueError(f"swarm.step: action must have shape ({self.num_robots}, "
                             f"{self.action_dim}) (robots, actuators), got shape {shape}")

    # -- dynamics ----------------------------------------------------------

    def start_positions(self, key: jax.Array) -> jax.Array:
        """(N, 2) start positions: one robot per cell of a jittered grid."""
        g, n = self._grid, self.num_robots
        cell = 2.0 * self.start_spread / g
        k_cells, k_jitter = jax.random.split(key)
        cells = jax.random.permutation(k_cells, g * g)[:n]
        centre = jnp.stack([cells % g, cells // g], axis=-1).astype(jnp.float32)
        centre = -self.start_spread + (centre + 0.5) * cell
        slack = 0.5 * cell - self.radius * 1.05
        jitter = jax.random.uniform(k_jitter, (n, 2), jnp.float32, -slack, slack)
        return centre + jitter

    def reset(self, key: jax.Array, params: SwarmParams) -> StepResult:
        _, pipeline = _load_brax()
        if not self.random_start:
            key = jax.random.key(self.layout_seed)
        q = self.start_positions(key).reshape(-1)
        with jax.numpy_rank_promotion("allow"):  # brax relies on implicit broadcasting
            physics = pipeline.init(self.system, q, jnp.zeros_like(q))
        return self._result(SwarmState(physics=physics, t=jnp.zeros((), jnp.int32)), params)

    def step(self, key: jax.Array, state: SwarmState, action: jax.Array,
             params: SwarmParams) -> StepResult:
        del key  # deterministic physics
        self.check_action(action)
        _, pipeline = _load_brax()
        act = jnp.clip(action.astype(jnp.float32), -1.0, 1.0).reshape(-1)
        done = state.t >= params.horizon
        with jax.numpy_rank_promotion("allow"):  # brax relies on implicit broadcasting
            nxt = pipeline.step(self.system, state.physics, act)
        physics = jax.tree.map(lambda old, new: jnp.where(done, old, new), state.physics, nxt)
        new = SwarmState(physics=physics, t=jnp.where(done, state.t, state.t + 1))
        return self._result(new, params)

    def observation(self, state: SwarmState, params: SwarmParams) -> jax.Array:
        """(N, 6): nearest-neighbour offset, local-centroid offset, velocity (physical)."""
        pos = _positions(state, self.num_robots)
        vel = state.physics.qd.reshape(self.num_robots, 2)
        offsets, dist = _neighbour_distances(pos)
        k = min(self.neighbours, self.num_robots - 1)
        order = jnp.argsort(dist, axis=-1)[:, :k]  # (N, k) nearest first
        near = jnp.take_along_axis(offsets, order[..., None], axis=1)  # (N, k, 2)
        return jnp.concatenate([near[:, 0], jnp.mean(near, axis=1), vel], axis=-1)

    def is_done(self, state: SwarmState, params: SwarmParams) -> jax.Array:
        return state.t >= params.horizon

    # -- what APRIL sees ---------------------------------------------------

    def policy_input(self, obs: jax.Array, params: SwarmParams) -> jax.Array:
        scaled = jnp.concatenate([obs[..., 0:4] / params.sensor_range,
                                  obs[..., 4:6] / self.top_speed], axis=-1)
        return jnp.clip(scaled, -1.0, 1.0)

    def action_from_output(self, output: jax.Array) -> jax.Array:
        return jnp.tanh(output)

    def sensorimotor(self, obs: jax.Array, action: jax.Array,
                     params: SwarmParams) -> jax.Array:
        """Per robot: (nearest-neighbour distance, local-centroid distance,
        velocity toward the local centroid, command toward it), in [-1, 1].

        A rotation-invariant summary of the robot's sensors and motors: four
        coordinates where the raw (six readings, two commands) would be eight,
        which ε = 0.5 would cut into hundreds of clusters.
        """
        nn, centre, vel = obs[..., 0:2], obs[..., 2:4], obs[..., 4:6]
        d_nn = jnp.sqrt(jnp.sum(nn**2, axis=-1) + 1e-12)
        d_c = jnp.sqrt(jnp.sum(centre**2, axis=-1) + 1e-12)
        toward = centre / d_c[..., None]
        r = params.sensor_range
        v_r = jnp.sum(vel * toward, axis=-1) / (math.sqrt(2.0) * self.top_speed)
        u_r = jnp.sum(action * toward, axis=-1) / math.sqrt(2.0)
        return jnp.stack([2.0 * jnp.clip(d_nn / r, 0.0, 1.0) - 1.0,
                          2.0 * jnp.clip(d_c / r, 0.0, 1.0) - 1.0,
                          jnp.clip(v_r, -1.0, 1.0), jnp.clip(u_r, -1.0, 1.0)], axis=-1)

    def outcome(self, final: SwarmState, params: SwarmParams) -> SwarmOutcome:
        del params
        pos = _positions(final, self.num_robots)
        centre = jnp.mean(pos, axis=0, keepdims=True)
        _, dist = _neighbour_distances(pos)
        nearest = jnp.min(dist, axis=-1)
        return SwarmOutcome(
            spread=jnp.mean(jnp.sqrt(jnp.sum((pos - centre) ** 2, axis=-1))),
            nn_distance=jnp.mean(nearest),
            min_distance=jnp.min(nearest),
        )

    def prefers(self, a: SwarmOutcome, b: SwarmOutcome) -> jax.Array:
        return self.metric(a) < self.metric(b)

    def metric(self, outcome: SwarmOutcome) -> jax.Array:
        if self.target == "aggregation":
            return outcome.spread
        return -outcome.nn_distance

    def success(self, outcome: SwarmOutcome) -> jax.Array:
        if self.target == "aggregation":
            return outcome.spread < AGGREGATED
        return outcome.nn_distance > DISPERSED

    def score(self, outcome: SwarmOutcome, params: SwarmParams) -> jax.Array:
        """The reference search's trajectory score (larger is better)."""
        del params
        return -self.metric(outcome)

    def report(self, outcome: SwarmOutcome) -> dict[str, jax.Array]:
        return {"spread": outcome.spread, "nn_distance": outcome.nn_distance}

    def success_threshold(self) -> tuple[str, float]:
        """On the metric: aggregation, spread < ``AGGREGATED``; dispersion,
        −(nearest-neighbour distance) < −``DISPERSED``."""
        return ("<", AGGREGATED) if self.target == "aggregation" else ("<", -DISPERSED)

    def physical_view(self, states: SwarmState, actions: np.ndarray,
                      params: SwarmParams) -> PhysicalView:
        """Every robot's position on the plane (``scene["robots"]``, (frames, N, 2)),
        with the spread (mean distance to the centroid) over time in seconds."""
        del actions, params
        q = np.asarray(states.physics.q)
        frames = q.shape[0]
        pos = np.asarray(q.reshape(frames, self.num_robots, 2), float)
        centre = pos.mean(axis=1)
        spread = np.linalg.norm(pos - centre[:, None], axis=-1).mean(axis=1)
        extent = float(max(np.abs(pos).max() + float(self.radius), 1.0))
        return PhysicalView(
            kind="plane",
            time=Series("time", "s", np.arange(frames) * float(self.timestep)),
            series=(Series("spread (mean distance to the centroid)", "", spread, 0.0),),
            scene={"robots": pos, "radius": float(self.radius), "extent": extent})

    # -- pictures ----------------------------------------------------------

    def paths(self, policy: Any, theta: jax.Array, params: SwarmParams,
              key: jax.Array | None = None) -> np.ndarray:
        """(T + 1, N, 2) robot positions over one episode of policy ``theta``."""
        return np.asarray(_paths_jit(self, policy, jnp.asarray(theta, jnp.float32), params,
                                     jax.random.key(0) if key is None else key))


@functools.partial(jax.jit, static_argnums=(0, 1))
def _paths_jit(env: Swarm, policy, theta, params, key):
    first = env.reset(key, params)

    def body(state, _):
        obs = env.observation(state, params)
        inputs = env.policy_input(obs, params)  # (N, I): one shared policy
        act = env.action_from_output(jax.vmap(lambda x: policy.apply(theta, x))(inputs))
        nxt = env.step(key, state, act, params).state
        return nxt, _positions(nxt, env.num_robots)

    _, pos = jax.lax.scan(body, first.state, None, length=env.horizon(params))
    return jnp.concatenate([_positions(first.state, env.num_robots)[None], pos], axis=0)

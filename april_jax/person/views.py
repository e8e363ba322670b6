"""What the web page draws: a demonstration re-traced in physical units.

A :class:`~april_jax.person.session.Shown` demonstration holds what the learner
saw: the scaled sensorimotor vectors (SPEC §2). A person wants the world
instead — the car on its hill, a patient's months, robots on a plane — so
:func:`trace` rolls the demonstrated policy out once more with the
demonstration's own key, exactly as :func:`april_jax.core.rollout.rollout_jit`
does for one trajectory (same keys, same batched policy layout), and keeps
the physical state of every step. :func:`view` turns that into the JSON the
page animates.

Views, chosen by what the env offers (this module never imports ``envs``):

* an env with a method ``physical(state, params) -> dict[str, scalar]`` (and
  optionally a ``physical_units`` dict) gets those named quantities plotted
  over time — the way for any env to supply its own view;
* ``mountain_car``: the car on the hill curve y = sin(3x) (the potential of
  the dynamics' ``-gravity cos(3x)`` term), position and velocity per step;
* ``cancer``: tumour size M, toxicity W and dose D per month, death marked;
* ``swarm``: every robot's position on the plane, with trails;
* any other env: every sensorimotor coordinate over time (scaled to
  [-1, 1]; a multi-agent env's mean over its agents).

Every view also carries the scaled sensorimotor coordinates (the learner's
view, an optional panel) and a thumbnail: a few polylines in the unit square.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.core.rollout import num_agents

__all__ = ["Trace", "trace", "view", "thumbnail"]

_THUMB_POINTS = 48


class Trace(NamedTuple):
    """One trajectory in physical units.

    Attributes:
      quantities: name -> (T + 1, ...) array: the physical quantities of the
        state before each step, then of the state after the last one.
      actions: (T, action_dim) or (T, N, action_dim) physical actions.
      sensorimotor: (T, S) or (T, N, S), as the rollout computes them.
      valid: (T,) bool, the step was taken before the trajectory ended.
      length: valid steps (the trajectory's frames are 0 … length).
    """

    quantities: dict
    actions: np.ndarray
    sensorimotor: np.ndarray
    valid: np.ndarray
    length: int


def _quantities(env, state, params) -> dict:
    """The named physical quantities of one state (inside jit)."""
    if callable(getattr(env, "physical", None)):
        return dict(env.physical(state, params))
    if env.name == "mountain_car":
        return {"position": state.position, "velocity": state.velocity}
    if env.name == "cancer":
        return {"tumour": state.tumor, "toxicity": state.toxicity, "alive": state.alive}
    if env.name == "swarm":
        return {"positions": state.physics.q.reshape(env.num_robots, 2)}
    return {}


@functools.partial(jax.jit, static_argnums=(0, 1))
def _trace_jit(env, policy, theta, key, params):
    # rollout_jit for P = K = 1, keeping each step's state and action.
    keys = jax.random.split(key, 1)
    agents = num_agents(env)
    weights = policy.batch_major(jnp.repeat(theta[None, :], agents, axis=0))
    reset = jax.vmap(lambda kk: env.reset(kk, params))
    step = jax.vmap(lambda kk, s, a: env.step(kk, s, a, params))
    policy_input = jax.vmap(
        lambda o: tuple(env.policy_input(o, params)[..., i] for i in range(env.obs_dim)))
    sensorimotor = jax.vmap(lambda o, a: env.sensorimotor(o, a, params))
    fold_in = jax.vmap(jax.random.fold_in, in_axes=(0, None))
    observation = jax.vmap(lambda s: env.observation(s, params))
    is_done = jax.vmap(lambda s: env.is_done(s, params))
    physical = jax.vmap(lambda s: _quantities(env, s, params))

    def body(state, t):
        obs = observation(state)
        inputs = tuple(x.reshape(-1) for x in policy_input(obs))
        action = env.action_from_output(policy.apply_batch(weights, inputs))
        if agents > 1:
            action = action.reshape(1, agents, -1)
        sm = sensorimotor(obs, action)
        live = ~is_done(state)
        nxt = step(fold_in(keys, t), state, action)
        return nxt.state, (physical(state), action[0], sm[0], live[0])

    first = reset(keys).state
    final, (q, actions, sm, live) = jax.lax.scan(
        body, first, jnp.arange(env.horizon(params), dtype=jnp.int32))
    q = jax.tree.map(lambda a, b: jnp.concatenate([a[:, 0], b], axis=0), q, physical(final))
    return q, actions, sm, live


def trace(env, policy, theta, key, params) -> Trace:
    """Re-run one demonstration (policy ``theta``, rollout key ``key``) in physical units."""
    q, actions, sm, live = _trace_jit(env, policy, jnp.asarray(theta, jnp.float32), key, params)
    live = np.asarray(live)
    # Done is absorbing: the valid steps are a prefix.
    length = int(live.sum())
    return Trace({k: np.asarray(v) for k, v in q.items()}, np.asarray(actions), np.asarray(sm),
                 live, length)


def _round(values, digits: int = 5) -> list:
    """Floats for JSON: ``digits`` significant digits, non-finite as None."""
    out = []
    for v in np.asarray(values, float).ravel():
        out.append(float(f"{v:.{digits}g}") if math.isfinite(v) else None)
    return out


def _series(name: str, unit: str, values, lo=None, hi=None) -> dict:
    values = np.asarray(values, float)
    finite = values[np.isfinite(values)]
    lo = float(finite.min()) if lo is None and finite.size else (0.0 if lo is None else lo)
    hi = float(finite.max()) if hi is None and finite.size else (1.0 if hi is None else hi)
    if hi <= lo:
        hi = lo + 1.0
    return {"name": name, "unit": unit, "lo": lo, "hi": hi, "values": _round(values)}


def _learner_series(env, tr: Trace) -> list[dict]:
    """The scaled sensorimotor coordinates per valid step (agents averaged)."""
    sm = tr.sensorimotor[:tr.length]
    if sm.ndim == 3:
        sm = sm.mean(axis=1)
    return [_series(f"sensorimotor[{i}]", "scaled", sm[:, i], -1.0, 1.0)
            for i in range(sm.shape[-1])]


def view(env, params, policy, shown) -> dict:
    """The page's JSON for one demonstration (a :class:`~april_jax.person.session.Shown`).

    Keys: ``kind`` (``mountain_car``, ``cancer``, ``swarm`` or ``series``),
    ``frames`` (how many time points to animate), ``time`` (``label``,
    ``unit``, ``values``: one per frame), ``series`` (named quantities, one
    value per frame, with ``lo``/``hi`` for the axis), ``learner`` (the
    scaled sensorimotor series, one per valid step), ``thumb`` (polylines in
    the unit square) and per kind: ``hill`` (mountain car), ``death``
    (cancer: the month of death or None), ``robots`` (swarm: per frame the
    (x, y) of every robot, plus ``radius`` and ``extent``).
    """
    tr = trace(env, policy, shown.theta, shown.key, params)
    n = tr.length
    frames = n + 1
    q = {k: v[:frames] for k, v in tr.quantities.items()}
    steps = np.arange(frames)
    out: dict[str, Any] = {"learner": _learner_series(env, tr)}
    if callable(getattr(env, "physical", None)):
        units = dict(getattr(env, "physical_units", {}) or {})
        out.update(kind="series", time={"label": "step", "unit": "", "values": steps.tolist()},
                   series=[_series(k, units.get(k, ""), np.asarray(v, float).reshape(frames, -1)
                                   .mean(axis=1)) for k, v in q.items()])
    elif env.name == "mountain_car":
        lo, hi = float(params.min_position), float(params.goal_position)
        xs = np.linspace(lo, hi, 61)
        action = np.append(tr.actions[:n].reshape(n, -1)[:, 0], np.nan)
        out.update(kind="mountain_car",
                   time={"label": "step", "unit": "", "values": steps.tolist()},
                   series=[_series("position", "", q["position"], lo, hi),
                           _series("velocity", "", q["velocity"], -float(params.max_speed),
                                   float(params.max_speed)),
                           _series("acceleration", "", action, -1.0, 1.0)],
                   hill={"x": _round(xs), "y": _round(np.sin(3.0 * xs)), "goal": hi, "min": lo})
    elif env.name == "cancer":
        dose = np.append(tr.actions[:n].reshape(n, -1)[:, 0], np.nan)
        alive = np.asarray(q["alive"], bool)
        death = int(np.argmin(alive)) if not alive.all() else None
        top = max(1.0, float(np.nanmax(np.concatenate([q["tumour"], q["toxicity"]]))))
        out.update(kind="cancer",
                   time={"label": "month", "unit": "", "values": steps.tolist()},
                   series=[_series("tumour size M", "", q["tumour"], 0.0, top),
                           _series("toxicity W", "", q["toxicity"], 0.0, top),
                           _series("dose D", "", dose, 0.0, 1.0)],
                   death=death)
    elif env.name == "swarm":
        pos = np.asarray(q["positions"], float)  # (frames, N, 2)
        centre = pos.mean(axis=1)
        spread = np.linalg.norm(pos - centre[:, None], axis=-1).mean(axis=1)
        extent = float(max(np.abs(pos).max() + float(env.radius), 1.0))
        dt = float(env.timestep)
        out.update(kind="swarm",
                   time={"label": "time", "unit": "s", "values": _round(steps * dt)},
                   series=[_series("spread (mean distance to the centroid)", "", spread, 0.0)],
                   robots=[[_round(p) for p in frame] for frame in pos],
                   radius=float(env.radius), extent=extent)
    else:
        learner = out["learner"]
        out.update(kind="series", time={"label": "step", "unit": "",
                                        "values": steps[:max(n, 1)].tolist()},
                   series=learner)
        frames = max(n, 1)
    out["frames"] = frames
    out["thumb"] = thumbnail(out, env.horizon(params))
    return out


def _down(values, points: int = _THUMB_POINTS) -> np.ndarray:
    values = np.asarray(values, float)
    if values.size <= points:
        return values
    return values[np.linspace(0, values.size - 1, points).round().astype(int)]


def thumbnail(v: dict, horizon: int) -> list[list[list[float]]]:
    """A few polylines in the unit square (x right, y up) sketching a view."""
    lines = []
    if v["kind"] == "swarm":
        e = v["extent"]
        robots = np.asarray(v["robots"], float)  # (frames, N, 2)
        for i in range(robots.shape[1]):
            path = (robots[:, i] + e) / (2 * e)
            idx = np.linspace(0, len(path) - 1, min(len(path), 16)).round().astype(int)
            lines.append(path[idx])
    else:
        names = {"mountain_car": 1, "cancer": 2}.get(v["kind"], 1)
        for s in v["series"][:names]:
            y = np.asarray([np.nan if x is None else x for x in s["values"]], float)
            y = (y - s["lo"]) / (s["hi"] - s["lo"])
            t = np.arange(y.size) / max(horizon, 1)
            keep = np.isfinite(y)
            lines.append(np.stack([_down(t[keep]), _down(y[keep])], axis=-1))
    return [[[round(float(a), 3), round(float(b), 3)] for a, b in line] for line in lines]

"""What the web page draws: a demonstration in physical units.

A :class:`~april_jax.person.session.Shown` demonstration holds what the learner
saw: the scaled sensorimotor vectors (docs/design.md §2). A person wants the
world instead — the car on its hill, a patient's months, robots on a plane —
so :func:`trace` rolls the demonstrated policy out once more with the
demonstration's own key through :func:`april_jax.core.rollout.rollout` with
``record_states=True``: the same rollout, so the page draws the very
trajectory the person judges. :func:`view` turns it into the JSON the page
animates.

What the view shows is the env's to say (this module never tests an env's name):

* an env with the contract's optional ``physical_view(states, actions,
  params)`` (:mod:`envs.base`) supplies its scene and its quantities in
  physical units (mountain car, cancer and the swarm do);
* any other env gets every sensorimotor coordinate over time (scaled to
  [-1, 1]; a multi-agent env's mean over its agents).

Every view also carries the scaled sensorimotor coordinates (the learner's
view, an optional panel) and a thumbnail: a few polylines in the unit square.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.core.rollout import num_agents, rollout
from envs.base import offers

__all__ = ["Trace", "trace", "view", "thumbnail"]

_THUMB_POINTS = 48


class Trace(NamedTuple):
    """One trajectory, step by step.

    Attributes:
      states: the env's state of every frame, NumPy leaves (T + 1, ...): the
        state before each step, then the state after the last one.
      actions: (T, action_dim) or (T, N, action_dim) physical actions.
      sensorimotor: (T, S) or (T, N, S), as the rollout computes them.
      valid: (T,) bool, the step was taken before the trajectory ended.
      length: valid steps (the trajectory's frames are 0 … length).
    """

    states: Any
    actions: np.ndarray
    sensorimotor: np.ndarray
    valid: np.ndarray
    length: int


def trace(env, policy, theta, key, params) -> Trace:
    """Re-run one demonstration (policy ``theta``, rollout key ``key``), keeping
    every step's state: :func:`~april_jax.core.rollout.rollout` for one policy
    and one trajectory, with ``record_states=True``."""
    traj = rollout(env, policy, jnp.asarray(theta, jnp.float32)[None], key, params, 1,
                   record_states=True)
    one = lambda x: np.asarray(x[0, 0])  # noqa: E731
    states = jax.tree.map(lambda s, f: np.concatenate([one(s), one(f)[None]], axis=0),
                          traj.states, traj.final_state)
    sm = one(traj.sensorimotor)
    agents = num_agents(env)
    if agents > 1:  # the rollout's T x N agent-steps, back to (T, N, S)
        sm = sm.reshape(-1, agents, sm.shape[-1])
    valid = one(traj.valid)[::agents]
    return Trace(states, one(traj.actions), sm, valid, int(traj.length[0, 0]))


def _round(values, digits: int = 5) -> list:
    """Floats for JSON: ``digits`` significant digits, non-finite as None."""
    out = []
    for v in np.asarray(values, float).ravel():
        out.append(float(f"{v:.{digits}g}") if math.isfinite(v) else None)
    return out


def _json(value):
    """A scene value for JSON: float arrays rounded (nested lists by the last
    axis), integer and bool arrays as lists, dicts and lists element-wise,
    anything else as it is."""
    if isinstance(value, dict):
        return {k: _json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json(v) for v in value]
    if isinstance(value, np.ndarray):
        if not np.issubdtype(value.dtype, np.floating):
            return value.tolist()
        if value.ndim <= 1:
            return _round(value)
        return [_json(v) for v in value]
    return value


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

    Keys: ``kind`` (the scene, e.g. ``hill``, ``patient``,
    ``plane``, or ``series``: plots only), ``frames`` (how many time points to
    animate), ``time`` (``label``, ``unit``, ``values``: one per frame),
    ``series`` (named quantities, one value per frame, with ``lo``/``hi`` for
    the axis), ``learner`` (the scaled sensorimotor series, one per valid
    step), ``thumb`` (polylines in the unit square) and the scene's own keys
    (:class:`envs.PhysicalView` ``.scene``: ``hill`` for mountain car,
    ``death`` for cancer — the month of death or None —, ``robots``,
    ``radius`` and ``extent`` for the swarm).
    """
    tr = trace(env, policy, shown.theta, shown.key, params)
    n = tr.length
    frames = n + 1
    out: dict[str, Any] = {"learner": _learner_series(env, tr)}
    sketch = 1
    if offers(env, "physical_view"):
        states = jax.tree.map(lambda s: s[:frames], tr.states)
        pv = env.physical_view(states, tr.actions[:n], params)
        out.update(kind=pv.kind,
                   time={"label": pv.time.name, "unit": pv.time.unit,
                         "values": _json(np.asarray(pv.time.values))},
                   series=[_series(s.name, s.unit, s.values, s.lo, s.hi) for s in pv.series],
                   **_json(dict(pv.scene or {})))
        sketch = pv.sketch
    else:
        learner = out["learner"]
        out.update(kind="series", time={"label": "step", "unit": "",
                                        "values": np.arange(max(n, 1)).tolist()},
                   series=learner)
        frames = max(n, 1)
    out["frames"] = frames
    out["thumb"] = thumbnail(out, env.horizon(params), sketch)
    return out


def _down(values, points: int = _THUMB_POINTS) -> np.ndarray:
    values = np.asarray(values, float)
    if values.size <= points:
        return values
    return values[np.linspace(0, values.size - 1, points).round().astype(int)]


def thumbnail(v: dict, horizon: int, sketch: int = 1) -> list[list[list[float]]]:
    """A few polylines in the unit square (x right, y up) sketching a view.

    A view with ``robots`` ((frames, N, 2) points on a plane of half-width
    ``extent``) is sketched by each robot's trail; any other by its first
    ``sketch`` series over time.
    """
    lines = []
    if "robots" in v:
        e = v["extent"]
        robots = np.asarray(v["robots"], float)  # (frames, N, 2)
        for i in range(robots.shape[1]):
            path = (robots[:, i] + e) / (2 * e)
            idx = np.linspace(0, len(path) - 1, min(len(path), 16)).round().astype(int)
            lines.append(path[idx])
    else:
        for s in v["series"][:sketch]:
            y = np.asarray([np.nan if x is None else x for x in s["values"]], float)
            y = (y - s["lo"]) / (s["hi"] - s["lo"])
            t = np.arange(y.size) / max(horizon, 1)
            keep = np.isfinite(y)
            lines.append(np.stack([_down(t[keep]), _down(y[keep])], axis=-1))
    return [[[round(float(a), 3), round(float(b), 3)] for a, b in line] for line in lines]

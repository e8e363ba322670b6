"""The Python outer loop: drive a method, checkpoint it, show progress.

Every learner of the studies (APRIL, IRL, CMA-ES, the one-bit ES) is a frozen,
hashable *method* with

    method.init(key, params, runs) -> state        # every leaf: leading axis R
    method.step(state, params)     -> (state, Performance (R, points_per_step))
    method.points_per_step: int                     # x-axis points per step
    method.name: str  (optional)                    # "APRIL", ... for the progress line

:func:`drive` jits ``step`` once per (method, shapes) — later iterations
compile nothing (:func:`trace_count` lets a test check it) — calls it until
the requested number of x-axis points is recorded, and after every step can
write a checkpoint (``.npz``, written atomically, read without pickle) from
which ``resume=True`` continues bit for bit. With several devices the runs are
split across them (``shard_map`` over the run axis, padded to a multiple of
the device count), each device running its runs' whole iteration on its own.

:func:`run` is the library entry point for APRIL itself.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import os
import sys
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_positive_int
from april_jax.core.evaluate import Performance

__all__ = ["Progress", "Results", "drive", "init_distributed", "load_checkpoint", "run",
           "save_checkpoint", "trace_count"]

FORMAT_VERSION = 1

_TRACES: collections.Counter = collections.Counter()


def trace_count(method: Any) -> int:
    """How many times :func:`drive` has traced ``method.step`` (1 after any number of steps)."""
    return _TRACES[method]


def _traced_step(method, state, params):
    _TRACES[method] += 1  # runs at trace time only
    return method.step(state, params)


_step_jit = jax.jit(_traced_step, static_argnums=0)


def _sharded_step(method, mesh):
    from jax.sharding import PartitionSpec as P

    def body(state, params):
        _TRACES[method] += 1
        return method.step(state, params)

    fn = jax.shard_map(body, mesh=mesh, in_specs=(P("runs"), P()), out_specs=P("runs"),
                       check_vma=False)
    return jax.jit(fn)


class Results(NamedTuple):
    """What :func:`drive` and :func:`run` return.

    Attributes:
      value: (R, points) numpy, the true performance after each x-axis point
        (queries for APRIL and IRL, trajectories for CMA-ES), point 1 first.
      success: (R, points) success rate.
      extras: ``name -> (R, points)`` (cancer: ``survival``).
      state: the method's final state (every leaf with leading axis R).
      seconds: wall time of each step (the first includes compilation).
      health: ``name -> (R,)`` per-run counts of numerical trouble, from the
        method's ``health(state)`` (APRIL: ``nonfinite`` trajectories,
        ``dropped_clusters``, ``unconverged`` RankSVM solves); empty for a
        method without one.
    """

    value: np.ndarray
    success: np.ndarray
    extras: dict[str, np.ndarray]
    state: Any
    seconds: list[float]
    health: dict[str, np.ndarray] = {}

    def _archives(self, where: str):
        archive = getattr(self.state, "archive", None)
        if archive is None:
            raise ValueError(f"Results.{where}: this method's state ({type(self.state).__name__}) "
                             f"has no archive; only APRIL's results (april_jax.run) have one")
        return archive

    @property
    def best_theta(self) -> np.ndarray:
        """(R, n) numpy, each run's best demonstrated policy parameters."""
        return np.asarray(self._archives("best_theta").best_theta)

    def archive(self, r: int) -> Any:
        """Run ``r``'s :class:`~april_jax.ranking.archive.Archive`, unbatched (``0 ≤ r < R``)."""
        batched = self._archives("archive")
        runs = self.value.shape[0]
        if isinstance(r, (bool, np.bool_)) or not isinstance(r, (int, np.integer)) or not 0 <= r < runs:
            raise ValueError(f"Results.archive: r must be an integer in [0, {runs}), got {r!r}")
        return jax.tree.map(lambda x: x[int(r)], batched)


class Progress:
    """A dependency-free progress line on stderr (``\\r``-updated on a terminal)."""

    def __init__(self, total: int, label: str, enabled: bool | None = None, stream=None):
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        tty = getattr(self.stream, "isatty", lambda: False)()
        self.enabled = tty if enabled is None else enabled
        self.tty = tty
        self.start = time.perf_counter()
        self.done = 0

    def update(self, done: int, note: str = "") -> None:
        self.done = done
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        frac = done / max(self.total, 1)
        bar = "#" * int(24 * frac) + "." * (24 - int(24 * frac))
        eta = elapsed / done * (self.total - done) if done else float("nan")
        line = (f"{self.label} [{bar}] {done}/{self.total}  {elapsed:6.1f} s"
                f"  eta {eta:6.1f} s  {note}")
        end = "\r" if self.tty and done < self.total else "\n"
        if not self.tty and done < self.total and done % max(1, self.total // 10):
            return  # a log file gets ~10 lines, not one per step
        self.stream.write(line + end)
        self.stream.flush()


# --------------------------------------------------------------------------
# Checkpoints: npz, atomic, no pickle
# --------------------------------------------------------------------------

def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def _flat(tree) -> dict[str, Any]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {"state" + jax.tree_util.keystr(path): leaf for path, leaf in leaves}


def save_checkpoint(path: str, state: Any, curves: dict[str, np.ndarray], points: int,
                    fingerprint: str) -> None:
    """Write ``state`` and the curves so far to ``path`` atomically (tmp + rename).

    An ``.npz`` of plain arrays (PRNG keys as their key data) read back with
    ``allow_pickle=False``; ``meta:json`` holds the metadata as JSON (format,
    points done, the configuration's fingerprint, the time written).
    """
    arrays = {}
    for name, leaf in _flat(state).items():
        if _is_key(leaf):
            arrays["key:" + name] = np.asarray(jax.random.key_data(leaf))
        else:
            arrays[name] = np.asarray(leaf)
    for name, value in curves.items():
        arrays["curve:" + name] = np.asarray(value)
    arrays["meta:points"] = np.asarray(points, np.int64)
    arrays["meta:fingerprint"] = np.asarray(fingerprint)
    arrays["meta:version"] = np.asarray(FORMAT_VERSION, np.int64)
    arrays["meta:json"] = np.asarray(json.dumps({
        "format": FORMAT_VERSION, "points": int(points), "fingerprint": fingerprint,
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "curves": sorted(curves), "leaves": len(arrays)}))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}.npz"
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _check_fingerprint(path: str, fingerprint: str) -> None:
    with np.load(path, allow_pickle=False) as data:
        version = int(data["meta:version"])
        if version != FORMAT_VERSION:
            raise ValueError(f"load_checkpoint: {path} has format {version}, "
                             f"this version reads {FORMAT_VERSION}")
        saved = str(data["meta:fingerprint"])
    if saved != fingerprint:
        raise ValueError(
            f"load_checkpoint: {path} was written by another configuration\n"
            f"  saved:   {saved}\n  current: {fingerprint}\n"
            "remove it or drop --resume to start afresh")


def load_checkpoint(path: str, template: Any, fingerprint: str):
    """Read a checkpoint written for the same configuration.

    Args:
      template: a state (or ``jax.eval_shape`` of one) giving the structure.
      fingerprint: must equal the one saved (else ``ValueError``: the
        checkpoint belongs to another configuration).
    Returns:
      ``(state, curves, points)``.
    """
    _check_fingerprint(path, fingerprint)
    with np.load(path, allow_pickle=False) as data:
        leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
        out = []
        for p, leaf in leaves:
            name = "state" + jax.tree_util.keystr(p)
            if _is_key(leaf):
                arr = jax.random.wrap_key_data(jnp.asarray(data["key:" + name]))
            else:
                arr = jnp.asarray(data[name])
            if arr.shape != leaf.shape or arr.dtype != leaf.dtype:
                raise ValueError(f"load_checkpoint: {name} has {arr.shape} {arr.dtype}, "
                                 f"expected {leaf.shape} {leaf.dtype}")
            out.append(arr)
        state = jax.tree_util.tree_unflatten(treedef, out)
        curves = {k[len("curve:"):]: np.asarray(data[k]) for k in data.files
                  if k.startswith("curve:")}
        points = int(data["meta:points"])
    return state, curves, points


# --------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------

def _fingerprint(method, params, runs: int, points: int, key) -> str:
    kd = np.asarray(jax.random.key_data(key)).tolist() if _is_key(key) else np.asarray(key).tolist()
    leaves = [np.asarray(x).tolist() for x in jax.tree.leaves(params)]
    return f"{method!r} params={params!r}{leaves} runs={runs} points={points} key={kd}"


def drive(method: Any, key: jax.Array, params: Any, runs: int, points: int, *,
          checkpoint: str | None = None, resume: bool = False,
          progress: bool | None = None, devices: int | None = None,
          on_step: Callable[[int, Performance, Any], None] | None = None) -> Results:
    """Run ``method`` on ``runs`` independent runs until ``points`` x-axis points.

    Args:
      method: a method (see the module docstring).
      key: PRNG key of the whole study; each method derives run r's key from
        it and r alone (``split(key, R)[r]`` or ``fold_in(key, r)``), so a run's
        result does not depend on R.
      params: the env's params.
      runs: R ≥ 1.
      points: x-axis points to record (queries, or trajectories for CMA-ES).
      checkpoint: path of an ``.npz`` written after every step (atomically).
      resume: continue from ``checkpoint`` if it exists (same configuration
        required; a finished checkpoint returns at once).
      progress: show a progress line (default: when stderr is a terminal).
      devices: split the runs over this many devices (default: every local
        device, at most ``runs``; 1 = no sharding). When ``runs`` is not a
        multiple, the batch is padded with extra runs whose results are
        dropped (a run's result does not depend on the batch).
      on_step: ``on_step(points_done, performance_of_step, state)`` after each step.
    """
    check_positive_int("runs", runs, "drive")
    check_positive_int("points", points, "drive")
    if resume and not checkpoint:
        raise ValueError("drive: resume=True needs a checkpoint path")
    limit = getattr(method, "max_points", None)
    if limit is not None and points > limit:
        raise ValueError(f"drive: points must be <= {limit}, the capacity of "
                         f"{getattr(method, 'name', type(method).__name__)}'s archive "
                         f"(queries={limit}), got {points}")
    n_dev = _devices(runs, devices)
    batch = -(-runs // n_dev) * n_dev
    per = method.points_per_step
    fingerprint = _fingerprint(method, params, runs, points, key) + f" batch={batch}"

    curves: dict[str, np.ndarray] = {}
    done = 0
    if resume and os.path.exists(checkpoint):
        _check_fingerprint(checkpoint, fingerprint)  # before anything compiles
    # ``init`` runs at the Python level (a method may read files, e.g. IRL's
    # cached reference policy); each method jits its own work inside.
    state = method.init(key, params, batch)
    if resume and os.path.exists(checkpoint):
        state, curves, done = load_checkpoint(checkpoint, state, fingerprint)

    multi = jax.process_count() > 1
    if n_dev > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
        mesh = Mesh(np.array(jax.devices()[:n_dev]), ("runs",))
        sharding = NamedSharding(mesh, P("runs"))
        state = _to_global(state, sharding) if multi else jax.device_put(state, sharding)
        step = _sharded_step(method, mesh)
    else:
        step = lambda s, p: _step_jit(method, s, p)  # noqa: E731

    if jax.process_index() != 0:
        progress = False  # one progress line per study, from process 0
    gathered = None
    bar = Progress(points, getattr(method, "name", type(method).__name__), progress)
    bar.update(done)
    seconds = []
    warned = False
    while done < points:
        t0 = time.perf_counter()
        state, perf = step(state, params)
        perf = _to_host(perf, multi)  # blocks: the step is done
        seconds.append(time.perf_counter() - t0)
        new = {"value": perf.value, "success": perf.success,
               **{"extra:" + k: v for k, v in perf.extras.items()}}
        for k, v in new.items():
            curves[k] = np.concatenate([curves[k], v], axis=1) if k in curves else v
        done += per
        # Under jax.distributed the state is gathered only to be written (the
        # check then runs on the final state).
        gathered = _to_host(state, multi, keep_keys=True) if multi and checkpoint else None
        if (not multi or checkpoint) and not warned:
            # Warn at the first trouble, and once more with the final counts.
            warned = _check_state(method, state if gathered is None else gathered, runs)
        if checkpoint and jax.process_index() == 0:
            save_checkpoint(checkpoint, state if gathered is None else gathered, curves, done,
                            fingerprint)
        if on_step is not None:
            on_step(min(done, points), perf, state)
        bar.update(min(done, points), f"mean {np.mean(curves['value'][:, -1]):.4g}")

    cut = {k: v[:runs, :points] for k, v in curves.items()}
    if multi:
        state = gathered if gathered is not None else _to_host(state, multi, keep_keys=True)
        if gathered is None or warned:
            _check_state(method, state, runs)
    elif warned:
        _check_state(method, state, runs)
    if batch != runs:
        state = jax.tree.map(lambda x: x[:runs], state)
    health = getattr(method, "health", None)
    return Results(
        value=cut["value"], success=cut["success"],
        extras={k[len("extra:"):]: v for k, v in cut.items() if k.startswith("extra:")},
        state=state, seconds=seconds,
        health={k: np.asarray(v) for k, v in health(state).items()} if health else {})


def _devices(runs: int, devices: int | None) -> int:
    if jax.process_count() > 1:
        # Several processes (jax.distributed): the runs span every device of
        # every process; each process runs its devices' share.
        total = jax.device_count()
        if devices not in (None, total):
            raise ValueError(f"drive: under jax.distributed devices must be None or {total} "
                             f"(every device of every process), got {devices}")
        return total
    available = jax.local_device_count()
    if devices is None:
        return min(available, runs)
    check_positive_int("devices", devices, "drive")
    if devices > available:
        raise ValueError(f"drive: devices must be <= {available} (the local devices), got {devices}")
    return devices


def _to_global(tree, sharding):
    """Host-local arrays, identical on every process → global arrays split over ``sharding``."""
    def one(x):
        key = _is_key(x)
        a = np.asarray(jax.random.key_data(x)) if key else np.asarray(x)
        g = jax.make_array_from_callback(a.shape, sharding, lambda idx: a[idx])
        return jax.jit(jax.random.wrap_key_data, out_shardings=sharding)(g) if key else g
    return jax.tree.map(one, tree)


def _to_host(tree, multi: bool, keep_keys: bool = False):
    """Numpy copies of (possibly global) arrays, gathered from every process when ``multi``.

    ``keep_keys``: PRNG key leaves come back as (host-local) key arrays.
    """
    if not multi:
        return jax.tree.map(np.asarray, tree)
    from jax.experimental import multihost_utils

    def one(x):
        if _is_key(x):
            data = multihost_utils.process_allgather(jax.jit(jax.random.key_data)(x), tiled=True)
            return jax.random.wrap_key_data(jnp.asarray(data)) if keep_keys else data
        out = multihost_utils.process_allgather(x, tiled=True)
        return jnp.asarray(out) if keep_keys else np.asarray(out)
    return jax.tree.map(one, tree)


def init_distributed(coordinator: str, num_processes: int, process_id: int) -> None:
    """Join a multi-process study (``jax.distributed``) before any JAX computation.

    Every process runs the same script with the same arguments and its own
    ``process_id``; ``drive`` then splits the runs over every device of every
    process and gathers the results on each (process 0 writes checkpoints).
    On CPUs the collectives go through gloo.
    """
    check_positive_int("num_processes", num_processes, "init_distributed")
    if isinstance(process_id, bool) or not isinstance(process_id, int) or not (
            0 <= process_id < num_processes):
        raise ValueError(f"init_distributed: process_id must be in [0, {num_processes}), "
                         f"got {process_id!r}")
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id)


def _check_state(method, state, runs: int) -> bool:
    """Let the method flag trouble in the first ``runs`` runs (the rest pad the
    batch) after a step (APRIL: a cluster overflow warns); True if it did."""
    check = getattr(method, "check_state", None)
    return bool(check(state, runs)) if check is not None else False


def run(env: Any, config: Any = None, key: jax.Array | int = 0, *, runs: int = 1,
        iterations: int = 40, params: Any = None, policy: Any = None,
        expert: Any = None, **drive_kwargs) -> Results:
    """Run APRIL: ``runs`` independent runs of ``iterations`` queries each.

    Args:
      env: an env following the ``envs`` contract (``envs.make(name)[0]`` or
        your own).
      config: :class:`april_jax.methods.loop.APRILConfig` (default: SPEC defaults).
      key: a PRNG key or an int seed.
      runs, iterations: R runs × T queries.
      params: the env's params (default ``env.default_params()``).
      policy: the network (default ``MLPPolicy.for_env(env)``).
      expert: a jittable expert (default the env's emulated expert).
      **drive_kwargs: ``checkpoint``, ``resume``, ``progress``, ``devices``,
        ``on_step`` of :func:`drive`.

    Returns:
      :class:`Results`: per-run, per-query true performance of the best
      policy, and the final state (``results.state.archive`` holds every
      run's archive, stacked; ``results.archive(r)`` is run r's alone and
      ``results.best_theta`` the (R, n) best policies).
    """
    from april_jax.methods.loop import APRILConfig, APRILMethod
    from april_jax.core.policy import MLPPolicy

    check_positive_int("runs", runs, "run")
    check_positive_int("iterations", iterations, "run")
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        key = jax.random.key(int(key))
    params = env.default_params() if params is None else params
    if hasattr(env, "check_params"):
        env.check_params(params)
    method = APRILMethod(env=env, policy=policy or MLPPolicy.for_env(env), queries=iterations,
                         config=config or APRILConfig(), expert=expert)
    return drive(method, key, params, runs, iterations, **drive_kwargs)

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
import functools
import json
import os
import sys
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_bool, check_int, check_positive_int
from april_jax._io import save_npz_atomic
from april_jax.core.evaluate import Performance

__all__ = ["Progress", "Results", "drive", "init_distributed", "load_checkpoint", "run",
           "save_checkpoint", "trace_count", "use_compile_cache", "use_host_devices"]

FORMAT_VERSION = 1

_TRACES: collections.Counter = collections.Counter()


def trace_count(method: Any) -> int:
    """How many times :func:`drive` has traced ``method.step`` (1 after any number of steps)."""
    return _TRACES[method]


def _traced_step(method, state, params):
    _TRACES[method] += 1  # runs at trace time only
    return method.step(state, params)


_step_jit = jax.jit(_traced_step, static_argnums=0)


@functools.lru_cache(maxsize=64)
def _sharded_step(method, mesh):
    """The step split over ``mesh``'s run axis, one jitted function per (method, mesh): a
    later drive of an equal method (another noise level of a study, whose params are an
    argument) reuses its trace and its compiled program instead of tracing again."""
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
    """Write ``state`` and the curves so far to ``path`` atomically (:mod:`april_jax._io`).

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
    save_npz_atomic(path, **arrays)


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


_DRIVE_OPTIONS = ("checkpoint", "resume", "progress", "devices", "on_step")


def _check_key(key: Any, where: str) -> jax.Array:
    """``key`` as a PRNG key: an int seed ``>= 0`` becomes ``jax.random.key(seed)``."""
    if isinstance(key, (int, np.integer)) and not isinstance(key, (bool, np.bool_)):
        return jax.random.key(check_int("key", key, 0, where))
    if (_is_key(key) and jnp.shape(key) == ()) or (  # a typed key, or a raw uint32 (2,) one
            isinstance(key, (jax.Array, np.ndarray)) and key.dtype == np.uint32
            and key.shape == (2,)):
        return key
    raise TypeError(f"{where}: key must be an int seed >= 0 or one PRNG key "
                    f"(jax.random.key(seed)), got {key!r}")


def _check_options(where: str, checkpoint=None, resume=False, progress=None, devices=None,
                   on_step=None) -> None:
    """:func:`drive`'s keyword options, checked by ``drive`` and by :func:`run`."""
    if checkpoint is not None and not isinstance(checkpoint, (str, os.PathLike)):
        raise TypeError(f"{where}: checkpoint must be a path (str) or None, got {checkpoint!r}")
    check_bool("resume", resume, where)
    if progress is not None:
        check_bool("progress", progress, where)
    check_int("devices", devices, 1, where, allow_none=True)
    if on_step is not None and not callable(on_step):
        raise TypeError(f"{where}: on_step must be callable as on_step(points_done, "
                        f"performance, state) or None, got {on_step!r}")
    if resume and not checkpoint:
        raise ValueError(f"{where}: resume=True needs a checkpoint path")


def _check_method(method: Any) -> None:
    per = getattr(method, "points_per_step", None)
    if (not all(callable(getattr(method, m, None)) for m in ("init", "step", "__hash__"))
            or isinstance(per, bool) or not isinstance(per, int) or per < 1):
        raise TypeError(f"drive: method must be hashable, with init(key, params, runs), "
                        f"step(state, params) and an int points_per_step >= 1 (e.g. "
                        f"APRILMethod), got {type(method).__name__}")


def drive(method: Any, key: jax.Array, params: Any, runs: int, points: int, *,
          checkpoint: str | None = None, resume: bool = False,
          progress: bool | None = None, devices: int | None = None,
          on_step: Callable[[int, Performance, Any], None] | None = None) -> Results:
    """Run ``method`` on ``runs`` independent runs until ``points`` x-axis points.

    Args:
      method: a method (see the module docstring).
      key: PRNG key of the whole study (or an int seed >= 0); each method
        derives run r's key from it and r alone (``split(key, R)[r]`` or
        ``fold_in(key, r)``), so a run's result does not depend on R.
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

    Raises:
      TypeError, ValueError: a bad argument, named, before anything compiles.
    """
    _check_method(method)
    key = _check_key(key, "drive")
    check_positive_int("runs", runs, "drive")
    check_positive_int("points", points, "drive")
    _check_options("drive", checkpoint, resume, progress, devices, on_step)
    checkpoint = os.fspath(checkpoint) if checkpoint is not None else None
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
        from jax.sharding import Mesh, NamedSharding
        from jax.sharding import PartitionSpec as P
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
    check_int("process_id", process_id, 0, "init_distributed")
    if not process_id < num_processes:
        raise ValueError(f"init_distributed: process_id must be in [0, {num_processes}), "
                         f"got {process_id!r}")
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id)


def use_host_devices(n: int | None = None) -> None:
    """Ask for ``n`` host (CPU) devices, before JAX's backend starts.

    Sets ``XLA_FLAGS=--xla_force_host_platform_device_count=n`` so that
    :func:`drive` can split the runs over ``n`` CPU devices. Importing
    ``april_jax`` (or ``envs``) does not start the backend: call this first,
    before anything computes. A device count already in ``XLA_FLAGS`` wins
    (the call then leaves the flags as they are).

    Args:
      n: the number of host devices, an integer >= 1 (default: one per CPU
        core, ``os.cpu_count()``).

    Raises:
      ValueError: ``n`` is not an integer >= 1 or None.
      RuntimeError: JAX's backend has already started (the count can no
        longer change).
    """
    check_int("n", n, 1, "use_host_devices", allow_none=True)
    if _backend_started():
        raise RuntimeError("use_host_devices: JAX's backend has already started (something "
                           "computed, or asked for jax.devices()); call it first, before "
                           "anything runs")
    n = (os.cpu_count() or 1) if n is None else n
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge
        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # another JAX: cannot tell, assume not
        return False


def use_compile_cache(path: str | os.PathLike | None = None) -> str | None:
    """Keep compiled programs on disk, so that a second run skips compiling.

    Sets JAX's persistent compilation cache to ``path`` (programs that took at
    least a second to compile are kept). ``None`` reads ``APRIL_JAX_CACHE``,
    default ``~/.cache/april_jax/xla``; the value ``off`` (either way) leaves
    the cache off. The console script and the benchmark scripts call it.

    Args:
      path: the cache's folder, ``"off"``, or None (the environment's choice).

    Returns:
      The folder in use, or None when the cache is off.

    Raises:
      TypeError: ``path`` is not a string, a path or None.
    """
    if path is None:
        path = os.environ.get("APRIL_JAX_CACHE",
                              os.path.join(os.path.expanduser("~"), ".cache", "april_jax", "xla"))
    elif isinstance(path, os.PathLike):
        path = os.fspath(path)
    if not isinstance(path, str):
        raise TypeError(f"use_compile_cache: path must be a folder (str or path), 'off' or "
                        f"None, got {path!r}")
    if path.lower() == "off":
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path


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
      config: :class:`april_jax.methods.loop.APRILConfig`, or None for the
        defaults.
      key: a PRNG key (``jax.random.key(seed)``) or an int seed >= 0.
      runs, iterations: R runs × T queries.
      params: the env's params (default ``env.default_params()``).
      policy: the network (default ``MLPPolicy.for_env(env)``).
      expert: a jittable expert (:mod:`april_jax.methods.experts`; default the
        env's emulated expert); a specification string is read by
        ``experts.parse(spec, env)``.
      **drive_kwargs: ``checkpoint``, ``resume``, ``progress``, ``devices``,
        ``on_step`` of :func:`drive`.

    Returns:
      :class:`Results`: per-run, per-query true performance of the best
      policy, and the final state (``results.state.archive`` holds every
      run's archive, stacked; ``results.archive(r)`` is run r's alone and
      ``results.best_theta`` the (R, n) best policies).

    Raises:
      TypeError, ValueError: a bad argument, named, before anything compiles
        (the expert's answer is checked on shapes, ``APRILMethod.init``).
    """
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import check_env
    from april_jax.methods.experts import check_expert
    from april_jax.methods.loop import APRILConfig, APRILMethod

    check_env(env, "run")
    if config is not None and not isinstance(config, APRILConfig):
        hint = "; APRILConfig(**config) builds one" if isinstance(config, dict) else ""
        raise TypeError(f"run: config must be an APRILConfig or None (the defaults), got "
                        f"{config!r}{hint}")
    key = _check_key(key, "run")
    check_positive_int("runs", runs, "run")
    check_positive_int("iterations", iterations, "run")
    if policy is not None and not isinstance(policy, MLPPolicy):
        raise TypeError(f"run: policy must be an MLPPolicy or None (MLPPolicy.for_env(env)), "
                        f"got {type(policy).__name__}")
    if expert is not None:
        check_expert(expert, "run")
    unknown = sorted(set(drive_kwargs) - set(_DRIVE_OPTIONS))
    if unknown:
        raise TypeError(f"run: unexpected keyword argument(s) {', '.join(unknown)}; the options "
                        f"passed on to drive are {', '.join(_DRIVE_OPTIONS)}")
    _check_options("run", **drive_kwargs)
    params = env.default_params() if params is None else params
    env.check_params(params)
    method = APRILMethod(env=env, policy=MLPPolicy.for_env(env) if policy is None else policy,
                         queries=iterations, config=APRILConfig() if config is None else config,
                         expert=expert)
    return drive(method, key, params, runs, iterations, **drive_kwargs)

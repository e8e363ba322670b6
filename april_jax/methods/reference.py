"""The reference (expert) policy of the IRL baseline, found once and cached (docs/design.md §6).

Inverse RL needs an expert demonstration; the paper's expert is a person, ours
is a near-optimal policy for the env's *true* objective, found by a long
search and stored on disk so every study demonstrates the same expert.

The search maximises a scalar fitness that respects the emulated expert's
order (``env.prefers``): the env's own trajectory score ``score(outcome,
params)`` (an optional method of the env contract, :mod:`envs.base`; larger is
better) averaged over a fixed set of rollouts (common random numbers, so the
fitness is a deterministic function of θ). Mountain car scores ``−steps`` and
every failure below every success; cancer ``−(M + W)_final`` (with
``preference="survival"`` a death scores below every survivor, so the mean
over rollouts puts the survival rate first); the swarm minus its metric; the
adapters the return.

The optimiser is :func:`april_jax.core.es.one_plus_lambda` (several chains side by
side, all from θ ~ N(0, I)) with a σ floor, run for ``rounds`` independent
rounds; the best θ over the rounds is kept. Its true performance is then
measured with :func:`april_jax.core.evaluate.evaluate` on a separate key and
stored beside θ.

Cache: one small ``.npz`` per (env, params) holding ``theta`` (n,) float32
and ``meta``, a JSON string (env name, every params field, the policy's
shape, the search settings, the measured performance, a format version). It
is written atomically (temporary file, fsync, rename) and read with
``allow_pickle=False``; a file whose metadata does not match the request is
regenerated. The default location is the package's ``data/`` folder, which
ships the references of mountain car and of cancer at σ ∈ {0, 0.05, 0.1, 0.2}.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
import re
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_int
from april_jax._io import save_npz_atomic
from april_jax.core import es
from april_jax.core.evaluate import evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import rollout_jit
from envs.base import offers

__all__ = [
    "FORMAT_VERSION",
    "DEFAULT_CACHE_DIR",
    "Reference",
    "ReferenceSearch",
    "load_reference",
    "reference_fitness",
    "reference_path",
    "reference_policy",
    "search_reference",
    "has_trajectory_score",
    "trajectory_score",
]

FORMAT_VERSION: int = 1
"""Version of the cache file layout; a file with another version is regenerated."""

DEFAULT_CACHE_DIR: str = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")
"""The package's ``data/`` folder (the shipped references)."""

REPORT_ROLLOUTS: int = 1000
"""Rollouts used to measure a stochastic reference's stored performance."""


@dataclasses.dataclass(frozen=True)
class ReferenceSearch:
    """Settings of the reference search (stored in the cache's metadata).

    Attributes:
      budget: fitness evaluations per round (all chains together).
      popsize: λ of every chain.
      chains: chains per round, all started from θ ~ N(0, I).
      rounds: independent rounds (fresh keys); the best θ over them is kept;
        ``None``: 3 for a deterministic env, 6 for a stochastic one (at
        σ = 0.1 three rounds of the cancer search all ended in a policy that
        never cures, mean final M + W 2.72, where the sixth found a better one).
      sigma0: initial step size; sigma_min: its floor (restarts exploration
        instead of letting σ collapse, docs/design.md §4).
      init_std: every chain starts from θ ~ N(0, init_std² I).
      eval_rollouts: rollouts per fitness evaluation (a fixed set, common to
        all candidates); ``None``: 1 for a deterministic env, 256 otherwise.
      seed: the search's PRNG seed.
      from_noiseless: for params with a ``noise_std`` > 0, start chain 0 of
        every round from the reference of the same params at ``noise_std``
        = 0 (found or read first) instead of θ ~ N(0, I): a continuation in
        the noise level. ``None`` (default) = yes; ``False``: random starts.
        Measured on cancer at σ = 0.1: six rounds from random starts all ended
        in a policy that never cures (mean final M + W 2.74, success 0).
    """

    budget: int = 10000
    popsize: int = 10
    chains: int = 4
    rounds: int | None = None
    sigma0: float = 2.0
    sigma_min: float = 0.1
    init_std: float = 1.0
    eval_rollouts: int | None = None
    seed: int = 0
    from_noiseless: bool | None = None

    def __post_init__(self):
        for name in ("budget", "popsize", "chains", "rounds"):
            if name == "rounds" and self.rounds is None:
                continue
            check_int(name, getattr(self, name), 1, "ReferenceSearch")
        check_int("seed", self.seed, 0, "ReferenceSearch")
        if self.eval_rollouts is not None:
            check_int("eval_rollouts", self.eval_rollouts, 1, "ReferenceSearch")
        for name in ("sigma0", "init_std"):
            value = getattr(self, name)
            if not isinstance(value, numbers.Real) or not 0.0 < value < math.inf:
                raise ValueError(f"ReferenceSearch: {name} must be a finite number > 0, got {value!r}")
        if not isinstance(self.sigma_min, numbers.Real) or not 0.0 <= self.sigma_min < math.inf:
            raise ValueError(
                f"ReferenceSearch: sigma_min must be a finite number >= 0, got {self.sigma_min!r}")
        if self.from_noiseless is not None and not isinstance(self.from_noiseless, bool):
            raise ValueError(f"ReferenceSearch: from_noiseless must be None or a bool, "
                             f"got {self.from_noiseless!r}")
        self.es_config()  # the budget must cover one generation of every chain

    def es_config(self) -> es.ESConfig:
        """The :class:`~april_jax.core.es.ESConfig` of one round."""
        try:
            return es.ESConfig(popsize=self.popsize, budget=self.budget, sigma0=float(self.sigma0),
                               restarts=self.chains - 1, sigma_min=float(self.sigma_min),
                               init_std=float(self.init_std))
        except ValueError as err:
            raise ValueError(f"ReferenceSearch: {err}") from None

    def for_env(self, env: Any) -> ReferenceSearch:
        """These settings with ``rounds`` resolved for ``env`` (what the cache stores)."""
        if self.rounds is not None:
            return self
        return dataclasses.replace(self, rounds=6 if env.stochastic else 3)

    def rollouts(self, env: Any) -> int:
        """Rollouts per fitness evaluation for ``env``."""
        if self.eval_rollouts is not None:
            return self.eval_rollouts
        return 256 if env.stochastic else 1


@dataclasses.dataclass(frozen=True)
class Reference:
    """A reference policy and what is known about it.

    Attributes:
      theta: (n,) float32 policy parameters.
      meta: the metadata dict stored beside it (JSON-compatible).
    """

    theta: np.ndarray
    meta: dict


# --------------------------------------------------------------------------
# The fitness: a scalar that respects the expert's order
# --------------------------------------------------------------------------


def has_trajectory_score(env: Any) -> bool:
    """Whether ``env`` has a trajectory score: the contract's optional
    ``score(outcome, params)`` (:func:`envs.base.offers`)."""
    return offers(env, "score")


def trajectory_score(env: Any, outcome: Any, params: Any) -> jax.Array:
    """Per-trajectory score ``s``, larger is better: ``env.score(outcome, params)``
    as float32, in the env's own units (steps, M + W), consistent with ``env.prefers``.

    Raises:
      ValueError: ``env`` has no ``score`` (:func:`has_trajectory_score`).
    """
    if not offers(env, "score"):
        raise ValueError(f"reference: no reference fitness for env {env.name!r}; give it "
                         f"a score(outcome, params) method (larger is better)")
    return jnp.asarray(env.score(outcome, params), jnp.float32)


def reference_fitness(env: Any, policy: MLPPolicy, thetas: jax.Array, key: jax.Array,
                      params: Any, num_rollouts: int) -> jax.Array:
    """Mean trajectory score of P policies, (P, n) → (P,), larger is better.

    All policies meet the same ``num_rollouts`` random streams (common random
    numbers from ``key``). Jittable with ``env``, ``policy`` and
    ``num_rollouts`` static.
    """
    traj = rollout_jit(env, policy, thetas, key, params, num_rollouts, True, None)
    return jnp.mean(trajectory_score(env, traj.outcome, params), axis=-1)


def _search_round(env, policy, params, key, fit_key, num_rollouts, config, start=None):
    def fitness(thetas, _key):
        return reference_fitness(env, policy, thetas, fit_key, params, num_rollouts)

    k0, k_es = jax.random.split(key)
    theta0 = config.init_std * policy.init(k0) if start is None else start
    return es.one_plus_lambda(fitness, theta0, k_es, config)


_search_round_jit = jax.jit(_search_round, static_argnums=(0, 1, 5, 6))


def _noiseless(params: Any) -> Any | None:
    """``params`` at ``noise_std`` = 0 if they have a positive ``noise_std``, else None."""
    noise = getattr(params, "noise_std", None)
    if noise is None or not float(noise) > 0.0:
        return None
    return dataclasses.replace(params, noise_std=0.0)


def _warm(params: Any, search: ReferenceSearch) -> bool:
    return search.from_noiseless is not False and _noiseless(params) is not None


def search_reference(env: Any, params: Any, search: ReferenceSearch = ReferenceSearch(),
                     policy: MLPPolicy | None = None, cache_dir: str | None = None) -> Reference:
    """Run the long search and measure the result (nothing is written for ``params``).

    A warm-started noisy level (``search.from_noiseless``) reads, or finds and
    caches, the noiseless reference in ``cache_dir`` (default
    :data:`DEFAULT_CACHE_DIR`).

    Returns:
      :class:`Reference` with ``theta`` (n,) and ``meta`` (see :func:`_metadata`).
    """
    env.check_params(params)
    policy = MLPPolicy.for_env(env) if policy is None else policy
    search = search.for_env(env)
    num_rollouts = search.rollouts(env)
    config = search.es_config()
    key = jax.random.key(search.seed)
    k_fit, k_rounds, k_report = jax.random.split(key, 3)
    start = None
    if _warm(params, search):
        start = jnp.asarray(reference_policy(env, _noiseless(params), cache_dir=cache_dir,
                                             search=search, policy=policy), jnp.float32)
    best_theta, best_fit = None, -math.inf
    for k in jax.random.split(k_rounds, search.rounds):
        result = _search_round_jit(env, policy, params, k, k_fit, num_rollouts, config, start)
        if float(result.fitness) > best_fit:
            best_fit, best_theta = float(result.fitness), np.asarray(result.theta, np.float32)
    report_rollouts = REPORT_ROLLOUTS if env.stochastic else 1
    perf = evaluate(env, policy, jnp.asarray(best_theta)[None], k_report, params, report_rollouts)
    measured = {
        "fitness": best_fit,
        "value": float(perf.value[0]),
        "success": float(perf.success[0]),
        "rollouts": report_rollouts,
        **{name: float(v[0]) for name, v in perf.extras.items()},
    }
    meta = _metadata(env, params, policy, search)
    meta["measured"] = measured
    return Reference(theta=best_theta, meta=meta)


# --------------------------------------------------------------------------
# The cache
# --------------------------------------------------------------------------


def _params_dict(params: Any) -> dict:
    """Every field of the params dataclass as a JSON number (static ones too)."""
    out = {}
    for field in dataclasses.fields(params):
        value = np.asarray(getattr(params, field.name))
        if value.shape != ():
            raise ValueError(
                f"reference: params.{field.name} must be a scalar to key the cache, "
                f"got shape {value.shape} (vmap over references, not inside one)")
        item = value.item()
        # floats as float32 values, so a Python 0.05 and a float32 0.05 key the same file
        out[field.name] = float(np.float32(item)) if isinstance(item, float) else item
    return out


def _search_dict(params: Any, search: ReferenceSearch) -> dict:
    """The search settings as stored: ``from_noiseless`` only where it applies."""
    out = dataclasses.asdict(search)
    del out["from_noiseless"]
    if _warm(params, search):
        out["start"] = "noiseless reference"
    return out


def _metadata(env: Any, params: Any, policy: MLPPolicy, search: ReferenceSearch) -> dict:
    """What a cached reference must match to be reused (``measured`` excluded)."""
    import envs

    options = envs.options(env)
    return {
        "format_version": FORMAT_VERSION,
        "env": env.name,
        **({"env_options": options} if options else {}),
        "params": _params_dict(params),
        "policy": {"num_inputs": policy.num_inputs, "num_hidden": policy.num_hidden,
                   "num_outputs": policy.num_outputs},
        "search": _search_dict(params, search.for_env(env)),
        "eval_rollouts": search.rollouts(env),
    }


def reference_path(env: Any, params: Any, cache_dir: str | None = None) -> str:
    """The cache file of (env, params): ``<env>[_<field><value>…].npz``.

    The name lists the env's settings and the params fields that differ from
    their classes' defaults, e.g. ``cancer_noise_std0.1.npz``,
    ``swarm_targetdispersion.npz``; the metadata inside is what decides
    whether the file is reused.
    """
    cache_dir = DEFAULT_CACHE_DIR if cache_dir is None else cache_dir
    mine = _params_dict(params)
    try:
        defaults = _params_dict(type(params)())
    except TypeError:  # a params class without defaults: name every field
        defaults = {}
    fmt = lambda name, value: (f"{name}{value:g}"  # noqa: E731
                               if isinstance(value, (int, float)) and not isinstance(value, bool)
                               else f"{name}{value}")
    import envs

    parts = ([env.name] + [fmt(n, v) for n, v in envs.options(env, changed_only=True).items()]
             + [fmt(n, v) for n, v in mine.items() if defaults.get(n) != v])
    # Names such as gymnax:CartPole-v1 carry characters that are not safe in a
    # file name everywhere (':' on Windows, '/').
    name = re.sub(r"[^\w.+-]", "_", "_".join(parts))
    return os.path.join(cache_dir, name + ".npz")


def _read(path: str) -> Reference | None:
    """A cached reference, or ``None`` if missing or unreadable."""
    try:
        with np.load(path, allow_pickle=False) as data:
            theta = np.asarray(data["theta"], np.float32)
            meta = json.loads(str(data["meta"]))
    except (OSError, KeyError, ValueError):
        return None
    return Reference(theta=theta, meta=meta)


def _write(path: str, ref: Reference) -> None:
    """Write atomically (:func:`april_jax._io.save_npz_atomic`: a temporary file
    beside it, fsync, rename), with the permissions a plain ``open`` gives."""
    save_npz_atomic(path, theta=np.asarray(ref.theta, np.float32),
                    meta=np.asarray(json.dumps(ref.meta, sort_keys=True)))


def _matches(ref: Reference, expected: dict, n: int) -> bool:
    meta = {k: v for k, v in ref.meta.items() if k != "measured"}
    return meta == expected and ref.theta.shape == (n,) and bool(np.all(np.isfinite(ref.theta)))


def load_reference(env: Any, params: Any, *, cache_dir: str | None = None,
                   search: ReferenceSearch = ReferenceSearch(),
                   policy: MLPPolicy | None = None) -> Reference | None:
    """The cached reference of (env, params), or ``None`` if missing or stale."""
    env.check_params(params)
    policy = MLPPolicy.for_env(env) if policy is None else policy
    ref = _read(reference_path(env, params, cache_dir))
    if ref is None:
        return None
    expected = json.loads(json.dumps(_metadata(env, params, policy, search)))
    return ref if _matches(ref, expected, policy.num_params) else None


def reference_policy(env: Any, params: Any, *, cache_dir: str | None = None,
                     regenerate: bool = False, search: ReferenceSearch = ReferenceSearch(),
                     policy: MLPPolicy | None = None) -> np.ndarray:
    """A near-optimal policy θ (n,) for ``env``'s true objective under ``params``.

    Read from the cache when a file with matching metadata exists; otherwise
    (or with ``regenerate=True``) found by :func:`search_reference` (about a
    minute on a 2-core CPU) and written to the cache.

    Args:
      env: an env with ``score(outcome, params)`` (every env of the project).
      params: the env's params (every field keys the cache).
      cache_dir: folder of the cache files; default :data:`DEFAULT_CACHE_DIR`.
      regenerate: search again even if a matching file exists.
      search: the search settings (part of the metadata).
      policy: the network; default ``MLPPolicy.for_env(env)``.

    Returns:
      (n,) float32 NumPy array.
    """
    if not isinstance(regenerate, bool):
        raise ValueError(f"reference_policy: regenerate must be a bool, got {regenerate!r}")
    if not isinstance(search, ReferenceSearch):
        raise ValueError(f"reference_policy: search must be a ReferenceSearch, got {type(search).__name__}")
    if not has_trajectory_score(env):
        raise ValueError(
            f"reference_policy: no reference fitness for env {env.name!r}; give it a "
            "score(outcome, params) method (larger is better)")
    policy = MLPPolicy.for_env(env) if policy is None else policy
    if not regenerate:
        ref = load_reference(env, params, cache_dir=cache_dir, search=search, policy=policy)
        if ref is not None:
            return ref.theta
    ref = search_reference(env, params, search, policy, cache_dir)
    path = reference_path(env, params, cache_dir)
    try:
        _write(path, ref)
    except OSError as err:
        warnings.warn(f"reference_policy: could not cache the reference at {path}: {err}",
                      RuntimeWarning, stacklevel=2)
    return ref.theta

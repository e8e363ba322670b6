"""The RankSVM solver's static settings and its argument checks.

:class:`SolverConfig` holds what fixes the solver's loop structure (hashable,
given once); the tolerances and ``C`` are dynamic arguments of the solve
functions instead. The ``check_*`` functions validate those functions'
arguments eagerly, before anything is traced (docs/ranksvm.md, "Contract").
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_choice, check_int, check_real

__all__ = [
    "DEFAULT_TOL",
    "PRECONDITIONERS",
    "RESTARTS",
    "SolverConfig",
    "WARM_STARTS",
    "check_mask",
    "check_rows",
    "check_scalars",
    "check_vector",
]

#: Momentum restart schemes: O'Donoghue & Candès' gradient test, the
#: function-value test, or plain FISTA.
RESTARTS = ("gradient", "function", "none")

#: Diagonal preconditioners: none, or Jacobi (rows scaled to unit Gram diagonal;
#: the box stays a box, so the projection stays a clip).
PRECONDITIONERS = ("none", "jacobi")

#: Warm starts of the pair problems (``warm=``): the archive's own solution
#: with the new multiplier at 0, or the end of the active-set path from it.
WARM_STARTS = ("archive", "path")

#: Default relative duality-gap tolerance. The reported objective is within
#: ``DEFAULT_TOL · F`` of the optimum, a margin below the 1e-4 accuracy target
#: that float32 reaches reliably on behaviour-like rows.
DEFAULT_TOL = 5e-5


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Static solver settings: they fix loop structure, so they are hashable and
    changing one compiles a new program (the tolerances ``tol``/``atol`` and ``C``
    are dynamic arguments instead).

    Attributes:
      max_iter: cap on FISTA steps (rounded up to a multiple of ``check_every``).
      check_every: FISTA steps per loop body (unrolled); the restart and
        duality-gap tests run once per body (docs/ranksvm.md, "FISTA", for
        why 8).
      lipschitz_steps: vectors tried by :func:`~april_jax.ranking.ranksvm.lipschitz_bound`
        (1 = Gershgorin).
      restart: one of :data:`RESTARTS`.
      precondition: one of :data:`PRECONDITIONERS`.
      patience: give up (``converged=False``) when the relative gap has not
        halved for this many steps — it sits at the working precision's floor.
      path_steps: cap on the active-set path's steps (``warm="path"`` of
        ``solve_pair`` / ``solve_pairs``); FISTA goes on from where it stops.
      path_tolerance: the path's thresholds, relative: a multiplier within
        ``path_tolerance·C`` of a bound is at the bound, and the new row
        counts as lying in the free rows' span when its projection off them
        has a squared norm below ``path_tolerance·‖d‖²``.
      path_free: the path's free-set slots (at most ``min(t, D)`` are used:
        independent free rows cannot outnumber the dimension); the path stops
        when a row would need one more.
      finish_rounds: rounds of the exact active-set finish
        (:func:`april_jax.ranking.ranksvm.finish.finish`) tried on a problem
        that FISTA leaves unconverged; 0 turns it off.
      fallback_steps: cap on the interior-point steps of the D-space fallback
        (:func:`april_jax.ranking.ranksvm.interior.fallback`) that ``solve``
        runs on a problem FISTA and the finish leave unconverged; 0 turns it
        off. ``solve_gram`` (no rows), ``solve_pair`` and ``solve_pairs``
        never run it.

    Raises:
      ValueError: an integer setting is not an int at least its minimum (1;
        0 for ``finish_rounds`` and ``fallback_steps``), ``restart`` or
        ``precondition`` is not one of its choices, or ``path_tolerance`` is
        outside (0, 0.5).
      TypeError: ``path_tolerance`` is not a real number.
    """

    max_iter: int = 20_000
    check_every: int = 8
    lipschitz_steps: int = 3
    restart: str = "gradient"
    precondition: str = "jacobi"
    patience: int = 4_000
    path_steps: int = 64
    path_tolerance: float = 1e-5
    path_free: int = 32
    finish_rounds: int = 4
    fallback_steps: int = 40

    def __post_init__(self):
        for name in ("max_iter", "check_every", "lipschitz_steps", "patience", "path_steps", "path_free",
                     "finish_rounds", "fallback_steps"):
            low = 0 if name in ("finish_rounds", "fallback_steps") else 1
            check_int(name, getattr(self, name), low, "SolverConfig")
        check_choice("restart", self.restart, RESTARTS, "SolverConfig")
        check_real("path_tolerance", self.path_tolerance, "SolverConfig", low=0.0, high=0.5,
                   low_open=True, high_open=True)
        check_choice("precondition", self.precondition, PRECONDITIONERS, "SolverConfig")


# --------------------------------------------------------------------------- #
# Argument checks (eager, before anything is traced).
# --------------------------------------------------------------------------- #


def _check_positive_scalar(name: str, value, where: str, allow_zero: bool = False) -> None:
    if isinstance(value, jax.core.Tracer):
        return  # Traced values are not known until run time; nothing raises there.
    if np.ndim(value) != 0:
        raise ValueError(f"{where}: {name} must be a real scalar, got {value!r}")
    check_real(name, value, where, low=0.0, high=math.inf, low_open=not allow_zero, high_open=True)


def check_scalars(C, tol, atol, config, where: str) -> None:
    """Check a solve's dynamic scalars and its configuration.

    Traced values pass (they are not known until run time).

    Args:
      C: soft-margin weight, finite and ``> 0``.
      tol: relative gap tolerance, finite and ``> 0``.
      atol: absolute gap tolerance, finite and ``≥ 0``.
      config: a :class:`SolverConfig`.
      where: the function the messages name.

    Raises:
      ValueError: a scalar is not 0-d, is out of range, or ``config`` is not a
        :class:`SolverConfig`.
      TypeError: a scalar is not a real number.
    """
    _check_positive_scalar("C", C, where)
    _check_positive_scalar("tol", tol, where)
    _check_positive_scalar("atol", atol, where, allow_zero=True)
    if not isinstance(config, SolverConfig):
        raise ValueError(f"{where}: config must be a SolverConfig, got {type(config).__name__}")


def check_rows(name: str, x, where: str) -> tuple[int, int]:
    """Return ``(t, D)``, the shape of the ``(t, D)`` matrix ``x``.

    Raises:
      ValueError: ``x`` is not 2-d with ``t, D ≥ 1``.
    """
    shape = np.shape(x)
    if len(shape) != 2 or shape[0] < 1 or shape[1] < 1:
        raise ValueError(f"{where}: {name} must be a (t, D) matrix with t, D >= 1, got shape {shape}")
    return shape


def check_mask(mask, t: int, where: str, name: str = "mask") -> None:
    """Check that ``mask`` is a ``(t,)`` boolean vector.

    Raises:
      ValueError: the shape or the dtype is wrong.
    """
    shape = np.shape(mask)
    if shape != (t,):
        raise ValueError(f"{where}: {name} must have shape ({t},) to match the rows, got {shape}")
    if jnp.result_type(mask) != jnp.bool_:
        raise ValueError(f"{where}: {name} must be boolean, got dtype {jnp.result_type(mask)}")


def check_vector(name: str, x, n: int, where: str) -> None:
    """Check that ``x`` is ``None`` or has shape ``(n,)``.

    Raises:
      ValueError: it has another shape.
    """
    if x is not None and np.shape(x) != (n,):
        raise ValueError(f"{where}: {name} must be None or have shape ({n},), got {np.shape(x)}")

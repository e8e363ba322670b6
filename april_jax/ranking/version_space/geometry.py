"""The version space: its constraints, their masking, and the unit ball.

Constraint ``i`` says ``a_i ≻ b_i`` and has the row ``d_i = u_{a_i} − u_{b_i}``;
the utilities consistent with every constraint are

    V = { w ∈ R^d : ‖w‖₂ ≤ 1,  ⟨w, d_i⟩ ≥ 0 for every active row i },

a polyhedral cone cut by the unit ball. Constraints are stored with fixed shapes:
``diffs`` is ``(t_max, d)`` and the bool ``mask`` ``(t_max,)`` says which rows are
real. Masked rows are zeroed before anything else (they may hold NaN), and an
all-zero row (a tie, "no information") constrains nothing; *active* means
"unmasked and non-zero" throughout the package.

The checks here run eagerly, before anything is traced, and raise
``ValueError`` naming the parameter; nothing raises inside ``jit``.

References:
  Akrour, Schoenauer & Sebag (2012), section "Validation of the approximate
  expected utility of selection" (Fig. 1); ``docs/design.md`` §6.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_int

__all__ = [
    "active_rows",
    "check_bool_vector",
    "check_constraints",
    "check_matrix",
    "uniform_ball",
]

Array = jax.Array


def check_matrix(name: str, x: Any, where: str, cols: int | None = None) -> tuple[int, int]:
    """Check that ``x`` is a ``(rows, d)`` matrix with ``rows, d >= 1``.

    Args:
      name: the parameter's name, as the caller spells it.
      x: the value given.
      where: the public function the message names.
      cols: the required number of columns ``d``, or ``None`` for any.

    Returns:
      ``(rows, d)``, the shape.

    Raises:
      ValueError: ``x`` is not such a matrix, or has other than ``cols`` columns.
    """
    shape = np.shape(x)
    if len(shape) != 2 or shape[0] < 1 or shape[1] < 1:
        raise ValueError(
            f"{where}: {name} must be a (rows, d) matrix with rows, d >= 1, got shape {shape}"
        )
    if cols is not None and shape[1] != cols:
        raise ValueError(f"{where}: {name} must have d={cols} columns, got shape {shape}")
    return shape


def check_bool_vector(name: str, x: Any, n: int, where: str) -> None:
    """Check that ``x`` is a boolean vector of shape ``(n,)``.

    Raises:
      ValueError: another shape or dtype; the message names ``name`` and ``where``.
    """
    if np.shape(x) != (n,):
        raise ValueError(f"{where}: {name} must have shape ({n},), got {np.shape(x)}")
    if jnp.result_type(x) != jnp.bool_:
        raise ValueError(f"{where}: {name} must be boolean, got dtype {jnp.result_type(x)}")


def check_constraints(diffs: Any, mask: Any, where: str) -> tuple[int, int]:
    """Check constraint rows ``diffs`` ``(t_max, d)`` and their bool ``mask`` ``(t_max,)``.

    Returns:
      ``(t_max, d)``.

    Raises:
      ValueError: a wrong shape or a non-boolean mask.
    """
    t, d = check_matrix("diffs", diffs, where)
    check_bool_vector("mask", mask, t, where)
    return t, d


def active_rows(diffs: Array, mask: Array, dtype) -> tuple[Array, Array]:
    """The constraint rows with the masked ones zeroed (NaN-safe), and the active rows.

    Traceable; inputs are not validated (see :func:`check_constraints`).

    Args:
      diffs: ``(t_max, d)`` constraint rows (masked rows may hold anything).
      mask: ``(t_max,)`` bool, the real rows.
      dtype: the float dtype of the returned rows.

    Returns:
      ``(rows, active)``: ``(t_max, d)`` rows in ``dtype``, zero where masked, and
      the ``(t_max,)`` bool mask of the rows that are unmasked and non-zero.
    """
    rows = jnp.where(mask[:, None], jnp.asarray(diffs), 0).astype(dtype)
    active = mask & jnp.any(rows != 0, axis=1)
    return rows, active


def uniform_ball(key: Array, num: int, dim: int, dtype=jnp.float32) -> Array:
    """``num`` exact samples of the uniform law on the unit ``dim``-ball, ``(num, dim)``.

    ``w = U^{1/d} z/‖z‖`` with ``z ~ N(0, I)``, ``U ~ U(0, 1)``: the direction is
    uniform and ``P(‖w‖ ≤ r) = r^d``. This is ``V`` before any constraint, the
    ``previous`` samples of the study's first iteration.

    Args:
      key: a PRNG key.
      num: the number of samples (>= 1).
      dim: the dimension d (>= 1).
      dtype: the float dtype of the samples.

    Returns:
      ``(num, dim)`` samples.

    Raises:
      ValueError: ``num`` or ``dim`` is not an integer >= 1.
    """
    check_int("num", num, 1, "uniform_ball")
    check_int("dim", dim, 1, "uniform_ball")
    k_dir, k_rad = jax.random.split(key)
    z = jax.random.normal(k_dir, (num, dim), dtype)
    radius = jax.random.uniform(k_rad, (num, 1), dtype) ** (1.0 / dim)
    return radius * z / jnp.linalg.norm(z, axis=1, keepdims=True)

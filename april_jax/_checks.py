"""Small helpers shared by the algorithm's modules: argument checks (Python
level, before compiling), the pytree dataclass, the working float dtype.

The integer checks and the pytree dataclass are the env contract's own
(:mod:`envs.base`), re-exported here so that an env and the algorithm validate
alike; the import goes this way only (``envs`` imports nothing from april_jax).
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from envs.base import check_bool, check_choice, check_int, check_positive_int, check_real, pytree_dataclass

__all__ = ["check_bool", "check_choice", "check_int", "check_positive_int", "check_real",
           "float_dtype", "pytree_dataclass"]


def float_dtype(x: Any):
    """float32 unless the input is already a wider float (float64 under x64)."""
    return jnp.promote_types(jnp.result_type(x), jnp.float32)

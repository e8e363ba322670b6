"""Test configuration: strict numerics and a persistent compilation cache.

Compile time dominates the test suite on a small CPU, so compiled programs are
cached on disk between runs (``APRIL_JAX_CACHE`` overrides the location).
"""

import os

import jax

jax.config.update("jax_numpy_rank_promotion", "raise")
_cache = os.environ.get(
    "APRIL_JAX_CACHE", os.path.join(os.path.dirname(__file__), "..", ".jax_cache")
)
jax.config.update("jax_compilation_cache_dir", os.path.abspath(_cache))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

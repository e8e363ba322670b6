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
# The CLI's subprocesses read the same folder (april_jax.use_compile_cache reads
# APRIL_JAX_CACHE): a program compiled in-process or by an earlier subprocess is
# not compiled again, and the suite writes nothing under ~/.cache.
os.environ.setdefault("APRIL_JAX_CACHE", os.path.abspath(_cache))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop the in-memory compiled programs after each test module.

    With every module's executables alive in one process, the full suite
    segfaulted inside jaxlib while deserialising a cached executable (in
    test_version_space, ~270 tests in); each module alone, or the suite
    without any one of several modules, passed. Later modules recompile or
    read the persistent cache.
    """
    yield
    jax.clear_caches()

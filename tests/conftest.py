"""Test configuration: strict numerics and a persistent compilation cache.

Compile time dominates the test suite on a small CPU, so compiled programs are
cached on disk between runs (``APRIL_JAX_CACHE`` overrides the location).
"""

import os

# Compile flags for the suite (much of its time is XLA compiling on a small CPU): XLA's classic
# elemental emitters instead of its fusion emitters, the LLVM module compiled in one part, and
# LLVM's optimisation level 0. benchmarks/speed/compile_flags.py measures them on one cancer
# APRIL step (docs/benchmarks.md, "The test suite"): the classic emitters compile with a quarter
# less CPU and the same values to the last bit; level 0 takes a third or more off the rest, and
# its code runs several times slower and rounds differently (float32 values move in their last
# bits), which the suite's tests allow: they compare within one program, or across programs
# within a float32 tolerance. The one-part flag measured neutral (test_loop.py, the same
# page) and stays because the suite's measured runs used it. They are the suite's flags, not
# the library's: the golden run (tests/tools/test_golden.py) compiles in a subprocess with
# the flags a user gets.
# Subprocesses inherit XLA_FLAGS; a test that sets its own XLA_FLAGS starts from
# APRIL_TEST_XLA_FLAGS.
SUITE_XLA_FLAGS = ("--xla_cpu_use_fusion_emitters=false --xla_cpu_parallel_codegen_split_count=1"
                   " --xla_backend_optimization_level=0")
os.environ.setdefault("APRIL_USER_XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))
os.environ["APRIL_TEST_XLA_FLAGS"] = SUITE_XLA_FLAGS
if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {SUITE_XLA_FLAGS}".strip()

import jax  # noqa: E402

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

# ``APRIL_COMPILE_LOG=DIR``: every trace, lowering and XLA compile of the suite, with the test
# that caused it and whether the persistent cache served it, one JSON line each in
# DIR/<worker>.jsonl (``python tools/compile_profile.py DIR`` sums them up).
if os.environ.get("APRIL_COMPILE_LOG"):
    import atexit
    import json
    import threading
    import time

    from jax import monitoring

    _log_dir = os.environ["APRIL_COMPILE_LOG"]
    os.makedirs(_log_dir, exist_ok=True)
    _log = open(os.path.join(_log_dir, os.environ.get("PYTEST_XDIST_WORKER", "main") + ".jsonl"),
                "a", buffering=1)
    atexit.register(_log.close)
    _now = {"test": "(collection)"}
    _cache = threading.local()
    _events = {"/jax/core/compile/jaxpr_trace_duration": "trace",
               "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
               "/jax/core/compile/backend_compile_duration": "compile"}

    def _on_event(event, **kwargs):
        if event.startswith("/jax/compilation_cache/cache_"):
            _cache.last = event.rsplit("_", 1)[-1]        # "hits" or "misses"

    def _on_duration(event, duration, **kwargs):
        kind = _events.get(event)
        if kind is None:
            return
        row = {"test": _now["test"], "kind": kind, "fun": kwargs.get("fun_name", "?"),
               "s": round(duration, 4)}
        if kind == "compile":
            row["cache"] = getattr(_cache, "last", None)
            _cache.last = None
        _log.write(json.dumps(row) + "\n")

    monitoring.register_event_listener(_on_event)
    monitoring.register_event_duration_secs_listener(_on_duration)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _now["test"] = item.nodeid
        t0 = time.perf_counter()
        yield
        _log.write(json.dumps({"test": item.nodeid, "kind": "test",
                               "s": round(time.perf_counter() - t0, 3)}) + "\n")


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


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject's addopts): one worker per CPU core, at most one per 4 GiB of memory.

    The suite is compile-bound and XLA compiles one program on one core, so a
    second worker on a 2-core CPU shortens it (1.4x measured, docs/benchmarks.md);
    ``--dist loadfile`` keeps each module on one worker, so a module's tests
    still share the programs it compiled. A worker's resident memory reached
    3.8 GB in that run (subprocesses and the browser beside it), hence the
    memory bound.
    """
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        memory = 0
    by_memory = max(1, memory // (4 << 30)) if memory else cores
    return max(1, min(cores, by_memory))


# The modules of the longest total time, longest first, as the suite measured them (its 60 longest
# tests summed by module, at commit 7e0287c: 833 passed in 3,188 s on two workers;
# docs/benchmarks.md, "The test suite"). Under ``-n auto --dist loadfile --no-loadscope-reorder``
# a worker takes the next module as it frees up, so starting with these keeps one long module
# from running alone at the end (longest-processing-time first); the golden run goes first, its
# one test (a subprocess) being the longest. A module not named keeps its place after them.
_LONGEST_FIRST = (
    "tools/test_golden.py", "ranking/test_criteria.py", "test_scale.py", "person/test_interactive.py",
    "methods/test_loop.py", "methods/test_remedies.py", "methods/test_teachers.py", "test_docs.py",
    "envs/test_swarm.py", "benchmarks/test_fig1.py", "ranking/test_ranksvm.py", "envs/test_adapters.py",
    "core/test_keys.py", "methods/test_reask.py", "person/test_web.py", "studies/test_diagnosis.py",
    "cli/test_cli.py", "person/test_web_browser.py", "methods/test_irl.py",
)


def pytest_collection_modifyitems(session, config, items):
    here = os.path.dirname(os.path.abspath(__file__))

    def rank(item):
        rel = os.path.relpath(str(item.path), here).replace(os.sep, "/")
        return _LONGEST_FIRST.index(rel) if rel in _LONGEST_FIRST else len(_LONGEST_FIRST)

    items.sort(key=rank)  # stable: a module's tests keep their order

"""``april_jax.use_host_devices`` and ``april_jax.use_compile_cache``: the
machine set-up the scripts share. Each check that needs a fresh JAX runs in a
subprocess (this process's backend has long started)."""

import os
import subprocess
import sys

import pytest

import april_jax

_SCRIPT = """
import os, sys
import jax
import april_jax
assert not jax._src.xla_bridge.backends_are_initialized()  # importing april_jax starts nothing
april_jax.use_host_devices(int(sys.argv[1]))
print("devices", jax.local_device_count())
try:
    april_jax.use_host_devices(2)
except RuntimeError as err:
    print("again:", err)
print("cache", april_jax.use_compile_cache(sys.argv[2]), jax.config.jax_compilation_cache_dir)
os.environ["APRIL_JAX_CACHE"] = "off"
print("off", april_jax.use_compile_cache())
"""


def _run(n, cache, xla_flags=None):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "APRIL_JAX_CACHE")}
    env["JAX_PLATFORMS"] = "cpu"
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    out = subprocess.run([sys.executable, "-c", _SCRIPT, str(n), cache], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout.splitlines()


def test_host_devices_before_the_backend_then_refused_after(tmp_path):
    lines = _run(3, str(tmp_path / "xla"))
    assert lines[0] == "devices 3"
    assert lines[1].startswith("again: use_host_devices: JAX's backend has already started")
    assert lines[2] == f"cache {tmp_path / 'xla'} {tmp_path / 'xla'}"
    assert lines[3] == "off None"


def test_an_explicit_device_count_in_xla_flags_wins(tmp_path):
    lines = _run(3, str(tmp_path), xla_flags="--xla_force_host_platform_device_count=2")
    assert lines[0] == "devices 2"


@pytest.mark.parametrize("bad", [0, -1, 2.0, "2", True])
def test_bad_device_counts_name_the_parameter(bad):
    with pytest.raises(ValueError, match="use_host_devices: n must be an integer >= 1"):
        april_jax.use_host_devices(bad)


def test_a_bad_cache_path_is_a_type_error():
    with pytest.raises(TypeError, match="use_compile_cache: path"):
        april_jax.use_compile_cache(3)

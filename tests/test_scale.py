"""Reliability: validated configurations before any compile, and resume after SIGKILL."""

import contextlib
import csv
import logging
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from tiny_env import Reach

import april_jax
import envs
from april_jax import driver
from april_jax.core.es import ESConfig
from april_jax.core.policy import MLPPolicy
from april_jax.methods.loop import APRILConfig, APRILMethod
from april_jax.studies import paper as studies

ENV = Reach()
CONFIG = APRILConfig(es=ESConfig(budget=42))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

class _Compiles(logging.Handler):
    """Collects JAX's own log lines about tracing and compiling (``jax_log_compiles``)."""

    def __init__(self):
        super().__init__(level=logging.DEBUG)
        self.lines = []

    def emit(self, record):
        msg = record.getMessage()
        if "Finished tracing" in msg or "Compiling" in msg or "Finished XLA compilation" in msg:
            self.lines.append(msg)


@contextlib.contextmanager
def no_compile():
    """Assert that nothing is traced or compiled inside the block.

    Uses JAX's compile log, switched on only inside the block (a process-wide
    jax.monitoring listener, the first version of this check, was followed by
    a segfault in a later test's cache read in the full suite).
    """
    jax.random.key(0)  # the key constructor itself, compiled once per process
    handler = _Compiles()
    logger = logging.getLogger("jax")
    logger.addHandler(handler)
    try:
        with jax.log_compiles(True):
            yield
    finally:
        logger.removeHandler(handler)
    assert not handler.lines, (f"{len(handler.lines)} programs traced or compiled before the "
                               f"error: {handler.lines[:3]}")


def test_the_compile_detector_detects_a_compile():
    with pytest.raises(AssertionError, match="traced or compiled"):
        with no_compile():
            jax.jit(lambda x: x * 3 + 1)(np.arange(7.0)).block_until_ready()


@pytest.mark.parametrize("make, match", [
    (lambda: envs.CancerParams(noise_std=-0.1), "noise_std must be finite and >= 0"),
    (lambda: APRILConfig(C=0.0), r"C must be a real number in \(0.0, inf\)"),
    (lambda: APRILConfig(C=-1.0), r"C must be a real number in \(0.0, inf\)"),
    (lambda: APRILConfig(eps=0.0), r"eps must be a real number in \(0.0, inf\)"),
    (lambda: APRILConfig(cluster_capacity=0), "cluster_capacity must be an integer >= 1"),
    (lambda: ESConfig(sigma0=-0.5), "sigma0"),
    (lambda: april_jax.run(ENV, CONFIG, key=0, runs=0, iterations=3), "runs must be"),
    (lambda: april_jax.run(ENV, CONFIG, key=0, runs=1, iterations=0), "iterations must be"),
    (lambda: driver.drive(APRILMethod(ENV, MLPPolicy.for_env(ENV), 5, CONFIG),
                          jax.random.key(0), ENV.default_params(), 2, 6),
     r"points must be <= 5, the capacity of APRIL's archive"),
    (lambda: studies.make_method("ppo", ENV, 5), "method must be one of"),
    (lambda: envs.make("cartpole"), "unknown environment 'cartpole'; valid names are"),
])
def test_bad_configuration_is_named_before_anything_compiles(make, match):
    with no_compile():
        with pytest.raises(ValueError, match=match):
            make()


def test_a_checkpoint_of_another_configuration_is_refused_before_compiling(tmp_path):
    path = str(tmp_path / "ck.npz")
    # The shape of the one-process run of the two-process test below: one program for both.
    april_jax.run(ENV, CONFIG, key=0, runs=3, iterations=4, checkpoint=path, progress=False)
    other = APRILConfig(es=ESConfig(budget=62))
    with no_compile():
        with pytest.raises(ValueError, match="written by another configuration"):
            april_jax.run(ENV, other, key=0, runs=3, iterations=4, checkpoint=path,
                          resume=True, progress=False)


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _env():
    env = dict(os.environ)
    env.setdefault("APRIL_JAX_CACHE", os.path.join(ROOT, ".jax_cache"))
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_sigkill_mid_run_then_resume_equals_an_uninterrupted_run(tmp_path):
    args = ["run", "--env", "mountain_car", "--method", "april", "--runs", "2",
            "--iterations", "12", "--budget", "42", "--no-progress"]
    cli = [sys.executable, "-m", "april_jax.cli"]
    # JAX writes compile-cache entries in place: a process killed mid-write
    # could leave a truncated entry, so the killed run (and its resume) use none.
    killed_env = {**_env(), "APRIL_JAX_CACHE": "off"}
    whole = tmp_path / "whole"
    r = subprocess.run(cli + args + ["--out", str(whole)], env=_env(), cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr

    killed = tmp_path / "killed"
    ck = killed / "checkpoints" / "april_mountain_car_mountain_car.npz"
    proc = subprocess.Popen(cli + args + ["--out", str(killed)], env=killed_env, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    done = 0
    deadline = time.monotonic() + 600
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if ck.exists():
                # Read while the run writes: the checkpoint is renamed into place whole.
                with np.load(ck, allow_pickle=False) as data:
                    done = int(data["meta:points"])
                if done >= 4:
                    os.kill(proc.pid, signal.SIGKILL)
                    break
            time.sleep(0.02)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    assert 4 <= done < 12
    r = subprocess.run(cli + args + ["--out", str(killed), "--resume"], env=killed_env, cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    # Bit for bit: the final checkpoint holds every leaf of the final state
    # ("state…", "key:state…") and the raw result arrays ("curve:…").
    with np.load(ck, allow_pickle=False) as a, \
            np.load(whole / "checkpoints" / ck.name, allow_pickle=False) as b:
        assert sorted(a.files) == sorted(b.files)
        leaves = [f for f in a.files if not f.startswith("meta:")]
        assert sum(f.startswith(("state", "key:state")) for f in leaves) > 10
        assert {"curve:value", "curve:success"} <= set(leaves)
        for name in leaves + ["meta:points", "meta:fingerprint"]:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name, strict=True)
        assert int(a["meta:points"]) == 12
    assert _rows(killed / "results.csv") == _rows(whole / "results.csv")
    assert _rows(killed / "results_health.csv") == _rows(whole / "results_health.csv")


_DISTRIBUTED = """
import sys
from april_jax import driver
driver.init_distributed("127.0.0.1:{port}", 2, int(sys.argv[1]))
import jax, numpy as np
import april_jax
from april_jax.core.es import ESConfig
from tiny_env import Reach
assert jax.process_count() == 2 and jax.device_count() == 2 and jax.local_device_count() == 1
cfg = april_jax.APRILConfig(es=ESConfig(budget=42))
res = april_jax.run(Reach(), cfg, key=5, runs=3, iterations=4, progress=False,
                    checkpoint={ck!r})
np.save({out!r} + "/value%d.npy" % jax.process_index(), res.value)
np.save({out!r} + "/theta%d.npy" % jax.process_index(), np.asarray(res.state.archive.theta))
"""


def _free_port():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_under_jax_distributed_give_the_one_process_results(tmp_path):
    """The run axis over the devices of two processes (gloo on CPU), gathered on each."""
    script = _DISTRIBUTED.format(port=_free_port(), ck=str(tmp_path / "ck.npz"), out=str(tmp_path))
    env = _env()
    env["PYTHONPATH"] = os.path.dirname(os.path.abspath(__file__)) + os.pathsep + env["PYTHONPATH"]  # tiny_env
    env["XLA_FLAGS"] = os.environ["APRIL_TEST_XLA_FLAGS"]  # one device per process (the suite's compile flags)
    procs = [subprocess.Popen([sys.executable, "-c", script, str(i)], env=env, cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in range(2)]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    one = april_jax.run(ENV, CONFIG, key=5, runs=3, iterations=4, progress=False)
    for i in range(2):  # every process holds every run's results
        value = np.load(tmp_path / f"value{i}.npy")
        np.testing.assert_allclose(value, one.value, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.load(tmp_path / f"theta{i}.npy"), one.state.archive.theta,
                                   rtol=1e-5, atol=1e-5)
    with np.load(tmp_path / "ck.npz", allow_pickle=False) as data:  # written by process 0
        assert int(data["meta:points"]) == 4
        assert '"points": 4' in str(data["meta:json"])

"""april_jax.ranking.ranksvm.linalg: vmap runs one LAPACK problem per call, the same values,
and no stall with two host devices (the deadlock it avoids is in its docstring)."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
from close import assert_close_f32

from april_jax.ranking.ranksvm import linalg

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_vmap_equals_a_loop_of_single_problems():
    xs = np.asarray(jax.random.normal(jax.random.key(0), (5, 9, 4)))
    got = np.asarray(jax.jit(jax.vmap(linalg.qr_r))(xs))
    for x, r in zip(xs, got):
        ref = np.linalg.qr(x, mode="r")  # numpy's LAPACK, signs aside
        np.testing.assert_allclose(np.abs(r), np.abs(ref), rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(r.T @ r, x.T @ x, rtol=1e-4, atol=1e-4)  # RᵀR = XᵀX
    # What the plain call gives, batched or one at a time: the lax.map of single
    # LAPACK calls vs one batched call, and jit(vmap) vs one eager call, are other
    # programs (the same kernel per matrix, but nothing promises their bits).
    assert_close_f32(got, np.asarray(jax.vmap(lambda a: jnp.linalg.qr(a, mode="r"))(xs)))
    assert_close_f32(got[2], np.asarray(linalg.qr_r(xs[2])))


def test_triangular_solves_batched_either_argument_and_nested():
    rng = np.random.default_rng(1)
    low = np.tril(rng.normal(size=(3, 4, 6, 6))) + 5 * np.eye(6)
    b = rng.normal(size=(3, 4, 6)).astype(np.float32)
    low = low.astype(np.float32)
    # Nested vmaps, both arguments batched.
    both = np.asarray(jax.vmap(jax.vmap(lambda a, v: linalg.solve_triangular(a, v, lower=True)))(low, b))
    for i in range(3):
        for j in range(4):
            x = both[i, j]
            np.testing.assert_allclose(low[i, j] @ x, b[i, j], rtol=1e-4, atol=1e-4)
            # Forward substitution written out.
            ref = np.zeros(6)
            for k in range(6):
                ref[k] = (b[i, j, k] - low[i, j, k, :k] @ ref[:k]) / low[i, j, k, k]
            np.testing.assert_allclose(x, ref, rtol=1e-4, atol=1e-5)
    # Only the right-hand side batched (the matrix closed over), upper triangular.
    up = low[0, 0].T
    one = np.asarray(jax.vmap(lambda v: linalg.solve_triangular(up, v, lower=False))(b[0]))
    for j in range(4):
        np.testing.assert_allclose(up @ one[j], b[0, j], rtol=1e-4, atol=1e-4)


def test_no_stall_on_two_host_devices():
    # Batched QR and triangular solves inside a while loop in shard_map over two
    # host devices: with jnp.linalg.qr in place of linalg.qr_r this program
    # stalled here within its first calls (both XLA pool threads waiting in
    # jax::ParallelBatchMap). The timeout is the failure.
    code = textwrap.dedent("""
        import jax, jax.numpy as jnp
        from jax.sharding import Mesh, PartitionSpec as P
        from april_jax.ranking.ranksvm import linalg
        assert jax.device_count() == 2, jax.devices()
        def one(x):
            def body(i, a):
                r = linalg.qr_r(a)                                    # (40, 40)
                y = linalg.solve_triangular(r + 5 * jnp.eye(40), a.T, lower=False)
                return a + 1e-3 * jnp.tanh(y.T)
            return jax.lax.fori_loop(0, 200, body, x)
        mesh = Mesh(jax.devices(), ("r",))
        f = jax.jit(jax.shard_map(jax.vmap(one), mesh=mesh, in_specs=P("r"), out_specs=P("r")))
        x = jax.random.normal(jax.random.key(0), (128, 60, 40))
        for k in range(4):
            f(x + k).block_until_ready()
        print("done")
    """)
    # Under the XLA flags a user has: the program a user gets is the one to check, and the
    # suite's own flags (tests/conftest.py) build slower code, which is this check's cost
    # (docs/benchmarks.md, "The test suite").
    user = os.environ.get("APRIL_USER_XLA_FLAGS", "")
    env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count=2 {user}".strip(),
           "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, env=env, cwd=ROOT)
    assert out.returncode == 0 and "done" in out.stdout, out.stderr[-2000:]

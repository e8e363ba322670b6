"""Linear algebra that a vmap does not batch into one LAPACK call.

jaxlib's CPU LAPACK kernels (QR, Cholesky, eigh, triangular solves) split a
batched call over XLA's intra-op thread pool and wait for the parts. With
several host devices (``--xla_force_host_platform_device_count``) each
device's program runs on a thread of that same pool, so two devices inside
batched kernels at once can take every thread and wait for parts no thread is
left to run: the process stalls at 0 % CPU (seen on 2 cores, 2 devices: two
``tf_XLAEigen`` threads in ``jax::ParallelBatchMap`` under ``lapack_sgeqrf_ffi``).
:func:`unbatched` makes a function's batched form a ``lax.map`` over the
batch, so each kernel call holds one matrix and runs on its caller's thread.
The RankSVM's finish and D-space fallback solve through :func:`qr_r` and
:func:`solve_triangular` (docs/scaling.md).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

__all__ = ["unbatched", "qr_r", "solve_triangular"]


def unbatched(fn: Callable) -> Callable:
    """``fn`` of positional array arguments whose vmap runs one problem at a time.

    Under ``jax.vmap`` the batched arguments are mapped with ``lax.map`` (nested
    vmaps nest maps); unbatched ones are closed over. The values are
    ``fn``'s, problem by problem. Not differentiable (``custom_vmap``).
    """

    @jax.custom_batching.custom_vmap
    def wrapped(*args):
        return fn(*args)

    @wrapped.def_vmap
    def _rule(axis_size, in_batched, *args):
        del axis_size
        batched = [a for a, b in zip(args, in_batched) if b]

        def one(xs):
            it = iter(xs)
            return wrapped(*(next(it) if b else a for a, b in zip(args, in_batched)))

        out = jax.lax.map(one, tuple(batched))
        return out, jax.tree.map(lambda _: True, out)

    return wrapped


qr_r = unbatched(lambda a: jnp.linalg.qr(a, mode="r"))
qr_r.__doc__ = "``jnp.linalg.qr(a, mode='r')``, one matrix per kernel call under vmap."


def _tri(lower: bool):
    return unbatched(lambda a, b: jax.scipy.linalg.solve_triangular(a, b, lower=lower))


_LOWER, _UPPER = _tri(True), _tri(False)


def solve_triangular(a, b, lower: bool):
    """``jax.scipy.linalg.solve_triangular(a, b, lower=lower)``, one system per call under vmap."""
    return (_LOWER if lower else _UPPER)(a, b)

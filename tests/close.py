"""Comparing the results of two differently compiled programs (issue 27).

XLA promises bit-for-bit equality only when one compiled program runs twice
on one machine. Two programs that compute the same maths -- jit and no jit,
a vmap and a Python loop, R = 1 and R = 6 runs, one device and two, a static
option that changes the trace -- may fuse and order their float32 reductions
differently, per program and per CPU vector width (AVX2 vs AVX-512): an AMD
EPYC gave 8e-8 relative differences where an Intel machine gave 0. Such
comparisons go through :func:`assert_close_f32`; one program run twice
(determinism, resume, replay) stays exact.
"""

import jax
import numpy as np

EPS32 = float(np.finfo(np.float32).eps)  # 1.19e-7: one float32 ulp at 1.0


def _plain(x) -> np.ndarray:
    if hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
        x = jax.random.key_data(x)
    return np.asarray(x)


def assert_close_f32(actual, desired, ulps: int = 64, err_msg: str = "") -> None:
    """``actual`` equals ``desired`` (arrays or pytrees of them) up to float32 reordering.

    Floats agree to ``ulps`` float32 ulps of their scale: ``rtol = ulps·eps``
    and ``atol = ulps·eps·max|desired|`` per array (finite entries; the
    absolute floor makes entries far below the array's scale, or that cancel,
    no stricter than the large ones). Integers, bools and PRNG keys (their key
    data) must be equal; shapes and tree structures too.

    Why 64 ulps (64 · 1.19e-7 = 7.6e-6 relative to the scale): a sum of n
    terms computed in another order moves by up to ~n·eps relative in the
    worst case, ~sqrt(n)·eps typically; the reductions in these tests (tens
    to a few hundred terms, then a few elementwise steps) move by a few ulps.
    Any change of algorithm or of a discrete choice (a flipped comparison in
    a search, another selected point, one more solver iteration) moves the
    values by orders of magnitude more, and still fails.
    """
    a_leaves, a_def = jax.tree.flatten(actual)
    d_leaves, d_def = jax.tree.flatten(desired)
    assert a_def == d_def, f"{err_msg}: tree structures differ: {a_def} vs {d_def}"
    for i, (x, y) in enumerate(zip(a_leaves, d_leaves)):
        x, y = _plain(x), _plain(y)
        msg = f"{err_msg} (leaf {i} of {len(d_leaves)})" if len(d_leaves) > 1 else err_msg
        assert x.shape == y.shape, f"{msg}: shapes differ: {x.shape} vs {y.shape}"
        if not (np.issubdtype(x.dtype, np.inexact) or np.issubdtype(y.dtype, np.inexact)):
            np.testing.assert_array_equal(x, y, err_msg=msg)
            continue
        finite = np.abs(y[np.isfinite(y)])
        scale = float(np.max(finite, initial=0.0))
        tol = ulps * EPS32
        np.testing.assert_allclose(x, y, rtol=tol, atol=tol * scale, err_msg=msg)

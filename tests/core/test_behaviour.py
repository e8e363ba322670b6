"""Tests of april_jax.core.clusters and april_jax.core.behaviour: ε-means leader
pass, private clusters, behaviour vectors, commit.

The reference is a plain-Python leader loop written here (NumPy float32, the
same distance formula evaluated operation by operation); both JAX methods
("scan", the sequential reference, and "fast") must agree with it and with
each other exactly: assignments, centres, creation steps, counts, vectors.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from april_jax.core import behaviour as bh
from april_jax.core import clusters as cl
from april_jax.core.behaviour import Behaviour, Clusters, behaviour, behaviour_batch, commit

EPS = np.float32(0.5)


# --------------------------------------------------------------------------
# References and data
# --------------------------------------------------------------------------


def np_sq_dist(x: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """‖x − c_j‖² in float32, coordinate by coordinate, left to right."""
    diff = (x[None, :] - centres).astype(np.float32)
    square = diff * diff
    total = square[:, 0].copy()
    for i in range(1, centres.shape[1]):
        total = total + square[:, i]
    return total


def python_leader(archive: np.ndarray, sm: np.ndarray, valid: np.ndarray,
                  eps: float, private_capacity: int) -> dict:
    """The leader rule, one step at a time, in plain Python.

    ``archive`` holds only the centres in use (n_a, S). Assignments are in the
    *compact* layout: archive centre j -> j, private centre i -> n_a + i,
    invalid -> -1. That is also the layout of the archive once the private
    centres are shared (the online leader pass over the archive).
    """
    archive = [np.asarray(c, np.float32) for c in archive]
    n_a = len(archive)
    eps2 = np.float32(eps) * np.float32(eps)
    private, born, assignment, n_overflow = [], [], [], 0
    for t in range(sm.shape[0]):
        if not valid[t]:
            assignment.append(-1)
            continue
        x = np.asarray(sm[t], np.float32)
        existing = archive + private
        if existing:
            d = np_sq_dist(x, np.stack(existing))
            j = int(np.argmin(d))             # first minimum: lowest index
            nearest = d[j]
        else:
            j, nearest = -1, np.float32(np.inf)
        if nearest < eps2:
            assignment.append(j)
        elif len(private) < private_capacity:
            private.append(x)
            born.append(t)
            assignment.append(n_a + len(private) - 1)
        else:
            n_overflow += 1
            assignment.append(j)
    assignment = np.asarray(assignment, np.int64)
    n_valid = int(np.sum(valid))
    counts = np.bincount(assignment[assignment >= 0], minlength=n_a + private_capacity)
    u_compact = counts.astype(np.float32) * (np.float32(1.0) / np.float32(max(n_valid, 1)))
    return dict(
        assignment=assignment, private=np.asarray(private, np.float32).reshape(-1, sm.shape[1]),
        born=np.asarray(born, np.int64), n_overflow=n_overflow, n_valid=n_valid,
        u_compact=u_compact, n_archive=n_a,
    )


def to_candidate_layout(ref: dict, k_max: int, private_capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """Compact layout -> the Behaviour layout (private i at K_max + i)."""
    n_a = ref["n_archive"]
    a = ref["assignment"]
    a = np.where(a >= n_a, a - n_a + k_max, a)
    u = np.zeros(k_max + private_capacity, np.float32)
    u[:n_a] = ref["u_compact"][:n_a]
    u[k_max:] = ref["u_compact"][n_a:n_a + private_capacity]
    return a, u


def smooth_walks(rng, n, horizon, dim=3, step=0.02, rho=0.9) -> np.ndarray:
    """(n, horizon, dim) float32 random walks in [−1, 1]^dim, AR(1) velocity, reflected."""
    x = np.empty((n, horizon, dim), np.float32)
    pos = rng.uniform(-1.0, 1.0, (n, dim))
    vel = np.zeros((n, dim))
    for t in range(horizon):
        x[:, t] = pos
        vel = rho * vel + step * rng.normal(size=(n, dim))
        pos = pos + vel
        for _ in range(2):
            hi, lo = pos > 1.0, pos < -1.0
            pos = np.where(hi, 2.0 - pos, np.where(lo, -2.0 - pos, pos))
            vel = np.where(hi | lo, -vel, vel)
    return np.clip(x, -1.0, 1.0)


def clusters_from(centres: np.ndarray, capacity: int) -> Clusters:
    """A Clusters holding the given centres in its first slots."""
    centres = np.asarray(centres, np.float32).reshape(-1, 3)
    buf = np.zeros((capacity, centres.shape[1]), np.float32)
    buf[: len(centres)] = centres
    return Clusters(centres=jnp.asarray(buf), count=jnp.int32(len(centres)), n_dropped=jnp.int32(0))


def build_archive(rng, capacity, horizon, target, **walk) -> Clusters:
    """Commit walks one by one (as the loop does) until count >= target."""
    clusters = bh.init_clusters(capacity, 3)
    ones = np.ones(horizon, bool)
    while int(clusters.count) < target:
        sm = smooth_walks(rng, 1, horizon, **walk)[0]
        clusters = commit(clusters, behaviour(clusters, sm, ones)).clusters
    return clusters


def assert_tree_equal(a, b):
    """Exact equality, leaf by leaf (structures included)."""
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def check_against_reference(clusters: Clusters, sm, valid, eps, beh: Behaviour):
    """One trajectory's Behaviour equals the plain-Python leader pass."""
    k_max, p_cap = clusters.capacity, beh.private_capacity
    archive = np.asarray(clusters.centres)[: int(clusters.count)]
    ref = python_leader(archive, np.asarray(sm), np.asarray(valid), eps, p_cap)
    a, u = to_candidate_layout(ref, k_max, p_cap)
    n = len(ref["born"])
    np.testing.assert_array_equal(np.asarray(beh.assignment), a)
    np.testing.assert_array_equal(np.asarray(beh.u), u)
    assert int(beh.n_private) == n
    assert int(beh.n_overflow) == ref["n_overflow"]
    assert int(beh.n_valid) == ref["n_valid"]
    np.testing.assert_array_equal(np.asarray(beh.private_centres)[:n], ref["private"])
    np.testing.assert_array_equal(np.asarray(beh.private_centres)[n:], 0.0)
    np.testing.assert_array_equal(np.asarray(beh.private_step)[:n], ref["born"])
    np.testing.assert_array_equal(np.asarray(beh.private_step)[n:], -1)
    return ref


def index(tree, i):
    return jax.tree.map(lambda leaf: leaf[i], tree)


# Shapes used below (each compiles once): LONG mountain-car like, SHORT
# cancer like, TINY for capacity edge cases.
LONG = dict(capacity=128, horizon=1000)
SHORT = dict(capacity=128, horizon=12)
TINY = dict(capacity=4, horizon=12, private_capacity=3)


@pytest.fixture(scope="module")
def long_archive() -> Clusters:
    return build_archive(np.random.default_rng(1), LONG["capacity"], LONG["horizon"], target=20)


@pytest.fixture(scope="module")
def short_archive() -> Clusters:
    return build_archive(np.random.default_rng(2), SHORT["capacity"], SHORT["horizon"], target=12,
                         step=0.25, rho=0.0)


# --------------------------------------------------------------------------
# Distance formula
# --------------------------------------------------------------------------


def test_sq_dist_is_plain_float32_in_every_layout():
    """No fused multiply-add: the batched, the per-step and NumPy's agree bit for bit."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (4000, 3)).astype(np.float32)
    c = rng.uniform(-1, 1, (16, 3)).astype(np.float32)
    expected = np.stack([np_sq_dist(xi, c) for xi in x])                       # (T, K)
    batched = jax.jit(lambda x, c: cl._sq_dist(x[:, None, :], c[None, :, :]))(x, c)
    per_row = jax.jit(jax.vmap(lambda xi: cl._sq_dist(xi[None, :], c)))(x)

    def per_step(x):
        return jax.lax.scan(lambda carry, xi: (carry, cl._sq_dist(xi[None, :], c)), 0, x)[1]

    scanned = jax.jit(per_step)(x)
    for got in (batched, per_row, scanned):
        np.testing.assert_array_equal(np.asarray(got), expected)


# --------------------------------------------------------------------------
# Against the plain-Python leader loop
# --------------------------------------------------------------------------


@pytest.mark.parametrize("method", bh.METHODS)
def test_long_walks_match_python_leader(method, long_archive):
    """T = 1000 smooth walks in [−1,1]^3 against a realistic archive and an empty one."""
    rng = np.random.default_rng(10)
    sm = smooth_walks(rng, 4, LONG["horizon"])
    valid = np.ones(sm.shape[:2], bool)
    valid[1, 637:] = False                                   # a trajectory that ended early
    empty = bh.init_clusters(LONG["capacity"], 3)
    for clusters in (long_archive, empty):
        out = behaviour_batch(clusters, sm, valid, EPS, method=method)
        assert out.u.shape == (4, LONG["capacity"] + 64)
        created = 0
        for i in range(sm.shape[0]):
            ref = check_against_reference(clusters, sm[i], valid[i], EPS, index(out, i))
            created += len(ref["born"])
        assert created > 0


@pytest.mark.parametrize("method", bh.METHODS)
def test_short_walks_match_python_leader(method, short_archive):
    """Cancer-shaped batch (P=8, K=11, T=12, S=3), random masks, three values of ε."""
    rng = np.random.default_rng(11)
    sm = smooth_walks(rng, 88, SHORT["horizon"], step=0.25, rho=0.0).reshape(8, 11, 12, 3)
    t0 = rng.integers(0, 13, (8, 11))
    valid = np.arange(12)[None, None, :] < t0[..., None]     # died at month t0 (0: no step)
    for eps in (np.float32(0.25), EPS, np.float32(1.0)):
        out = behaviour_batch(short_archive, sm, valid, eps, method=method)
        assert out.u.shape == (8, 11, 128 + 12)
        for p in range(8):
            for k in range(11):
                check_against_reference(short_archive, sm[p, k], valid[p, k], eps,
                                        index(index(out, p), k))


@pytest.mark.parametrize("method", bh.METHODS)
def test_tiny_buffers_match_python_leader(method):
    """Uniform points: a full archive (count = K_max) and a private buffer that overflows."""
    rng = np.random.default_rng(12)
    sm = rng.uniform(-1, 1, (16, TINY["horizon"], 3)).astype(np.float32)
    valid = rng.uniform(size=sm.shape[:2]) < 0.8             # arbitrary masks, not prefixes
    full = clusters_from(rng.uniform(-1, 1, (4, 3)), TINY["capacity"])
    partial = clusters_from(rng.uniform(-1, 1, (2, 3)), TINY["capacity"])
    empty = bh.init_clusters(TINY["capacity"], 3)
    overflowed = 0
    for clusters in (full, partial, empty):
        out = behaviour_batch(clusters, sm, valid, EPS, private_capacity=3, method=method)
        for i in range(sm.shape[0]):
            check_against_reference(clusters, sm[i], valid[i], EPS, index(out, i))
        overflowed += int(np.sum(np.asarray(out.n_overflow)))
    assert overflowed > 0                                     # the edge case was exercised


def test_fast_equals_scan_on_random_data():
    """Many random cases through one compiled pair: walks, noise, masks, ε, archives."""
    rng = np.random.default_rng(13)
    sm = np.concatenate([
        smooth_walks(rng, 24, 12, step=0.3, rho=0.3),
        rng.uniform(-1, 1, (24, 12, 3)).astype(np.float32),
        np.round(rng.uniform(-1, 1, (16, 12, 3)) * 4).astype(np.float32) / 4,   # exact ties
    ])
    valid = rng.uniform(size=sm.shape[:2]) < 0.9
    for n_archive in (0, 3, 40):
        clusters = clusters_from(np.round(rng.uniform(-1, 1, (n_archive, 3)) * 4) / 4, 128)
        for eps in (0.25, 0.5, 0.75, 1.0):
            fast = behaviour_batch(clusters, sm, valid, eps, method="fast")
            scan = behaviour_batch(clusters, sm, valid, eps, method="scan")
            assert_tree_equal(fast, scan)


# --------------------------------------------------------------------------
# Edge cases
# --------------------------------------------------------------------------


@pytest.mark.parametrize("method", bh.METHODS)
def test_no_valid_step(method, short_archive):
    sm = np.zeros((12, 3), np.float32)
    out = behaviour(short_archive, sm, np.zeros(12, bool), method=method)
    np.testing.assert_array_equal(np.asarray(out.u), 0.0)
    np.testing.assert_array_equal(np.asarray(out.assignment), bh.UNASSIGNED)
    assert int(out.n_private) == 0 and int(out.n_valid) == 0 and int(out.n_overflow) == 0


@pytest.mark.parametrize("method", bh.METHODS)
def test_invalid_steps_are_ignored_entirely(method, short_archive):
    """After t0 the values do not matter; the result is the prefix's."""
    rng = np.random.default_rng(14)
    sm = smooth_walks(rng, 1, 12, step=0.25, rho=0.0)[0]
    t0 = 7
    valid = np.arange(12) < t0
    garbage = sm.copy()
    garbage[t0:] = rng.uniform(-1, 1, (12 - t0, 3))
    a = behaviour(short_archive, sm, valid, method=method)
    b = behaviour(short_archive, garbage, valid, method=method)
    assert_tree_equal(a, b)
    ref = python_leader(np.asarray(short_archive.centres)[: int(short_archive.count)],
                        sm[:t0], np.ones(t0, bool), EPS, 12)
    a_ref, u_ref = to_candidate_layout(ref, 128, 12)
    np.testing.assert_array_equal(np.asarray(a.assignment)[:t0], a_ref)
    np.testing.assert_array_equal(np.asarray(a.assignment)[t0:], bh.UNASSIGNED)
    np.testing.assert_array_equal(np.asarray(a.u), u_ref)
    assert int(a.n_valid) == t0


@pytest.mark.parametrize("method", bh.METHODS)
def test_distance_exactly_eps_founds_a_centre(method):
    """Joining needs ‖x − c‖ < ε, strictly; ties between centres go to the lowest index."""
    below = np.nextafter(np.float32(0.5), np.float32(0.0))
    archive = clusters_from([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0]], TINY["capacity"])
    sm = np.zeros((12, 3), np.float32)
    sm[0] = [0.0, -0.5, 0.0]        # exactly ε from centre 0      -> private 0
    sm[1] = [below, 0.0, 0.0]       # just inside ε of centre 0, 0.1 from centre 1 -> 1
    sm[2] = [0.3, 0.0, 0.0]         # equidistant (0.3) from 0 and 1 -> 0 (lowest index)
    sm[3] = [0.0, -1.0, 0.0]        # exactly ε from private 0     -> private 1
    sm[4] = [0.0, 0.0, 0.5]         # exactly ε from centre 0 only -> private 2
    sm[5] = [0.0, -0.75, 0.0]       # equidistant from privates 0 and 1 (0.25) -> private 0
    sm[6] = [0.0, -0.25, 0.0]       # equidistant from centre 0 and private 0 -> 0 (archive first)
    valid = np.arange(12) < 7
    out = behaviour(archive, sm, valid, EPS, private_capacity=3, method=method)
    k = TINY["capacity"]
    np.testing.assert_array_equal(np.asarray(out.assignment)[:7], [k, 1, 0, k + 1, k + 2, k, 0])
    assert int(out.n_private) == 3 and int(out.n_overflow) == 0
    np.testing.assert_array_equal(np.asarray(out.private_step), [0, 3, 4])
    # 3-4-5 triangle with ε = 0.625: (−0.375, 0.5) is exactly ε from centre 0, in binary.
    sm2 = np.zeros((12, 3), np.float32)
    sm2[1] = [-0.375, 0.5, 0.0]
    out2 = behaviour(archive, sm2, np.arange(12) < 2, 0.625, private_capacity=3, method=method)
    np.testing.assert_array_equal(np.asarray(out2.assignment)[:2], [0, k])


@pytest.mark.parametrize("method", bh.METHODS)
def test_private_centre_created_earlier_can_win(method):
    """A step near an archive centre joins a *private* centre if one created earlier is nearer,
    never one created later."""
    archive = clusters_from([[0.0, 0.0, 0.0]], TINY["capacity"])
    sm = np.zeros((12, 3), np.float32)
    sm[:3, 0] = [0.45, 0.8, 0.45]
    valid = np.arange(12) < 3
    out = behaviour(archive, sm, valid, EPS, private_capacity=3, method=method)
    k = TINY["capacity"]
    # step 0: 0.45 from the archive centre (the private one does not exist yet)
    # step 1: 0.8 from it -> founds private 0; step 2: 0.35 from private 0 < 0.45 -> private 0
    np.testing.assert_array_equal(np.asarray(out.assignment)[:3], [0, k, k])
    np.testing.assert_allclose(np.asarray(out.u)[[0, k]], [1 / 3, 2 / 3])


@pytest.mark.parametrize("method", bh.METHODS)
def test_empty_archive(method):
    """The first valid step founds private centre 0 at its own position."""
    sm = np.zeros((12, 3), np.float32)
    sm[:, 0] = np.linspace(-1, 1, 12)
    valid = np.arange(12) >= 2
    out = behaviour(bh.init_clusters(TINY["capacity"], 3), sm, valid, EPS, private_capacity=3,
                    method=method)
    k = TINY["capacity"]
    assert int(out.private_step[0]) == 2 and int(out.assignment[2]) == k
    np.testing.assert_array_equal(np.asarray(out.private_centres[0]), sm[2])
    np.testing.assert_array_equal(np.asarray(out.u)[:k], 0.0)


@pytest.mark.parametrize("method", bh.METHODS)
def test_private_buffer_full(method):
    """Steps past a full private buffer join their nearest centre (≥ ε away) and are counted."""
    sm = np.zeros((12, 3), np.float32)
    sm[:, 0] = np.linspace(-1, 1, 12)                     # spacing 2/11 ≈ 0.18
    sm[:, 1] = np.where(np.arange(12) % 2 == 0, -1.0, 1.0)  # zig-zag between y = ±1
    out = behaviour(bh.init_clusters(TINY["capacity"], 3), sm, np.ones(12, bool), EPS,
                    private_capacity=3, method=method)
    assert int(out.n_private) == 3
    assert int(out.n_overflow) > 0 and bool(out.overflow)
    a = np.asarray(out.assignment)
    assert np.all((a >= TINY["capacity"]) & (a < TINY["capacity"] + 3))   # no wrap-around
    # Once the buffer is full, every step (overflowing or not) joins its nearest centre.
    centres = np.asarray(out.private_centres)
    for t in range(int(out.private_step[2]), 12):
        assert a[t] - TINY["capacity"] == int(np.argmin(np_sq_dist(sm[t], centres)))
    np.testing.assert_allclose(float(jnp.sum(out.u)), 1.0, rtol=1e-6)


def test_behaviour_invariants(long_archive):
    rng = np.random.default_rng(15)
    sm = smooth_walks(rng, 4, LONG["horizon"])
    valid = np.ones(sm.shape[:2], bool)
    out = behaviour_batch(long_archive, sm, valid)
    u = np.asarray(out.u)
    np.testing.assert_allclose(u.sum(-1), 1.0, rtol=1e-5)
    assert np.all(u >= 0)
    np.testing.assert_array_equal(u[:, int(long_archive.count):128], 0.0)
    for i in range(4):
        n = int(out.n_private[i])
        np.testing.assert_array_equal(u[i, 128 + n:], 0.0)
        steps = np.asarray(out.private_step[i, :n])
        assert np.all(np.diff(steps) > 0)                         # created in time order
        np.testing.assert_array_equal(np.asarray(out.private_centres[i, :n]), sm[i, steps])
        # Every step is within ε of its centre unless it overflowed.
        centres = np.concatenate([np.asarray(long_archive.centres), np.asarray(out.private_centres[i])])
        a = np.asarray(out.assignment[i])
        d = np.sum((sm[i] - centres[a]) ** 2, axis=-1)
        assert np.all(d < 0.25)


# --------------------------------------------------------------------------
# Commit
# --------------------------------------------------------------------------


def test_commit_appends_private_centres_and_relayouts(long_archive):
    rng = np.random.default_rng(16)
    sm = smooth_walks(rng, 1, LONG["horizon"])[0]
    valid = np.ones(LONG["horizon"], bool)
    valid[800:] = False
    beh = behaviour(long_archive, sm, valid)
    n, count = int(beh.n_private), int(long_archive.count)
    assert n > 0
    out = commit(long_archive, beh)
    new = out.clusters
    assert int(new.count) == count + n and int(new.n_dropped) == 0 and not bool(new.overflow)
    centres = np.asarray(new.centres)
    np.testing.assert_array_equal(centres[:count], np.asarray(long_archive.centres)[:count])
    np.testing.assert_array_equal(centres[count:count + n], np.asarray(beh.private_centres)[:n])
    np.testing.assert_array_equal(centres[count + n:], 0.0)
    u, u_cand = np.asarray(out.u), np.asarray(beh.u)
    assert u.shape == (128,)
    np.testing.assert_array_equal(u[:count], u_cand[:count])
    np.testing.assert_array_equal(u[count:count + n], u_cand[128:128 + n])
    np.testing.assert_array_equal(u[count + n:], 0.0)
    np.testing.assert_allclose(u.sum(), 1.0, rtol=1e-5)
    # It is the online leader pass over the archive (new centres shared as they appear).
    ref = python_leader(np.asarray(long_archive.centres)[:count], sm, valid, EPS, 64)
    np.testing.assert_array_equal(np.asarray(out.assignment), ref["assignment"])
    np.testing.assert_array_equal(u[:count + n], ref["u_compact"][:count + n])


def test_commit_vector_vs_a_fresh_pass(long_archive):
    """A new pass of the committed trajectory against the grown archive creates nothing,
    and differs from the committed assignment exactly at steps whose overall nearest centre
    was created after them (the leader pass could not join it then)."""
    rng = np.random.default_rng(17)
    sm = smooth_walks(rng, 1, LONG["horizon"])[0]
    valid = np.ones(LONG["horizon"], bool)
    beh = behaviour(long_archive, sm, valid)
    out = commit(long_archive, beh)
    fresh = behaviour(out.clusters, sm, valid)
    assert int(fresh.n_private) == 0
    count = int(long_archive.count)
    born = np.full(128, -1)
    born[count:count + int(beh.n_private)] = np.asarray(beh.private_step)[: int(beh.n_private)]
    a_fresh, a_commit = np.asarray(fresh.assignment), np.asarray(out.assignment)
    t = np.arange(LONG["horizon"])
    np.testing.assert_array_equal(a_fresh == a_commit, born[a_fresh] <= t)


@pytest.mark.parametrize("method", bh.METHODS)
def test_commit_counterexample_to_a_fresh_pass(method):
    """Worked example of the difference (the module documents the choice)."""
    archive = clusters_from([[0.0, 0.0, 0.0]], TINY["capacity"])
    sm = np.zeros((12, 3), np.float32)
    sm[:2, 0] = [0.45, 0.8]
    valid = np.arange(12) < 2
    out = commit(archive, behaviour(archive, sm, valid, EPS, private_capacity=3, method=method))
    np.testing.assert_array_equal(np.asarray(out.u)[:2], [0.5, 0.5])   # step 0 joined centre 0
    fresh = behaviour(out.clusters, sm, valid, EPS, private_capacity=3, method=method)
    np.testing.assert_array_equal(np.asarray(fresh.u)[:2], [0.0, 1.0])  # 0.35 < 0.45: centre 1


def test_archived_vectors_never_change():
    """Commit A, then B: A's slots are untouched, A's vector is 0 on B's dimensions, and A's
    candidate vector against the later archive agrees with its archived one on A's support."""
    rng = np.random.default_rng(18)
    a_sm, b_sm = smooth_walks(rng, 2, LONG["horizon"])
    valid = np.ones(LONG["horizon"], bool)
    clusters = bh.init_clusters(LONG["capacity"], 3)
    a = commit(clusters, behaviour(clusters, a_sm, valid))
    u_a = np.asarray(a.u)
    b = commit(a.clusters, behaviour(a.clusters, b_sm, valid))
    c_a, c_b = int(a.clusters.count), int(b.clusters.count)
    assert c_b > c_a
    np.testing.assert_array_equal(np.asarray(b.clusters.centres)[:c_a],
                                  np.asarray(a.clusters.centres)[:c_a])
    np.testing.assert_array_equal(u_a[c_a:], 0.0)                 # new dims are 0 for A
    # Re-deriving A's archived vector from the archive state before A is reproducible.
    again = commit(clusters, behaviour(clusters, a_sm, valid))
    np.testing.assert_array_equal(np.asarray(again.u), u_a)
    # B's vector on the old dimensions was computed against A's clusters, unchanged by B.
    np.testing.assert_array_equal(np.asarray(b.u)[:c_a],
                                  np.asarray(behaviour(a.clusters, b_sm, valid).u)[:c_a])


def test_commit_overflow_is_reported_never_wrapped():
    """A full archive drops the centres that do not fit and counts them."""
    far_below = [[-1.0, -1.0, -1.0], [1.0, 1.0, -1.0], [0.0, 0.0, -1.0]]   # z = −1
    archive = clusters_from(far_below, TINY["capacity"])                      # 1 slot left
    sm = np.zeros((12, 3), np.float32)
    sm[:, 0] = np.linspace(-1, 1, 12)
    sm[:, 1] = np.where(np.arange(12) % 2 == 0, -1.0, 1.0)
    sm[:, 2] = 1.0
    valid = np.ones(12, bool)
    beh = behaviour(archive, sm, valid, EPS, private_capacity=3)
    assert int(beh.n_private) == 3 and int(beh.n_overflow) > 0
    out = commit(archive, beh)
    new = out.clusters
    assert int(new.count) == 4
    assert int(new.n_dropped) == 2 + int(beh.n_overflow) and bool(new.overflow)
    np.testing.assert_array_equal(np.asarray(new.centres)[:3], np.asarray(archive.centres)[:3])
    np.testing.assert_array_equal(np.asarray(new.centres)[3], np.asarray(beh.private_centres)[0])
    a = np.asarray(out.assignment)
    cand = np.asarray(beh.assignment)
    np.testing.assert_array_equal(a[cand == TINY["capacity"]], 3)
    np.testing.assert_array_equal(a[cand > TINY["capacity"]], bh.UNASSIGNED)
    assert float(jnp.sum(out.u)) < 1.0
    # A further commit to a full buffer writes nothing and keeps counting.
    beh2 = behaviour(new, -sm, valid, EPS, private_capacity=3)
    out2 = commit(new, beh2)
    np.testing.assert_array_equal(np.asarray(out2.clusters.centres), np.asarray(new.centres))
    assert int(out2.clusters.count) == 4
    assert int(out2.clusters.n_dropped) == (int(new.n_dropped) + int(beh2.n_private)
                                            + int(beh2.n_overflow))


# --------------------------------------------------------------------------
# Transformations: jit, vmap, retracing
# --------------------------------------------------------------------------


@pytest.mark.parametrize("method", bh.METHODS)
def test_jit_equals_no_jit(method, short_archive):
    rng = np.random.default_rng(20)
    sm = smooth_walks(rng, 1, 12, step=0.3, rho=0.0)[0]
    valid = np.arange(12) < 10
    jitted = behaviour(short_archive, sm, valid, method=method)
    with jax.disable_jit():
        eager = behaviour(short_archive, sm, valid, method=method)
        eager_commit = commit(short_archive, eager)
    assert_tree_equal(jitted, eager)
    assert_tree_equal(commit(short_archive, jitted), eager_commit)


def test_vmap_equals_loop(short_archive):
    rng = np.random.default_rng(21)
    sm = smooth_walks(rng, 6, 12, step=0.3, rho=0.0).reshape(3, 2, 12, 3)
    valid = rng.uniform(size=(3, 2, 12)) < 0.8
    batched = behaviour_batch(short_archive, sm, valid)
    vmapped = jax.vmap(jax.vmap(lambda s, v: behaviour(short_archive, s, v)))(sm, valid)
    assert_tree_equal(batched, vmapped)
    for p in range(3):
        for k in range(2):
            assert_tree_equal(index(index(batched, p), k), behaviour(short_archive, sm[p, k], valid[p, k]))


def test_vmap_over_eps_and_archives(short_archive):
    """ε is a traced leaf (a study may sweep it), and archives of several runs batch."""
    rng = np.random.default_rng(22)
    sm = smooth_walks(rng, 1, 12, step=0.3, rho=0.0)[0]
    valid = np.ones(12, bool)
    eps = jnp.asarray([0.25, 0.5, 1.0], jnp.float32)
    swept = jax.vmap(lambda e: behaviour(short_archive, sm, valid, e))(eps)
    for i, e in enumerate(np.asarray(eps)):
        assert_tree_equal(index(swept, i), behaviour(short_archive, sm, valid, e))
    runs = jax.tree.map(lambda *x: jnp.stack(x), short_archive, bh.init_clusters(128, 3))
    per_run = jax.vmap(lambda c: commit(c, behaviour(c, sm, valid)))(runs)
    assert_tree_equal(index(per_run, 1),
                      commit(index(runs, 1), behaviour(index(runs, 1), sm, valid)))


def test_no_retrace_when_only_values_change():
    """Ten loop-like iterations (candidates, then commit) trace once."""
    chex.clear_trace_counter()

    @jax.jit
    @chex.assert_max_traces(n=1)
    def iteration(clusters, sm, valid, eps):
        cand = behaviour_batch(clusters, sm, valid, eps)
        demo = jax.tree.map(lambda leaf: leaf[0, 0], cand)
        return cand.u, commit(clusters, demo)

    rng = np.random.default_rng(23)
    clusters = bh.init_clusters(TINY["capacity"], 3)
    for i in range(10):
        sm = rng.uniform(-1, 1, (2, 3, 12, 3)).astype(np.float32) * 0.2
        valid = rng.uniform(size=(2, 3, 12)) < 0.9
        _, out = iteration(clusters, sm, valid, np.float32(0.5 + 0.01 * i))
        clusters = out.clusters
    assert int(clusters.count) > 0
    # The module's own compiled functions are reused too when called eagerly.
    cache = getattr(bh.behaviour_unchecked, "_cache_size", None)
    if cache is not None:
        behaviour(clusters, sm[0, 0], valid[0, 0], 0.5)
        before = cache()
        for eps in (0.3, 0.6, np.float32(0.7), jnp.float32(0.8)):
            behaviour(clusters, sm[1, 1] * np.float32(eps), valid[1, 1], eps)
        assert cache() == before


def test_pytrees_roundtrip(short_archive):
    leaves, treedef = jax.tree.flatten(short_archive)
    assert len(leaves) == 3
    assert_tree_equal(jax.tree.unflatten(treedef, leaves), short_archive)
    assert short_archive.capacity == 128 and short_archive.dim == 3
    np.testing.assert_array_equal(np.asarray(short_archive.mask),
                                  np.arange(128) < int(short_archive.count))
    runs = jax.tree.map(lambda *x: jnp.stack(x), short_archive, bh.init_clusters(128, 3))
    np.testing.assert_array_equal(np.asarray(runs.mask[1]), False)
    np.testing.assert_array_equal(np.asarray(runs.mask[0]), np.asarray(short_archive.mask))
    beh = behaviour(short_archive, np.zeros((12, 3), np.float32), np.ones(12, bool))
    assert beh.private_capacity == 12 and beh.archive_capacity == 128
    assert len(jax.tree.leaves(beh)) == 7


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------


def test_validation_errors():
    c = bh.init_clusters(8, 3)
    sm = np.zeros((12, 3), np.float32)
    ok = np.ones(12, bool)
    cases = [
        (lambda: bh.init_clusters(0, 3), "capacity"),
        (lambda: bh.init_clusters(8, 0), "dim"),
        (lambda: bh.init_clusters(2.5, 3), "capacity"),
        (lambda: behaviour(c, sm, ok, 0.0), "eps"),
        (lambda: behaviour(c, sm, ok, -0.5), "eps"),
        (lambda: behaviour(c, sm, ok, float("nan")), "eps"),
        (lambda: behaviour(c, sm, ok, np.ones(2)), "eps"),
        (lambda: behaviour(c, sm, ok, private_capacity=0), "private_capacity"),
        (lambda: behaviour(c, sm, ok, private_capacity=True), "private_capacity"),
        (lambda: behaviour(c, np.zeros((12, 2), np.float32), ok), "sm"),
        (lambda: behaviour(c, np.zeros((2, 12, 3), np.float32), np.ones((2, 12), bool)), "sm"),
        (lambda: behaviour(c, np.zeros((0, 3), np.float32), np.ones(0, bool)), "sm"),
        (lambda: behaviour(c, sm, np.ones(11, bool)), "valid"),
        (lambda: behaviour(c, sm, np.ones(12, np.float32)), "valid"),
        (lambda: behaviour(c, sm, ok, method="slow"), "method"),
        (lambda: behaviour_batch(c, sm[None], np.ones((2, 12), bool)), "valid"),
        (lambda: bh.default_private_capacity(0), "horizon"),
    ]
    for call, name in cases:
        with pytest.raises(ValueError, match=name):
            call()
    beh = behaviour(c, sm, ok)
    with pytest.raises(ValueError, match="K_max"):
        commit(bh.init_clusters(16, 3), beh)
    with pytest.raises(ValueError, match="one trajectory"):
        commit(c, behaviour_batch(c, sm[None], ok[None]))
    with pytest.raises(TypeError, match="clusters"):
        behaviour(np.zeros((8, 3)), sm, ok)
    assert bh.default_private_capacity(1000) == 64 and bh.default_private_capacity(12) == 12

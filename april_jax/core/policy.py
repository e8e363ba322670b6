"""Policies: a one-hidden-layer tanh network over a flat parameter vector.

    o(x) = b2 + sum_h W2[h] tanh(b1[h] + sum_i W1[i, h] x[i])

The paper's nets have 2 inputs and 1 output: 9 hidden units for mountain car
(37 parameters), 99 for cancer (397). The raw output ``o`` is mapped to a
physical action by the environment (``env.action_from_output``).

Flat layout (row-major), ``n = I*H + H + H*O + O``::

    theta = [W1 (I, H) | b1 (H,) | W2 (H, O) | b2 (O,)]
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp

from april_jax._checks import check_positive_int


class MLPWeights(NamedTuple):
    """The unflattened weights; leading axes of ``theta`` are kept."""

    w1: jax.Array  # (..., I, H)
    b1: jax.Array  # (..., H)
    w2: jax.Array  # (..., H, O)
    b2: jax.Array  # (..., O)


@dataclasses.dataclass(frozen=True)
class MLPPolicy:
    """A static description of the network; hashable, so a valid jit static arg.

    Attributes:
      num_inputs: I, the policy's inputs (scaled to [-1, 1] by the env).
      num_hidden: H, tanh hidden units.
      num_outputs: O, raw outputs (1 for both paper tasks).
    """

    num_inputs: int
    num_hidden: int
    num_outputs: int = 1

    def __post_init__(self):
        for name in ("num_inputs", "num_hidden", "num_outputs"):
            check_positive_int(name, getattr(self, name), "MLPPolicy")

    @classmethod
    def for_env(cls, env, num_hidden: int | None = None) -> MLPPolicy:
        """The paper's network for ``env`` (its ``default_hidden`` units)."""
        hidden = env.default_hidden if num_hidden is None else num_hidden
        return cls(env.obs_dim, hidden, env.action_dim)

    @property
    def num_params(self) -> int:
        i, h, o = self.num_inputs, self.num_hidden, self.num_outputs
        return i * h + h + h * o + o

    def init(self, key: jax.Array, shape: tuple[int, ...] = ()) -> jax.Array:
        """theta ~ N(0, I), shape ``shape + (num_params,)`` (docs/design.md §1)."""
        return jax.random.normal(key, (*shape, self.num_params), jnp.float32)

    def check_theta(self, theta, where: str = "MLPPolicy") -> None:
        """Raise ``ValueError`` if the last axis of ``theta`` is not ``num_params``."""
        shape = jnp.shape(theta)
        if len(shape) == 0 or shape[-1] != self.num_params:
            raise ValueError(
                f"{where}: theta must have last axis num_params={self.num_params} "
                f"(I={self.num_inputs}, H={self.num_hidden}, O={self.num_outputs}), "
                f"got shape {shape}"
            )

    def unflatten(self, theta: jax.Array) -> MLPWeights:
        """Split ``theta`` (..., n) into weights with the same leading axes."""
        i, h, o = self.num_inputs, self.num_hidden, self.num_outputs
        lead = theta.shape[:-1]
        cuts = [i * h, i * h + h, i * h + h + h * o]
        w1, b1, w2, b2 = jnp.split(theta, cuts, axis=-1)
        return MLPWeights(
            w1.reshape(*lead, i, h), b1, w2.reshape(*lead, h, o), b2
        )

    def flatten(self, weights: MLPWeights) -> jax.Array:
        """Inverse of ``unflatten``."""
        lead = weights.b1.shape[:-1]
        return jnp.concatenate(
            [weights.w1.reshape(*lead, -1), weights.b1,
             weights.w2.reshape(*lead, -1), weights.b2], axis=-1)

    def apply(self, theta: jax.Array, x: jax.Array) -> jax.Array:
        """Raw outputs for inputs ``x`` (..., I) of one policy ``theta`` (n,).

        Returns shape (..., O).
        """
        wt = self.unflatten(theta)
        hidden = jnp.tanh(x @ wt.w1 + wt.b1)
        return hidden @ wt.w2 + wt.b2

    def batch_major(self, thetas: jax.Array) -> BatchWeights:
        """Unflatten (B, n) parameters with the batch axis *last*.

        Returns :class:`BatchWeights`: one (H, B) array per input for W1,
        b1 (H, B), one (H, B) array per output for W2, b2 (O, B) — the layout
        :meth:`apply_batch` wants. Do it once, outside the time loop.
        """
        wt = self.unflatten(thetas)
        return BatchWeights(
            w1=tuple(wt.w1[:, i, :].T for i in range(self.num_inputs)),
            b1=wt.b1.T,
            w2=tuple(wt.w2[:, :, j].T for j in range(self.num_outputs)),
            b2=wt.b2.T,
        )

    def apply_batch(self, weights: BatchWeights, x: Sequence[jax.Array]) -> jax.Array:
        """Raw outputs of B policies, one input each (the rollout's hot loop).

        Args:
          weights: from :meth:`batch_major` (batch axis last).
          x: the I inputs, each of shape (B,) (or a (B, I) array).
        Returns:
          (B, O) outputs. Computed as broadcasts and sums with the batch on
          the minor axis, so every operation vectorises over B rather than
          over the 9 hidden units; on a CPU this is several times faster than
          batched matmuls or a (P, K, H) layout (measured while building the rollout).
        """
        if not isinstance(x, (tuple, list)):
            x = [x[:, i] for i in range(self.num_inputs)]
        pre = weights.b1
        for xi, w in zip(x, weights.w1):
            pre = pre + xi[None, :] * w
        hidden = jnp.tanh(pre)  # (H, B)
        outs = [_sum_rows(hidden * w) for w in weights.w2]
        return jnp.stack(outs, axis=-1) + weights.b2.T


def _sum_rows(x: jax.Array) -> jax.Array:
    """Sum (H, B) over H as a pairwise tree of elementwise adds.

    Same value as ``jnp.sum(x, axis=0)`` up to rounding order, but XLA's CPU
    backend fuses it into the surrounding elementwise loop instead of
    emitting a separate reduction (or dot) kernel per time step — measured
    1.3x faster on the mountain car rollout.
    """
    while x.shape[0] > 1:
        half = x.shape[0] // 2
        top = x[:half] + x[half:2 * half]
        x = top if x.shape[0] % 2 == 0 else jnp.concatenate([top, x[2 * half:]], axis=0)
    return x[0]


class BatchWeights(NamedTuple):
    """Weights of B policies with the batch axis last (see ``batch_major``)."""

    w1: tuple  # I arrays (H, B)
    b1: jax.Array  # (H, B)
    w2: tuple  # O arrays (H, B)
    b2: jax.Array  # (O, B)

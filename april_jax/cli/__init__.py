"""The ``april`` console script."""

from april_jax.cli.main import main

__all__ = ["main"]

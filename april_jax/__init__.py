"""april-jax: active preference-based reinforcement learning (APRIL) in JAX."""

__version__ = "0.1.0"

__all__: list[str] = ["__version__"]

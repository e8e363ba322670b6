"""Why more answers can hurt APRIL: the champion's shown value, wrong promotions, their survival.

    python benchmarks/studies/diagnosis.py [--runs 21] [--iterations 40] [--settings ...]

A thin command line over :mod:`april_jax.studies.diagnosis` (its docstring
is the usage).
"""

import sys

from april_jax.studies.diagnosis import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

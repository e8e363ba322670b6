"""APRIL with a fallible expert: answers flipped with probability p, Boltzmann, B-Pref.

    python benchmarks/studies/robustness.py [--runs 101] [--flips 0 0.1 0.2] ...

A thin command line over :mod:`april_jax.studies.robustness` (its docstring
is the usage); ``april reproduce --all`` runs the same study.
"""

import sys

from april_jax.studies.robustness import main

__all__ = ["main"]

if __name__ == "__main__":
    main(sys.argv[1:])

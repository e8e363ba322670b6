"""Issue 28's remedies against the paper's rule, on paired seeds, counted in answers.

    python benchmarks/studies/remedies.py [--runs 21] [--iterations 40] [--settings ...]
        [--variants paper expected evidence expected+evidence] [--resume]

A thin command line over :mod:`april_jax.studies.remedies` (its docstring is
the usage).
"""

import sys

from april_jax.studies.remedies import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

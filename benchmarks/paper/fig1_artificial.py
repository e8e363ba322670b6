"""Fig. 1 of the paper: the artificial active-ranking study.

    python benchmarks/paper/fig1_artificial.py [--dims 10 20 50 100] [--runs 101] ...

A thin command line over :mod:`april_jax.studies.artificial` (its docstring
is the usage); ``april reproduce --all`` runs the same study.
"""

import sys

from april_jax.studies.artificial import main

__all__ = ["main"]

if __name__ == "__main__":
    main(sys.argv[1:], host_devices=True)

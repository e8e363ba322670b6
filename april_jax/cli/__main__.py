"""``python -m april_jax.cli``: the ``april`` console script."""

import sys

from april_jax.cli.main import main

sys.exit(main())

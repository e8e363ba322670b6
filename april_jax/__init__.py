"""april-jax: active preference-based reinforcement learning (APRIL) in JAX.

Akrour, Schoenauer and Sebag, "APRIL: Active Preference-learning based
Reinforcement Learning", ECML PKDD 2012.

This module is the contract: what it exports is the public API, documented in
``docs/usage.md``; the layout behind it is ``docs/architecture.md``:

* :mod:`april_jax.core`    — policy, rollouts, sensorimotor clusters and behaviour
  vectors, the true-performance evaluation, the self-training ES, the key streams;
* :mod:`april_jax.ranking` — the archive, the RankSVM (one algorithm per file),
  AEUS / EUBO / Thompson, the Bayesian posterior, the version space of Fig. 1;
* :mod:`april_jax.methods` — the APRIL loop, every expert and teacher, IRL and its
  reference policies, the CMA-ES and one-bit baselines;
* :mod:`april_jax.driver`  — ``run``/``drive``: batched runs, devices, processes,
  checkpoints, progress;
* :mod:`april_jax.person`  — a person as the expert: log, session, terminal, replay, web page;
* :mod:`april_jax.studies` — what ``april reproduce`` runs: tidy results, tables, figures;
* :mod:`april_jax.cli`     — the ``april`` console script.

    >>> import april_jax, envs
    >>> env, params = envs.make("mountain_car")
    >>> res = april_jax.run(env, key=0, runs=2, iterations=3)
    >>> res.value.shape        # (runs, iterations): steps to the top, lower is better
    (2, 3)

Environments live in the sibling package ``envs`` (``envs.make(name, **options)``).
"""

from april_jax import core, methods, ranking
from april_jax.core.es import ESConfig
from april_jax.core.policy import BatchWeights, MLPPolicy, MLPWeights
from april_jax.core.rollout import Trajectory, rollout, rollout_jit
from april_jax.driver import Results, drive, run, use_compile_cache, use_host_devices
from april_jax.methods import experts
from april_jax.methods.cmaes import CMAESMethod
from april_jax.methods.experts import (
                                       EQUAL,
                                       NO,
                                       SKIP,
                                       YES,
                                       BoltzmannExpert,
                                       EmulatedExpert,
                                       Equal,
                                       Mistake,
                                       Myopic,
                                       NoisyExpert,
                                       Rational,
                                       SimTeacher,
                                       Skip,
)
from april_jax.methods.irl import IRLConfig, IRLMethod
from april_jax.methods.loop import APRILConfig, APRILMethod, APRILState, Proposal
from april_jax.methods.onebit import OneBitMethod
from april_jax.ranking.ranksvm import SolverConfig

__version__ = "0.1.0"

__all__ = [
    # running APRIL
    "run", "drive", "Results", "use_compile_cache", "use_host_devices",
    # the method and its configuration
    "APRILConfig", "APRILMethod", "APRILState", "Proposal", "ESConfig", "SolverConfig",
    # the experts and teachers (every one in april_jax.methods.experts)
    "experts", "YES", "NO", "EQUAL", "SKIP",
    "EmulatedExpert", "NoisyExpert", "BoltzmannExpert",
    "SimTeacher", "Equal", "Skip", "Myopic", "Mistake", "Rational",
    # the baselines
    "IRLConfig", "IRLMethod", "CMAESMethod", "OneBitMethod",
    # building blocks
    "MLPPolicy", "MLPWeights", "BatchWeights", "Trajectory", "rollout", "rollout_jit",
    # the subpackages
    "core", "ranking", "methods",
    "__version__",
]

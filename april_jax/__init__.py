"""april-jax: active preference-based reinforcement learning (APRIL) in JAX.

Akrour, Schoenauer and Sebag, "APRIL: Active Preference-learning based
Reinforcement Learning", ECML PKDD 2012. The modules follow the paper:

* ``policy``    — the one-hidden-layer tanh network over a flat parameter vector;
* ``rollout``   — batched trajectories (P policies x K trajectories x T steps);
* ``behaviour`` — epsilon-means sensorimotor clusters and behaviour vectors;
* ``ranksvm``   — the RankSVM dual solver and the AEUS pair;
* ``archive``   — demonstrations, ranking constraints, the best so far;
* ``criteria``  — AEUS (Eq. (ct)) and the greedy utility;
* ``version_space`` — hit-and-run sampling, eEUS, Random, Max-Coord (Fig. 1);
* ``es``        — the self-training (1+λ)-ES;
* ``evaluate``  — the true performance the studies record;
* ``loop``      — the APRIL iteration, batched over runs; experts;
* ``driver``    — the Python outer loop: ``run``/``drive``, checkpoints, progress;
* ``irl``, ``reference``, ``cmaes`` — the baselines (SPEC §6);
* ``studies``, ``report`` — Fig. 2 / Fig. 3 and the swarm study, tidy CSVs,
  tables, figures;
* ``swarm_views`` — the swarm's robot paths as a PNG grid and a GIF;
* ``teachers``  — B-Pref's simulated teachers (SimTeacher, Equal, Skip, ...).
* ``interactive`` — a person as the expert: session, JSON Lines log, replay.

    >>> import april_jax, envs
    >>> env, params = envs.make("mountain_car")
    >>> res = april_jax.run(env, key=0, runs=8, iterations=20)
    >>> res.value.shape        # (runs, iterations): steps to the top, lower is better
    (8, 20)

Environments live in the sibling package ``envs`` (``envs.make(name, **options)``:
``mountain_car``, ``cancer``, ``swarm``).
"""

from april_jax.ranking import archive
from april_jax.core import behaviour
from april_jax.methods import cmaes
from april_jax.ranking import criteria
from april_jax.core import es
from april_jax.core import evaluate
from april_jax.methods import irl
from april_jax.methods import loop
from april_jax.ranking import ranksvm
from april_jax.methods import reference
from april_jax.driver import Results, drive, run, use_compile_cache, use_host_devices
from april_jax.methods.loop import APRILConfig, APRILMethod
from april_jax.methods.experts import (BoltzmannExpert, EmulatedExpert, Equal, Mistake, Myopic,
                                       NoisyExpert, Rational, SimTeacher, Skip)
from april_jax.core.policy import BatchWeights, MLPPolicy, MLPWeights
from april_jax.core.rollout import Trajectory, rollout, rollout_jit

__version__ = "0.1.0"

__all__ = [
    "APRILConfig",
    "APRILMethod",
    "BoltzmannExpert",
    "EmulatedExpert",
    "NoisyExpert",
    "SimTeacher",
    "Equal",
    "Skip",
    "Myopic",
    "Mistake",
    "Rational",
    "teachers",
    "Results",
    "drive",
    "cmaes",
    "es",
    "evaluate",
    "irl",
    "reference",
    "loop",
    "run",
    "BatchWeights",
    "MLPPolicy",
    "MLPWeights",
    "Trajectory",
    "__version__",
    "archive",
    "behaviour",
    "criteria",
    "ranksvm",
    "rollout",
    "rollout_jit",
    "use_compile_cache",
    "use_host_devices",
]

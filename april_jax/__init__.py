"""april-jax: active preference-based reinforcement learning (APRIL) in JAX.

Akrour, Schoenauer and Sebag, "APRIL: Active Preference-learning based
Reinforcement Learning", ECML PKDD 2012. The modules follow the paper:

* ``policy``    — the one-hidden-layer tanh network over a flat parameter vector;
* ``rollout``   — batched trajectories (P policies x K trajectories x T steps);
* ``behaviour`` — epsilon-means sensorimotor clusters and behaviour vectors;
* ``ranksvm``   — the RankSVM dual solver and the AEUS pair;
* ``archive``   — demonstrations, ranking constraints, the best so far;
* ``criteria``  — AEUS (Eq. (ct)) and the greedy utility;
* ``version_space`` — hit-and-run sampling, eEUS, Random, Max-Coord (Fig. 1).

Environments live in the sibling package ``envs`` (``envs.make(name)``).
"""

from april_jax import archive, behaviour, criteria, ranksvm
from april_jax.policy import BatchWeights, MLPPolicy, MLPWeights
from april_jax.rollout import Trajectory, rollout, rollout_jit

__version__ = "0.1.0"

__all__ = [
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
]

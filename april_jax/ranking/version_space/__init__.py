"""Version-space sampling and the baselines of the artificial ranking study (Fig. 1).

The version space ``V = {‖w‖ ≤ 1, ⟨w, d_i⟩ ≥ 0}`` holds the utilities consistent
with the expert's answers so far. The study estimates the expected utility of
selection on samples of ``V`` (eEUS) and compares it with AEUS and two simple
query strategies. One algorithm per module:

* :mod:`.geometry` — the constraints and their masking, :func:`uniform_ball`;
* :mod:`.hit_and_run` — :func:`hit_and_run`, parallel chains on ``V``;
* :mod:`.max_margin` — :func:`max_margin_direction`, a strictly feasible point;
* :mod:`.sampler` — :func:`restart_points` (warm starts) and
  :func:`sample_version_space`, one iteration of the study;
* :mod:`.eeus` — :func:`eeus` and :func:`select_eeus`;
* :mod:`.baselines` — :func:`select_random` and :func:`select_max_coord`.

Every selection rule excludes the points already queried and returns ``-1``
when none is left. Everything handles *one* run; batch runs with ``jax.vmap``
or ``jax.lax.map``. Shapes and static settings are validated eagerly with
``ValueError``; nothing raises inside ``jit``.

References:
  Akrour, Schoenauer & Sebag (2012), section "Validation of the approximate
  expected utility of selection" (Fig. 1); ``docs/design.md`` §6;
  ``docs/fig1.md``.
"""

from april_jax.ranking.version_space.baselines import select_max_coord, select_random
from april_jax.ranking.version_space.eeus import DEFAULT_CHUNK, eeus, select_eeus
from april_jax.ranking.version_space.geometry import uniform_ball
from april_jax.ranking.version_space.hit_and_run import DIRECTIONS, HitAndRunResult, hit_and_run
from april_jax.ranking.version_space.max_margin import MaxMargin, max_margin_direction
from april_jax.ranking.version_space.sampler import (
    FALLBACK_RADIUS,
    Restart,
    SamplerConfig,
    VersionSpaceSample,
    restart_points,
    sample_version_space,
)

__all__ = [
    "DEFAULT_CHUNK",
    "DIRECTIONS",
    "FALLBACK_RADIUS",
    "HitAndRunResult",
    "MaxMargin",
    "Restart",
    "SamplerConfig",
    "VersionSpaceSample",
    "eeus",
    "hit_and_run",
    "max_margin_direction",
    "restart_points",
    "sample_version_space",
    "select_eeus",
    "select_max_coord",
    "select_random",
    "uniform_ball",
]

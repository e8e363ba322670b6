"""The configuration of an APRIL run: :class:`APRILConfig` and the named choices
of its rules (criterion, best, equal).

The loop that reads it is :mod:`april_jax.methods.loop`; the design behind each
default is docs/design.md §1–§4.
"""

from __future__ import annotations

import dataclasses

from april_jax._checks import check_bool, check_choice, check_real
from april_jax._checks import check_int as _int
from april_jax.core.clusters import DEFAULT_CAPACITY, DEFAULT_EPS
from april_jax.core.es import ESConfig
from april_jax.methods.champion import BAYES_FACTOR
from april_jax.ranking import ranksvm

__all__ = ["APRILConfig", "BEST_RULES", "CHAMPION_RULES", "CRITERIA", "EQUAL_RULES",
           "PROMOTION_RULES"]

CRITERIA = ("aeus", "eubo", "thompson", "utility")
"""Self-training criteria: AEUS (the paper), EUBO or Thompson sampling on a Laplace
posterior (issue 21, :mod:`april_jax.ranking.bayes`), or the plain utility J_t (PPL, the ablation)."""

EQUAL_RULES = ("skip", "tie")
"""What APRIL does with an "equal" answer (``APRILConfig.equal``): nothing, like a
skip (the default), or a tie, both orders as RankSVM constraints."""


BEST_RULES = ("last_winner", "utility", "expected", "posterior", "confident")
"""Which demonstration is the best (``APRILConfig.best``, :mod:`april_jax.methods.champion`):
the last one the expert preferred (the paper, docs/design.md §1), the archived one of
highest learned utility, the archived policy of highest learned utility of its *mean*
behaviour over fresh rollouts, that utility the RankSVM's (``"expected"``) or a
posterior's that weighs every answer under an inferred noise level (``"posterior"``), or
the last winner unless that posterior is confident another policy is better
(``"confident"``) (issue 28, docs/design.md §1 "Remedies for a noisy world")."""

CHAMPION_RULES = ("stored", "fresh")
"""What the expert compares a new demonstration with (``APRILConfig.champion``): the best's
stored demonstration (the paper), or a fresh rollout of the best policy under the new
demonstration's key (issue 28, docs/design.md §1 "Remedies for a noisy world")."""

PROMOTION_RULES = ("answer", "evidence", "surprise")
"""When an answer is taken (``APRILConfig.promotion``): at once (the paper); a "yes" once
the answers on the pair make it probable under an inferred flip rate (``"evidence"``); or
at once unless the posterior finds it improbable, then by two votes (``"surprise"``)
(issue 28, docs/design.md §1 "Remedies for a noisy world")."""


# --------------------------------------------------------------------------
# Configuration and state
# --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class APRILConfig:
    """Settings of an APRIL run (hashable: a static jit argument).

    Defaults follow docs/design.md §2–§4; the measurements behind the
    defaults that are this project's choice are in docs/deviations.md
    ("Measurements behind the defaults").

    Attributes:
      es: the self-training (1+λ)-ES (budget 200, λ = 10, 1 restart; σ0 by the
        policy's dimension, 0.5 on mountain car and 5.36 on cancer).
      criterion: ``"aeus"`` (the paper), ``"eubo"``, ``"thompson"`` or
        ``"utility"`` (greedy J_t, ablation). ``"eubo"`` and ``"thompson"``
        fit :func:`april_jax.ranking.bayes.laplace` (its default settings) to the
        archive once per query: ``"eubo"`` ranks candidates by
        ``EUBOValue.log_improvement``, the log of EUBO minus its
        candidate-independent part (the same order as EUBO, without float
        underflow far below the best; the recorded ``fitness`` is in these
        units); ``"thompson"`` by ``⟨w̃, u⟩`` for one posterior draw per run
        per query, shared by the whole self-training search. Its key is
        the query's ``draw`` stream (:func:`april_jax.core.keys.streams`),
        so it is fixed within a search, differs between runs and
        queries (a skip included), and is reproduced by the same seed.
      C: RankSVM soft-margin weight (100).
      eps: ε of the sensorimotor clusters (0.5).
      num_trajectories: K per self-training candidate; None = 11 for a
        stochastic env, 1 for a deterministic one (docs/design.md §3).
      cluster_capacity: K_max, the archive's shared clusters (128).
      private_capacity: private cluster slots per candidate trajectory; None =
        ``min(64, horizon)``.
      eval_rollouts: rollouts of the recorded true performance; None = 100 on
        a stochastic env, 1 otherwise (docs/design.md §5).
      solver: the RankSVM solver's static settings
        (:class:`april_jax.ranking.ranksvm.SolverConfig`). The loop's default
        gives up FISTA on a problem whose duality gap has not halved in 500
        steps (``patience``; the solver's own default is 4000) and hands it to
        the exact active-set finish (``finish_rounds``). Solves left
        unconverged are counted (``unconverged`` in
        :meth:`APRILMethod.health` and the results' health CSV).
      aeus_chunk, aeus_method: how AEUS batches its problems (see
        :func:`april_jax.ranking.criteria.aeus`); the work queue (default) keeps one
        slow problem from holding up a whole chunk.
      aeus_dedup: solve each distinct candidate behaviour vector once (same
        values; see :func:`april_jax.ranking.criteria.aeus`).
      aeus_warm: the pair problems' warm start, ``"archive"`` (default:
        FISTA from the archive's solution) or ``"path"`` (the active-set
        path, then FISTA where its point fails the gap test; with
        ``aeus_method="queue"``). Same values up to the solver's tolerance.
      aeus_runs: ``"map"`` (default): the runs' RankSVM problems are solved
        one run after the other (``lax.map``), each run's work queue alone;
        ``"vmap"``: all runs' queues in one batched loop, which runs until
        the slowest problem of any run stops. Same values.
      terminal_cluster: behaviour vectors normalised over the horizon, with
        the steps after death or the goal in one reserved cluster (the
        ablation of docs/design.md §5;
        :func:`april_jax.ranking.archive.with_terminal`).
      common_random_numbers: the candidates of one self-training call share
        their K trajectory keys (the same deaths and noise for every
        candidate of a fitness call); off by default.
      best: which demonstration is the best, compared with each new one and
        the start of self-training: ``"last_winner"`` (the paper: a
        demonstration the expert prefers becomes the best) or ``"utility"``
        (after every answer, the archived demonstration of highest learned
        utility ⟨w, u⟩, :func:`april_jax.ranking.archive.utility_best`, so the
        RankSVM's soft margin can outvote a single wrong answer), ``"expected"``,
        ``"posterior"`` or ``"confident"`` (:data:`BEST_RULES`,
        :func:`april_jax.methods.champion.choose`: the archived policies' mean
        behaviour over ``best_rollouts`` fresh rollouts scored by the RankSVM's w, by
        the mean of the Laplace posterior at the lowest temperature whose evidence is
        within ``bayes_factor`` of the highest
        (:func:`april_jax.ranking.bayes.fit_temperature`), or the last winner unless
        that posterior puts another policy ahead with probability ``≥ 1 −
        promotion_alpha``).
      equal: what an "equal" answer (:data:`~april_jax.methods.experts.EQUAL`, from a teacher with an
        ``equal`` threshold or a person's ``e``) does: ``"skip"`` (default: no
        constraint, the demonstration is not archived, like a skip) or
        ``"tie"`` (the demonstration is archived with both orders against the
        best as constraints, ``u_new ≻ u_best`` and ``u_best ≻ u_new``, whose
        hinges together are flat while ``|⟨w, u_new − u_best⟩| ≤ 1`` and push
        the utility difference back inside that band; the archive gets room
        for two constraints per query). A skip (:data:`~april_jax.methods.experts.SKIP`) never adds anything.
      best_rollouts: with ``best="expected"`` (or ``"posterior"``, ``"confident"``), the rollouts of each archived
        policy whose mean behaviour vector is scored; None = ``num_trajectories``
        (11 on a stochastic env, 1 on a deterministic one).
      champion: ``"stored"`` (the paper: each new demonstration is compared
        with the best's stored demonstration) or ``"fresh"``: every query
        also rolls the best policy out again with the new demonstration's key
        (common random numbers: the same start and noise draws), the expert
        compares the two fresh trajectories, and both join the archive (the
        champion's as a new row of the same θ, which becomes the best's row,
        :func:`april_jax.ranking.archive.redemonstrate_best`), so the
        constraint is between the two trajectories shown. The archive has
        room for ``2 · queries + 1`` demonstrations. A person is shown two
        new trajectories per answer; the terminal and web sessions do not
        offer it yet.
      promotion: ``"answer"`` (the paper: one "yes" promotes the new
        demonstration) or ``"evidence"``: a "yes" is asked again, on the same
        pair, until the answers make ``P(new ≻ best | answers) ≥ 1 −
        promotion_alpha`` (promoted, the constraint ``u_new ≻ u_best``) or
        ``< 1/2`` (not promoted, ``u_best ≻ u_new``), at most ``max_asks``
        answers (undecided: nothing archived, like a skip). The flip rate ε of
        that posterior is inferred from the run's own re-asked pairs (a grid
        posterior, uniform prior on (0, 1/2)), never set per env. A "no" is
        taken at once. Every answer counts: the step's ``Performance.extras``
        carry ``answers``, the run's answers so far. Needs an expert the loop
        can ask again (the batched ``step``; :meth:`APRILMethod.update` takes
        the answers as an (R, max_asks) array).
        ``"surprise"`` (:mod:`april_jax.methods.reask`): the first answer is
        taken unless the fitted posterior of ``best="posterior"`` (before the
        answer) gives it a probability σ(⟨μ, d⟩ / s) below ``promotion_alpha``;
        a surprising "yes" or "no" is asked again until one of them has two
        votes (at most ``max_asks`` answers; undecided: nothing archived). Every
        answer counts, as under ``"evidence"``.
      promotion_alpha: the evidence rule's α, the surprise rule's, and ``best="confident"``'s,
        in (0, 1/2) (0.1).
      max_asks: the evidence and surprise rules' most answers per query, an integer >= 2 (3).
      bayes_factor: ``best="posterior"`` and ``"confident"`` fit the posterior at the
        lowest temperature whose evidence is within this factor of the highest, a real
        number >= 1 (3: "barely worth mentioning" on Jeffreys' scale;
        :func:`april_jax.ranking.bayes.fit_temperature`).
      optimizer: ``"es"`` (the (1+λ)-ES of ``es``, docs/design.md §4) or
        ``"cmaes"`` (the ablation of docs/design.md §4: CMA-ES with its default
        λ and σ0 = ``es.sigma0``, started at the best demonstration's θ,
        ``es.budget // λ`` generations ranked by AEUS; the proposal is the
        best candidate it evaluated).

    Raises:
      TypeError: a setting of the wrong type (a bool or a string for a
        number, a number for a bool, ``es`` or ``solver`` not their config).
      ValueError: a setting out of its range or not one of its named choices.

    References:
      Akrour, Schoenauer & Sebag (2012), APRIL: paper §2.2 (the loop, problem
      (P)) and §3.2 (AEUS, Eq. (ct)); docs/design.md §1–§4;
      docs/deviations.md.
    """

    es: ESConfig = ESConfig()
    criterion: str = "aeus"
    C: float = 100.0
    eps: float = DEFAULT_EPS
    num_trajectories: int | None = None
    cluster_capacity: int = DEFAULT_CAPACITY
    private_capacity: int | None = None
    eval_rollouts: int | None = None
    solver: ranksvm.SolverConfig = ranksvm.SolverConfig(patience=500)
    aeus_chunk: int = 44
    aeus_method: str = "queue"
    aeus_dedup: bool = True
    aeus_warm: str = "archive"
    aeus_runs: str = "map"
    terminal_cluster: bool = False
    common_random_numbers: bool = False
    optimizer: str = "es"
    best: str = "last_winner"
    equal: str = "skip"
    best_rollouts: int | None = None
    champion: str = "stored"
    promotion: str = "answer"
    promotion_alpha: float = 0.1
    max_asks: int = 3
    bayes_factor: float = BAYES_FACTOR

    def __post_init__(self):
        where = "APRILConfig"
        if not isinstance(self.es, ESConfig):
            raise TypeError(f"{where}: es must be an ESConfig, got {self.es!r}")
        if not isinstance(self.solver, ranksvm.SolverConfig):
            raise TypeError(f"{where}: solver must be a ranksvm.SolverConfig, got {self.solver!r}")
        for name in ("C", "eps"):
            check_real(name, getattr(self, name), where, low=0.0, high=float("inf"),
                       low_open=True, high_open=True)
        _int("num_trajectories", self.num_trajectories, 1, where, allow_none=True)
        _int("cluster_capacity", self.cluster_capacity, 1, where)
        _int("private_capacity", self.private_capacity, 1, where, allow_none=True)
        _int("eval_rollouts", self.eval_rollouts, 1, where, allow_none=True)
        _int("aeus_chunk", self.aeus_chunk, 1, where)
        _int("best_rollouts", self.best_rollouts, 1, where, allow_none=True)
        _int("max_asks", self.max_asks, 2, where)
        check_real("promotion_alpha", self.promotion_alpha, where, low=0.0, high=0.5,
                   low_open=True, high_open=True)
        check_real("bayes_factor", self.bayes_factor, where, low=1.0, high=float("inf"),
                   high_open=True)
        for name in ("aeus_dedup", "terminal_cluster", "common_random_numbers"):
            check_bool(name, getattr(self, name), where)
        for name, choices in (("criterion", CRITERIA), ("best", BEST_RULES),
                              ("equal", EQUAL_RULES), ("promotion", PROMOTION_RULES),
                              ("champion", CHAMPION_RULES), ("optimizer", ("es", "cmaes")),
                              ("aeus_runs", ("map", "vmap")), ("aeus_method", ("chunked", "queue")),
                              ("aeus_warm", ranksvm.WARM_STARTS)):
            check_choice(name, getattr(self, name), choices, where)

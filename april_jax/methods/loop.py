"""The APRIL loop (docs/design.md §1): self-training, demonstration, ranking, record.

One iteration of one run, with archive ``A`` (best demonstration ``u_best``):

1. **Self-training** — :func:`april_jax.core.es.one_plus_lambda_batch` searches the
   policy space for the θ of maximal AEUS (docs/design.md §3) against ``A``: each
   candidate is rolled out K times (11 on a stochastic env, 1 otherwise), its
   trajectories are assigned to ``A``'s clusters (new ones are private to the
   candidate) and scored with :func:`april_jax.ranking.criteria.aeus`. The simulator
   and the archive only: the expert is not consulted.
2. **Demonstration** — the chosen θ is run once with a fresh key; its
   trajectory's behaviour vector and new clusters join the archive.
3. **Ranking** — the expert answers "is it better than the best so far?";
   :func:`april_jax.ranking.archive.demonstrate` adds the constraint (none for a
   duplicate of the best, docs/design.md §4) and re-solves the archive's RankSVM.
4. **Record** — the true performance of the best demonstration's policy
   (:func:`april_jax.core.evaluate.evaluate`, one fixed evaluation key per run).

Iteration 0 (:meth:`APRILMethod.init`) demonstrates θ ~ N(0, I).

The method is a frozen, hashable description (a static jit argument) with a
pure ``init``/``step`` pair whose state carries a leading run axis R on every
leaf: one jitted ``step`` advances all R runs by one query (vmap over runs),
and the Python driver (:mod:`april_jax.driver`) loops, checkpoints and shows
progress. Run r's key is ``split(key, R)[r]``, so its result does not depend on
how many runs share the batch.

An expert that cannot run under jit (a person at the terminal) uses the same
step split in two: :meth:`APRILMethod.propose` (1–2, jitted), the answer from
Python, then :meth:`APRILMethod.update` (3–4, jitted).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from april_jax._checks import check_int as _int
from april_jax._checks import pytree_dataclass
from april_jax.core import keys as keys_lib
from april_jax.core.behaviour import Behaviour, commit
from april_jax.core.behaviour import behaviour_batch_unchecked as _behaviour_batch_jit
from april_jax.core.behaviour import behaviour_unchecked as _behaviour_jit
from april_jax.core.clusters import default_private_capacity
from april_jax.core.es import one_plus_lambda_batch
from april_jax.core.evaluate import Performance, default_eval_rollouts, evaluate
from april_jax.core.policy import MLPPolicy
from april_jax.core.rollout import check_env, rollout_jit
from april_jax.methods import champion as champion_lib
from april_jax.methods import evidence, reask, selftraining
from april_jax.methods.config import BEST_RULES, CHAMPION_RULES, CRITERIA, EQUAL_RULES, PROMOTION_RULES, APRILConfig
from april_jax.methods.experts import EQUAL, SKIP, YES, EmulatedExpert, answer_code, check_answers, check_expert
from april_jax.methods.selftraining import nonfinite_count
from april_jax.ranking import archive as archive_lib
from april_jax.ranking import bayes

__all__ = [
    "APRILConfig",
    "APRILMethod",
    "APRILState",
    "Proposal",
    "BEST_RULES",
    "CHAMPION_RULES",
    "CRITERIA",
    "EQUAL_RULES",
    "PROMOTION_RULES",
]

@pytree_dataclass
class APRILState:
    """The state of R runs (every leaf has a leading run axis R).

    Attributes:
      archive: each run's :class:`~april_jax.ranking.archive.Archive`.
      best_outcome: the env outcome of each run's best demonstration (what
        the expert compares a new demonstration with).
      outcomes: the env outcome of every demonstration, (R, N, ...) per leaf
        (rows ``≥`` the archive's count are zero): with ``best="utility"``
        an older demonstration can become the best again.
      key: each run's PRNG key (split every iteration).
      eval_key: each run's fixed key of the recorded evaluation.
      queries: () per run, queries asked so far.
      fitness: AEUS (or J_t) of the last demonstrated θ in self-training.
      sigma: (chains,) final step sizes of the last self-training.
      unconverged: RankSVM solves of AEUS that hit their cap, summed.
      nonfinite: trajectories (self-training candidates' and demonstrations')
        with a non-finite sensorimotor value on a valid step, summed.
      answers: () per run, the expert's answers so far (the queries, unless
        ``promotion="evidence"`` asked a pair again).
      flip_loglik: (G,) per run, the log-likelihood of each flip rate of
        :data:`april_jax.methods.evidence.FLIP_GRID` given the run's re-asked pairs (``promotion="evidence"``;
        zeros otherwise).
    """

    archive: archive_lib.Archive
    best_outcome: Any
    outcomes: Any
    key: jax.Array
    eval_key: jax.Array
    queries: jax.Array
    fitness: jax.Array
    sigma: jax.Array
    unconverged: jax.Array
    nonfinite: jax.Array
    answers: jax.Array
    flip_loglik: jax.Array


class Proposal(NamedTuple):
    """Steps 1–2 of an iteration (leading run axis R): what the expert is shown.

    Attributes:
      theta: (n,) the demonstrated policy's parameters.
      behaviour: its trajectory's :class:`~april_jax.core.behaviour.Behaviour`.
      outcome: its env outcome (what an emulated expert compares).
      trajectory_sm, trajectory_valid: (T, S), (T,) the trajectory itself, for
        a person to look at.
      fitness, sigma, unconverged, nonfinite: self-training diagnostics
        (``nonfinite`` counts the demonstration too).
      chain: () int32, the ES chain the proposal came from (0: started from
        the best demonstration, ≥ 1: a restart from θ ~ N(0, I)).
      key: the run's key after this iteration.
      champion_behaviour, champion_outcome, champion_sm, champion_valid: with
        ``champion="fresh"``, the best policy's fresh trajectory under the
        demonstration's key (what the expert compares with); None otherwise.
        ``behaviour`` is then placed among the clusters the champion's
        trajectory extends.
    """

    theta: jax.Array
    behaviour: Behaviour
    outcome: Any
    trajectory_sm: jax.Array
    trajectory_valid: jax.Array
    fitness: jax.Array
    sigma: jax.Array
    unconverged: jax.Array
    chain: jax.Array
    key: jax.Array
    nonfinite: jax.Array
    champion_behaviour: Any = None
    champion_outcome: Any = None
    champion_sm: Any = None
    champion_valid: Any = None


def _index0(tree):
    return jax.tree.map(lambda x: x[0, 0], tree)


@dataclasses.dataclass(frozen=True)
class APRILMethod:
    """APRIL on one env for a fixed number of queries (hashable, static).

    Attributes:
      env: an env following the ``envs`` contract.
      policy: the policy network (``MLPPolicy.for_env(env)``).
      queries: the number of queries the archive has room for (its capacity
        is ``queries + 1`` demonstrations; static).
      config: :class:`APRILConfig`.
      expert: a jittable, hashable expert ``expert(key, new_outcome,
        best_outcome)`` returning a bool or an int32 answer code
        (:mod:`april_jax.methods.experts`: ``YES``, ``NO``, ``EQUAL``,
        ``SKIP``); default :class:`~april_jax.methods.experts.EmulatedExpert`
        of ``env``. Its answer is checked once, on shapes, by :meth:`init`.

    Raises:
      TypeError: ``env`` not an environment, ``policy`` not an
        :class:`MLPPolicy`, ``config`` not an :class:`APRILConfig`, ``expert``
        not an expert (:func:`~april_jax.methods.experts.check_expert`).
      ValueError: ``queries`` not an integer >= 1; the policy's inputs do not
        match the env.
    """

    env: Any
    policy: MLPPolicy
    queries: int
    config: APRILConfig = APRILConfig()
    expert: Any = None
    points_per_step = 1
    name = "APRIL"

    def __post_init__(self):
        where = "APRILMethod"
        check_env(self.env, where)
        if not isinstance(self.policy, MLPPolicy):
            raise TypeError(f"{where}: policy must be an MLPPolicy (MLPPolicy.for_env(env)), "
                            f"got {type(self.policy).__name__}")
        _int("queries", self.queries, 1, where)
        if not isinstance(self.config, APRILConfig):
            raise TypeError(f"{where}: config must be an APRILConfig, got {self.config!r}")
        if self.expert is None:
            object.__setattr__(self, "expert", EmulatedExpert(self.env))
        check_expert(self.expert, where)
        if self.policy.num_inputs != self.env.obs_dim:
            raise ValueError(
                f"APRILMethod: policy has {self.policy.num_inputs} inputs, env "
                f"{self.env.name!r} has obs_dim {self.env.obs_dim}")

    # ----- derived static settings

    @property
    def max_points(self) -> int:
        """The most queries a run can record: the archive's room (``queries``)."""
        return self.queries

    @property
    def num_trajectories(self) -> int:
        k = self.config.num_trajectories
        return k if k is not None else (11 if self.env.stochastic else 1)

    @property
    def capacity(self) -> int:
        """The archive's demonstrations: ``queries + 1``, or ``2 · queries + 1`` with a fresh
        champion (two trajectories per query)."""
        return (2 if self.config.champion == "fresh" else 1) * self.queries + 1

    @property
    def best_rollouts(self) -> int:
        """The rollouts per archived policy of ``best="expected"``."""
        k = self.config.best_rollouts
        return k if k is not None else self.num_trajectories

    @property
    def asks(self) -> int:
        """The most answers one query takes: ``max_asks`` under ``promotion="evidence"`` or
        ``"surprise"``, else 1."""
        return self.config.max_asks if self.config.promotion != "answer" else 1

    @property
    def eval_rollouts(self) -> int:
        n = self.config.eval_rollouts
        return n if n is not None else default_eval_rollouts(self.env)

    def private_capacity(self, params) -> int:
        p = self.config.private_capacity
        return p if p is not None else default_private_capacity(self.env.horizon(params))

    def _terminal_horizon(self, params):
        return self.env.horizon(params) if self.config.terminal_cluster else None

    # ----- one run, unbatched

    def behaviour(self, clusters, sm, valid, params, batched):
        """Trajectories' behaviour among ``clusters`` (ε = ``config.eps``; new clusters
        private, :meth:`private_capacity`): (T, S) ``sm`` or, ``batched``, (K, T, S)."""
        eps = jnp.float32(self.config.eps)
        fn = _behaviour_batch_jit if batched else _behaviour_jit
        return fn(clusters.centres, clusters.count, sm, valid, eps,
                  private_capacity=self.private_capacity(params), method="fast")

    def demonstrate(self, clusters, theta, key, params):
        """Run θ once (one run, unbatched) and place its trajectory among ``clusters``.

        Args:
          clusters: the run's archive clusters.
          theta: (n,) the policy.
          key: the demonstration's key.
          params: the env's params.

        Returns:
          ``(behaviour, outcome, sensorimotor (T, S), valid (T,))``.
        """
        traj = rollout_jit(self.env, self.policy, theta[None, :], key, params, 1, False, None)
        sm, valid = traj.sensorimotor[0, 0], traj.valid[0, 0]
        beh = self.behaviour(clusters, sm, valid, params, batched=False)
        return beh, _index0(traj.outcome), sm, valid

    def _init_one(self, key, params):
        k_theta, k_demo, k_eval, k_run = keys_lib.start(key)
        env = self.env
        rows = 2 * self.queries if self.config.equal == "tie" else self.queries
        arch = archive_lib.init_archive(self.capacity, self.policy.num_params,
                                        self.config.cluster_capacity, env.sensorimotor_dim,
                                        terminal=self.config.terminal_cluster, rows=rows)
        theta = self.policy.init(k_theta)
        beh, outcome, sm, valid = self.demonstrate(arch.clusters, theta, k_demo, params)
        arch = archive_lib.demonstrate(arch, theta, beh, jnp.bool_(True), self.config.C,
                                       self.config.solver, self._terminal_horizon(params))
        chains = self.config.es.chains
        outcomes = jax.tree.map(
            lambda x: jnp.zeros((self.capacity,) + x.shape, x.dtype).at[0].set(x), outcome)
        return APRILState(
            archive=arch, best_outcome=outcome, outcomes=outcomes, key=k_run, eval_key=k_eval,
            queries=jnp.int32(0), fitness=jnp.float32(0.0),
            sigma=jnp.zeros((chains,), jnp.float32), unconverged=jnp.int32(0),
            nonfinite=nonfinite_count(sm, valid), answers=jnp.int32(0),
            flip_loglik=jnp.zeros(evidence.FLIP_GRID.shape, jnp.float32))

    def fitness(self, arch, params, draw_keys=None):
        """The batched self-training criterion of ``config.criterion``
        (:data:`april_jax.methods.selftraining.CRITERIA`).

        A subclass may wrap it (the person session's progress report does).

        Args:
          arch: the runs' batched archives.
          params: the env's params.
          draw_keys: (R,) each run's key of Thompson's posterior draw, fixed for the
            whole search (``criterion="thompson"`` only).

        Returns:
          ``fitness(thetas (R, M, n), keys (R,)) -> (values (R, M), aux (R, 2))``, aux
          the counts (unconverged solver problems, non-finite trajectories) per run.

        Raises:
          ValueError: ``criterion="thompson"`` without ``draw_keys``.
        """
        k = self.num_trajectories
        cfg = self.config
        crit = selftraining.CRITERIA[cfg.criterion]
        posterior = None
        if crit.posterior:
            # Once per query, outside the search: the posterior and (Thompson)
            # each run's draw key, fixed for the whole search.
            # One run at a time: a vmapped (batched) Cholesky inside shard_map can
            # stall on two host devices (as the eigendecomposition of CMA-ES did).
            posterior = jax.lax.map(bayes.laplace, arch.ranking)
        if crit.draw and draw_keys is None:
            raise ValueError(f"APRILMethod.fitness: criterion {cfg.criterion!r} needs draw_keys, "
                             "one key per run for the search's posterior draw")

        def fitness(thetas, keys):
            crn = cfg.common_random_numbers
            traj = jax.vmap(lambda th, kk: rollout_jit(self.env, self.policy, th, kk, params, k,
                                                       crn, None))(thetas, keys)
            beh = jax.vmap(lambda c, sm, v: self.behaviour(c, sm, v, params, batched=True))(
                arch.clusters, traj.sensorimotor, traj.valid)
            bad = jax.vmap(nonfinite_count)(traj.sensorimotor, traj.valid)  # (R,)
            u = beh.u
            if cfg.terminal_cluster:
                u = archive_lib.with_terminal(u, beh.n_valid, self.env.horizon(params),
                                              cfg.cluster_capacity)
            value, unconverged = crit.value(cfg, arch.ranking, u, posterior, draw_keys)
            return value, jnp.stack([unconverged, bad], -1)  # aux: (R, 2) counts

        return fitness

    def _propose_batch(self, state: APRILState, params) -> Proposal:
        arch = state.archive
        streams = jax.vmap(keys_lib.streams)(state.key)
        key, k_es, k_demo = streams.next, streams.es, streams.demo
        best = jax.vmap(lambda a: a.best_theta)(arch)
        draw_keys = None
        if self.config.criterion == "thompson":
            draw_keys = streams.draw
        fitness = self.fitness(arch, params, draw_keys)
        if self.config.optimizer == "cmaes":
            es = selftraining.cmaes_search(fitness, best, k_es, self.config.es)
        else:
            es = one_plus_lambda_batch(fitness, best, k_es, self.config.es, has_aux=True)
        demo = jax.vmap(self.demonstrate, in_axes=(0, 0, 0, None))
        clusters, champion = arch.clusters, {}
        if self.config.champion == "fresh":
            # The best again, with the demonstration's key: both meet the same noise.
            cb, co, csm, cv = demo(arch.clusters, best, k_demo, params)
            clusters = jax.vmap(lambda c, b: commit(c, b).clusters)(arch.clusters, cb)
            champion = {"champion_behaviour": cb, "champion_outcome": co, "champion_sm": csm,
                        "champion_valid": cv}
        beh, outcome, sm, valid = demo(clusters, es.theta, k_demo, params)
        bad = jax.vmap(nonfinite_count)(sm, valid)
        if champion:
            bad = bad + jax.vmap(nonfinite_count)(champion["champion_sm"], champion["champion_valid"])
        return Proposal(theta=es.theta, behaviour=beh, outcome=outcome, trajectory_sm=sm,
                        trajectory_valid=valid, fitness=es.fitness, sigma=es.sigma,
                        unconverged=es.aux[:, 0], chain=es.chain, key=key,
                        nonfinite=es.aux[:, 1] + bad, **champion)

    def expected_scores(self, arch, params, key):
        """The learned utility ``⟨w, ū⟩`` of each archived policy's mean behaviour ``ū`` over
        fresh rollouts that share their keys (one run; ``best="expected"``,
        :func:`april_jax.methods.champion.mean_behaviours`).

        Args:
          arch: one run's archive.
          params: the env's params.
          key: the query's ``score`` stream (:func:`april_jax.core.keys.streams`).

        Returns:
          (N,) scores, one per archive row (rows ``≥`` the count are scored
          too, from θ = 0; :func:`~april_jax.ranking.archive.scored_best` masks them).
        """
        return champion_lib.mean_behaviours(self, arch, params, key) @ archive_lib.weights(arch.ranking)

    def _update_one(self, state: APRILState, proposal: Proposal, answer, params):
        arch = state.archive
        tie = self.config.equal == "tie"
        fresh = self.config.champion == "fresh"
        shown = arch
        if fresh:  # the champion's fresh trajectory becomes the best's row first
            shown = archive_lib.redemonstrate_best(arch, proposal.champion_behaviour,
                                                   self._terminal_horizon(params))
        code, asked, flip_loglik = answer_code(answer), jnp.int32(1), state.flip_loglik
        if self.config.promotion == "evidence":
            code, asked, flip_loglik = evidence.decide(code, flip_loglik, self.config.promotion_alpha)
        elif self.config.promotion == "surprise":
            code, asked = reask.decide(code, reask.p_yes(shown, proposal.behaviour,
                                                         self._terminal_horizon(params),
                                                         self.config.bayes_factor),
                                       self.config.promotion_alpha)
        new_arch = archive_lib.demonstrate(shown, proposal.theta, proposal.behaviour,
                                           code == YES, self.config.C, self.config.solver,
                                           self._terminal_horizon(params),
                                           tie=(code == EQUAL) if tie else False)
        # No answer (a skip, or "equal" under equal="skip"): the demonstration
        # is not archived; the query is spent.
        ignored = (code == SKIP) | ((code == EQUAL) & (not tie)) | (code < 0) | (code > SKIP)
        new_arch = jax.tree.map(lambda old, nw: jnp.where(ignored, old, nw), arch, new_arch)
        def put(outcomes, ranking, outcome):  # the outcome of the row `ranking` adds next
            i = jnp.minimum(ranking.count, ranking.capacity - 1)
            room = ~ranking.full & ~ignored
            return jax.tree.map(lambda all_, o: jnp.where(room, all_.at[i].set(o), all_),
                                outcomes, outcome)

        outcomes = state.outcomes
        if fresh:
            outcomes = put(outcomes, arch.ranking, proposal.champion_outcome)
        outcomes = put(outcomes, shown.ranking, proposal.outcome)
        new_arch = champion_lib.with_best(new_arch, champion_lib.choose(
            self, new_arch, params, keys_lib.streams(state.key).score))
        became_best = new_arch.ranking.best != arch.ranking.best
        b = jnp.maximum(new_arch.ranking.best, 0)
        best_outcome = jax.tree.map(lambda all_, o: jnp.where(became_best, all_[b], o),
                                    outcomes, state.best_outcome)
        new = dataclasses.replace(
            state, archive=new_arch, best_outcome=best_outcome, outcomes=outcomes, key=proposal.key,
            queries=state.queries + 1, fitness=proposal.fitness, sigma=proposal.sigma,
            unconverged=state.unconverged + proposal.unconverged,
            nonfinite=state.nonfinite + proposal.nonfinite, answers=state.answers + asked,
            flip_loglik=flip_loglik)
        perf = evaluate(self.env, self.policy, new_arch.best_theta[None, :], state.eval_key,
                        params, self.eval_rollouts)
        perf = jax.tree.map(lambda x: x[0], perf)
        if self.asks > 1:
            perf = perf._replace(extras={**perf.extras,
                                         "answers": new.answers.astype(jnp.float32)})
        return new, perf


    def health(self, state: APRILState) -> dict:
        """Per-run numerical health counts, each (R,) numpy int.

        ``nonfinite``: trajectories with a non-finite sensorimotor value;
        ``dropped_clusters``: sensorimotor clusters the archive had no room
        for (``cluster_capacity``); ``unconverged``: self-training candidates
        with an AEUS RankSVM solve that stopped at its cap (``solver.patience``
        or ``max_iter``) unconverged (informational, see
        :attr:`APRILConfig.solver`).
        """
        import numpy as np

        return {"nonfinite": np.asarray(state.nonfinite),
                "dropped_clusters": np.asarray(state.archive.clusters.n_dropped),
                "unconverged": np.asarray(state.unconverged)}

    def check_state(self, state: APRILState, runs: int | None = None) -> bool:
        """Warn when a run's archive lost clusters to capacity (counted in
        :meth:`health`); return whether it warned.

        ``runs``: only the first ``runs`` count (the driver pads the batch)."""
        import warnings

        import numpy as np

        dropped = np.asarray(state.archive.clusters.n_dropped)[:runs]
        if np.any(dropped > 0):
            runs = np.flatnonzero(dropped > 0)
            warnings.warn(
                f"APRIL: the archive's cluster buffer (cluster_capacity = "
                f"{self.config.cluster_capacity}) overflowed in {runs.size} run(s) "
                f"{runs.tolist()[:10]} (up to {int(dropped.max())} clusters dropped; counted "
                f"in the results' health); raise APRILConfig.cluster_capacity or eps "
                f"(now {self.config.eps})", RuntimeWarning, stacklevel=3)
            return True
        return False

    # ----- the batched interface the driver uses

    def init(self, key: jax.Array, params, runs: int) -> APRILState:
        """Iteration 0 of ``runs`` independent runs (θ ~ N(0, I) demonstrated).

        Before anything compiles, the expert's answer to one query is checked
        on shapes alone (``jax.eval_shape``, on the outcomes the loop gives
        it): a bool or an integer code of shape (), not a float
        (:func:`~april_jax.methods.experts.check_answers`).

        Raises:
          ValueError: ``runs`` not an integer >= 1; an answer of the wrong shape.
          TypeError: an answer that is not a bool or an integer code.
        """
        _int("runs", runs, 1, "APRILMethod.init")
        self._check_expert_answer(key, params)
        return _init_jit(self, key, params, runs)

    def _check_expert_answer(self, key, params):
        def one_query(key, params):
            k = keys_lib.start(key)
            traj = rollout_jit(self.env, self.policy, self.policy.init(k.theta)[None, :], k.demo,
                               params, 1, False, None)
            outcome = _index0(traj.outcome)
            return self.expert(keys_lib.streams(k.run).expert, outcome, outcome)

        check_answers(jax.eval_shape(one_query, key, params), "APRILMethod", shape=(),
                      name=f"the answer of expert {type(self.expert).__name__}")

    def _init_batch(self, key, params, runs):
        keys = keys_lib.runs(key, runs)
        return jax.vmap(self._init_one, in_axes=(0, None))(keys, params)

    def step(self, state: APRILState, params) -> tuple[APRILState, Performance]:
        """One query of every run → (state, Performance with fields (R, 1))."""
        proposal = self._propose_batch(state, params)
        return self.update(state, proposal, self.ask(state, proposal), params)

    def ask(self, state: APRILState, proposal: Proposal) -> jax.Array:
        """The jittable expert's answer codes to every run's query (jittable).

        Returns:
          (R,) int32 codes; under ``promotion="evidence"`` or ``"surprise"`` (R, ``max_asks``):
          the first answer (the query's ``expert`` stream) and the answers the
          expert gives when the same pair is asked again (one ``reask`` key
          each; :meth:`update` uses as many as the rule needs and counts them).
        """
        s = jax.vmap(keys_lib.streams)(state.key)
        best = self.shown_best(state, proposal)
        first = answer_code(jax.vmap(self.expert)(s.expert, proposal.outcome, best))
        if self.asks == 1:
            return first

        def again(key, new, best):
            ks = jax.random.split(key, self.asks - 1)
            return jax.vmap(lambda k: answer_code(self.expert(k, new, best)))(ks)

        more = jax.vmap(again)(s.reask, proposal.outcome, best)
        return jnp.concatenate([first[:, None], more], axis=1)

    def shown_best(self, state: APRILState, proposal: Proposal):
        """The outcome the expert compares ``proposal`` with: the best's stored one, or
        with ``champion="fresh"`` the best policy's fresh rollout (leading axis R)."""
        return proposal.champion_outcome if self.config.champion == "fresh" else state.best_outcome

    def propose(self, state: APRILState, params) -> Proposal:
        """Steps 1–2 for every run (for an expert outside jit)."""
        return self._propose_batch(state, params)

    def update(self, state: APRILState, proposal: Proposal, answer: jax.Array,
               params) -> tuple[APRILState, Performance]:
        """Steps 3–4 given the expert's (R,) answers: bools (``True``: the new
        demonstration is better) or int32 codes (``YES``, ``NO``, ``EQUAL``,
        ``SKIP`` of :mod:`april_jax.methods.experts`). Under
        ``promotion="evidence"`` or ``"surprise"`` also (R, A): each run's answers when its pair
        is asked A ≤ ``max_asks`` times (:meth:`ask`); the rule uses as many as
        it needs, and with one answer an undecided "yes" archives nothing.

        Concrete answers are checked (:func:`~april_jax.methods.experts.check_answers`:
        a float or a code outside 0..3 raises); a traced code outside 0..3
        cannot be read and is treated as ``SKIP`` (the query is spent, the
        archive unchanged).

        Raises:
          ValueError: answers of another shape (or more than ``max_asks`` per run).
        """
        shape = jnp.shape(state.queries)
        if self.asks > 1:
            answer = jnp.asarray(answer)
            if answer.ndim == len(shape):
                answer = answer[..., None]
            many = answer.shape[-1] if answer.ndim == len(shape) + 1 else self.asks
            check_answers(answer, "APRILMethod.update", shape=shape + (min(many, self.asks),))
        else:
            check_answers(answer, "APRILMethod.update", shape=shape)
        new, perf = jax.vmap(self._update_one, in_axes=(0, 0, 0, None))(
            state, proposal, answer, params)
        return new, jax.tree.map(lambda x: x[:, None], perf)


_init_jit = jax.jit(APRILMethod._init_batch, static_argnums=(0, 3))

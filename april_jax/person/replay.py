"""What a log teaches: the archive rebuilt from it, the learned utility, a summary.

``april replay LOG`` rebuilds a session from its log (never writing to it,
:meth:`~april_jax.person.session.Session.rebuild`) and summarises it: the
answers by kind, the best demonstration, the best policy's true performance,
how often the answers agree with the env's emulated expert, and the learned
utility ⟨w, u⟩ of every archived demonstration.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_int
from april_jax.methods.loop import APRILConfig
from april_jax.person.log import ANSWERS, read_log
from april_jax.person.session import Session
from april_jax.person.terminal import brief

__all__ = ["Replay", "replay", "summarise"]


@dataclasses.dataclass
class Replay:
    """What a log teaches: the rebuilt archive, the learned utility, a summary.

    Attributes:
      session: the rebuilt :class:`~april_jax.person.session.Session`
        (``session.state`` holds the archive).
      counts: answers by kind (``y``, ``n``, ``e``, ``s``).
      utility: (demonstrations,) the learned utility ⟨w, u_i⟩ of each
        archived demonstration (archive order: iteration 0 first), ``w`` the
        archive's RankSVM solution.
      iterations: (demonstrations,) the iteration each came from.
      agreement: fraction of the ``y``/``n`` answers the env's emulated expert
        gives too on the logged outcomes (None if there are none).
      value: (answers,) the best policy's true performance (the env's metric)
        after each answer (NaN after a skip).
    """

    session: Session
    counts: dict
    utility: np.ndarray
    iterations: np.ndarray
    agreement: float | None
    value: np.ndarray

    def as_dict(self) -> dict:
        """The summary as plain JSON values (``april replay --json``)."""
        s = self.session
        return {"log": s.log, "env": s.env.name, "seed": s.seed, "answers": s.done,
                "counts": self.counts, "best_iteration": s.best.iteration,
                "best_outcome": s.best.outcome, "agreement": self.agreement,
                "value": [None if np.isnan(v) else float(v) for v in self.value],
                "utility": [float(u) for u in self.utility],
                "iterations": [int(i) for i in self.iterations]}

    def summary(self) -> str:
        """The summary as lines of text (what ``april replay`` prints)."""
        s = self.session
        best = s.best
        lines = [f"{s.log}: {s.env.name}, seed {s.seed}, {s.done} answers "
                 f"({self.counts['y']} y, {self.counts['n']} n, {self.counts['e']} equal, "
                 f"{self.counts['s']} skipped)"]
        if s.mismatches:
            lines.append(f"  warning: the rebuilt outcomes differ from the logged ones at "
                         f"iterations {s.mismatches[:10]} (another version or machine?)")
        lines.append(f"  best demonstration: iteration {best.iteration}, candidate "
                     f"{best.candidate}: {brief(best.outcome)}")
        finite = self.value[np.isfinite(self.value)]
        if finite.size:
            lines.append(f"  the best policy's true performance (the env's metric, lower is "
                         f"better): {finite[-1]:.4g}")
        if self.agreement is not None:
            lines.append(f"  agreement with the env's emulated expert: {self.agreement:.0%} of "
                         f"the y/n answers")
        order = np.argsort(-self.utility, kind="stable")
        lines.append("  learned utility <w, u> of the archived demonstrations, best first:")
        for rank, i in enumerate(order[:8]):
            lines.append(f"    {rank + 1}. iteration {int(self.iterations[i]):>3}  utility "
                         f"{self.utility[i]:+.4f}  {brief(s.demos[i].outcome)}")
        if order.size > 8:
            lines.append(f"    ... and {order.size - 8} more")
        ranking = s.state.archive.ranking
        lines.append(f"  archive: {int(ranking.count[0])} demonstrations, "
                     f"{int(ranking.n_constraints[0])} constraints, "
                     f"{int(s.state.archive.clusters.count[0])} sensorimotor clusters, "
                     f"RankSVM objective {float(ranking.objective[0]):.4g}")
        return "\n".join(lines)


def replay(log: str, env=None, params=None, config: APRILConfig | None = None,
           notify: Callable[[str], None] | None = None) -> Replay:
    """Rebuild the archive and the learned utility of a session log (never writes it).

    Args:
      log: the log's path.
      env, params: default the registered env the log names (with its logged
        options) and its default params.
      config: default the loop's defaults with the log's self-training budget
        (a log written with another configuration needs it given).
      notify: a callable for messages (a skipped bad last line); default stderr.

    Returns:
      The :class:`Replay`.

    Raises:
      LogError: the log cannot be read or was written for another configuration.
      ValueError: the header's budget is not an integer >= 1.
    """
    header = read_log(log).header
    if env is None:
        import envs
        env, default = envs.make(header["env"], **header.get("env_options", {}))
        params = default if params is None else params
    elif params is None:
        params = env.default_params()
    if config is None:
        from april_jax.core.es import ESConfig
        budget = header.get("budget", ESConfig().budget)
        check_int("budget", budget, 1, f"{log}: the header's")
        config = APRILConfig(es=ESConfig(budget=budget))
    return summarise(Session.rebuild(log, env, params, config, notify))


def summarise(session: Session) -> Replay:
    """The :class:`Replay` summary of a live or rebuilt session."""
    env = session.env
    ranking = jax.tree.map(lambda x: x[0], session.state.archive.ranking)
    w = np.asarray(ranking.alpha @ ranking.rows())
    utility = np.asarray(ranking.u)[:int(ranking.count)] @ w
    counts = {a: sum(r["answer"] == a for r in session.answers) for a in ANSWERS}
    kind = type(session.demos[0].outcome_tree)
    agree = []
    for r in session.answers:
        if r["answer"] in ("s", "e") or not r.get("best_outcome") or not hasattr(kind, "_fields"):
            continue
        new = kind(**{k: jnp.asarray(v) for k, v in r["outcome"].items()})
        best = kind(**{k: jnp.asarray(v) for k, v in r["best_outcome"].items()})
        agree.append(bool(env.prefers(new, best)) == (r["answer"] == "y"))
    value = np.array([np.nan if r.get("value") is None else r["value"]
                      for r in session.answers], float)
    return Replay(session=session, counts=counts, utility=utility,
                  iterations=np.array([d.iteration for d in session.demos]),
                  agreement=float(np.mean(agree)) if agree else None, value=value)

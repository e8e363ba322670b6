"""RankSVM: the utility ``w`` of APRIL from ranking constraints (docs/design.md §3).

Constraint ``i`` says ``a_i ≻ b_i``; its row is ``d_i = u_{a_i} − u_{b_i}``, and
``w`` solves the soft-margin problem without bias

    (P)  min_w  F(w) = ½‖w‖² + C Σ_i max(0, 1 − ⟨w, d_i⟩),

through its box-constrained dual ``max_α Σα − ½αᵀQα``, ``0 ≤ α ≤ C``,
``Q = D Dᵀ``, ``w = Dᵀα``. Every solve returns a record (:class:`Solution`)
whose ``gap`` bounds the distance of ``objective`` to the optimum and whose
``converged`` says whether ``gap ≤ tol·F + atol``.

* :func:`solve` — one problem from its rows; :func:`solve_gram` — from its
  Gram matrix (no ``w``).
* :func:`solve_pair` — the AEUS pair (the archive plus ``u ≻ u_best``, and
  plus ``u_best ≻ u``), warm-started from the archive's solution;
  :func:`solve_pairs` — many pairs through a work queue.

Every function solves *one* problem (or one archive's pairs); batch with
:func:`jax.vmap`. Masked rows (``mask[i] = False``) are not constraints: they
may hold anything, NaN included. Nothing raises inside ``jit``/``vmap``;
arguments are validated eagerly (shapes always, values when concrete).

The algorithms, one a module: FISTA on the scaled dual (``fista``), the exact
active-set finish (``finish``), the D-space interior-point fallback
(``interior``), the active-set path warm start (``path``), the work queue
(``queue``); the problem and its records (``problem``), the settings and
checks (``config``). How they fit together, when each runs, the convergence
test and the measurements behind the defaults: docs/ranksvm.md.
"""

from april_jax.ranking.ranksvm.config import DEFAULT_TOL, PRECONDITIONERS, RESTARTS, WARM_STARTS, SolverConfig
from april_jax.ranking.ranksvm.pairs import solve_pair, solve_pairs
from april_jax.ranking.ranksvm.problem import PairSolution, Solution, gram, lipschitz_bound, primal_objective
from april_jax.ranking.ranksvm.single import solve, solve_gram

__all__ = [
    "DEFAULT_TOL",
    "PRECONDITIONERS",
    "RESTARTS",
    "PairSolution",
    "Solution",
    "SolverConfig",
    "WARM_STARTS",
    "gram",
    "lipschitz_bound",
    "primal_objective",
    "solve",
    "solve_gram",
    "solve_pair",
    "solve_pairs",
]

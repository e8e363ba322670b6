"""The ``april`` console script.

    april demo [--env mountain_car] [--policies 1000] [--seed 0] [--out DIR]
    april run --env {mountain_car,cancer,swarm,gymnax:NAME,brax:NAME} --method {april,irl,cmaes,onebit,april-utility}
              --runs R --iterations T [--noise S] [--target T --robots N] [--seed N]
              --out DIR [--resume]
              [--budget B] [--no-progress] [--expert TEACHER] [--best RULE] [--equal RULE]
              [--criterion {aeus,eubo,thompson,utility}]
    april reproduce [--quick | --all] [--runs R] [--iterations T] [--out DIR] [--resume]
                    [--devices N] [--jobs J]

``run`` drives one method for R independent runs (checkpointed after every
step in ``DIR/checkpoints``, ``--resume`` continues), prints a summary table
and writes ``DIR/results.csv``; for APRIL, ``--expert`` picks a simulated
teacher (:func:`april_jax.methods.experts.parse`: ``flip=P``, ``boltzmann=B``,
``equal=T``, ``skip=T`` or several joined by commas, a B-Pref SimTeacher),
``--best`` and ``--equal`` the :class:`~april_jax.methods.loop.APRILConfig` rules.
``reproduce`` runs the paper's Fig. 2 and
Fig. 3 studies (``--quick``: 11 runs, noise 0 and 0.1) and writes their CSVs
and figures. Compiled programs are cached in ``~/.cache/april_jax/xla``
(``APRIL_JAX_CACHE`` overrides; ``APRIL_JAX_CACHE=off`` disables).

``interactive`` runs one APRIL run with a person as the expert (or an
emulated, possibly fallible one: ``--expert emulated|TEACHER``, a teacher as for ``run``),
appending every answer to the JSON Lines ``--log`` and resuming from it;
``replay`` rebuilds the archive and the learned utility from a log (see
:mod:`april_jax.person.session`).

    april interactive --env ENV --log FILE [--iterations N]
                      [--seed S] [--budget B] [--expert person] [--no-figure]
    april replay FILE [--json OUT]

``web`` serves the same session as a local page (:mod:`april_jax.person.web`): the two
behaviours animated side by side in physical units, answered by buttons or keys.

    april web --env ENV --log FILE [--iterations N] [--seed S] [--budget B]
              [--host 127.0.0.1] [--port 0] [--open]

``demo`` rolls out a batch of random policies (theta ~ N(0, I), the paper's
networks), prints a summary (what the emulated expert sees: the metric and the
success rate, the best policy, the throughput) and, when matplotlib is
installed (the ``[plot]`` extra), writes ``DIR/demo_<env>.png``.
"""

from __future__ import annotations

import argparse
import sys

from april_jax.cli import person, run

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``) and run the command; return its exit code.

    The commands live in :mod:`april_jax.cli.run` (``demo``, ``run``,
    ``reproduce``) and :mod:`april_jax.cli.person` (``interactive``, ``web``,
    ``replay``). A bad argument exits through ``argparse`` (status 2) before
    anything compiles.
    """
    ap = argparse.ArgumentParser(prog="april", description="APRIL in JAX")
    sub = ap.add_subparsers(dest="command", required=True)
    run.add_parsers(sub)
    person.add_parsers(sub)
    args = ap.parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())

"""A person as the expert: the log, the session, the terminal, the replay, the web page.

* :mod:`~april_jax.person.log` — the JSON Lines log: its format, reading it back,
  the durable append;
* :mod:`~april_jax.person.session` — one APRIL run asked query by query
  (:class:`Session`), the queries and the experts that answer them;
* :mod:`~april_jax.person.terminal` — a person at the terminal: the text view,
  the figure, the prompt;
* :mod:`~april_jax.person.replay` — what a log teaches: the rebuilt archive, the
  learned utility, a summary;
* :mod:`~april_jax.person.web` and :mod:`~april_jax.person.views` — the session as
  a local web page (the ``[web]`` extra; imported on their own).
"""

from april_jax.person.log import ANSWERS, FORMAT, LogContents, LogError, candidate_id, read_log
from april_jax.person.replay import Replay, replay, summarise
from april_jax.person.session import Demo, EmulatedAnswers, Expert, Query, Session, Shown, fitness_calls
from april_jax.person.terminal import TerminalExpert, render, text_plot, write_view_png

__all__ = [
    "ANSWERS",
    "FORMAT",
    "Demo",
    "EmulatedAnswers",
    "Expert",
    "LogContents",
    "LogError",
    "Query",
    "Replay",
    "Session",
    "Shown",
    "TerminalExpert",
    "candidate_id",
    "fitness_calls",
    "read_log",
    "render",
    "replay",
    "summarise",
    "text_plot",
    "write_view_png",
]

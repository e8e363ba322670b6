"""``april interactive``, ``april web`` and ``april replay``: a person as the expert.

``interactive`` and ``web`` run one APRIL session whose answers come from a
person (the terminal or a local page; :mod:`april_jax.person.session`,
:mod:`april_jax.person.web`), each answer appended to a JSON Lines log the same
command resumes from; ``replay`` rebuilds a session from its log. The usage is
in :mod:`april_jax.cli.main`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from april_jax.cli.args import env_name, expert_spec, int_at_least, port, positive_int

__all__ = ["add_parsers"]


def add_parsers(sub) -> None:
    """Add ``interactive``, ``web`` and ``replay`` to the subparsers ``sub``; each
    parser's ``handler`` default is its command (``handler(args) -> exit code``)."""
    import envs

    inter_p = sub.add_parser("interactive", help="a person (or an emulated one) as the expert, "
                                                 "logged and resumable")
    inter_p.add_argument("--env", required=True, type=env_name,
                         help="mountain_car, cancer, swarm, gymnax:NAME or brax:NAME (an env "
                              "without a view of its own is shown by its sensorimotor coordinates)")
    inter_p.add_argument("--log", required=True, help="JSON Lines log; resumed if it exists")
    inter_p.add_argument("--iterations", type=positive_int("--iterations"), default=None,
                         help="answers the log should hold at the end (default 20, or the "
                              "log's)")
    _session_arguments(inter_p)
    inter_p.add_argument("--preference", default=None, choices=list(envs.CANCER_PREFERENCES),
                         help="cancer: the emulated expert's rule (default final_sum, or the "
                              "log's); a person answers by their own")
    inter_p.add_argument("--expert", type=expert_spec, default="person",
                         help="person (default), emulated, or a simulated teacher: "
                              "KEY=VALUE[,KEY=VALUE...] with KEY flip (eps), boltzmann (beta), "
                              "equal, skip or gamma (docs/robustness.md), e.g. flip=0.1,equal=5")
    inter_p.add_argument("--no-figure", action="store_true",
                         help="no PNG of each query next to the log")

    web_p = sub.add_parser("web", help="the interactive session as a local web page: the two "
                                       "behaviours animated side by side")
    web_p.add_argument("--env", required=True, type=env_name,
                       help="mountain_car, cancer, swarm, gymnax:NAME or brax:NAME (any env "
                            "of the contract; those without a view of their own get the generic one)")
    web_p.add_argument("--log", required=True, help="JSON Lines log (as april interactive's); "
                                                    "resumed if it exists")
    web_p.add_argument("--iterations", type=positive_int("--iterations"), default=None,
                       help="answers the log should hold at the end (default 20, or the log's)")
    _session_arguments(web_p)
    web_p.add_argument("--preference", default=None, choices=list(envs.CANCER_PREFERENCES),
                       help="cancer: the emulated expert's rule, logged with the session "
                            "(default final_sum, or the log's)")
    web_p.add_argument("--target", default=None, choices=list(envs.SWARM_TARGETS),
                       help="swarm: the emulated expert's collective criterion (default "
                            "aggregation, or the log's)")
    web_p.add_argument("--robots", type=int_at_least("--robots", 2), default=None,
                       help="swarm: number of robots (default 8, or the log's)")
    web_p.add_argument("--host", default="127.0.0.1",
                       help="address to listen on (default 127.0.0.1: this machine only)")
    web_p.add_argument("--port", type=port, default=0,
                       help="port to listen on, 0-65535 (default 0: a free one)")
    web_p.add_argument("--open", action="store_true", help="open the page in the browser")

    replay_p = sub.add_parser("replay", help="rebuild the archive and utility of a session log")
    replay_p.add_argument("log")
    replay_p.add_argument("--json", default=None, help="also write the summary as JSON here")
    inter_p.set_defaults(handler=_interactive)
    web_p.set_defaults(handler=_web)
    replay_p.set_defaults(handler=_replay)


def _session_arguments(p: argparse.ArgumentParser) -> None:
    """The options ``april interactive`` and ``april web`` share, each defaulting
    to the log's: --seed, --best, --equal, --budget."""
    from april_jax.methods.loop import BEST_RULES, EQUAL_RULES

    p.add_argument("--seed", type=int_at_least("--seed", 0), default=None,
                   help="the run's seed (default 0, or the log's)")
    p.add_argument("--best", default=None, choices=list(BEST_RULES),
                   help="the best after each answer: last_winner (the paper's, default), "
                        "utility, expected, posterior (weighs every answer at an inferred "
                        "noise level) or confident (docs/design.md section 1); default the log's")
    p.add_argument("--equal", default=None, choices=list(EQUAL_RULES),
                   help="what an 'equal' answer (key e) does: skip (no constraint, "
                        "default) or tie (both orders as constraints); default the log's")
    p.add_argument("--budget", type=positive_int("--budget"), default=None,
                   help="self-training evaluations per query (default 200, or the log's)")


def _logged_field(config_repr, name: str) -> str | None:
    """The string value of ``name=...`` in a logged ``repr(APRILConfig)``, or None
    (a log from before the field existed was written under its default)."""
    import re

    if not isinstance(config_repr, str):
        return None
    m = re.search(rf"[(, ]{name}='([A-Za-z_]+)'", config_repr)
    return m.group(1) if m else None


def _answers(n: int) -> str:
    return f"{n} answer" + ("" if n == 1 else "s")


def _open_session(args, prog: str, live: dict):
    """The session of ``april interactive`` / ``april web``: (session, iterations), or an exit code.

    Seed, budget, iterations and the env's options default to the log's, so
    the same command (or the other one) resumes the same session.
    """
    import envs
    from april_jax import person as ia
    from april_jax.core.es import ESConfig
    from april_jax.methods.loop import APRILConfig

    log = args.log
    header = None
    if os.path.exists(log):
        try:
            header = ia.read_log(log).header
        except ia.LogError as err:
            print(f"{prog}: {err}", file=sys.stderr)
            return 2
    seed = args.seed if args.seed is not None else (header or {}).get("seed", 0)
    budget = args.budget if args.budget is not None else (header or {}).get("budget", 200)
    iterations = args.iterations if args.iterations is not None else (
        (header or {}).get("capacity", 20))
    logged = (header or {}).get("env_options", {})
    if args.preference is not None and args.env != "cancer":
        print(f"{prog}: --preference applies to cancer only (got --env "
              f"{args.env})", file=sys.stderr)
        return 2
    options = dict(logged if header and header.get("env") == args.env else {})
    if args.preference is not None:
        options["preference"] = args.preference
    swarm = {k: v for k, v in (("target", getattr(args, "target", None)),
                               ("num_robots", getattr(args, "robots", None))) if v is not None}
    if swarm and args.env != "swarm":
        print(f"{prog}: --target and --robots apply to swarm only (got --env {args.env})",
              file=sys.stderr)
        return 2
    options.update(swarm)
    try:
        env, params = envs.make(args.env, **options)
    except ValueError as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return 2
    rules = {}
    for name in ("best", "equal"):  # the flag, else the log's, else APRILConfig's default
        value = getattr(args, name, None)
        if value is None:
            value = _logged_field((header or {}).get("config"), name)
        if value is not None:
            rules[name] = value
    try:
        config = APRILConfig(es=ESConfig(budget=budget), **rules)
    except ValueError as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return 2
    from april_jax import driver

    driver.use_compile_cache()
    print(f"{prog}: {args.env}, seed {seed}, log {log}"
          + (" (resuming)" if header else "") + "; compiling ...", flush=True)
    try:
        session = ia.Session(env, params, log, seed=seed, iterations=iterations,
                             config=config, notify=lambda m: print(m, flush=True))
    except (ia.LogError, ValueError) as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return 2
    live["session"] = session
    if session.mismatches:
        print(f"warning: the rebuilt outcomes differ from the logged ones at iterations "
              f"{session.mismatches[:10]} (another version or machine?)")
    return session, iterations


def _saved(log: str, live: dict) -> str:
    # Count what the log holds: an interrupt can fall between an answer's
    # record and the next query.
    if "session" in live:
        n = live["session"].done
    else:
        try:
            from april_jax.person.log import read_log
            n = len(read_log(log).answers)
        except Exception:
            n = 0
    return _answers(n)


def _interactive(args) -> int:
    """``april interactive``: exit 0 on completion, quit, end of input and Ctrl-C."""
    log = args.log
    live = {}

    def saved() -> str:
        return _saved(log, live)

    try:
        from april_jax import person as ia
        from april_jax.methods import experts as teachers

        fields = None if args.expert == "person" else teachers.parse_fields(args.expert)
        if fields and fields.get("gamma", 1.0) < 1.0:
            print(f"april interactive: --expert {args.expert}: gamma < 1 (Myopic) needs the "
                  f"discounted env (envs.Discounted), which sessions do not run (their logs "
                  f"and views read the plain outcome); use it with april run --expert or "
                  f"benchmarks/studies/robustness.py", file=sys.stderr)
            return 2
        opened = _open_session(args, "april interactive", live)
        if isinstance(opened, int):
            return opened
        session, iterations = opened
        env, params = session.env, session.params
        if args.expert == "person":
            png = None if args.no_figure else os.path.splitext(log)[0] + ".png"
            expert = ia.TerminalExpert(png=png)
        else:
            try:
                jit_expert = teachers.parse(args.expert, env, params)
            except ValueError as err:
                print(f"april interactive: {err}", file=sys.stderr)
                return 2
            expert = ia.EmulatedAnswers(jit_expert, name=args.expert.replace(" ", ""),
                                        echo=sys.stdout)
        if session.done >= iterations:
            print(f"the log already holds {session.done} answers (--iterations {iterations})")
        else:
            print(f"{_answers(session.done)} in the log; asking {iterations - session.done} more "
                  f"(self-training takes a few seconds per query)", flush=True)
        status = session.run(expert, iterations)
        if status == "quit":
            print(f"quit: {_answers(session.done)} saved in {log}; run the same command to resume")
            return 0
        print(f"session complete: {session.done} answers in {log}")
        print(ia.summarise(session).summary())
        return 0
    except EOFError:
        print(f"end of input: {saved()} saved in {log}; run the same command to "
              f"resume")
        return 0
    except KeyboardInterrupt:
        print(f"\ninterrupted: {saved()} saved in {log}; run the same command to "
              f"resume")
        return 0


def _web(args) -> int:
    """``april web``: the session of ``april interactive`` served as a local page."""
    log = args.log
    live = {}
    try:
        try:
            from april_jax.person import web
        except ImportError as err:
            print(f"april web: needs the [web] extra (pip install 'april-jax[web]'): {err}",
                  file=sys.stderr)
            return 2
        opened = _open_session(args, "april web", live)
        if isinstance(opened, int):
            return opened
        session, iterations = opened
        page = web.WebSession(session, iterations, notify=lambda m: print(m, flush=True))
        if args.host not in ("127.0.0.1", "localhost", "::1"):
            print(f"april web: warning: --host {args.host} lets other machines reach the page "
                  f"(they still need its token)", flush=True)
        print(f"{_answers(session.done)} in the log; {max(iterations - session.done, 0)} to "
              f"ask; Ctrl-C or the page's Stop ends (every answer is saved as it is given)",
              flush=True)
        try:
            status = web.serve(page, host=args.host, port=args.port, open_browser=args.open,
                               announce=lambda url: print(f"april web: open {url}", flush=True))
        except ValueError as err:
            print(f"april web: {err}", file=sys.stderr)
            return 2
        if status != "done":
            print(f"stopped: {_saved(log, live)} saved in {log}; run the same command to "
                  f"resume")
        return 0
    except KeyboardInterrupt:
        print(f"\ninterrupted: {_saved(log, live)} saved in {log}; run the same command to "
              f"resume")
        return 0


def _replay(args) -> int:
    try:
        from april_jax import person as ia
        try:
            rep = ia.replay(args.log, notify=lambda m: print(m))
        except (ia.LogError, ValueError) as err:
            print(f"april replay: {err}", file=sys.stderr)
            return 2
        print(rep.summary())
        if args.json:
            from april_jax.studies.report import write_text_atomic
            write_text_atomic(args.json, json.dumps(rep.as_dict(), indent=1) + "\n")
            print(f"wrote {args.json}")
        return 0
    except KeyboardInterrupt:
        return 0

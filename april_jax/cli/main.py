"""The ``april`` console script.

    april demo [--env mountain_car] [--policies 1000] [--seed 0] [--out DIR]
    april run --env {mountain_car,cancer,swarm,gymnax:NAME,brax:NAME} --method {april,irl,cmaes,onebit,april-utility}
              --runs R --iterations T [--noise S] [--target T --robots N] [--seed N]
              --out DIR [--resume]
              [--budget B] [--no-progress] [--expert SPEC] [--best RULE] [--equal RULE]
              [--criterion {aeus,eubo,thompson,utility}]
    april reproduce [--quick] [--runs R] [--iterations T] [--out DIR] [--resume]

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
emulated, possibly fallible one: ``--expert emulated|SPEC``, a teacher as for ``run``),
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
import json
import os
import sys
import time

import numpy as np


def _int_at_least(name, minimum):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= {minimum}, "
                                             f"got {text!r}")
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= {minimum}, "
                                             f"got {value}")
        return value
    return parse


def _positive_int(name):
    return _int_at_least(name, 1)


def _env_name(text):
    """An ``envs.make`` name: one of the project's envs, ``gymnax:NAME`` or ``brax:NAME``."""
    import envs

    try:
        envs.check_name(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err).replace("envs.make: ", "")) from None
    return text


def _port(text):
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"--port must be an integer in [0, 65535] (0: a free "
                                         f"port), got {text!r}")
    return value


def _demo(args) -> int:
    import jax

    import envs
    from april_jax.core.policy import MLPPolicy
    from april_jax.core.rollout import rollout

    env, params = envs.make(args.env)
    policy = MLPPolicy.for_env(env)
    k = 11 if env.stochastic else 1
    key = jax.random.key(args.seed)
    k_theta, k_roll = jax.random.split(key)
    thetas = policy.init(k_theta, (args.policies,))

    t0 = time.perf_counter()
    traj = jax.block_until_ready(rollout(env, policy, thetas, k_roll, params, k))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    traj = jax.block_until_ready(rollout(env, policy, thetas, k_roll, params, k))
    run = time.perf_counter() - t0

    metric = np.asarray(env.metric(traj.outcome))  # (P, K)
    success = np.asarray(env.success(traj.outcome))
    per_policy = metric.mean(axis=1)
    best = int(np.argmin(per_policy))
    T = env.horizon(params)
    steps = args.policies * k * T
    print(f"april demo: {args.env}, {args.policies} random policies "
          f"({policy.num_params} parameters) x {k} trajectories x {T} steps")
    print(f"  compile + first run {first:.2f} s, run {run * 1e3:.1f} ms "
          f"= {steps / run / 1e6:.1f} M env steps/s on {jax.devices()[0].platform}")
    print(f"  metric (lower is better): mean {metric.mean():.3f}, median "
          f"{np.median(per_policy):.3f}, best policy #{best}: {per_policy[best]:.3f}")
    print(f"  success rate: {success.mean():.3f} of trajectories")
    if args.env == "cancer":
        alive = np.asarray(traj.outcome.alive)
        print(f"  survival: {alive.mean():.3f}; best policy's survival {alive[best].mean():.3f}")
    lengths = np.asarray(traj.length)
    print(f"  valid steps per trajectory: mean {lengths.mean():.1f}, min {lengths.min()}, max {lengths.max()}")

    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("  (install the [plot] extra to get a figure)")
        return 0
    os.makedirs(args.out, exist_ok=True)
    order = np.argsort(per_policy)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    sm = np.asarray(traj.sensorimotor)
    valid = np.asarray(traj.valid)
    labels = ("position (scaled)", "velocity (scaled)") if args.env == "mountain_car" \
        else ("tumour (scaled)", "toxicity (scaled)")
    for rank, p in enumerate(list(order[:5]) + list(order[-3:])):
        v = valid[p, 0]
        style = "-" if rank < 5 else ":"
        axes[0].plot(sm[p, 0, v, 0], sm[p, 0, v, 1], style, lw=1,
                     label=f"#{p}: {per_policy[p]:.2f}")
    axes[0].set(xlabel=labels[0], ylabel=labels[1],
                title="sensorimotor paths: 5 best (solid), 3 worst (dotted)")
    axes[0].legend(fontsize=7)
    axes[1].hist(per_policy, bins=40)
    axes[1].set(xlabel="metric of a random policy (lower is better)", ylabel="policies",
                title=f"{args.policies} random policies")
    fig.tight_layout()
    path = os.path.join(args.out, f"demo_{args.env}.png")
    from april_jax.studies.report import save_figure

    save_figure(fig, path)
    print(f"  wrote {path}")
    return 0


def _compile_cache() -> None:
    path = os.environ.get("APRIL_JAX_CACHE",
                          os.path.join(os.path.expanduser("~"), ".cache", "april_jax", "xla"))
    if path.lower() == "off":
        return
    import jax
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def _nonneg_float(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number >= 0, got {text!r}")
        if not value >= 0 or value == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number >= 0, got {text}")
        return value
    return parse


def _run(args) -> int:
    import dataclasses

    import envs
    from april_jax.studies import report
    from april_jax.studies import paper as studies

    swarm_options = {k: v for k, v in (("target", args.target), ("num_robots", args.robots))
                     if v is not None}
    if swarm_options and args.env != "swarm":
        print(f"april run: --target and --robots apply to swarm only (got --env {args.env})",
              file=sys.stderr)
        return 2
    if args.preference is not None:
        if args.env != "cancer":
            print(f"april run: --preference applies to cancer only (got --env {args.env})",
                  file=sys.stderr)
            return 2
        swarm_options["preference"] = args.preference
    env, params = envs.make(args.env, **swarm_options)
    if args.noise is not None:
        if args.env != "cancer":
            print(f"april run: --noise applies to cancer only (got --env {args.env})",
                  file=sys.stderr)
            return 2
        params = dataclasses.replace(params, noise_std=args.noise)
    setting = (f"{params.noise_std:g}" if args.env == "cancer"
               else env.target if args.env == "swarm" else args.env)
    april_options = {k: v for k, v in (("best", args.best), ("equal", args.equal),
                                       ("criterion", args.criterion)) if v is not None}
    if args.expert is not None or april_options:
        if args.method not in ("april", "april-utility"):
            given = ["--expert"] * (args.expert is not None) + [f"--{k}" for k in april_options]
            print(f"april run: {', '.join(given)} apply to APRIL only (got --method "
                  f"{args.method})", file=sys.stderr)
            return 2
        if args.expert is not None:
            from april_jax.methods import experts as teachers
            try:
                env = teachers.env_for(args.expert, env)
                april_options["expert"] = teachers.parse(args.expert, env, params)
            except ValueError as err:
                print(f"april run: {err}", file=sys.stderr)
                return 2
            setting = f"{setting} {args.expert}"
        if args.criterion is not None:
            setting = f"{setting} {args.criterion}"
    clusters = args.method in ("april", "april-utility", "irl", "irl-goal")
    if args.capacity is not None and not clusters:
        print(f"april run: --capacity applies to APRIL and IRL only (got --method "
              f"{args.method})", file=sys.stderr)
        return 2
    capacity = args.capacity
    if capacity is None and clusters and args.env == "swarm":
        capacity = studies.SWARM_CAPACITY
    if capacity is not None:
        april_options["capacity"] = capacity
    _compile_cache()
    curve, seconds = studies.run_method(
        args.method, env, params, setting, runs=args.runs, points=args.iterations,
        seed=args.seed, out=args.out, resume=args.resume,
        progress=False if args.no_progress else None, budget=args.budget, **april_options)
    print(f"april run: {curve.method} on {args.env} (setting {setting}), {args.runs} runs x "
          f"{args.iterations} queries in {seconds:.1f} s")
    extra = {"cancer": "survival", "swarm": "spread" if setting == "dispersion"
             else "nn_distance"}.get(args.env)
    print(report.summary_table([curve], studies.success_threshold(env),
                               wanted=sorted({*report.CHECKPOINTS, args.iterations}), extra=extra))
    studies._print_health([curve])
    if not studies.is_writer():
        return 0
    path = os.path.join(args.out, "results.csv")
    report.write_csv(path, [curve])
    print(f"wrote {path}")
    return 0


def _reproduce(args) -> int:
    import time

    from april_jax.studies import paper as studies

    _compile_cache()
    runs = args.runs or (11 if args.quick else 101)
    noise = (0.0, 0.1) if args.quick else studies.NOISE_LEVELS
    t0 = time.perf_counter()
    print(f"april reproduce: Fig. 2 (cancer, noise {', '.join(f'{s:g}' for s in noise)}) "
          f"and Fig. 3 (mountain car), {runs} runs x {args.iterations} queries")
    studies.fig2(noise, runs=runs, iterations=args.iterations, seed=args.seed,
                 out=os.path.join(args.out, "fig2"), resume=args.resume,
                 preference=args.preference,
                 progress=False if args.no_progress else None)
    studies.fig3(runs=runs, iterations=args.iterations, seed=args.seed,
                 out=os.path.join(args.out, "fig3"), resume=args.resume,
                 progress=False if args.no_progress else None)
    print(f"april reproduce: done in {time.perf_counter() - t0:.0f} s")
    return 0


def _expert_spec(text):
    """``person`` or a teacher (:func:`april_jax.methods.experts.parse`): ``emulated``, or
    ``KEY=VALUE[,KEY=VALUE...]`` with KEY among eps/flip, beta/boltzmann, equal,
    skip, gamma; the syntax and ranges are checked here, before any env or compile."""
    from april_jax.methods import experts as teachers

    text = text.strip()
    if text == "person":
        return text
    try:
        teachers.parse_fields(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{err} (or person)") from None
    return text


def _session_arguments(p: argparse.ArgumentParser) -> None:
    """The options ``april interactive`` and ``april web`` share, each defaulting
    to the log's: --seed, --best, --equal, --budget."""
    from april_jax.methods.loop import BEST_RULES, EQUAL_RULES

    p.add_argument("--seed", type=_int_at_least("--seed", 0), default=None,
                   help="the run's seed (default 0, or the log's)")
    p.add_argument("--best", default=None, choices=list(BEST_RULES),
                   help="the best after each answer: last_winner (the paper's, default) "
                        "or utility (the archived demonstration of highest learned "
                        "utility); default the log's")
    p.add_argument("--equal", default=None, choices=list(EQUAL_RULES),
                   help="what an 'equal' answer (key e) does: skip (no constraint, "
                        "default) or tie (both orders as constraints); default the log's")
    p.add_argument("--budget", type=_positive_int("--budget"), default=None,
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
    from april_jax.person import session as ia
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
    _compile_cache()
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
            from april_jax.person.session import read_log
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
        from april_jax.person import session as ia
        from april_jax.methods import experts as teachers

        fields = None if args.expert == "person" else teachers.parse_fields(args.expert)
        if fields and fields.get("gamma", 1.0) < 1.0:
            print(f"april interactive: --expert {args.expert}: gamma < 1 (Myopic) needs the "
                  f"discounted env (envs.Discounted), which sessions do not run (their logs "
                  f"and views read the plain outcome); use it with april run --expert or "
                  f"benchmarks/robustness.py", file=sys.stderr)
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
        from april_jax.person import session as ia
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


def main(argv: list[str] | None = None) -> int:
    import envs

    ap = argparse.ArgumentParser(prog="april", description="APRIL in JAX")
    sub = ap.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="roll out random policies and summarise them")
    demo.add_argument("--env", default="mountain_car", choices=["mountain_car", "cancer"])
    demo.add_argument("--policies", type=_positive_int("--policies"), default=1000)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--out", default="results")

    from april_jax.studies import paper as studies_mod
    from april_jax.methods.loop import BEST_RULES, CRITERIA, EQUAL_RULES
    from april_jax.studies.paper import METHODS

    run = sub.add_parser("run", help="R independent runs of one method; results.csv and a table")
    run.add_argument("--env", required=True, type=_env_name,
                     help="mountain_car, cancer, swarm, gymnax:NAME (e.g. gymnax:CartPole-v1) "
                          "or brax:NAME (e.g. brax:inverted_pendulum)")
    run.add_argument("--method", required=True, choices=list(METHODS))
    run.add_argument("--runs", type=_positive_int("--runs"), default=11)
    run.add_argument("--iterations", type=_positive_int("--iterations"), default=40,
                     help="queries (trajectories shown to the expert)")
    run.add_argument("--noise", type=_nonneg_float("--noise"), default=None,
                     help="cancer: std of the dynamics noise (default 0)")
    run.add_argument("--target", default=None, choices=list(envs.SWARM_TARGETS),
                     help="swarm: the expert's collective criterion (default aggregation)")
    run.add_argument("--robots", type=_int_at_least("--robots", 2), default=None,
                     help="swarm: number of robots (default 8)")
    run.add_argument("--preference", default=None, choices=list(envs.CANCER_PREFERENCES),
                     help="cancer: the emulated expert, final_sum (default, the paper's: "
                          "smaller final M + W wins) or survival (a survivor first)")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--budget", type=_positive_int("--budget"), default=200,
                     help="self-training / policy-search evaluations per iteration")
    run.add_argument("--expert", type=_expert_spec, default=None,
                     help="APRIL: a simulated teacher instead of the emulated expert: "
                          "KEY=VALUE[,KEY=VALUE...] with KEY flip (eps), boltzmann (beta), "
                          "equal, skip or gamma, e.g. flip=0.1,equal=5 (docs/robustness.md)")
    run.add_argument("--best", default=None, choices=list(BEST_RULES),
                     help="APRIL: the best demonstration, last_winner (default, the paper's) "
                          "or utility (highest learned utility)")
    run.add_argument("--equal", default=None, choices=list(EQUAL_RULES),
                     help="APRIL: what an 'equal' answer does, skip (default) or tie")
    run.add_argument("--criterion", default=None, choices=list(CRITERIA),
                     help="APRIL: the self-training criterion, aeus (default, the paper's), "
                          "eubo, thompson or utility")
    run.add_argument("--capacity", type=_positive_int("--capacity"), default=None,
                     help="APRIL and IRL: the cluster buffer K_max (default 128, SPEC; "
                          f"swarm {studies_mod.SWARM_CAPACITY}, as benchmarks/swarm.py)")
    run.add_argument("--out", required=True)
    run.add_argument("--resume", action="store_true")
    run.add_argument("--no-progress", action="store_true")
    studies_mod.add_distributed_arguments(run)

    rep = sub.add_parser("reproduce", help="the paper's Fig. 2 and Fig. 3 studies")
    rep.add_argument("--quick", action="store_true", help="11 runs, noise 0 and 0.1")
    rep.add_argument("--runs", type=_positive_int("--runs"), default=None)
    rep.add_argument("--iterations", type=_positive_int("--iterations"), default=40)
    rep.add_argument("--seed", type=int, default=0)
    rep.add_argument("--preference", default="final_sum", choices=list(envs.CANCER_PREFERENCES),
                     help="Fig. 2's emulated expert (default final_sum, the paper's)")
    rep.add_argument("--out", default="results")
    rep.add_argument("--resume", action="store_true")
    rep.add_argument("--no-progress", action="store_true")
    studies_mod.add_distributed_arguments(rep)

    inter = sub.add_parser("interactive", help="a person (or an emulated one) as the expert, "
                                               "logged and resumable")
    inter.add_argument("--env", required=True, type=_env_name,
                       help="mountain_car, cancer, swarm, gymnax:NAME or brax:NAME (an env "
                            "without a view of its own is shown by its sensorimotor coordinates)")
    inter.add_argument("--log", required=True, help="JSON Lines log; resumed if it exists")
    inter.add_argument("--iterations", type=_positive_int("--iterations"), default=None,
                       help="answers the log should hold at the end (default 20, or the "
                            "log's)")
    _session_arguments(inter)
    inter.add_argument("--preference", default=None, choices=list(envs.CANCER_PREFERENCES),
                       help="cancer: the emulated expert's rule (default final_sum, or the "
                            "log's); a person answers by their own")
    inter.add_argument("--expert", type=_expert_spec, default="person",
                       help="person (default), emulated, or a simulated teacher: "
                            "KEY=VALUE[,KEY=VALUE...] with KEY flip (eps), boltzmann (beta), "
                            "equal, skip or gamma (docs/robustness.md), e.g. flip=0.1,equal=5")
    inter.add_argument("--no-figure", action="store_true",
                       help="no PNG of each query next to the log")

    wb = sub.add_parser("web", help="the interactive session as a local web page: the two "
                                    "behaviours animated side by side")
    wb.add_argument("--env", required=True, type=_env_name,
                    help="mountain_car, cancer, swarm, gymnax:NAME or brax:NAME (any env "
                         "of the contract; those without a view of their own get the generic one)")
    wb.add_argument("--log", required=True, help="JSON Lines log (as april interactive's); "
                                                 "resumed if it exists")
    wb.add_argument("--iterations", type=_positive_int("--iterations"), default=None,
                    help="answers the log should hold at the end (default 20, or the log's)")
    _session_arguments(wb)
    wb.add_argument("--preference", default=None, choices=list(envs.CANCER_PREFERENCES),
                    help="cancer: the emulated expert's rule, logged with the session "
                         "(default final_sum, or the log's)")
    wb.add_argument("--target", default=None, choices=list(envs.SWARM_TARGETS),
                    help="swarm: the emulated expert's collective criterion (default "
                         "aggregation, or the log's)")
    wb.add_argument("--robots", type=_int_at_least("--robots", 2), default=None,
                    help="swarm: number of robots (default 8, or the log's)")
    wb.add_argument("--host", default="127.0.0.1",
                    help="address to listen on (default 127.0.0.1: this machine only)")
    wb.add_argument("--port", type=_port, default=0,
                    help="port to listen on, 0-65535 (default 0: a free one)")
    wb.add_argument("--open", action="store_true", help="open the page in the browser")

    rp = sub.add_parser("replay", help="rebuild the archive and utility of a session log")
    rp.add_argument("log")
    rp.add_argument("--json", default=None, help="also write the summary as JSON here")

    args = ap.parse_args(argv)
    if args.command in ("run", "reproduce"):
        studies_mod.start_distributed({"run": run, "reproduce": rep}[args.command], args)
    if args.command == "interactive":
        return _interactive(args)
    if args.command == "replay":
        return _replay(args)
    if args.command == "web":
        return _web(args)
    if args.command == "demo":
        return _demo(args)
    if args.command == "run":
        return _run(args)
    if args.command == "reproduce":
        return _reproduce(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())

"""Command line: argument parsing and dispatch only; the work lives in the modules."""

from __future__ import annotations

import argparse
import atexit
import dataclasses
import json
import os
import signal
import sys
import traceback
from pathlib import Path

from bench import __version__
from bench.config import RunConfig
from bench.errors import ConfigError, RegistryError, failure
from bench.paths import PRESETS
from bench.signals import Terminated, held, stop_on_signals

DEBUG_VARIABLE = "VIEWBENCH_DEBUG"  # set (not 0): as --debug

BACKENDS = ("auto", "egl", "osmesa")  # OpenGL backends of the renderer
RUN_FLAGS = [f for f in dataclasses.fields(RunConfig) if f.name != "method_options"]


def _add_run_flags(parser: argparse.ArgumentParser, skip=()) -> None:
    """One flag per RunConfig field; unset flags stay None so profiles can fill them."""
    for f in RUN_FLAGS:
        if f.name in skip:
            continue
        kind = f.type if f.type in ("int", "float") else "str"
        parser.add_argument(f"--{f.name.replace('_', '-')}", dest=f.name, default=None,
                            type={"int": int, "float": float}.get(kind, str),
                            help=f"{f.metadata['help']} (default: {f.default})")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a method hyperparameter (see `bench ls --options METHOD`)")
    parser.add_argument("--lam", default=None, help="the paper's λ for the methods that have "
                        "it: 'auto', 'F*auto' or a number (the same as --set lam=VALUE)")
    parser.add_argument("--config", help="TOML file of run settings (below flags)")


def _overrides(args) -> dict:
    from bench.config import parse_assignments

    values = {f.name: getattr(args, f.name, None) for f in RUN_FLAGS}
    values["lam"] = args.lam
    if args.set:
        values["method_options"] = parse_assignments(args.set)
    return values


def emit(args, text: str, data) -> None:
    """With --json, stdout carries exactly one JSON document and the text goes to stderr."""
    if getattr(args, "json", False):
        if text:
            print(text, file=sys.stderr)
        print(json.dumps(data, default=str))
    elif text:
        print(text)


def cmd_ls(args) -> int:
    from bench.cli import listing

    if args.options:
        options = listing.method_options(args.options)
        emit(args, "" if args.json else listing.method_options_text(args.options, options),
             {"method": args.options, "options": options})
        return 0
    data = listing.listing()
    emit(args, "" if args.json else listing.listing_text(data), data)
    return 0


def cmd_render(args) -> int:
    from bench.cli.render import render_dataset

    render_dataset(args.dataset, args.category, args.workers, args.backend, args.force,
                   args.cache_dir, args.skip_bad_meshes, args.install)
    return 0


def cmd_run(args) -> int:
    from bench.config import resolve, validate
    cfg = resolve(_overrides(args), args.config)
    if args.print_config:
        from bench.data.spec import with_label_percent

        cfg = with_label_percent(cfg)  # as the run logs it
        validate(cfg)  # print only a config that would run
        print(cfg.to_json())
        return 0
    from bench.run.experiment import run_experiment

    result = run_experiment(cfg, progress=not args.quiet)
    test, val = result["test"], result["val"]
    aligned = " (predictions aligned to truth by a rotation fitted on val)" \
        if result["aligned"] else ""
    emit(args, f"{result['method']} {result['category']} {result['labels']:g}% labels seed "
         f"{result['seed']}: test Acc@30 {test['acc30']:.1f}%  MedErr {test['mederr']:.1f}°"
         f" | val {val['acc30']:.1f}% {val['mederr']:.1f}° | {result['steps']} steps "
         f"({result['stopped_by']}), {result['wall_s']:.0f}s{aligned}; run {result['run_id']}"
         + (f"\n  {result['address']}" if result["address"] else ""), result)
    return 0


def cmd_score(args) -> int:
    from bench.report.score import score_file

    result = score_file(args.file)
    emit(args, f"{result['n']} predictions: Acc@30 {result['acc30']:.2f}%  "
         f"MedErr {result['mederr']:.2f}°", result)
    return 0


def cmd_synth(args) -> int:
    from bench.run.novel_views import synth_from_run
    from bench.tracking import tracking_uri

    uri = args.tracking_uri or tracking_uri()
    print(synth_from_run(args.run, uri, args.out or f"novel_views_{args.run[:8]}.png"))
    return 0


def cmd_sweep(args) -> int:
    from bench.cli.sweep import SweepRequest, sweep_command
    from bench.sweep.files import portable_preset

    preset = portable_preset(args.preset)
    command = ["bench", *(preset if word == args.preset else word for word in sys.argv[1:])]
    request = SweepRequest(
        preset=preset, name=args.name, seeds=args.seeds, label_seeds=args.label_seeds,
        methods=() if args.methods is None else tuple(args.methods.split(",")),
        labels=() if args.labels_list is None else tuple(args.labels_list.split(",")),
        executor=args.executor, parallel=args.parallel, address=args.address,
        cpus_per_cell=args.cpus_per_cell, reuse=not args.no_reuse, dry_run=args.dry_run,
        until_decided=args.until_decided, max_seeds=args.max_seeds, round_seeds=args.round,
        resume_from=args.resume_from, command=" ".join(command))
    code, summary = sweep_command(request, _overrides(args))
    emit(args, summary.pop("text"), summary)
    return code


def cmd_report(args) -> int:
    from bench.cli.report import report_command

    summary = report_command(args)
    if args.summary and not args.json:  # Markdown on stdout, the files written on stderr
        print("\n".join(summary["written"]), file=sys.stderr)
        print(summary["summary"])
        return 0
    emit(args, "\n".join(summary["written"]), summary)
    return 0


def cmd_plan(args) -> int:
    from bench.cli.report import plan_command

    summary = plan_command(args)
    emit(args, summary.pop("text"), summary)
    return 0


def cmd_index(args) -> int:
    from bench.report.index import write_index

    print(write_index(Path(args.out)))
    return 0


def cmd_ui(args) -> int:
    from bench.cli.ui import serve
    from bench.tracking import tracking_uri

    return serve(args.tracking_uri or tracking_uri(), args.port, args.experiment, args.sweep)


class OneLineParser(argparse.ArgumentParser):
    """Bad flags are one line and exit 2, like every other bad input (argparse's own error
    prints the whole usage block first); --help still prints the usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="bench", description="viewbench: semi-supervised viewpoint estimation benchmark",
        epilog="Rendered datasets are cached in ./.cache/ and runs tracked in "
               "./results/mlflow.db, in the current folder ($VIEWBENCH_CACHE and "
               "$MLFLOW_TRACKING_URI override them).")
    parser.add_argument("--version", action="version", version=f"viewbench {__version__}")
    parser.add_argument("--debug", action="store_true", help="print the whole traceback of a "
                        f"crash (also ${DEBUG_VARIABLE}=1); a failed run keeps it as the "
                        "artefact traceback.txt either way")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("ls", help="list methods, dataset families, datasets and profiles")
    p.add_argument("--options", metavar="METHOD", help="list one method's hyperparameters")
    p.add_argument("--json", action="store_true", help="print one JSON document instead")
    p.set_defaults(func=cmd_ls)

    p = sub.add_parser("render", help="render a dataset into the cache")
    p.add_argument("--dataset", default="default", help="spec name or path (default: default)")
    p.add_argument("--category", help="render only this category")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    p.add_argument("--backend", default="auto", choices=BACKENDS, help="auto | egl | osmesa")
    p.add_argument("--force", action="store_true", help="re-render even if cached")
    p.add_argument("--skip-bad-meshes", action="store_true", help="leave out meshes that "
                   "cannot be rendered (unreadable, empty, non-finite) instead of stopping")
    p.add_argument("--cache-dir", default="", help="cache folder (default: .cache/)")
    p.add_argument("--install", action="store_true", help="apt-get install the Debian "
                   "packages a package dataset reads, if missing (as root)")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("run", help="train and evaluate one method (tracked in MLflow)")
    _add_run_flags(p)
    p.add_argument("--print-config", action="store_true", help="print the resolved config")
    p.add_argument("--json", action="store_true", help="stdout: one JSON document of results "
                   "(the summary line goes to stderr)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("score", help="score a predictions CSV with the harness metric")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="stdout: one JSON document")
    p.set_defaults(func=cmd_score)

    p = sub.add_parser("synth", help="novel-view grid from a finished run of 'ours'")
    p.add_argument("--run", required=True, help="MLflow run id")
    p.add_argument("--out", help="PNG path (default: novel_views_<run>.png)")
    p.add_argument("--tracking-uri", default="", help="MLflow tracking URI")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("sweep", help="run a preset grid of experiments, resumable")
    p.add_argument("preset", help="a shipped sweep file's name (" + " | ".join(PRESETS)
                   + ") or a sweep file of your own, PATH.toml (docs/tracking_and_sweeps.md)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per cell (default: the "
                   "preset's count per label percent, else 3)")
    p.add_argument("--label-seeds", type=int, default=None, help="cross this many label seeds "
                   "(which models are labelled) with the seeds (initialisation and draw "
                   "order); default: one seed sets both")
    p.add_argument("--methods", help="comma-separated methods to run instead of the preset's")
    p.add_argument("--labels-list", help="comma-separated label percents to keep")
    p.add_argument("--executor", default="local", help="local | ray")
    p.add_argument("--parallel", default="auto", help="local worker processes: a number, or "
                   "auto (default): one per core, one thread each, as memory allows")
    p.add_argument("--address", default=None, help="Ray cluster address (with --executor ray; "
                   "default: start a local one)")
    p.add_argument("--cpus-per-cell", type=int, default=1, help="CPUs (and torch/XLA threads) "
                   "each Ray task asks for (default: 1, one cell per core)")
    p.add_argument("--name", help="sweep name (default: the preset)")
    p.add_argument("--until-decided", action="store_true", help="add seeds in rounds: "
                   "--seeds (default 5) first, then --round more to each arm with a contrast "
                   "still undecided but decidable within --max-seeds, until none is left "
                   "(each look tests at α/looks; bench/sweep/rounds.py)")
    p.add_argument("--max-seeds", type=int, default=None, metavar="N", help="with "
                   "--until-decided: the most seeds an arm gets (default 20)")
    p.add_argument("--round", type=int, default=None, metavar="K", help="with --until-decided: "
                   "the seeds each round adds (default 5)")
    p.add_argument("--resume-from", metavar="DIR", help="this sweep's committed run records "
                   "(reports/data/NAME, written by bench report): the cells they hold at this "
                   "code version count as finished, and the sweep's reports keep their rows, "
                   "so a sweep goes on in a fresh store")
    p.add_argument("--dry-run", action="store_true", help="list the cells and exit")
    p.add_argument("--no-reuse", action="store_true", help="train every cell of this sweep "
                   "even where another sweep of the store finished it at the same code "
                   "version (by default that run is reused, linked as a child of this sweep)")
    p.add_argument("--json", action="store_true", help="stdout: one JSON document (cells, "
                   "counts, parent run id)")
    _add_run_flags(p, skip=("method", "seed", "label_seed"))
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("report", help="Markdown tables and figures from the tracking store "
                       "(writing the sweep's run records), or from run records alone")
    p.add_argument("sweep", help="sweep name (as given to bench sweep)")
    p.add_argument("--from", dest="from_records", default=None, metavar="FOLDER",
                   help="make the report from run records (e.g. reports/data/SWEEP) "
                   "without the tracking store")
    p.add_argument("--out", default="reports", help="output folder (default: reports/)")
    p.add_argument("--where", action="append", default=[], metavar="SETTING=VALUE",
                   help="report only the runs with this setting (repeatable; a setting "
                   "named twice keeps either value), e.g. --where select=best")
    p.add_argument("--as", dest="as_name", default=None, metavar="NAME",
                   help="write NAME.md and NAME_* figures (default: the sweep's name)")
    p.add_argument("--tracking-uri", default="", help="MLflow tracking URI")
    p.add_argument("--experiment", default="viewbench", help="MLflow experiment name")
    p.add_argument("--against", metavar="OTHER", help="also pair this sweep's cells with the "
                   "same cells of sweep OTHER (e.g. before a change to a method), seed by "
                   "seed, per arm")
    p.add_argument("--against-tracking-uri", default="", metavar="URI", help="the store of "
                   "--against's sweep (default: this report's)")
    p.add_argument("--summary", action="store_true", help="stdout: the report in brief, as "
                   "Markdown (results, verdicts, compute), e.g. >> \"$GITHUB_STEP_SUMMARY\"; "
                   "the full report is written as usual")
    p.add_argument("--json", action="store_true", help="stdout: one JSON document (files "
                   "written, the tables as data)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("plan", help="the seeds each declared contrast of a sweep needs "
                       "for a verdict, and their cost, from the store or from run records")
    p.add_argument("sweep", help="sweep name (as given to bench sweep)")
    p.add_argument("--from", dest="from_records", default=None, metavar="FOLDER",
                   help="plan from run records (e.g. reports/data/SWEEP) without the store")
    p.add_argument("--max-seeds", type=int, default=20, metavar="N", help="the most seeds "
                   "an arm may get: contrasts that need more are counted apart (default 20)")
    p.add_argument("--tracking-uri", default="", help="MLflow tracking URI")
    p.add_argument("--experiment", default="viewbench", help="MLflow experiment name")
    p.add_argument("--json", action="store_true", help="stdout: one JSON document (each "
                   "contrast's plan, the extra cells and core-hours)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("index", help="write the reports' index, OUT/README.md, from their "
                       "run records (OUT/data/) and OUT/legacy.toml")
    p.add_argument("--out", default="reports", help="the reports folder (default: reports/)")
    p.set_defaults(func=cmd_index)

    p = sub.add_parser("ui", help="MLflow's web UI on the tracking store (127.0.0.1; Ctrl-C "
                       "stops it)")
    p.add_argument("--tracking-uri", default="", help="the sqlite store (default: "
                   "results/mlflow.db, or $MLFLOW_TRACKING_URI)")
    p.add_argument("--port", type=int, default=0, help="port (default: a free one)")
    p.add_argument("--experiment", default="viewbench", help="MLflow experiment name")
    p.add_argument("--sweep", help="also print the address of this sweep's parent run")
    p.set_defaults(func=cmd_ui)
    return parser


_STOPPED: list[int] = []  # the exit status of a command a signal stopped


def entry() -> None:
    """The `bench` command: main's exit status, as the process's. A Ctrl-C that bench had
    caught (its runs ended KILLED, "bench: interrupted" printed, 130 returned) was seen,
    rarely, to end the process by SIGINT all the same (status -2) at the interpreter's
    shutdown; so a stopped command leaves by os._exit with its status, from the exit
    handler registered first, which runs after every other (multiprocessing's included)."""
    atexit.register(_leave_stopped)
    code = main()
    # the command's work is done: a signal in the interpreter's shutdown changes nothing
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if code in (130, 143):
        _STOPPED.append(code)
    sys.exit(code)


def _leave_stopped() -> None:
    if _STOPPED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_STOPPED[0])


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as done:  # a bad flag (one line, exit 2), --help or --version
        return done.code
    debug = args.debug or os.environ.get(DEBUG_VARIABLE, "") not in ("", "0")
    # MLflow's INFO lines (creating a store's tables) are noise to a user; --debug keeps them
    os.environ.setdefault("MLFLOW_LOGGING_LEVEL", "INFO" if debug else "WARNING")
    # a killed run ends KILLED, not RUNNING forever; a killed report says so and leaves
    # every file it had written whole (bench.paths.write_atomically)
    if args.command in ("run", "sweep", "render", "report", "index"):
        stop_on_signals()
    try:
        if args.command in ("run", "sweep", "render"):
            # trimesh wraps its optional imports in `except BaseException`: a Ctrl-C there
            # would be swallowed and leave it half-imported, so it waits for the import
            with held():
                import trimesh  # noqa: F401
        return args.func(args)
    except (ConfigError, RegistryError, FileNotFoundError) as err:
        print(f"bench: error: {err}", file=sys.stderr)
        return 2
    except Terminated:
        print("bench: stopped by SIGTERM", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("bench: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # a crash: one line and where, the traceback with --debug
        from bench.tracking import stopped_answering

        if (line := stopped_answering(err)) is not None:
            print(f"bench: error: {line}", file=sys.stderr)
            return 2
        if debug:
            traceback.print_exc()
        print(f"bench: failed: {failure(err)}"
              + ("" if debug else " (--debug prints the traceback)"), file=sys.stderr)
        return 1


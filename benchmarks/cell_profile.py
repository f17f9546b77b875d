"""Where a sweep cell's seconds go: one run of each method at a sweep's settings, in a
process of its own that has already run one smoke cell (as a sweep worker has, after its
first cell), its wall time split into parts.

    python -m benchmarks.cell_profile table2_decided --category car \\
        --methods regression,mean_teacher,fixmatch,fishermatch,ours --parallel 2 \\
        --out reports/cell_profile.md

Each part is the time spent in it less the time of the parts inside it, so the parts add
up to the cell's wall time. Start-up (the interpreter, the imports and the first cell's
one-off work) is measured apart: `bench run` pays it once a run, a sweep worker once for
all its cells. The parts: preparing (settings, the dataset's cache and split), the store
(creating the MLflow run, logging metrics and tags, ending it), training steps (the method's
``train_step``), batches (drawing and perturbing them), FLOP counting, validation
evaluations (the curve), state copies (the best state kept), the final scores (validation
and test of the tested state, decoder diagnostics), artefacts (predictions, plots, the
state file; written and logged) and the rest (the loop's own bookkeeping). A method that
keeps a teacher or draws pairs spends its extra work inside ``train_step``.
"""

from __future__ import annotations

import time

STARTED = time.perf_counter()  # before any import of the harness

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from concurrent.futures import ThreadPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

PARTS = ("preparing", "store", "training steps", "batches", "FLOP counting",
         "validation evaluations", "state copies", "final scores", "artefacts", "rest")
TRAINING = "training steps"
PIPELINE = "batches"  # the training loop's inputs: drawn and perturbed for every step


class Clock:
    """Exclusive time per part: a part's time less that of the parts called inside it."""

    def __init__(self):
        self.spent = dict.fromkeys(PARTS, 0.0)
        self.stack = []

    @contextlib.contextmanager
    def part(self, name: str):
        started = time.perf_counter()
        self.stack.append([name, 0.0])
        try:
            yield
        finally:
            _, inner = self.stack.pop()
            total = time.perf_counter() - started
            self.spent[name] += total - inner
            if self.stack:
                self.stack[-1][1] += total

    def wrap(self, owner, attribute: str, name: str, not_inside: str = "") -> None:
        """Time every call of ``owner.attribute`` as part ``name``, except those made
        inside part ``not_inside`` (they stay that part's)."""
        original = getattr(owner, attribute)

        def timed(*args, **kwargs):
            if not_inside and self.stack and self.stack[-1][0] == not_inside:
                return original(*args, **kwargs)
            with self.part(name):
                return original(*args, **kwargs)

        setattr(owner, attribute, timed)


def one_cell(sweep: str, method: str, category: str, augment: str | None) -> dict:
    """Run the sweep's first cell of ``method`` in ``category`` here, timed by part."""
    from bench.config import RunConfig, resolve
    from bench.registry import METHODS
    from bench.run import experiment, loop, mlflow_run, sampling
    from bench.sweep.files import expand

    cells = [c for c in expand(sweep, 1, {"threads": 1}, {"method": [method],
                                                           "category": [category]})
             if augment is None or c.augment == augment]
    cfg: RunConfig = cells[0]
    method_cls = METHODS.load(method)
    experiment.run_experiment(resolve({"method": method, "profile": "smoke", "threads": 1}),
                              progress=False)
    start_up = time.perf_counter() - STARTED
    clock = Clock()
    clock.wrap(loop, "prepare", "preparing")
    for attribute in ("__init__", "log_metrics", "set_tags", "end", "flush"):
        clock.wrap(mlflow_run.RunTracker, attribute, "store")
    clock.wrap(mlflow_run.RunTracker, "log_artifacts", "artefacts")
    clock.wrap(experiment, "write_artifacts", "artefacts")
    clock.wrap(method_cls, "train_step", TRAINING)
    clock.wrap(method_cls, "flops_per_step", "FLOP counting")
    clock.wrap(method_cls, "state", "state copies")
    clock.wrap(sampling.BatchSampler, "next", "batches")
    clock.wrap(loop, "evaluate", "validation evaluations", not_inside="final scores")
    clock.wrap(loop, "final_scores", "final scores")
    clock.wrap(experiment, "summary", "store")
    with clock.part("rest"):
        result = experiment.run_experiment(cfg, progress=False)
    spent = clock.spent
    return {"method": method, "augment": cfg.augment, "steps": result["steps"],
            "seconds": spent, "wall_s": sum(spent.values()), "start_up_s": start_up}


def profile(sweep: str, methods: list[str], category: str, parallel: int) -> list[dict]:
    """Each method's cell in a process of its own, ``parallel`` at a time, each on a copy
    of one scratch store made beforehand (a sweep's store exists before its cells run; the
    cache is the usual one, rendered beforehand)."""
    import shutil

    from bench import tracking

    scratch = tempfile.TemporaryDirectory()
    template = Path(scratch.name) / "template.db"
    tracking.client(f"sqlite:///{template}").search_experiments()  # its tables, once

    def run(method):
        name, _, augment = method.partition(":")
        with tempfile.TemporaryDirectory() as store:
            shutil.copy(template, Path(store) / "mlflow.db")
            env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{store}/mlflow.db"}
            started = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "benchmarks.cell_profile", sweep,
                                   "--one", name, "--category", category,
                                   *(["--augment", augment] if augment else [])],
                                  env=env, capture_output=True, text=True, check=False)
            wall = time.perf_counter() - started
        if done.returncode:
            raise RuntimeError(f"{method}: {done.stderr.strip().splitlines()[-1]}")
        row = json.loads(done.stdout.strip().splitlines()[-1])
        row["start_up_s"] = wall - row["wall_s"]  # the interpreter's start and exit too
        return row

    with ThreadPoolExecutor(parallel) as pool:
        rows = list(pool.map(run, methods))
    scratch.cleanup()
    return rows


def table(rows: list[dict]) -> str:
    """Seconds and shares of each cell's wall time; "not training" is every part but the
    training steps and the batches they train on."""
    lines = ["| Method | Steps | Cell wall (s) | " + " | ".join(PARTS)
             + " | Not training | Start-up, once per process (s) |",
             "|---|---:|---:|" + "---:|" * (len(PARTS) + 2)]
    for row in rows:
        wall, seconds = row["wall_s"], row["seconds"]
        cells = [f"{seconds[p]:.1f} ({100 * seconds[p] / wall:.0f}%)" for p in PARTS]
        other = wall - seconds[TRAINING] - seconds[PIPELINE]
        lines.append(f"| {row['method']} [{row['augment']}] | {row['steps']} | {wall:.0f} | "
                     + " | ".join(cells) + f" | **{100 * other / wall:.1f}%** | "
                     f"{row['start_up_s']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep")
    parser.add_argument("--category", default="car")
    parser.add_argument("--methods", default="regression,mean_teacher,fixmatch,fishermatch,ours",
                        help="comma-separated; METHOD:AUGMENT picks one of its trials")
    parser.add_argument("--parallel", type=int, default=2)
    parser.add_argument("--out", help="a Markdown file to write (default: print)")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    parser.add_argument("--augment", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(one_cell(args.sweep, args.one, args.category, args.augment)))
        return 0
    rows = profile(args.sweep, args.methods.split(","), args.category, args.parallel)
    command = " ".join(["python -m benchmarks.cell_profile", *(argv or sys.argv[1:])])
    text = (f"Cell profile of sweep `{args.sweep}`, {args.category}: one cell per method, "
            f"{args.parallel} processes at a time at one thread each (as a sweep packs them), "
            f"each part's seconds and share of the cell's wall time (`{command}`).\n\n"
            + table(rows))
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`bench report SWEEP`: Markdown tables and figures from the MLflow store.

Tables follow the paper's layout: one row per (method, setting), two columns (Acc@30 ↑,
MedErr ↓) per category, each cell ``mean ± std (n)`` over seeds, the best per column and
setting in bold.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from bench.config import ConfigError

SETTING_AXES = ("labels", "views", "lam")  # what a table row varies besides the method
COLUMNS = ["run_id", "cell", "method", "category", "labels", "views", "lam", "seed", "profile",
           "dataset_hash", "git_commit", "test_acc30", "test_mederr", "wall_s", "train_flops",
           "steps", "lr_cuts", "stopped_by", "stopping_rule", "start_time"]


def stopping_rule(params: dict) -> str:
    """How a run was told to end, in words (runs from before min_delta and lr_drops existed
    stopped at the first plateau and counted any gain)."""
    cuts = int(params.get("lr_drops", 0))
    rule = (f"cap {params['max_steps']} steps; plateau = {params['patience']} evaluations "
            f"(every {params['eval_every']} steps) without a val Acc@30 gain over "
            f"{float(params.get('min_delta', 0)):g} points; ")
    return rule + (f"{cuts} learning-rate cut(s) x{float(params['lr_drop_factor']):g}, then "
                   "stop" if cuts else "stop at the first plateau")


def runs_frame(store, experiment_id: str, sweep: str) -> pd.DataFrame:
    """One row per finished cell (the latest run of a cell wins)."""
    from bench.sweep import CELL_TAG, SWEEP_TAG

    runs = store.search_runs([experiment_id], f"tags.`{SWEEP_TAG}` = '{sweep}' and "
                             "attributes.status = 'FINISHED'", max_results=50000)
    rows = []
    for run in runs:
        tags, params, metrics = run.data.tags, run.data.params, run.data.metrics
        if tags.get("kind") == "sweep" or "test_acc30" not in metrics:
            continue
        rows.append({
            "run_id": run.info.run_id, "cell": tags.get(CELL_TAG, run.info.run_id),
            "method": params["method"], "category": params["category"],
            "labels": float(params["labels"]), "views": int(params["views"]),
            "lam": params["lam"], "seed": int(params["seed"]), "profile": params["profile"],
            "dataset_hash": tags.get("dataset_hash", "?"),
            "git_commit": tags.get("git_commit", "?"),
            "test_acc30": metrics["test_acc30"], "test_mederr": metrics["test_mederr"],
            "wall_s": metrics.get("wall_s", math.nan),
            "train_flops": metrics.get("train_flops", math.nan),
            "steps": metrics.get("steps", math.nan), "lr_cuts": metrics.get("lr_cuts", 0.0),
            "stopped_by": tags.get("stopped_by", "?"), "stopping_rule": stopping_rule(params),
            "start_time": run.info.start_time})
    frame = pd.DataFrame(rows, columns=COLUMNS)
    return frame.sort_values("start_time").drop_duplicates("cell", keep="last")


METHOD_ORDER = ("regression", "mean_teacher", "ours", "ours_jax")  # baselines first, as the paper


def _method_rank(method: str):
    return (METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER), method)


def _label(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def setting_axes(frame: pd.DataFrame) -> list[str]:
    varying = [a for a in SETTING_AXES if frame[a].nunique() > 1]
    return varying or ["labels"]


def _fmt(values: pd.Series) -> str:
    if len(values) == 0:
        return "–"
    std = values.std(ddof=1) if len(values) > 1 else 0.0
    return f"{values.mean():.1f} ± {std:.1f} ({len(values)})"


def markdown_table(frame: pd.DataFrame) -> str:
    """The paper-layout table for the runs in ``frame`` (pure: golden-file tested)."""
    axes = setting_axes(frame)
    categories = sorted(frame["category"].unique())
    methods = sorted(frame["method"].unique(), key=_method_rank)
    header = ["Method", *[a.capitalize() for a in axes]]
    header += [f"{c} {m}" for c in categories for m in ("Acc@30 ↑", "MedErr ↓")]
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join(["---"] * (1 + len(axes)) + ["---:"] * 2 * len(categories)) + "|"]
    settings = frame[axes].drop_duplicates().sort_values(axes, ascending=False)
    for _, setting in settings.iterrows():
        mask = np.logical_and.reduce([frame[a] == setting[a] for a in axes])
        group = frame[mask]
        best = {}
        for c in categories:
            means = group[group.category == c].groupby("method")[["test_acc30", "test_mederr"]]\
                .mean()
            if len(means) > 1:
                best[(c, "acc")] = means["test_acc30"].idxmax()
                best[(c, "err")] = means["test_mederr"].idxmin()
        for method in methods:
            rows = group[group.method == method]
            if rows.empty:
                continue
            cells = [method, *[_label(setting[a]) for a in axes]]
            for c in categories:
                sub = rows[rows.category == c]
                for key, column in (("acc", "test_acc30"), ("err", "test_mederr")):
                    text = _fmt(sub[column])
                    cells.append(f"**{text}**" if best.get((c, key)) == method and len(sub)
                                 else text)
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def compute_table(frame: pd.DataFrame) -> str:
    lines = ["| Method | Runs | Median wall time (s) | Total wall time (min) | Median steps | "
             "Median training GFLOPs | Early-stopped | Hit step cap | Cut the learning rate |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for method in sorted(frame["method"].unique(), key=_method_rank):
        rows = frame[frame.method == method]
        stopped = int((rows.stopped_by == "early_stopping").sum())
        capped = int((rows.stopped_by == "step_cap").sum())
        cut = int((rows.lr_cuts > 0).sum())
        lines.append(f"| {method} | {len(rows)} | {rows.wall_s.median():.0f} | "
                     f"{rows.wall_s.sum() / 60:.0f} | {rows.steps.median():.0f} | "
                     f"{rows.train_flops.median() / 1e9:.0f} | {stopped} | {capped} | {cut} |")
    return "\n".join(lines) + "\n"


def published_table(preset: str) -> str | None:
    from bench.paper_numbers import PUBLISHED

    if preset not in PUBLISHED:
        return None
    table, axis = PUBLISHED[preset]
    categories = ["aeroplane", "car", "chair"]
    lines = [f"| Method | {axis.capitalize()} | " +
             " | ".join(f"{c} Acc@30 | {c} MedErr" for c in categories) + " |",
             "|---|---|" + "---:|" * 6]
    for (method, setting), values in table.items():
        cells = " | ".join(f"{values[c][0]:.1f} | {values[c][1]:.1f}" for c in categories)
        lines.append(f"| {method} | {setting} | {cells} |")
    return "\n".join(lines) + "\n"


def write_figures(frame: pd.DataFrame, store, out: Path, name: str) -> list[str]:
    from bench import plots

    plt = plots._pyplot()
    import seaborn as sns

    written = []
    if frame["labels"].nunique() > 1:
        fig, axes = plt.subplots(2, frame.category.nunique(), figsize=(
            4 * frame.category.nunique(), 6), squeeze=False, dpi=110)
        for j, (category, rows) in enumerate(frame.groupby("category")):
            for i, metric in enumerate(("test_acc30", "test_mederr")):
                dodge = 0.2 if rows.method.nunique() > 1 else False  # seaborn needs 2+ hues
                sns.pointplot(rows, x="labels", y=metric, hue="method", errorbar="sd",
                              dodge=dodge, ax=axes[i, j], native_scale=False)
                axes[i, j].set(title=category if i == 0 else "", xlabel="labels (%)",
                               ylabel="Acc@30 (%)" if i == 0 else "MedErr (°)")
        fig.tight_layout()
        fig.savefig(out / f"{name}_vs_labels.png")
        plt.close(fig)
        written.append(f"{name}_vs_labels.png")
    curves = validation_curves(store, frame) if store is not None else pd.DataFrame()
    if not curves.empty:  # were runs still improving when they stopped?
        grid = sns.relplot(curves, x="step", y="val_acc30", hue="method", kind="line",
                           col="labels", row="category", errorbar="sd", height=2.4,
                           col_order=[f"{v:g}%" for v in sorted(frame["labels"].unique(),
                                                                 reverse=True)],
                           facet_kws=dict(margin_titles=True))
        grid.set_axis_labels("training step", "val Acc@30 (%)")
        grid.savefig(out / f"{name}_val_curves.png", dpi=110)
        plt.close(grid.figure)
        written.append(f"{name}_val_curves.png")
    # predicted-vs-true azimuth of seed 0 at 1% and 10%, per method and category
    for (method, category, labels), rows in frame[frame.seed == frame.seed.min()].groupby(
            ["method", "category", "labels"]):
        if labels not in (1.0, 10.0) and frame["labels"].nunique() > 1:
            continue
        run_id = rows.iloc[-1].run_id
        target = f"{name}_azimuth_{method}_{category}_{labels:g}.png"
        if _copy_artifact(store, run_id, "azimuth_scatter.png", out / target):
            written.append(target)
    ours = frame[frame.method.str.startswith("ours")].sort_values("labels", ascending=False)
    if not ours.empty and _copy_artifact(store, ours.iloc[0].run_id, "novel_views.png",
                                         out / f"{name}_novel_views.png"):
        written.append(f"{name}_novel_views.png")
    return written


def validation_curves(store, frame: pd.DataFrame) -> pd.DataFrame:
    """Validation Acc@30 at every evaluation of every run in ``frame`` (long format)."""
    rows = []
    for run in frame.itertuples():
        seen = set()
        # the last step is logged twice: during training, then after the best state is
        # restored; the curve keeps the first
        for metric in sorted(store.get_metric_history(run.run_id, "val_acc30"),
                             key=lambda m: m.timestamp):
            if metric.step not in seen:
                seen.add(metric.step)
                rows.append({"method": run.method, "category": run.category,
                             "labels": f"{run.labels:g}%", "step": metric.step,
                             "val_acc30": metric.value})
    return pd.DataFrame(rows)


def _copy_artifact(store, run_id: str, artifact: str, target: Path) -> bool:
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        try:
            path = store.download_artifacts(run_id, artifact, tmp)
        except Exception:
            return False
        shutil.copy(path, target)
    return True


def build_report(store, experiment_id: str, sweep: str, out: Path) -> Path:
    from bench.sweep import COMMANDS_SEPARATOR, SWEEP_TAG

    frame = runs_frame(store, experiment_id, sweep)
    if frame.empty:
        raise ConfigError(f"no finished runs of sweep {sweep!r} in the tracking store")
    parents = store.search_runs([experiment_id], f"tags.`{SWEEP_TAG}` = '{sweep}' and "
                                "tags.kind = 'sweep'")
    command = parents[0].data.tags.get("command", "?") if parents else "?"
    out.mkdir(parents=True, exist_ok=True)
    figures = write_figures(frame, store, out, sweep)
    preset = command.split()[2] if command.startswith("bench sweep") else sweep
    parts = [
        f"# Sweep `{sweep}`\n",
        f"Generated by `bench report {sweep}` from the MLflow store; the runs came from "
        + " and ".join(f"`{c.strip()}`" for c in command.split(COMMANDS_SEPARATOR)) + ".\n",
        f"- profile: {', '.join(sorted(frame.profile.unique()))}; dataset spec hash: "
        f"{', '.join(h[:12] for h in sorted(frame.dataset_hash.unique()))}",
        *[f"- stopping: {rule}" for rule in sorted(frame.stopping_rule.unique())],
        f"- code commit(s): {', '.join(sorted(frame.git_commit.unique()))}; "
        f"{len(frame)} finished runs",
        "- cells: test-split `mean ± std (n)` over seeds; best per column and setting in "
        "bold; Acc@30 in %, MedErr in degrees (geodesic error of the look-at rotation)\n",
        "## Results\n", markdown_table(frame),
        "## Compute\n", compute_table(frame),
    ]
    published = published_table(preset)
    if published:
        parts += ["## Published ShapeNet numbers (for reference only)\n",
                  "From Mariotti & Bilen (2020). Different data (ShapeNet renders) and scale: "
                  "not comparable in absolute terms with these procedural datasets.\n",
                  published]
    if figures:
        parts.append("## Figures\n")
        parts += [f"![{f}]({f})\n" for f in figures]
    path = out / f"{sweep}.md"
    path.write_text("\n".join(parts))
    return path


def report_command(args) -> int:
    from bench import tracking

    uri = args.tracking_uri or tracking.tracking_uri()
    store = tracking.client(uri)
    experiment = store.get_experiment_by_name(args.experiment)
    if experiment is None:
        raise ConfigError(f"no experiment {args.experiment!r} in {uri}")
    path = build_report(store, experiment.experiment_id, args.sweep, Path(args.out))
    print(path)
    return 0

"""Figures of a report: accuracy against labels, validation curves, run artifacts."""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import pandas as pd

from bench.metrics import PRIMARY, RESULT, UNCERTAINTY_AUROC, VAL_ACC30, surest
from bench.paths import write_atomically
from bench.run import plots
from bench.verdicts.arms import (
    ARM_AXES,
    PLAIN_VALUES,
    arm_labels,
    label_column,
    labelled_count,
    labels_label,
    sorted_values,
    varies,
)


def _labels(row: dict) -> str:
    label = labels_label(row["labels"], row.get("labelled_models"))
    return label if label.endswith("models") else f"{label}%"


def write_figures(frame: pd.DataFrame, curves: pd.DataFrame, out: Path, name: str,
                  store=None, recorded: dict | None = None, contrasts: tuple = ((), {})
                  ) -> tuple[dict, dict]:
    """Write every figure of a report into ``out``: those drawn from the records
    (``frame``, ``curves``; ``contrasts``: the verdict rows shown and each question's δ),
    then the per-run ones copied from the store's artefacts, or
    without a store the ``recorded`` ones that are in ``out`` already. Returns file name
    -> caption ("" for none) of all it shows, in the order the report shows them, and of
    the per-run ones the records list (without a store: ``recorded``, unchanged)."""

    # the verdict rows name arms as the report does; the figures' legends more briefly
    methods = dict(zip(frame.arm, frame.method, strict=True)) if "arm" in frame else {}
    frame = frame.assign(arm=arm_labels(frame))  # method, or method [augment=..., options]
    written: dict[str, str] = {}
    if varies(frame, "lam"):  # its own figure; seven arms against labels would be a tangle
        written.update(lambda_figure(frame, out, name))
    elif frame[label_column(frame)[0]].nunique() > 1:
        written.update(labels_figure(frame, out, name))
    written.update(contrast_figure(*contrasts, methods, out, name))
    written.update(selective_figure(frame, out, name))
    written.update(curves_figure(frame, curves, out, name))
    kept = {f: caption for f, caption in (recorded or {}).items() if (out / f).is_file()}
    if store is None:  # the records keep their list though ``out`` lacks some files
        return {**written, **kept}, dict(recorded or {})
    frame = frame[few_arms(frame)]
    per_run = azimuth_figures(frame, store, out, name, kept)
    per_run.update(novel_view_figures(frame, store, out, name, kept))
    return {**written, **per_run}, per_run


def labels_figure(frame: pd.DataFrame, out: Path, name: str) -> dict[str, str]:
    """Acc@30 and MedErr against the label percent (or the labelled-model count, in a grid
    of counts), one panel per category and metric."""
    import seaborn as sns

    column, axis_name = label_column(frame)

    plt = plots.pyplot()
    # One legend under both rows: drawn inside an axis it covered the 1% points.
    legend_rows = math.ceil(frame.arm.nunique() / 2)
    height = 6 + 0.25 * legend_rows
    fig, axes = plt.subplots(2, frame.category.nunique(), figsize=(
        max(4 * frame.category.nunique(), 6), height), squeeze=False, dpi=110)
    arms = list(pd.unique(frame.arm))  # one colour per arm in every panel
    for j, (category, rows) in enumerate(frame.groupby("category")):
        for i, metric in enumerate(m.name for m in RESULT):
            dodge = 0.2 if rows.arm.nunique() > 1 else False  # seaborn needs 2+ hues
            sns.pointplot(rows, x=column, y=metric, hue="arm", hue_order=arms,
                          errorbar="sd", dodge=dodge, ax=axes[i, j], native_scale=False)
            axes[i, j].set(title=category if i == 0 else "", xlabel=axis_name.lower(),
                           ylabel="Acc@30 (%)" if i == 0 else "MedErr (°)")
    handles, names = axes[0, 0].get_legend_handles_labels()
    for ax in axes.flat:
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    fig.legend(handles, names, loc="lower center", ncol=2, frameon=False)
    fig.tight_layout(rect=(0, 0.25 * legend_rows / height + 0.01, 1, 1))
    write_atomically(out / f"{name}_vs_labels.png", lambda path: fig.savefig(path))
    plt.close(fig)
    return {f"{name}_vs_labels.png": ""}


def curves_figure(frame: pd.DataFrame, curves: pd.DataFrame, out: Path, name: str
                  ) -> dict[str, str]:
    """Validation Acc@30 during training: were runs still improving when they stopped?"""
    import seaborn as sns

    curves = validation_curves(frame, curves)
    if curves.empty:
        return {}
    # panels from the most labels to the fewest, as the tables
    order = list(dict.fromkeys(label_facets(frame.sort_values(label_column(frame)[0],
                                                              ascending=False))))
    grid = sns.relplot(curves, x="step", y=VAL_ACC30, hue="arm", kind="line",
                       col="labels", row="category", errorbar="sd", height=3, aspect=1.5,
                       col_order=order, facet_kws=dict(margin_titles=True))
    grid.set_axis_labels("training step", "val Acc@30 (%)")
    write_atomically(out / f"{name}_val_curves.png", lambda path: grid.savefig(path, dpi=110))
    plots.pyplot().close(grid.figure)
    return {f"{name}_val_curves.png": (
        "Validation Acc@30 during training, mean ± std over seeds. Each arm's curve ends at "
        "its median run's last evaluation, so every point averages at least half of its "
        "runs.")}


def azimuth_figures(frame: pd.DataFrame, store, out: Path, name: str,
                    kept: dict | None = None) -> dict[str, str]:
    """Predicted against true azimuth at 1% and 10% (at every count in a grid of model
    counts, whose percents differ by category), per arm and category, copied from the
    artefacts of the lowest seed (see _lowest_seed_figure for a store without it)."""
    written, kept = {}, kept or {}
    column, _ = label_column(frame)
    for (method, arm, category, labels), rows in frame.groupby(
            ["method", "arm", "category", "labels"]):
        if (labels not in (1.0, 10.0) and frame["labels"].nunique() > 1
                and column != "labelled_models"):
            continue
        most_views = rows[rows.views == rows.views.max()]
        target = (f"{name}_azimuth_{method}{_variant(method, arm)}_{category}_"
                  f"{_file_labels(rows, column)}.png")
        run = _lowest_seed_figure(most_views, store, "azimuth_scatter.png", out / target, kept)
        if run is not None:
            written[target] = f"{arm}, {category}, {label_setting(run, column)}, seed {run.seed}."
        elif target in kept:
            written[target] = kept[target]
    return written


def selective_figure(frame: pd.DataFrame, out: Path, name: str) -> dict[str, str]:
    """Acc@30 of the surest share of test images against that share, for the runs that
    carry an uncertainty: one line per arm and label percent, one panel per category."""
    from bench import geometry

    rows = frame[frame.get(UNCERTAINTY_AUROC.name, pd.Series(index=frame.index,
                                                             dtype=float)).notna()]
    if rows.empty:
        return {}
    shares = [*geometry.SURE_SHARES, 100]
    long = pd.concat([rows.assign(kept=share, acc30=rows[surest(RESULT[0], share)])
                      for share in shares])
    long["arm, labels"] = long.arm + ", " + long["labels"].map("{:g}%".format)
    plt = plots.pyplot()
    import seaborn as sns

    grid = sns.relplot(long, x="kept", y="acc30", hue="arm, labels", col="category", kind="line",
                       marker="o", errorbar="sd", height=3, aspect=1.3)
    grid.set_axis_labels("surest test images kept (%)", "Acc@30 (%)")
    write_atomically(out / f"{name}_selective.png", lambda path: grid.savefig(path, dpi=110))
    plt.close(grid.figure)
    return {f"{name}_selective.png": (
        "Selective prediction: Acc@30 of the test images a run is surest of, mean ± std "
        "over seeds; a flat line means the uncertainty does not rank the errors.")}


VERDICT_COLOURS = {"ahead": "tab:green", "behind": "tab:red", "equivalent": "tab:blue",
                   "undecided": "tab:gray"}


def contrast_figure(rows: list[dict], deltas: dict, methods: dict, out: Path,
                    name: str) -> dict[str, str]:
    """Each planned contrast against a regression arm: the mean paired difference in
    Acc@30 with its 95% interval (the one with the test models where the runs have it),
    the question's ±δ band and the verdict, one panel per category. ``deltas``: question
    name -> δ; ``methods``: arm name -> method."""
    chosen = [r for r in rows if r["planned"] and methods.get(r["a"]) == "regression"
              and r[PRIMARY]["ci"] is not None]
    if not chosen:
        return {}
    categories = list(dict.fromkeys(r["category"] for r in chosen))
    most = max(sum(r["category"] == c for r in chosen) for c in categories)
    plt = plots.pyplot()
    # one panel above another: side by side, a panel's long contrast names run into the
    # panel on its left
    fig, axes = plt.subplots(len(categories), 1, figsize=(5.5, (1.2 + 0.45 * most)
                                                          * len(categories)),
                             squeeze=False, dpi=110)
    for ax, category in zip(axes[:, 0], categories, strict=True):
        mine = [r for r in chosen if r["category"] == category]
        delta = max(deltas[r["question"]] for r in mine)
        ax.axvspan(-delta, delta, color="0.9", zorder=0)
        ax.axvline(0, color="0.5", lw=0.8)
        for y, row in enumerate(mine):
            result = row[PRIMARY]
            low, high = result.get("ci_test") or result["ci"]
            word = result["verdict"].split(":")[0].split(" (")[0]
            kind = ("ahead" if word == "B ahead" else "behind" if word == "A ahead"
                    else "equivalent" if word.startswith("equivalent") else "undecided")
            ax.errorbar(result["mean"], y, xerr=[[result["mean"] - low], [high - result["mean"]]],
                        fmt="o", color=VERDICT_COLOURS[kind], capsize=3)
            shown = {"ahead": "B ahead", "behind": "A ahead"}.get(kind, word)
            at = f", look {result['look']}" if result.get("look") else ""
            ax.annotate(f"{shown} (n={result['n']}{at})", (1.01, y), xycoords=("axes fraction",
                        "data"), va="center", fontsize=8, color=VERDICT_COLOURS[kind])
        ax.set_yticks(range(len(mine)), [f"B {r['b']} − A {r['a']}, {_labels(r)}"
                                        for r in mine], fontsize=8)
        ax.set_ylim(len(mine) - 0.5, -0.5)
        ax.set_title(category)
    axes[-1, 0].set_xlabel("paired difference in Acc@30 (points)")
    fig.tight_layout()
    # tight: the arms' names and the verdicts lie outside the axes
    write_atomically(out / f"{name}_contrasts.png",
                     lambda path: fig.savefig(path, bbox_inches="tight"))
    plt.close(fig)
    return {f"{name}_contrasts.png": (
        "Each method against regression, seed by seed: the mean paired difference in "
        "Acc@30 with its 95% interval (covering the test models' sampling where the runs "
        "have per-model numbers), the grey band ±δ of the question, and the verdict "
        "(green: ahead, red: behind, blue: equivalent, grey: undecided).")}


def few_arms(frame: pd.DataFrame) -> pd.Series:
    """Which runs get per-run figures (azimuth scatter, novel views): all, unless an arm
    setting takes more than three values; of those only the two ends and the plain value
    are kept (λ = 0, auto and 10×auto of the λ preset), one figure per arm being too many
    to look at."""

    keep = pd.Series(True, index=frame.index)
    for axis in (a for a in ARM_AXES if a in frame):
        values = sorted_values(frame, axis)
        if len(values) > 3:
            shown = {"", values[0], values[-1], PLAIN_VALUES.get(axis)}
            keep &= frame[axis].isin(shown)
    return keep


def lambda_figure(frame: pd.DataFrame, out: Path, name: str) -> dict[str, str]:
    """Test Acc@30 and MedErr against λ, one column per category and label percent: each
    seed's runs joined by a thin line (a seed fixes the labelled set, so the lines are the
    paired comparison), the mean and its 95% t interval in black, and each method without
    a λ (regression) as a dashed line with its interval shaded."""
    from bench.verdicts import stats

    plt = plots.pyplot()
    values = sorted_values(frame, "lam")
    panels = [(c, x) for c in sorted(frame.category.unique())
              for x in sorted(frame["labels"].unique(), reverse=True)]
    fig, axes = plt.subplots(2, len(panels), figsize=(4.2 * len(panels), 6.4), squeeze=False,
                             dpi=110)
    for j, (category, labels) in enumerate(panels):
        rows = frame[(frame.category == category) & (frame["labels"] == labels)]
        tuned = rows[rows.lam != ""].assign(x=lambda r: r.lam.map(values.index))
        for i, metric in enumerate(RESULT):
            ax, column = axes[i, j], metric.name
            for _, seed in tuned.sort_values("x").groupby("seed"):
                ax.plot(seed.x, seed[column], color="0.7", lw=0.8, marker=".", ms=4)
            for x, at in tuned.groupby("x"):
                low, high = stats.t_interval(at[column])
                mean = at[column].mean()
                ax.errorbar([x], [mean], yerr=[[mean - low], [high - mean]] if math.isfinite(low)
                            else None, color="k", marker="o", ms=5, capsize=3)
            for k, (method, base) in enumerate(rows[rows.lam == ""].groupby("method")):
                colour = f"C{k}"
                low, high = stats.t_interval(base[column])
                ax.axhline(base[column].mean(), color=colour, ls="--", lw=1,
                           label=f"{method} (n = {len(base)})")
                if math.isfinite(low):
                    ax.axhspan(low, high, color=colour, alpha=0.12, lw=0)
            ax.set_xticks(range(len(values)), [v.replace("*", "×") for v in values],
                          rotation=30)
            ax.tick_params(labelbottom=i == 1)  # the λ names once per column
            ax.set(title=f"{category}, {labels:g}% labels" if i == 0 else "",
                   xlabel="λ" if i else "", ylabel=f"{metric.label} ({metric.unit})")
            if i == 0 and j == 0 and ax.get_legend_handles_labels()[0]:
                ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    target = f"{name}_vs_lam.png"
    write_atomically(out / target, lambda path: fig.savefig(path))
    plt.close(fig)
    methods = ", ".join(sorted(frame.loc[frame.lam != "", "method"].unique()))
    return {target: f"Test split, {methods} at each λ: grey lines join one seed's runs, "
                    "black is the mean and its 95% t interval; a dashed line and band is a "
                    "method without λ (mean and interval over its seeds)."}


# the sentence of a novel-view caption that a report redoes over the seeds it has
IDENTITY_RATIO = "Identity ratio of this cell over seeds"


def novel_view_figures(frame: pd.DataFrame, store, out: Path, name: str,
                       kept: dict | None = None) -> dict[str, str]:
    """Per decoder arm and category, the novel views of one run (the label percent closest
    to 10%, the most views per model, the lowest seed, as azimuth_figures): 4 test inputs,
    each beside its 12 decoded views, captioned with the identity ratio of that run's
    cell."""
    written, kept = {}, kept or {}
    column, _ = label_column(frame)
    decoders = frame[frame.identity_ratio.notna()] if "identity_ratio" in frame else frame[:0]
    several_views = decoders.views.nunique() > 1 if len(decoders) else False
    for (method, arm, category), rows in decoders.groupby(["method", "arm", "category"]):
        chosen = rows.assign(distance=(rows.labels - 10).abs(), fewer=-rows.views
                             ).sort_values(["distance", "fewer"]).iloc[0]
        cell_runs = rows[(rows.labels == chosen.labels) & (rows.views == chosen.views)]
        views = f"_{chosen.views}views" if several_views else ""
        target = (f"{name}_novel_views_{method}{_variant(method, arm)}_{category}_"
                  f"{_file_labels(cell_runs, column)}{views}.png")
        run = _lowest_seed_figure(cell_runs, store, "novel_views.png", out / target, kept)
        ratios = cell_runs.identity_ratio  # of every seed the records hold, not the figure's
        identity = f"{IDENTITY_RATIO}: {ratios.mean():.2f} (n = {len(ratios)})."
        if run is None and target in kept:
            written[target] = f"{kept[target].split(IDENTITY_RATIO)[0].rstrip()} {identity}"
        elif run is not None:
            setting = label_setting(run, column) + (f", {run.views} views per model"
                                                   if several_views else "")
            written[target] = (
                f"{arm}, {category}, {setting}, seed {run.seed}: each row is a test "
                "input, then its embedding decoded every 30° of azimuth at 20° elevation. "
                f"{identity}")
    return written


def _file_labels(rows: pd.DataFrame, column: str) -> str:
    """The label setting of ``rows`` (one setting) as a file-name part: "5models" in a grid
    of labelled-model counts (``column``, label_column's) or where labels_label reads a
    count, else the percent ("10")."""
    count = labelled_count(rows)
    if column == "labelled_models" and count is not None:
        return f"{int(count)}models"
    return labels_label(rows.labels.iloc[0], count).replace(" labelled models", "models")


def _variant(method: str, arm: str) -> str:
    """What an arm adds to its method's name ("ours [colour_offset=False]"), as a file-name
    part ("_colour_offset_False"); "" for the method's own arm."""
    variant = "".join(c if c.isalnum() else "_" for c in arm[len(method):]).strip("_")
    return f"_{variant}" if variant else ""


def validation_curves(frame: pd.DataFrame, curves: pd.DataFrame) -> pd.DataFrame:
    """Validation Acc@30 at every evaluation of every run in ``frame`` (long format, from
    the records' curves), up to the step where half of each arm's runs have stopped."""
    if curves.empty:
        return pd.DataFrame()
    runs = frame[["cell", "method", "arm", "category", "labels"]].assign(
        labels=label_facets(frame))
    curves = curves.merge(runs, on="cell")
    if curves.empty:
        return curves
    # Runs stop at different steps, so the mean at a late step is over the few runs that
    # trained longest, and it jumps when one stops (one seed alone drew a 25-point step at
    # car 1%). End each arm's curve at the median run's last step: every point shown
    # averages at least half of the arm's runs.
    cell = ["arm", "category", "labels"]
    last = curves.groupby(cell + ["cell"]).step.max().groupby(cell).median().rename("end")
    curves = curves.join(last, on=cell)
    return curves[curves.step <= curves.end].drop(columns=["cell", "end"])


def label_facets(frame: pd.DataFrame) -> pd.Series:
    """Each run's label setting as a panel names it: "1%", or "10 labelled models" in a
    grid of model counts (whose categories do not share their percents)."""
    column, _ = label_column(frame)
    unit = "%" if column == "labels" else " labelled models"
    return frame[column].map(lambda value: f"{value:g}{unit}")


def label_setting(run, column: str) -> str:
    """One run's labels as a caption says them: "1% labels", or "5 labelled models
    (0.19%)" in a grid of model counts (``column``, from label_column, names which)."""
    if column == "labelled_models":
        return f"{run.labelled_models:g} labelled models ({run.labels:g}%)"
    return f"{run.labels:g}% labels"


def _lowest_seed_figure(runs: pd.DataFrame, store, artifact: str, target: Path,
                        kept: dict):
    """The run whose ``artifact`` the store copied to ``target``: the run of lowest seed
    among ``runs``. A sweep resumed from run records has its first seeds' runs in an
    earlier, perhaps deleted, store: then the figure an earlier report made (``kept``:
    file -> caption, in ``out`` already) stays, so that a report's figures do not change
    seed, or vanish for an arm that stopped, with each new store; without one the lowest
    seed the store holds. None: nothing copied."""
    for position, (_, run) in enumerate(runs.sort_values("seed").iterrows()):
        if _copy_artifact(store, run.run_id, artifact, target):
            return run
        if position == 0 and target.name in kept:
            return None
    return None


def _copy_artifact(store, run_id: str, artifact: str, target: Path) -> bool:
    with tempfile.TemporaryDirectory() as tmp:
        try:
            path = store.download_artifacts(run_id, artifact, tmp)
        except Exception:
            return False
        write_atomically(target, lambda temporary: shutil.copy(path, temporary))
    return True

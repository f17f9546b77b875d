"""`bench report SWEEP`: a sweep's report, from its run records.

The records come from the tracking store (and are written under ``reports/data/SWEEP/``)
or, with ``--from``, from such a folder alone. A report is a list of sections (SECTIONS),
each a function of one ``View``: the runs it shows, the verdicts of the sweep's declared
questions (bench/report/verdicts.py) for those runs, and the figures.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pandas as pd

from bench.errors import ConfigError
from bench.paths import sweep_name, write_atomically
from bench.report import aggregate, contrast_tables, paper_check, plan, tables
from bench.report import records as records_
from bench.report.arms import label_column, with_arm_names
from bench.report.figures import write_figures
from bench.report.looks import planned_look_seeds, sweep_verdicts
from bench.report.verdicts import Question, shown

DATA_FOLDER = records_.DATA


@dataclasses.dataclass
class View:
    """What one report shows: a part (or all) of a sweep's runs and their verdicts."""

    records: records_.Records
    frame: pd.DataFrame  # the runs shown, categories named with their datasets
    categories: list
    questions: list[Question]
    rows: list[dict]  # the verdict rows whose arms are shown, renamed as shown
    family_sizes: dict  # question name -> contrasts in its whole family
    name: str
    invocation: str
    figures: dict = dataclasses.field(default_factory=dict)
    against: tuple | None = None  # (other sweep's name, paired rows)
    replayed: dict | None = None  # a sweep in rounds: its rounds under the rule now


def build_report(records: records_.Records, out: Path, where=None, name: str | None = None,
                 store=None, against: records_.Records | None = None) -> dict:
    """Write OUT/NAME.md (NAME: the sweep's, unless given) and its figures from the
    records, showing the runs that ``where`` selects, with the verdicts of the whole
    sweep's questions; ``store``: where the per-run figures come from (else the records
    name those already in ``out``). Returns the files, tables and the summary."""
    name = name or records.sweep
    everything = records_.by_dataset(records.runs)
    frame = records_.by_dataset(records_.select_runs(records.runs, where or {}))
    if frame.empty:
        raise ConfigError(f"no finished run of sweep {records.sweep!r} matches --where")
    categories = records_.dataset_categories(everything)
    questions, verdicts = sweep_verdicts(records)
    replayed = mark_unasked(verdicts, records)
    selection = "".join(f" --where {key}={value}" for key, values in (where or {}).items()
                        for value in sorted(values))
    view = View(records, with_arm_names(frame), categories, questions, shown(verdicts, frame),
                {q.name: next((r["family"] for r in verdicts if r["question"] == q.name),
                              q.family) for q in questions}, name,
                f"bench report {records.sweep}{selection}" + (f" --as {name}"
                                                               if name != records.sweep else ""))
    view.replayed = replayed
    if against is not None:
        compared = contrast_tables.against_rows(frame, records_.by_dataset(records_.select_runs(
            against.runs, where or {})))
        if not compared:
            raise ConfigError(f"sweeps {records.sweep!r} and {against.sweep!r} share no "
                              "finished cell")
        view.against = (against.sweep, compared)
    out.mkdir(parents=True, exist_ok=True)
    view.figures, per_run = write_figures(
        view.frame, records.curves, out, name, store, records.figures.get(name),
        (view.rows, {q.name: q.delta for q in questions}))
    records.figures[name] = per_run
    records.reports[name] = {key: sorted(values) for key, values in (where or {}).items()}
    path = out / f"{name}.md"
    text = "\n".join(part for section in SECTIONS for part in section(view))
    write_atomically(path, lambda temporary: temporary.write_text(text))
    return {"written": [str(path), *(str(out / f) for f in view.figures)],
            "tables": {"results": tables.summary_rows(frame), "verdicts": view.rows},
            "summary": short_summary(view, path)}


def mark_unasked(rows: list[dict], records: records_.Records) -> dict | None:
    """A sweep in rounds, its rounds taken again under the rule as it is now
    (bench/sweep/rounds.py replay): each decided contrast whose deciding pairs include runs
    that rule would not have asked for gets ``unasked`` in its Acc@30 result. Returns the
    replay with the contrasts it decides, or None for a sweep not run in rounds."""
    from bench.report.verdicts import PRIMARY, is_decided
    from bench.sweep.rounds import planned_looks, replay

    plan = records.round_plan
    if not plan or records.runs.empty:
        return None
    found = replay(records)
    seed_of = dict(zip(records.runs.cell, records.runs.seed, strict=True))
    look_seeds = planned_look_seeds(plan, planned_looks(plan["first"], plan["step"],
                                                        plan["max_seeds"]))
    for row in rows:
        result = row[PRIMARY]
        if not row["planned"] or not is_decided(result["verdict"]):
            continue
        bound = look_seeds[result["look"] - 1] if result.get("look") else math.inf
        result["unasked"] = any(c in found["unasked"] and seed_of[c] < bound
                                for c in row["cells_a"] + row["cells_b"])
    _, again = sweep_verdicts(found["records"], descriptive=False)
    found["decided"] = sum(is_decided(r[PRIMARY]["verdict"]) for r in again if r["planned"])
    found["planned"] = sum(r["planned"] for r in again)
    return found


def header(view: View) -> list[str]:
    frame, commands = view.frame, view.records.commands
    shows_part = len(view.frame) < len(view.records.runs)
    return [
        f"# Sweep `{view.records.sweep}`" + (f": `{view.name}`" if view.name != view.records.sweep
                                             else "") + "\n",
        *summary_lines(view),
        f"Generated by `{view.invocation}` from the sweep's run records "
        f"(`{DATA_FOLDER}/{view.records.sweep}/`)"
        + (", showing the runs that match its --where" if shows_part else "")
        + "; the runs came from "
        + (f"`{commands[0]}`.\n" if len(commands) == 1 else
           f"these {len(commands)} commands, in order (a sweep skips the cells an earlier "
           "one finished):\n\n" + "\n".join(f"  1. `{c}`" for c in commands) + "\n"),
        f"- profile: {', '.join(sorted(frame.profile.unique()))}; dataset spec hash: "
        f"{', '.join(h[:12] for h in sorted(frame.dataset_hash.unique()))}",
        *[f"- stopping: {rule}" for rule in sorted(frame.stopping_rule.unique())],
        protocol_line(frame),
        f"- code commit(s): {', '.join(sorted(frame.git_commit.unique()))}; "
        f"{len(frame)} finished runs" + reused_note(frame),
        "- cells: test-split `mean ± std [95% t interval] (n)` over seeds; Acc@30 in %, "
        "MedErr in degrees (geodesic error of the look-at rotation)",
        "- **bold** (Acc@30 only) = the verdict engine puts that method ahead of every other "
        "method in its setting (Verdicts); no bold = not decided\n",
        *questions_lines(view)]


def summary_lines(view: View) -> list[str]:
    """What the report found, first: per question, how many of its contrasts shown are
    decided and, per setting, the arms in the order the decided ones give (as the front
    page, bench/report/index.py), and the collapsed runs."""
    from bench.report.index import chain, setting_label
    from bench.report.tables import collapses
    from bench.report.verdicts import PRIMARY, is_decided

    lines = ["**In short** (`>` ahead, `~` within the margin, `?` undecided, `·` not compared; "
             "mean Acc@30 differences in points).\n"]
    for question in view.questions:
        planned = [r for r in view.rows if r["planned"] and r["question"] == question.name]
        if not planned:
            continue
        decided = sum(is_decided(r[PRIMARY]["verdict"]) for r in planned)
        lines.append(f"Question `{question.name}`: {decided} of the {len(planned)} planned "
                     f"contrasts shown are decided (δ = {question.delta:g}, margin "
                     f"±{question.margin:g}).")
        by_setting: dict[str, list[dict]] = {}
        for row in planned:
            by_setting.setdefault(setting_label(row), []).append(row)
        lines += [f"- {setting}: {chain(rows)}"
                  for setting, rows in by_setting.items()
                  if any(is_decided(r[PRIMARY]["verdict"]) for r in rows)]
    count, total = collapses(view.frame.test_acc30)
    lines.append(f"\n{count} of the {total} runs collapsed (Collapsed runs).\n")
    return ["\n".join(lines) + "\n"]


def questions_lines(view: View) -> list[str]:
    lines = ["## Questions\n",
             "Each verdict below belongs to one declared question of the sweep; its Holm "
             "family is every planned contrast of the question over the whole sweep, "
             "whatever part of it this report shows.\n",
             "| Question | What it asks | Runs | α | δ (Acc@30 points) | Equivalence margin | "
             "Family (contrasts) | Shown here |", "|---|---|---|---:|---:|---:|---:|---:|"]
    for q in view.questions:
        runs = "; ".join(f"{k} ∈ {{{', '.join(v)}}}" for k, v in q.where) or "all"
        here = sum(r["planned"] for r in view.rows if r["question"] == q.name)
        alpha = f"{q.alpha:g}" + (f" over {q.looks} looks" if q.looks > 1 else "")
        lines.append(f"| {q.name} | {q.text} | {runs} | {alpha} | {q.delta:g} | "
                     f"{q.margin:g} | {view.family_sizes[q.name]} | {here} |")
    return ["\n".join(lines) + "\n"]


TUNING_PRESETS = ("mt_tuning", "fixmatch_tuning", "tuning")


def tuning(view: View) -> list[str]:
    """A tuning sweep chooses on validation: that table comes first and decides; the test
    table below it is for reference only."""
    if sweep_name(view.records.preset) not in TUNING_PRESETS:
        return []
    return ["## Validation split (this decides the tuning)\n",
            "The restored best state's validation numbers. Choose the setting from this "
            "table only; the test table below is not used for the choice.\n",
            tables.markdown_table(view.frame, view.categories, split="val"),
            "The tuning budget of each method: its trials and the label seeds each ran on "
            "(every method gets the same number of runs).\n",
            tables.budget_table(view.frame)]


def rounds(view: View) -> list[str]:
    """A sweep run in rounds (bench sweep --until-decided): what each look decided."""
    if not view.records.rounds and not view.records.round_plan:
        return []
    return ["## Rounds\n",
            "The sweep added seeds in rounds (`bench/sweep/rounds.py`): after each, the verdict "
            "engine looked at the runs, and only the arms with a contrast still undecided, "
            "and decidable within the most seeds, got more. Each look tested at α/looks. A "
            "contrast keeps the verdict of the first look that decided it (its pairs say "
            "which look): the later seeds its arms got for other contrasts don't undo it.\n",
            "\n".join(f"- {line}" for line in view.records.rounds) + "\n"
            if view.records.rounds else "No round has ended yet.\n",
            *plan.round_in_progress(view.records),
            *([plan.rounds_table(view.records)] if view.records.round_plan else []),
            *replay_lines(view)]


def replay_lines(view: View) -> list[str]:
    """What the rounds would have been under the rule as the code has it now."""
    found = view.replayed
    if found is None:
        return []
    marked = sum(bool(r["test_acc30"].get("unasked")) for r in view.rows if r["planned"])
    lines = ["The same rounds taken again on these records under the rule as it is now "
             "(`bench/sweep/rounds.py` replay: the exact power of `bench/report/power.py`, "
             "one family for both verdict words): "
             + "; ".join(found["records"].rounds) + f". It decides {found['decided']} of "
             f"the {found['planned']} planned contrasts. "
             f"{len(found['unasked'])} of the {len(view.records.runs)} runs are ones it "
             "would not have asked for"
             + (f"; {marked} verdicts shown rest on some of them, marked † in Verdicts. "
                "They stay valid verdicts: the bound over the looks holds for any rule of "
                "which arms go on, so a look with more runs than the rule asks for is still "
                "a look at α/looks" if marked else "; no verdict shown rests on them")
             + "." + (f" It would have run {len(found['short'])} arms further than the "
                      "records go." if found["short"] else "") + "\n"]
    return lines


def results(view: View) -> list[str]:
    return ["## Results (test split)\n",
            tables.markdown_table(view.frame, view.categories, contrasts=view.rows)]


def _section(title: str, text: str, table: str | None) -> list[str]:
    return [f"## {title}\n", text, table] if table else []


def labelled(view: View) -> list[str]:
    return _section("What the label percents mean",
                    "A label percent is of the training models (every view of a labelled "
                    "model is labelled). The labelled training models and the labelled "
                    "validation images each setting gave, over its runs:\n",
                    tables.labelled_table(view.frame, view.categories))


def verdicts(view: View) -> list[str]:
    return _section("Verdicts", VERDICT_TEXT, contrast_tables.verdict_table(view.rows))


VERDICT_TEXT = (
    "The planned contrasts: the pairs of arms of one category and label percent that "
    "differ in one thing (the method, or one setting such as the augmentation). Each has "
    "one word, on Acc@30 (`bench/report/verdicts.py`): **B ahead** / **A ahead** (B: the "
    "first-named arm) when the paired t-test's adjusted p is under α (α/looks for a sweep "
    "in rounds) and the 95% interval that also covers the sampling of the fixed test models "
    "excludes 0; **equivalent within ±m** when the two one-sided tests (TOST) give an "
    "adjusted p under that level and the (1 − 2 × level) interval with the test models lies "
    "inside ±m (90% for one look at α = 0.05); both words where both pass. The t-tests and "
    "the TOSTs of a question's whole family are adjusted together (Holm's step-down with "
    "Shaffer's count: a contrast's two nulls cannot both be true), so the chance of any "
    "false word, either kind, is at most α. Otherwise **undecided**, with the pairs that "
    "would detect a difference of δ at 80% power at level α/K (K: the family's size) given "
    "the observed spread, or, where the pairs already would, the difference seen. No verdict "
    "under 5 pairs. A contrast decided at an earlier look shows that look's difference and, "
    "after it, that of all the pairs the records hold. "
    "The interval with the test models adds the variance over test models of each "
    "model's seed-mean difference, over the number of models, to the squared standard "
    "error over seeds. MedErr is secondary and has no verdict words (Paired differences).\n")


def collapsed(view: View) -> list[str]:
    return _section("Collapsed runs", COLLAPSE_TEXT,
                    tables.collapses_table(view.frame, view.categories))


COLLAPSE_TEXT = (
    f"A run has collapsed when its test Acc@30 is under {tables.COLLAPSE_BELOW:.1f}%, the "
    "most a constant prediction can score when the test azimuths spread round the circle. "
    "A collapse is a seed's whole result, so it moves a paired mean by its full size over "
    "the pairs; the verdicts keep them (the engine's error-rate simulation, "
    "tests/sweep/test_error_rate.py, holds α with collapses in every arm).\n")


def across_categories(view: View) -> list[str]:
    column, name = label_column(view.frame)
    return _section(
        "Across categories",
        "One answer beside the per-category verdicts: each arm against the reference arm "
        "(augmented regression where it ran) over every category of a dataset and setting "
        "(`bench/report/aggregate.py`). The aggregate "
        "ΔAcc@30 is the mean over categories of the mean paired difference; P(improvement) is "
        "the mean over categories of the chance that a run of the arm beats a run of the "
        "reference (ties count half). The intervals are stratified bootstrap percentile "
        "intervals (runs resampled within each category). Descriptive: no verdict words.\n",
        aggregate.aggregate_table(view.frame, column, name))


def against_paper(view: View) -> list[str]:
    found = paper_check.paper_section(view.records.preset, view.rows, view.frame,
                                      view.questions)
    return _section(*found) if found else []


def transfer(view: View) -> list[str]:
    return _section(
        "Does the ordering transfer between datasets?",
        "Each planned contrast (Verdicts) of a category on one dataset beside the same "
        "contrast on another: its difference, interval and verdict on each, and how far the "
        "two differences are apart (Welch's t on the two estimates, each with a standard "
        "error that covers its own test models, since the datasets' runs see different "
        "models and are not paired). \"yes\": the same decided verdict on both; \"only on\": "
        "decided on one; \"reversed\": ahead both ways.\n",
        contrast_tables.transfer_table(view.rows))


def gaps(view: View) -> list[str]:
    return _section(
        "The same arm on each dataset",
        "Each arm's test numbers on one dataset and on another, and the gap between them: "
        "Welch's t (the datasets' runs see different models, so they are not paired), whose "
        "Acc@30 standard errors cover each dataset's test models as well as its seeds. "
        "Descriptive: unadjusted, no verdict. At 100% labels it says how much harder one "
        "dataset is than the other.\n",
        contrast_tables.dataset_gap_table(view.frame, view.categories))


def paired(view: View) -> list[str]:
    return _section(
        "Paired differences",
        "B − A over the seeds both have (a seed fixes the labelled subset, so a pair saw the "
        "same labels): mean difference, its 95% t interval and the paired t-test (neither "
        "reported under 3 pairs), for planned contrasts the Holm-adjusted t and TOST p-values "
        "and the verdict (see Verdicts; the other pairs are exploratory: unadjusted, no "
        "verdict), and the Wilcoxon signed-rank test (not reported under 5 pairs). MedErr: "
        "unadjusted and without verdict. Positive ΔAcc@30 and negative ΔMedErr favour B.\n",
        contrast_tables.paired_table(view.rows))


def spread(view: View) -> list[str]:
    return _section(
        "Where the spread comes from",
        "Arms run on crossed label seeds (which models are labelled, for training and for "
        "validation) and seeds (initialisation and draw order): the standard deviation of "
        "test Acc@30 (points) that each explains, from the two variance components of a "
        "one-way random-effects model with the label seed as the factor (the ANOVA estimator "
        "for unbalanced designs).\n", contrast_tables.spread_table(view.frame, view.categories))


def per_seed(view: View) -> list[str]:
    return _section("Per-seed values",
                    "Test Acc@30 (%) / MedErr (°) of every run, by seed: the numbers every "
                    "table above is computed from.\n",
                    tables.per_seed_table(view.frame, view.categories))


def diagnostics(view: View) -> list[str]:
    return (_section("Front/back flips", FLIPS_TEXT, tables.flips_table(view.frame,
                                                                         view.categories))
            + _section("Azimuth or elevation?", ANGLES_TEXT,
                       tables.angles_table(view.frame, view.categories))
            + _section("Mirror folds", MIRRORS_TEXT,
                       tables.mirrors_table(view.frame, view.categories))
            + _section("Selective prediction", SELECTIVE_TEXT,
                       tables.selective_table(view.frame, view.categories))
            + _section("Test models under full supervision", FACING_TEXT,
                       tables.facing_table(view.frame, view.categories)))


FLIPS_TEXT = ("Test split: the share of errors above 150°, and Acc@30 if a prediction could "
              "also match the true camera turned 180° in azimuth. The last column is how much "
              "of the Acc@30 shortfall the paper's §4.4 symmetric solution explains.\n")
ANGLES_TEXT = ("Test split, from each run's predictions: the median absolute error of each "
               "angle (azimuth the short way round), and the share of azimuth errors of "
               "60-120°, a side view taken for a front or back one or the other way round.\n")
MIRRORS_TEXT = (
    "Test split, from each run's predictions: the Acc@30 points gained if a prediction could "
    "also match the true camera mirrored in a vertical plane through the object: the plane "
    "of the 90° and 270° cameras (azimuth a taken for 180° − a, the fold in the 1% azimuth "
    "scatters) or the plane of the 0° and 180° cameras (a taken for −a). In the procedural "
    "families, whose front faces the 0° camera, the first takes a view from the front for "
    "one from the back on the same side, the second a left view for a right one. The flips "
    "above are both mirrors at once.\n")
SELECTIVE_TEXT = (
    "Methods that say how sure they are of each test image (FisherMatch: the entropy of its "
    "distribution): Acc@30 (%) and MedErr (°) of the images each run is surest of, mean ± "
    "std (n) over seeds, then the AUROC of the uncertainty for telling errors above 30° from "
    "the rest (1: every such error is less sure than every right answer; 0.5: chance). A "
    "method whose uncertainty ranks its errors gains Acc@30 as it keeps fewer images.\n")
FACING_TEXT = ("Each test model's mean absolute azimuth error (the short way round) over its "
               "views and the runs at 100% labels, worst first: a model whose error is near "
               "180° is likely turned round against the others in the dataset (flagged above "
               "150°).\n")


def against(view: View) -> list[str]:
    if view.against is None:
        return []
    other, rows = view.against
    return _section(f"Against `{other}`",
                    f"The cells this sweep shares with sweep `{other}` (equal identity: the "
                    "same config and seed, e.g. before and after a change to a method), "
                    "paired cell by cell: this sweep's number minus the other's, the 95% t "
                    "interval over the pairs, the paired t-test and Holm's adjustment over "
                    "the arms.\n", contrast_tables.against_table(rows, view.records.sweep, other))


def compute(view: View) -> list[str]:
    return ["## Compute\n", tables.compute_table(view.frame)] + _section(
        "Does the decoder generate conditionally?",
        "On the validation split, at the best state: the reconstruction error of I' decoded "
        "from f_e(I) at the predicted camera, divided by the error with the embedding of "
        "another model's view (identity ratio) or at another view's camera (pose ratio). "
        "About 1: that input is ignored.\n",
        tables.diagnostics_table(view.frame, view.categories))


def published(view: View) -> list[str]:
    return _section("Published ShapeNet numbers (for reference only)",
                    "From Mariotti & Bilen (2020). Different data (ShapeNet renders) and "
                    "scale: not comparable in absolute terms with these procedural datasets.\n",
                    tables.published_table(sweep_name(view.records.preset)))


def figures(view: View) -> list[str]:
    if not view.figures:
        return []
    return ["## Figures\n", *(f"![{f}]({f})\n" + (f"\n{caption}\n" if caption else "")
                              for f, caption in view.figures.items())]


SECTIONS = (header, tuning, rounds, results, labelled, verdicts, collapsed, across_categories,
            against_paper, transfer, gaps, paired, spread, per_seed, diagnostics, against,
            compute, published, figures)


def short_summary(view: View, path: Path) -> str:
    """The report in brief, GitHub-flavoured Markdown for a CI job's summary page or a
    pull-request comment: results, verdicts (and whether they transfer between
    datasets), one line of compute, where the rest is."""
    frame = view.frame
    minutes = frame.wall_s.sum() / 60
    spent = f"{minutes / 60:.1f} h" if minutes >= 60 else f"{minutes:.1f} min"
    verdict_text = contrast_tables.verdict_table(view.rows)
    transfer_text = contrast_tables.transfer_table(view.rows)
    parts = [f"### viewbench: `{view.name}`\n",
             f"{len(frame)} finished runs ({', '.join(sorted(frame.profile.unique()))} "
             f"profile), {spent} of run wall time; test split, mean ± std [95% t "
             f"interval] (n) over seeds.\n",
             tables.markdown_table(frame, view.categories, contrasts=view.rows)]
    if verdict_text:
        parts += ["Planned contrasts, with their questions' verdicts:\n", verdict_text]
    if transfer_text:
        parts += ["The same contrasts on each dataset:\n", transfer_text]
    if view.against:
        parts += ["The same cells against the other sweep:\n",
                  contrast_tables.against_table(view.against[1], view.records.sweep,
                                                view.against[0])]
    parts.append(f"Full report: `{path}` (from `{view.invocation}`).\n")
    return "\n".join(parts)


VALIDATION_WORDS = {"full": "the whole validation split",
                    "budget": "as many labelled validation images as labelled training "
                              "images (`--val-labels budget`)"}
SELECTION_WORDS = {"best": "the checkpoint with the best validation Acc@30 is tested",
                   "last": "no early stopping; the last state is tested (`--select last`)"}


def protocol_line(frame: pd.DataFrame) -> str:
    """The validation set and the checkpoint selection of the runs, each value named."""
    def words(values, known, number):
        return "; ".join(known.get(v) or number.format(v) for v in sorted(values))

    return ("- validation: " + words(frame["val_labels"].unique(), VALIDATION_WORDS,
                                     "{0} labelled validation images (`--val-labels {0}`)")
            + "; selection: " + words(frame["select"].unique(), SELECTION_WORDS, "{}"))


def reused_note(frame: pd.DataFrame) -> str:
    """Which of the runs this sweep reused from other sweeps rather than trained."""
    reused = frame.reused_from[frame.reused_from != ""].value_counts()
    if reused.empty:
        return ""
    return (f", {reused.sum()} of them reused from the same cells (identity and code "
            "version) of other sweeps: " + ", ".join(f"`{sweep}` ({count})" for sweep, count
                                                  in sorted(reused.items())))



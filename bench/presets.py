"""Sweep presets as data, and their expansion into cells (one resolved RunConfig each).

A preset maps axes to values; every combination is one cell, crossed with its seeds.
Special keys: ``seeds`` (seed count per label percent), ``defaults`` (settings a run flag
replaces) and the ``settings`` axis (dicts of run settings set together). A preset may also
be a list of such grids: its cells are those of every grid (e.g. a full-supervision
reference beside the semi-supervised arms, in one sweep and one report).
"""

from __future__ import annotations

import dataclasses
from itertools import product

from bench.cells import cell_id
from bench.config import RunConfig, method_options, resolve
from bench.errors import ConfigError
from bench.registry import METHODS

EVERY_CATEGORY = "*"  # a preset's category axis: every category of the cells' dataset
EVERY = [EVERY_CATEGORY]

# Full supervision on real aeroplanes and their procedural twin: how much harder real
# shapes are, and whether any real model faces the other way.
REAL_AEROPLANE_FULL = dict(method=["regression"], labels=[100], category=["aeroplane"],
                           dataset=["real-aeroplane", "procedural-aeroplane"],
                           augment=["light"], seeds={100: 5})

# Each preset's axes (or a list of such grids); every combination is one cell (before
# --seeds).
PRESETS: dict[str, dict | list[dict]] = {
    "table1": dict(method=["regression", "ours"], labels=[100, 25, 10, 5, 1],
                   category=EVERY),
    # The supervised baseline runs too, so every method has a paired reference, and
    # each method both with and without the shared perturbations (bench/augment.py).
    "table2": dict(method=["regression", "mean_teacher", "ours"], labels=[10, 1],
                   augment=["none", "light"], category=EVERY,
                   seeds={10: 5, 1: 10}),  # the 1% cells hang on the labelled set
    # Mean Teacher's consistency weight and EMA, chosen on the validation split.
    "mt_tuning": dict(method=["mean_teacher"], labels=[10], category=["car"],
                      method_options=[(("consistency", c), ("ema", e))
                                      for c in (1.0, 10.0, 30.0) for e in (0.99, 0.999)],
                      seeds={10: 2}),
    # FixMatch's agreement threshold tau, chosen on the validation split.
    "fixmatch_tuning": dict(method=["fixmatch"], labels=[10, 1], category=["car"],
                            augment=["light"], seeds={10: 1, 1: 1},
                            method_options=[(("tau", t),) for t in (10.0, 20.0, 40.0)]),
    # FixMatch against the supervised baseline with the same shared perturbation.
    "fixmatch": dict(method=["regression", "fixmatch"], labels=[10, 1], category=["car"],
                     augment=["light"], seeds={10: 3, 1: 3}),
    # The protocol itself: full validation labels, a labelled validation set the size
    # of the labelled training set (the default), and no validation at all (fixed length,
    # last state).
    "protocol": dict(method=["regression", "mean_teacher", "ours", "fixmatch"],
                     labels=[1], category=["car"], augment=["light"], seeds={1: 10},
                     settings=[{"val_labels": "full"}, {"val_labels": "budget"},
                               {"val_labels": "full", "select": "last"}]),
    # Every method tuned alike: the same number of trials (its defaults before the
    # tuning and three changes of its main knobs), chosen on the default budgeted
    # validation set, on label seeds that no test sweep uses (those start at 0). The
    # trials name the values they tried, so the chosen defaults do not change the cells.
    "tuning": dict(method=["regression", "mean_teacher", "ours", "fixmatch"], labels=[1],
                   category=["car"], augment=["light"], label_seed=[100, 101],
                   seeds={1: 1}, trials={
                       "regression": [{"lr": lr} for lr in (1e-3, 3e-4, 3e-3, 1e-2)],
                       "mean_teacher": [{"method_options": (("consistency", 10.0),) + more}
                                        for more in ((), (("consistency", 1.0),),
                                                     (("consistency", 30.0),),
                                                     (("ema", 0.999),))],
                       "ours": [{"lr": 1e-3}, {"lam": "0.3*auto", "lr": 1e-3},
                                {"lam": "3*auto", "lr": 1e-3}, {"lr": 3e-3}],
                       "fixmatch": [{"method_options": (("weight", 1.0),) + more}
                                    for more in ((), (("tau", 20.0),), (("weight", 0.3),),
                                                 (("weight", 3.0),))]}),
    # Table 2 under the realistic protocol (the default budgeted validation set and the
    # tuned defaults), every semi-supervised method beside
    # regression with the same shared perturbation (Mean Teacher and FixMatch perturb
    # their own views too; that is part of the method).
    "table2_realistic": dict(
        method=["regression", "mean_teacher", "ours", "fixmatch"], labels=[1, 10],
        category=["car", "chair"], seeds={1: 10, 10: 5},
        trials={"regression": [{"augment": "none"}, {"augment": "light"}],
                "ours": [{"augment": "none"}, {"augment": "light"}],
                "mean_teacher": [{"augment": "light"}], "fixmatch": [{"augment": "light"}]}),
    # Real aeroplanes (FlightGear's, datasets/real-aeroplane.toml) beside their procedural
    # twin (the same model count, views and background) at two label ratios: does the
    # ordering of the methods transfer? A report names each category with its dataset.
    "real_aeroplane": [
        dict(method=["regression", "mean_teacher", "ours", "fixmatch"], labels=[10, 25],
             dataset=["real-aeroplane", "procedural-aeroplane"], category=["aeroplane"],
             seeds={10: 5, 25: 5},
             trials={"regression": [{"augment": "none"}, {"augment": "light"}],
                     "ours": [{"augment": "light"}], "mean_teacher": [{"augment": "light"}],
                     "fixmatch": [{"augment": "light"}]}),
        REAL_AEROPLANE_FULL],
    # The full-supervision grid alone.
    "real_aeroplane_full": REAL_AEROPLANE_FULL,
    # Views per model at one training-set size (that of 2 views), with the baseline.
    "table3": dict(method=["regression", "ours"], labels=[10], views=[2, 5, 10],
                   truncate_to_views=[2], category=EVERY),
    # λ = 0 trains f_v on the labels alone: regression beside it says whether it
    # matches the supervised baseline, seed by seed.
    "lambda": dict(method=["regression", "ours"], labels=[10, 1], category=EVERY,
                   lam=["0", "0.1*auto", "0.3*auto", "auto", "3*auto", "10*auto"]),
    # The octahedron by default; `--dataset default --category car` gives the paper's
    # cars without labels, into the same sweep.
    "unsupervised": dict(method=["ours"], labels=[0], category=EVERY,
                         defaults=dict(dataset="octahedron")),
    "smoke": dict(method=["regression", "mean_teacher", "ours", "ours_jax"],
                  labels=[50, 10], category=["car"], profile=["smoke"]),
}


# The questions each preset is run to answer (bench/report/verdicts.py's Question, as
# keyword arguments); a preset without any gets one: every planned contrast of its runs.
QUESTIONS: dict[str, list[dict]] = {}


def declared_questions(preset: str) -> list:
    """The preset's declared questions (verdicts.Question); [] where it declares none."""
    from bench.report.verdicts import Question

    preset_grids(preset)  # an unknown preset: the same error as for its grids
    return [Question.from_dict(q, f"preset {preset}") for q in QUESTIONS.get(preset, [])]


def preset_grids(preset: str) -> list[dict]:
    """The grids of one preset (copies: expanding them must not change the table)."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown sweep preset {preset!r}; known: {', '.join(PRESETS)}")
    grids = PRESETS[preset]
    return [dict(grid) for grid in (grids if isinstance(grids, list) else [grids])]


DEFAULT_SEEDS = 3
SETTINGS_AXIS = "settings"  # an axis whose values are dicts of run settings, set together
TRIALS = "trials"  # method -> its own list of settings dicts, one cell each (for tuning)


class NoCells(ConfigError):
    """A flag narrows a grid of the preset to nothing."""


def expand(preset: str, seeds: int | None, base: dict, keep: dict,
           label_seeds: int | None = None) -> list[RunConfig]:
    """All cells of a preset, narrowed by ``keep`` (axis -> allowed values). ``seeds``
    None: the preset's seed count per label percent, else DEFAULT_SEEDS. ``label_seeds``
    K crosses K label seeds (which models are labelled) with the seeds (initialisation
    and draw order); None: one seed sets both. Of a preset of several grids, a grid that
    ``keep`` narrows to nothing is left out; an error only if all are."""
    if seeds is not None and seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {seeds}")
    if label_seeds is not None and label_seeds < 1:
        raise ConfigError(f"--label-seeds must be >= 1, got {label_seeds}")
    cells, empty = [], []
    grids = preset_grids(preset)
    for grid in grids:
        try:
            cells += _grid_cells(grid, seeds, base, keep, label_seeds, len(grids) == 1)
        except NoCells as error:
            empty.append(f"{error} in preset {preset}")
    if not cells and empty:
        raise NoCells(empty[0])
    # Seed-major: a sweep stopped part-way leaves every arm with the same seeds, which is
    # what the paired comparisons of its report need.
    return sorted(cells, key=lambda cell: (cell.seed, cell.label_seed))


def _grid_cells(grid: dict, seeds: int | None, base: dict, keep: dict,
                label_seeds: int | None, swap_methods: bool) -> list[RunConfig]:
    """One grid's cells. ``swap_methods``: --method replaces the grid's methods (ours_jax
    for ours) rather than narrowing them; in a preset of several grids it narrows, so a
    grid keeps its own methods."""
    seeds_by_labels = grid.pop("seeds", {})
    trials = grid.pop(TRIALS, {})
    # a preset's defaults are settings, not axes: a run flag replaces them
    base = {**grid.pop("defaults", {}), **{k: v for k, v in base.items() if v is not None}}
    if grid["category"] == [EVERY_CATEGORY]:
        from bench.data.spec import load_spec

        # the dataset the cells resolve to (a --profile or --dataset flag can change it)
        narrowed = {axis: values[0] for axis, values in keep.items()
                    if axis in ("profile", "dataset") and len(values) == 1}
        grid["category"] = list(load_spec(resolve({**base, **narrowed}).dataset).categories)
    for axis, allowed in keep.items():
        if axis not in grid or (axis == "method" and swap_methods):
            grid[axis] = allowed
            continue
        grid[axis] = [v for v in grid[axis] if any(_same(v, a) for a in allowed)]
        if not grid[axis]:
            raise NoCells(f"--{axis} leaves no cells")
    axes = list(grid)
    cells = []
    for values in product(*(grid[a] for a in axes)):
        overrides = {**{k: v for k, v in base.items() if v is not None},
                     **dict(zip(axes, values, strict=True))}
        overrides.update(overrides.pop(SETTINGS_AXIS, None) or {})
        count = seeds or seeds_by_labels.get(overrides.get("labels"), DEFAULT_SEEDS)
        crossed = [{}] if label_seeds is None else [{"label_seed": label} for label in
                                                    range(label_seeds)]
        cells += [resolve({**overrides, **trial, "seed": seed, **label})
                  for trial in trials.get(overrides.get("method"), [{}])
                  for seed in range(count) for label in crossed]
    return cells


def _same(a, b) -> bool:
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)


def own_options_only(cells: list[RunConfig]) -> list[RunConfig]:
    """A sweep's --set options go to the cells whose method has them (--set points=128
    changes ours, not regression); an option no method of the sweep has is an error.
    Cells that become one (regression on every λ of the lambda preset) are kept once."""
    fields = {}
    for method in {c.method for c in cells}:
        fields[method] = {f.name for f in dataclasses.fields(METHODS.load(method).Options)}
    given = {name for c in cells for name, _ in c.method_options}
    unknown = given - set().union(*fields.values())
    if unknown:
        raise ConfigError(f"no method of this sweep has the option(s) {', '.join(sorted(unknown))}")
    own = [_without_defaults(dataclasses.replace(c, method_options=tuple(
        (k, v) for k, v in c.method_options if k in fields[c.method]))) for c in cells]
    return list({cell_id(c): c for c in own}.values())


def _without_defaults(cell: RunConfig) -> RunConfig:
    """The cell less the options that only restate what its method and profile give
    anyway (λ = auto of the lambda preset): it is then the same cell as the other
    presets' default one, so a sweep can reuse that run instead of training it again."""
    options_cls = METHODS.load(cell.method).Options
    wanted = method_options(options_cls, cell)
    kept = list(cell.method_options)
    for option in cell.method_options:
        fewer = [o for o in kept if o != option]
        if method_options(options_cls, dataclasses.replace(cell, method_options=tuple(fewer))) \
                == wanted:
            kept = fewer
    return dataclasses.replace(cell, method_options=tuple(kept))



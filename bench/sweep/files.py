"""Sweep files (sweeps/*.toml, or a user's PATH.toml), and their expansion into cells (one
resolved RunConfig each).

A sweep file holds one or more ``[[grid]]`` tables and the ``[[question]]`` tables its
report answers (bench/verdicts/rule.py). A grid maps axes to values; every combination
is one cell, crossed with its seeds. Special keys: ``seeds`` (seed count per label
percent), ``defaults`` (settings a run flag replaces), the ``settings`` axis (tables of
run settings set together) and ``trials`` (per method, its own list of settings, one cell
each). The cells of a file are those of every grid (e.g. a full-supervision reference
beside the semi-supervised arms, in one sweep and one report).
"""

from __future__ import annotations

import dataclasses
from itertools import product
from pathlib import Path

from bench.config import RunConfig, method_option, method_options, resolve
from bench.data.spec import with_label_percent
from bench.errors import ConfigError
from bench.paths import PRESETS, SWEEP_DIR
from bench.registry import METHODS
from bench.sweep.cells import cell_id
from bench.verdicts.questions import declared_questions, paper_labels, read_sweep_file

EVERY_CATEGORY = "*"  # a preset's category axis: every category of the cells' dataset
# a grid's axes: any run setting, and its special keys
GRID_KEYS = (*(f.name for f in dataclasses.fields(RunConfig)), "lam", "settings", "seeds",
             "defaults", "trials")


def portable_preset(preset: str) -> str:
    """``preset`` as a record names it: a path to a shipped sweep file by the file's name,
    so that the recorded command, and a report that reads the sweep file again, work from
    any checkout, not only from the folder the sweep ran in."""
    path = Path(preset)
    if preset.endswith(".toml") and path.stem in PRESETS \
            and path.resolve() == (SWEEP_DIR / path.name).resolve():
        return path.stem
    return preset


def load_sweep(preset: str) -> dict:
    """A sweep file, read and checked: its grids (as expand takes them), questions and
    about."""
    path, data = read_sweep_file(preset)
    paper_labels(preset)  # checked before any run, though only a report reads it
    grids = data.get("grid")
    if not isinstance(grids, list) or not grids or not all(isinstance(g, dict) for g in grids):
        raise ConfigError(f"{path}: a sweep file needs at least one [[grid]] table")
    return {"grids": [_grid(g, path) for g in grids], "about": str(data.get("about", "")),
            "questions": data.get("question", [])}


def _grid(table: dict, path: Path) -> dict:
    """One [[grid]] table as expand takes it: method options as (name, value) pairs, the
    seed counts keyed by label percent."""
    unknown = set(table) - set(GRID_KEYS)
    if unknown:
        raise ConfigError(f"{path}: a grid has no axis {', '.join(sorted(unknown))}; its axes "
                          "are run settings (bench run --help) and seeds, defaults, settings, "
                          "trials")
    for axis in ("method", "labels" if "labelled_models" not in table else "labelled_models",
                 "category"):
        if not isinstance(table.get(axis), list) or not table[axis]:
            raise ConfigError(f"{path}: every grid lists its {axis} (a non-empty array)")
    for axis, values in table.items():
        if axis not in ("seeds", "defaults", "trials") and not (isinstance(values, list)
                                                                 and values):
            raise ConfigError(f"{path}: grid axis {axis} is a non-empty array, got {values!r}")
    if not all(isinstance(m, str) for m in table["method"]):
        raise ConfigError(f"{path}: grid axis method takes method names, got "
                          f"{table['method']!r}")
    if not all(isinstance(s, dict) for s in table.get(SETTINGS_AXIS, [])):
        raise ConfigError(f"{path}: grid axis {SETTINGS_AXIS} takes tables of run settings, "
                          f"got {table[SETTINGS_AXIS]!r}")
    for key in ("defaults", "trials"):
        if not isinstance(table.get(key, {}), dict):
            raise ConfigError(f"{path}: a grid's {key} is a table, got {table[key]!r}")
    if not all(isinstance(t, list) and t for t in table.get("trials", {}).values()):
        raise ConfigError(f"{path}: each method's trials are a non-empty array of tables")
    _check_axis_values(table, path)
    _check_axis_values({k: [v] for k, v in table.get("defaults", {}).items()}, path)
    grid = dict(table)
    if "seeds" in grid:
        grid["seeds"] = _seed_counts(table, path)
    unknown_trials = set(table.get("trials", {})) - set(table["method"])
    if unknown_trials:
        raise ConfigError(f"{path}: trials for {', '.join(sorted(unknown_trials))}, which "
                          "the grid's method axis does not list")
    if "method_options" in grid:
        grid["method_options"] = [_options(o, path) for o in grid["method_options"]]
    if "trials" in grid:
        grid["trials"] = {method: [_trial(t, path) for t in trials]
                          for method, trials in grid["trials"].items()}
    return grid


MOST_SEEDS = 10_000  # a seed count a sweep file may ask for (more is a typo)


def _check_axis_values(table: dict, path: Path) -> None:
    """Each run-setting axis's values of the setting's type: numbers for a number (a
    boolean or a string is not one), whole numbers for a count, and labelled-model
    counts of at least one (0 would mean "use the percent")."""
    kinds = {f.name: type(f.default) for f in dataclasses.fields(RunConfig)}
    for axis, values in table.items():
        kind = kinds.get(axis)
        if kind not in (int, float) or not isinstance(values, list):
            continue
        for value in values:
            if isinstance(value, bool) or not isinstance(value, int | float) \
                    or (kind is int and not float(value).is_integer()):
                raise ConfigError(f"{path}: grid axis {axis} takes "
                                  f"{'whole numbers' if kind is int else 'numbers'}, got "
                                  f"{value!r}")
    if any(value < 1 for value in table.get("labelled_models", [])):
        raise ConfigError(f"{path}: labelled_models are counts of at least 1 (a percent "
                          "goes in labels)")


def _seed_counts(table: dict, path: Path) -> dict[float, int]:
    """The seeds table, keyed by the label values of the grid it names, each count a
    whole number in [1, MOST_SEEDS]."""
    axis = "labelled_models" if "labelled_models" in table else "labels"
    usage = (f"{path}: seeds maps a value of the grid's {axis} to a seed count, e.g. "
             '{"1" = 10}')
    if not isinstance(table["seeds"], dict):
        raise ConfigError(usage)
    counts = {}
    for key, count in table["seeds"].items():
        try:
            value = float(key)
        except ValueError:
            raise ConfigError(usage) from None
        if value not in [float(v) for v in table[axis]]:
            raise ConfigError(f"{path}: seeds names {axis} {key}, which the grid does not "
                              f"list ({', '.join(map(str, table[axis]))})")
        if isinstance(count, bool) or not isinstance(count, int) \
                or not 1 <= count <= MOST_SEEDS:
            raise ConfigError(f"{path}: seeds for {axis} {key} is a whole number of seeds "
                              f"in [1, {MOST_SEEDS}], got {count!r}")
        counts[value] = count
    return counts


def _options(table, path: Path) -> tuple:
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: method options are a table of name = value, got {table!r}")
    return tuple(table.items())


def _trial(trial, path: Path) -> dict:
    if not isinstance(trial, dict):
        raise ConfigError(f"{path}: a trial is a table of settings, got {trial!r}")
    if "method_options" in trial:
        return {**trial, "method_options": _options(trial["method_options"], path)}
    return trial


def preset_grids(preset: str) -> list[dict]:
    """The grids of one sweep file (fresh copies: expanding them changes them)."""
    return load_sweep(preset)["grids"]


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
        labels = overrides.get("labelled_models", overrides.get("labels"))
        count = seeds or seeds_by_labels.get(labels, DEFAULT_SEEDS)
        crossed = [{}] if label_seeds is None else [{"label_seed": label} for label in
                                                    range(label_seeds)]
        cells += [with_label_percent(resolve({**overrides, **trial, "seed": seed, **label}))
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


def declared_families(preset: str) -> dict[str, int]:
    """Each of the sweep file's questions' planned contrasts over the whole file, every
    grid, arm and setting of it, whatever part of it a command runs (--category,
    --methods, a first round): the family its verdicts are adjusted for from the start."""
    import pandas as pd

    from bench.report.records import varying_options
    from bench.verdicts.arms import by_dataset
    from bench.verdicts.rule import Question, planned_families

    cells = own_options_only(expand(preset, 1, {}, {}, None))
    frame = pd.DataFrame([{
        "cell": cell_id(c), "method": c.method, "category": c.category,
        "labels": float(c.labels), "views": c.views, "lam": str(method_option(c, "lam", "")),
        "lr": c.lr, "augment": c.augment, "precision": c.precision,
        "val_labels": c.val_labels, "select": c.select, "dataset": c.dataset,
        "options": {k: v for k, v in c.method_options if k != "lam"},
        "seed": c.seed, "label_seed": c.seed} for c in cells])
    frame = by_dataset(frame.assign(options=varying_options(frame)))
    return planned_families(frame, declared_questions(preset) or [Question()])

"""Train/val/test splits by model, nested labelled subsets and the views experiment.

Every view of a model lands in one split. The split of each category is written once to
``datasets/<spec>.splits.json`` and checked against the generator on every load.
Labelled subsets are prefixes of one seeded permutation of the training models, so the
1% models are inside the 5% ones, inside 10%, and so on.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass

import numpy as np

from bench.config import validation_images
from bench.data.cache import RenderedCategory, stable_int
from bench.data.spec import DatasetSpec, labelled_percent, split_sizes
from bench.errors import ConfigError


@dataclass
class ViewSet:
    """All views of some models: images (M, V, H, W, 3) uint8 and their viewpoints."""

    model_names: list[str]
    images: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    positions: np.ndarray

    @property
    def num_models(self) -> int:
        return len(self.model_names)

    @property
    def num_images(self) -> int:
        return int(self.images.shape[0] * self.images.shape[1])


@dataclass(frozen=True)
class LabelRequest:
    """What one run asks of its split (bench/data/prepare.py makes it from the run's
    settings): make_splits's one argument."""

    labels: float = dataclasses.field(metadata={
        "help": "--labels: the percent of training models that carry labels"})
    views: int = dataclasses.field(metadata={"help": "views kept per training model"})
    label_seed: int = dataclasses.field(default=0, metadata={
        "help": "picks the labelled training (and budgeted validation) models"})
    labelled_models: int = dataclasses.field(default=0, metadata={
        "help": "--labelled-models: this many labelled models instead (0: the percent)"})
    truncate_to_views: int = dataclasses.field(default=0, metadata={
        "help": "keep as many training models as give the training set its size at this "
                "many views per model (0: all)"})
    val_labels: str = dataclasses.field(default="full", metadata={
        "help": "labelled validation set: full, budget or a number of images"})


@dataclass(frozen=True)
class LabelledSet:
    """The labelled training models of one run, resolved once, when its data is split:
    which they are, how many, and what percent of the category's training models that is
    (the percent asked, or the percent a --labelled-models count is)."""

    indices: np.ndarray  # into the training split's models, sorted
    percent: float

    @property
    def count(self) -> int:
        return len(self.indices)


@dataclass
class Splits:
    train: ViewSet
    labelled: LabelledSet
    val: ViewSet
    test: ViewSet

    @property
    def unlabelled(self) -> np.ndarray:
        """Indices of the training models without labels."""
        return np.setdiff1d(np.arange(self.train.num_models), self.labelled.indices)


def split_models(spec: DatasetSpec, category: str, names: list[str]) -> dict[str, list[str]]:
    order = np.random.default_rng([spec.seed, stable_int(category), 2]).permutation(len(names))
    shuffled = [names[i] for i in order]
    n_train, n_val, _ = split_sizes(spec.split, len(names))
    return {"train": shuffled[:n_train], "val": shuffled[n_train:n_train + n_val],
            "test": shuffled[n_train + n_val:]}


def most_training_images(spec: DatasetSpec, category: str, views: int,
                         truncate_to_views: int = 0) -> int:
    """The training images a run can have, known from the spec before anything is
    rendered (make_splits may drop unreadable models, never add any)."""
    models = spec.training_models(category)
    if truncate_to_views:
        models = math.floor(models * truncate_to_views / views)
    return models * views


def count_for_percent(percent: float, num_models: int) -> int:
    """How many of ``num_models`` training models ``percent`` labels (at least one)."""
    if percent <= 0:
        return 0
    return min(num_models, max(1, int(round(percent / 100.0 * num_models))))


def pick_labelled(num_models: int, count: int, label_seed: int, category: str) -> np.ndarray:
    """Indices of ``count`` labelled training models: prefixes of one seeded permutation,
    so nested across percents and counts for one label seed."""
    order = np.random.default_rng([label_seed, stable_int(category), 3]).permutation(num_models)
    return np.sort(order[:count])


def labelled_set(request: LabelRequest, spec: DatasetSpec, category: str,
                 num_models: int) -> LabelledSet:
    """The run's labelled models, of the ``num_models`` its training split kept."""
    if request.labelled_models:
        count = min(request.labelled_models, num_models)
        percent = labelled_percent(spec, category, request.labelled_models)
    else:
        count, percent = count_for_percent(request.labels, num_models), request.labels
    return LabelledSet(pick_labelled(num_models, count, request.label_seed, category),
                       percent)


def validation_models(num_models: int, images: int, views: int, label_seed: int,
                      category: str) -> np.ndarray:
    """Indices of the validation models kept as labelled for a budget of ``images``
    validation images: at least one model; nested across budgets for one label seed."""
    keep = min(num_models, max(1, int(round(images / views))))
    order = np.random.default_rng([label_seed, stable_int(category), 4]).permutation(num_models)
    return np.sort(order[:keep])


def manifest_splits(spec: DatasetSpec, category: str, names: list[str]) -> dict[str, list[str]]:
    """The committed split of a category, written on first use and verified after."""
    expected = split_models(spec, category, names)
    path = spec.splits_path()
    stored = json.loads(path.read_text()) if path.exists() else {}
    if stored.get("spec_hash") not in (None, spec.digest()):
        stored = {}  # a new spec version gets a new manifest
    if category in stored.get("categories", {}):
        if stored["categories"][category] != expected:
            raise ConfigError(f"{path}: the split of {category!r} differs from what the spec "
                              f"generates; restore the file from git or delete it")
        return expected
    stored.setdefault("categories", {})[category] = expected
    stored["spec_hash"] = spec.digest()
    stored["note"] = "generated by bench render; model names per split"
    if not may_write_manifest(path):
        return expected
    try:
        path.write_text(json.dumps(stored, indent=1, sort_keys=True) + "\n")
    except OSError:
        pass  # a read-only checkout can still use splits it regenerates
    return expected


def may_write_manifest(path) -> bool:
    """A manifest is written beside a user's spec or into a source checkout's datasets/,
    never into an installed package (where a shipped spec without a manifest, such as
    symmetric, regenerates its split on every load instead)."""
    from pathlib import Path

    from bench import paths

    if Path(path).resolve().parent != paths.SPEC_DIR.resolve():
        return True
    return paths.is_source_checkout()


def make_splits(spec: DatasetSpec, rendered: RenderedCategory, request: LabelRequest) -> Splits:
    """Splits for one run.

    ``views`` keeps the first V views of every training model. With
    ``truncate_to_views = T > 0`` only as many training models are kept as make the
    training set the size it has with T views per model (the paper's multiview
    experiment, T = 2), so that every view count trains on the same number of images.
    ``val_labels`` keeps all validation models, or only those a label budget allows
    (validation_images); the test split is always whole. The labelled models are resolved
    here, once (labelled_set).
    """
    views, truncate_to_views = request.views, request.truncate_to_views
    total_views = rendered.images.shape[1]
    if views > total_views:
        raise ConfigError(f"--views {views} exceeds the {total_views} views rendered per model")
    if truncate_to_views and not 0 < truncate_to_views <= views:
        raise ConfigError(f"truncate_to_views must be in [1, views], got {truncate_to_views}")
    split = manifest_splits(spec, rendered.category, rendered.model_names)
    index = {name: i for i, name in enumerate(rendered.model_names)}

    def subset(names, view_count):
        rows = np.array([index[n] for n in names if n in index])  # unreadable ones dropped
        return ViewSet([rendered.model_names[i] for i in rows],
                       rendered.images[rows, :view_count], rendered.azimuth[rows, :view_count],
                       rendered.elevation[rows, :view_count],
                       rendered.positions[rows, :view_count])

    train = subset(split["train"], views)
    if truncate_to_views:
        keep = math.floor(train.num_models * truncate_to_views / views)
        train = subset(train.model_names[:keep], views)
    labelled = labelled_set(request, spec, rendered.category, train.num_models)
    val = subset(split["val"], total_views)
    budget = validation_images(request.val_labels, labelled.count * views)
    if budget is not None:
        kept = validation_models(val.num_models, budget, total_views, request.label_seed,
                                 rendered.category)
        val = subset([val.model_names[i] for i in kept], total_views)
    return Splits(train, labelled, val, subset(split["test"], total_views))

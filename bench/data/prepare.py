"""The dataset one run trains on, ready before the run starts: its spec checked against
the run's settings, its category rendered (once, into the cache) and split."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from bench.config import RunConfig, cache_dir
from bench.data import cache
from bench.data import spec as specs
from bench.data import splits as splitting
from bench.errors import ConfigError
from bench.paths import check_writable_folder


@dataclass(frozen=True)
class RunData:
    cfg: RunConfig  # with views = 0 replaced by the views the dataset has, and labels by
    #                 the percent its labelled models are (splits.labelled.percent)
    spec: specs.DatasetSpec
    rendered: cache.RenderedCategory
    splits: splitting.Splits


def label_seed(cfg: RunConfig) -> int:
    """The seed that picks the labelled models: --label-seed, else --seed."""
    return cfg.seed if cfg.label_seed < 0 else cfg.label_seed


def label_request(cfg: RunConfig) -> splitting.LabelRequest:
    """What the run's settings ask of its split."""
    return splitting.LabelRequest(
        labels=cfg.labels, views=cfg.views, label_seed=label_seed(cfg),
        labelled_models=cfg.labelled_models, truncate_to_views=cfg.truncate_to_views,
        val_labels=cfg.val_labels)


def checked_against(spec: specs.DatasetSpec, cfg: RunConfig) -> RunConfig:
    """``cfg`` with views = 0 resolved, once its settings are checked against what the spec
    says its category holds (no render needed): a ConfigError where they ask for more.
    A sweep checks every cell this way before it renders anything."""
    spec.check_category(cfg.category)
    if cfg.labelled_models:
        specs.labelled_percent(spec, cfg.category, cfg.labelled_models)
    if cfg.views > spec.views:
        raise ConfigError(f"--views {cfg.views} exceeds the {spec.views} views per model of "
                          f"dataset {spec.name}")
    if cfg.views == 0:
        cfg = dataclasses.replace(cfg, views=spec.views)
    if cfg.truncate_to_views and not 0 < cfg.truncate_to_views <= cfg.views:
        raise ConfigError(f"truncate_to_views must be in [1, views], got "
                          f"{cfg.truncate_to_views} with {cfg.views} views")
    most = splitting.most_training_images(spec, cfg.category, cfg.views, cfg.truncate_to_views)
    if cfg.batch_size > most:  # checked again after the render, once unreadable models go
        raise ConfigError(f"--batch-size {cfg.batch_size} exceeds the {most} training images "
                          "of this run")
    return cfg


def prepare_data(cfg: RunConfig, quiet: bool = False, before_render=None) -> RunData:
    """Check the run's settings against its dataset, render the category if the cache
    lacks it, and split it; a ConfigError before anything is rendered where it can be.
    ``before_render``: called once the settings have passed, before the cache is touched
    (the run checks its store there)."""
    spec = specs.load_spec(cfg.dataset)
    cfg = checked_against(spec, cfg)
    if before_render is not None:
        before_render()
    root = cache_dir(cfg)
    check_writable_folder(root, "the cache")
    cache.render_category(spec, root, cfg.category, cfg.workers, quiet=quiet)
    rendered = cache.load_category(spec, root, cfg.category)
    splits = splitting.make_splits(spec, rendered, label_request(cfg))
    if cfg.batch_size > splits.train.num_images:  # a batch drawn many times over: no use
        raise ConfigError(f"--batch-size {cfg.batch_size} exceeds the "
                          f"{splits.train.num_images} training images of this run")
    return RunData(dataclasses.replace(cfg, labels=splits.labelled.percent), spec, rendered,
                   splits)
